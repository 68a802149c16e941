"""The output folder of a batch: one batch at a time, a probe write, and what a killed run left; and
the missing folders of ``generate``'s outputs, made before the run and removed again when nothing was
written into them (:func:`make_folders`, :func:`remove_empty`).

A batch holds :class:`OutputLock` on ``OUTDIR/.warpcage.lock`` (``fcntl.flock``) while it runs. The
kernel releases the lock when its holder dies, however it dies (SIGKILL included), so a lock is never
stale: a batch killed half-way leaves a lock file that the next batch simply takes. The file holds the
holder's pid, for the message of the batch that finds it taken.

Under the lock, :func:`remove_leftovers` deletes the temporary files of :func:`warpcage.mesh.atomic_write`
that a killed run left behind (``.warpcage-*``): nothing else writes them, and no other batch can be
writing into the folder at that moment.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import os
import tempfile

from .mesh import InputError

LOCK_NAME = ".warpcage.lock"
TEMP_PATTERN = ".warpcage-*"  # atomic_write's and check_writable's temporary files
PROBE_BYTES = 64 * 1024  # what the probe write asks of the disk: a full one says so here, not mid-batch


class OutputLock:
    """The exclusive right to write one output folder, held from :meth:`acquire` to :meth:`release`.

    Raises
    ------
    InputError
        From :meth:`acquire`: another live process holds the folder.
    """

    def __init__(self, outdir: str):
        self.path = os.path.join(outdir, LOCK_NAME)
        self.fd: int | None = None

    def acquire(self) -> OutputLock:
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)  # not inherited by the workers
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _read_pid(fd)
                os.close(fd)
                if exc.errno not in (errno.EWOULDBLOCK, errno.EACCES):
                    raise InputError(f"could not lock the output folder {os.path.dirname(self.path)}: "
                                     f"{exc.strerror or exc}") from None
                who = f" (pid {holder})" if holder else ""
                raise InputError(f"the output folder {os.path.dirname(self.path)} is in use by another "
                                 f"warpcage batch{who}: wait for it to end, or use another folder") from None
            if _same_file(fd, self.path):  # not a file unlinked by a holder that just released it
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        self.fd = fd
        return self

    def release(self) -> None:
        """Remove the lock file and let go (unlinked first: a batch waiting on it then retries)."""
        if self.fd is None:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def probe_write(outdir: str) -> None:
    """Write and remove ``PROBE_BYTES`` in ``outdir``, flushed to the disk.

    Raises
    ------
    InputError
        The folder is read-only, full, or refuses files for any other reason.
    """
    try:
        fd, path = tempfile.mkstemp(prefix=".warpcage-probe-", dir=outdir)
    except OSError as exc:
        raise InputError(f"output folder is not writable: {outdir} ({exc.strerror or exc})") from None
    try:
        block = memoryview(b"\0" * PROBE_BYTES)
        while block:  # a nearly full disk takes part of a write, then refuses the rest
            block = block[os.write(fd, block):]
        os.fsync(fd)
    except OSError as exc:
        raise InputError(f"output folder cannot take files: {outdir} ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


def remove_leftovers(outdir: str) -> list[str]:
    """Delete the temporary files a killed run left in ``outdir`` (call it holding the lock);
    return their paths."""
    removed = []
    for path in glob.glob(os.path.join(glob.escape(outdir), TEMP_PATTERN)):
        if os.path.isfile(path) and not os.path.islink(path):
            os.unlink(path)
            removed.append(path)
    return removed


def make_folders(paths) -> list[str]:
    """Make the missing parent folders of the files ``paths``, as ``batch -o`` makes its folder; return
    the folders made, outermost first, for :func:`remove_empty` when the run writes nothing.

    Raises
    ------
    InputError
        A parent that exists and is not a folder, or a folder that cannot be made (what was made
        by this call is removed again).
    """
    made: list[str] = []
    for path in paths:
        folder = os.path.dirname(os.path.abspath(os.fspath(path)))
        missing = []
        while not os.path.exists(folder):
            missing.append(folder)
            folder = os.path.dirname(folder)
        if not os.path.isdir(folder):
            remove_empty(made)
            raise InputError(f"output folder is a file: {folder}")
        for new in reversed(missing):
            try:
                os.mkdir(new)
            except FileExistsError:
                continue
            except OSError as exc:
                remove_empty(made)
                raise InputError(f"could not make the output folder {new}: {exc.strerror or exc}") from None
            made.append(new)
    return made


def remove_empty(folders: list[str]) -> None:
    """Remove the folders of :func:`make_folders` that are still empty, innermost first."""
    for folder in reversed(folders):
        with contextlib.suppress(OSError):
            os.rmdir(folder)


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _same_file(fd: int, path: str) -> bool:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (mine.st_dev, mine.st_ino)
