"""Checks of a mesh file against its own length, before a reader allocates from what its header says.

A PLY header or an STL triangle count can claim billions of elements in a file of a few hundred bytes;
trimesh trusts some of these claims (an ASCII PLY that claims more faces than it holds loads with
the faces that are there; a binary STL of the wrong length is read again as ASCII and gives
nothing). :func:`check_mesh_file` reads the header itself, compares each claim with what the file
can hold, and scans text formats for what trimesh would read silently wrong (binary noise, OBJ face
index 0). Every problem is one line, for :class:`warpcage.mesh.InputError`. Memory stays bounded:
the body of a file is read in chunks, never whole.
"""

from __future__ import annotations

import os
import re

CHUNK = 1 << 22  # bytes read at a time when a whole file is scanned
PLY_HEADER_LIMIT = 1 << 20  # a PLY header longer than this is refused (real ones are a few hundred bytes)
STL_HEADER = 84  # 80 bytes of text, then the triangle count, uint32
STL_RECORD = 50  # normal, three corners (12 float32), attribute (uint16)

# PLY's scalar types and their sizes in bytes: the specification's names and those trimesh reads
PLY_SIZES = {
    "char": 1, "uchar": 1, "short": 2, "ushort": 2, "int": 4, "uint": 4, "float": 4, "double": 8,
    "int8": 1, "uint8": 1, "int16": 2, "uint16": 2, "int32": 4, "uint32": 4, "int64": 8, "uint64": 8,
    "float16": 2, "float32": 4, "float64": 8,
}
PLY_UNSIGNED = {"uchar", "ushort", "uint", "uint8", "uint16", "uint32", "uint64"}

_OBJ_INDEX_ZERO = re.compile(rb"[ \t]*f[ \t][^\n]*?(?<=[ \t])[+-]?0+(?=[/ \t\r\n]|$)", re.M)


class FileProblem(ValueError):
    """What is wrong with a mesh file, one line, without the file's name."""


def check_mesh_file(path: str) -> None:
    """Compare what ``path``'s header claims with its length, and scan text formats, by extension.

    PLY: the header's element counts against the bytes (binary) or lines (ASCII) after it. STL: a
    binary file's triangle count against its length. OFF: the counts line against the lines after
    it. OBJ and OFF: no NUL byte (binary data); OBJ: no face index 0. Other extensions pass.

    Raises
    ------
    FileProblem
        With a message such as "the header claims 2000000000 vertices but the file holds 120 bytes
        after the header".
    """
    ext = os.path.splitext(path)[1].lower()
    size = os.path.getsize(path)
    with open(path, "rb") as handle:
        if ext == ".ply":
            _check_ply(handle, size)
        elif ext == ".stl":
            _check_stl(handle, size)
        elif ext == ".off":
            _check_text(handle, "OFF", obj=False)
            handle.seek(0)
            _check_off(handle)
        elif ext == ".obj":
            _check_text(handle, "OBJ", obj=True)


def _plural(count: int, word: str) -> str:
    return f"{count} {word}" if count == 1 else f"{count} {word}s"


def _element_word(name: str, count: int) -> str:
    words = {"vertex": ("vertex", "vertices"), "face": ("face", "faces")}
    one, many = words.get(name, (f"'{name}' element", f"'{name}' elements"))
    return f"{count} {one if count == 1 else many}"


def _read_ply_header(handle) -> tuple[str, list, int]:
    """The format, the elements ``[(name, count, [(kind, ...)])]`` and the header's length in bytes."""
    head = handle.read(PLY_HEADER_LIMIT)
    match = re.search(rb"(?:^|\n)end_header[ \t]*(\r\n|\n|\r|$)", head)
    if not head.startswith(b"ply"):
        raise FileProblem("not a PLY file: it does not start with 'ply'")
    if match is None:
        if len(head) == PLY_HEADER_LIMIT:
            raise FileProblem(f"no 'end_header' line in the first {PLY_HEADER_LIMIT >> 20} MB")
        raise FileProblem("the header has no 'end_header' line (the file ends inside the header)")
    try:
        text = head[: match.start()].decode("ascii")
    except UnicodeDecodeError:
        text = head[: match.start()].decode("latin-1")
    fmt, elements = None, []
    for number, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if not words or words[0] in ("ply", "comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise FileProblem(f"header line {number}: unknown format '{line.strip()}'")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not re.fullmatch(r"\+?\d+", words[2]):
                raise FileProblem(f"header line {number}: an element needs a name and a count, got '{line.strip()}'")
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property":
            if not elements:
                raise FileProblem(f"header line {number}: a property before any element")
            if len(words) == 5 and words[1] == "list" and words[2] in PLY_SIZES and words[3] in PLY_SIZES:
                elements[-1][2].append(("list", words[2], words[3]))
            elif len(words) == 3 and words[1] in PLY_SIZES:
                elements[-1][2].append(("scalar", words[1]))
            else:
                raise FileProblem(f"header line {number}: unknown property '{line.strip()}'")
    if fmt is None:
        raise FileProblem("the header has no 'format' line")
    return fmt, elements, match.end()


def _check_ply(handle, size: int) -> None:
    fmt, elements, header = _read_ply_header(handle)
    left = size - header
    if fmt == "ascii":
        needed = sum(count for _, count, _ in elements)  # trimesh reads one element per line
        lines = _count_lines(handle, header)
        if lines < needed:
            claims = " and ".join(_element_word(name, count) for name, count, _ in elements)
            raise FileProblem(f"the header claims {claims} (one a line) but the file holds "
                              f"{_plural(lines, 'line')} after the header")
        return
    order = "<" if fmt == "binary_little_endian" else ">"
    at = header  # where the element starts, as far as it can be known
    for name, count, properties in elements:
        fixed = sum(PLY_SIZES[p[1]] for p in properties)  # each list at least its count, with no items
        if count * fixed > size - at:
            before = "" if at == header else f" and the {at - header} bytes of the elements before"
            raise FileProblem(f"the header claims {_element_word(name, count)} ({count} x {fixed} bytes at least) "
                              f"but the file holds {size - at} bytes after the header{before}")
        lists = [p for p in properties if p[0] == "list"]
        if not lists or count == 0:
            at += count * fixed
            continue
        # trimesh reads every list of an element as long as the first element's: the size follows
        record = _first_record_size(handle, at, properties, order)
        if record is None:
            raise FileProblem(f"the file is truncated: it ends before the first of the {_element_word(name, count)}")
        if count * record > size - at:
            raise FileProblem(f"the header claims {_element_word(name, count)} ({count} x {record} bytes, each as the "
                              f"first) but {size - at} bytes are left for them: the file is truncated, or its lists "
                              f"have different lengths (faces of different numbers of corners), which binary PLY "
                              f"is not read with")
        at += count * record
    if at != size:
        raise FileProblem(f"the binary data does not match the header: it describes {at - header} bytes, the file "
                          f"holds {left} after the header (extra bytes, or lists of different lengths, such as "
                          f"faces of different numbers of corners, which binary PLY is not read with)")


def _first_record_size(handle, at: int, properties, order: str) -> int | None:
    """The byte size of the element record at ``at``, reading its list counts; None past the end."""
    import struct

    codes = {1: "b", 2: "h", 4: "i", 8: "q"}
    size = 0
    for prop in properties:
        if prop[0] == "scalar":
            size += PLY_SIZES[prop[1]]
            continue
        _, count_type, item_type = prop
        width = PLY_SIZES[count_type]
        handle.seek(at + size)
        raw = handle.read(width)
        if len(raw) < width:
            return None
        if count_type.startswith("float"):
            raise FileProblem(f"a list's count is declared {count_type}: it must be an integer type")
        code = codes[width].upper() if count_type in PLY_UNSIGNED else codes[width]
        items = struct.unpack(order + code, raw)[0]
        if items < 0:
            raise FileProblem(f"a list of the binary data has a negative length ({items})")
        size += width + items * PLY_SIZES[item_type]
    return size


def _count_lines(handle, start: int) -> int:
    """Lines from byte ``start`` to the end (a last line without a line end counts), in chunks."""
    handle.seek(start)
    newlines = returns = 0
    last = b""
    while chunk := handle.read(CHUNK):
        newlines += chunk.count(b"\n")
        returns += chunk.count(b"\r")
        last = chunk[-1:]
    lines = max(newlines, returns)  # \n, \r\n or old Mac \r line ends
    return lines + (1 if last not in (b"", b"\n", b"\r") else 0)


def _check_stl(handle, size: int) -> None:
    head = handle.read(STL_HEADER)
    if head.lstrip()[:5].lower() == b"solid" and b"\0" not in head + handle.read(1024):
        return  # ASCII STL: no counts to check, read as text
    if size < STL_HEADER:
        raise FileProblem(f"not an STL file: {size} bytes, shorter than a binary STL's {STL_HEADER}-byte header, "
                          f"and no ASCII 'solid' at the start")
    count = int.from_bytes(head[80:84], "little")
    data = size - STL_HEADER
    if count * STL_RECORD != data:
        what = "truncated, or not an STL file" if count * STL_RECORD > data else "extra bytes after the triangles"
        raise FileProblem(f"the binary STL header claims {_plural(count, 'triangle')} ({count * STL_RECORD} bytes) "
                          f"but the file holds {data} bytes after the {STL_HEADER}-byte header ({what})")


def _check_text(handle, kind: str, obj: bool) -> None:
    """No NUL byte (binary data) in a text format; for OBJ, no face index 0 (trimesh reads it as -1)."""
    offset = 0
    while chunk := handle.read(CHUNK):
        chunk += handle.readline()  # whole lines, for the OBJ pattern
        nul = chunk.find(b"\0")
        if nul >= 0:
            raise FileProblem(f"not an {kind} file: it holds binary data (a NUL byte at offset {offset + nul}), "
                              f"and {kind} is text")
        if obj:
            zero = _obj_index_zero(chunk)
            if zero is not None:
                line = chunk[:zero].count(b"\n") + _lines_before(handle, offset) + 1
                raise FileProblem(f"line {line}: face index 0 (OBJ counts vertices from 1, and from -1 backwards)")
        offset += len(chunk)


def _obj_index_zero(chunk: bytes) -> int | None:
    """The start of the first line of ``chunk`` (whole lines) that is a face with a vertex index 0
    (``0``, ``-0``, ``00``, ``0/1``...), or None.

    numpy finds the tokens that are a run of zeros after a blank (and an optional sign) and before a
    blank, ``/`` or the line's end; only lines among those that start with ``f`` or a blank go to
    the exact pattern, so a file of ``v 0 0 0`` lines costs a few passes over its bytes, not a
    regular expression over every line.
    """
    import numpy as np

    a = np.frombuffer(chunk, dtype=np.uint8)
    n = len(a)
    if n == 0:
        return None
    blank = (a == 32) | (a == 9)
    zero = a == 48
    after_blank = np.zeros(n, dtype=bool)
    after_blank[1:] = blank[:-1]
    signed = np.zeros(n, dtype=bool)  # a sign after a blank, then a zero
    signed[1:] = ((a[:-1] == 43) | (a[:-1] == 45)) & after_blank[:-1] & zero[1:]
    starts = np.flatnonzero((zero & after_blank) | signed)
    if len(starts) == 0:
        return None
    others = np.flatnonzero(~zero)  # the end of each run of zeros: the next byte that is not one
    ends = np.searchsorted(others, starts)
    ends = np.where(ends < len(others), others[np.minimum(ends, len(others) - 1)], n)
    after = np.where(ends < n, a[np.minimum(ends, n - 1)], 10)
    hits = starts[(after == 47) | (after == 32) | (after == 9) | (after == 13) | (after == 10)]
    if len(hits) == 0:
        return None
    newlines = np.flatnonzero(a == 10)
    line_starts = np.concatenate([[0], newlines + 1])[np.searchsorted(newlines, hits)]  # ascending
    first = a[line_starts]
    maybe = line_starts[(first == 102) | (first == 32) | (first == 9)]  # 'f', or a blank before the keyword
    maybe = maybe[np.r_[True, maybe[1:] != maybe[:-1]]] if len(maybe) else maybe
    for start in maybe.tolist():
        end = chunk.find(b"\n", start)
        if _OBJ_INDEX_ZERO.match(chunk, start, len(chunk) if end < 0 else end + 1):
            return start
    return None


def _lines_before(handle, end: int) -> int:
    """Newlines in the first ``end`` bytes (only for a message; the file position is kept)."""
    if end == 0:
        return 0
    keep = handle.tell()
    handle.seek(0)
    lines, left = 0, end
    while left > 0 and (chunk := handle.read(min(CHUNK, left))):
        lines += chunk.count(b"\n")
        left -= len(chunk)
    handle.seek(keep)
    return lines


def _check_off(handle) -> None:
    """The counts line of an OFF file against the lines after it (trimesh reads one element per line)."""
    head = handle.read(1 << 16)
    match = re.match(rb"\s*(?:#[^\n]*\n\s*)*C?OFF(?:[ \t]*#[^\n]*)?\s*(?:#[^\n]*\n\s*)*(\d+)[ \t]+(\d+)[^\n]*(?:\n|$)",
                     head)  # the counts may follow OFF on its line
    if match is None:
        return  # trimesh gives its own error for a bad OFF header
    vertices, faces = int(match.group(1)), int(match.group(2))
    lines = _count_lines(handle, match.end())
    if lines < vertices + faces:
        raise FileProblem(f"the header claims {_element_word('vertex', vertices)} and {_element_word('face', faces)} "
                          f"(one a line) but the file holds {_plural(lines, 'line')} after the counts")
