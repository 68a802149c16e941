"""Command-line front end: ``warpcage generate``, ``render``, ``batch``, ``verify`` and ``deform``.

Exit codes: 0 success (for ``generate``: a valid cage was written); 1 no valid cage could be made
(nothing is written at ``-o`` unless ``--keep-invalid``), or an internal error; 2 bad input or usage,
found before any work. ``batch``: 0 when every model got a valid cage, 1 when some did not, 2 bad
usage. ``verify``: 0 the cage is valid, 1 it is not, 2 a file could not be read. ``deform``: 0 written,
2 bad input (a deformed cage that does not match, model vertices outside the cage). Errors are one
line, never a traceback.

Each subcommand has its own ``_add_<name>_parser(sub)``, which registers the function that runs it.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from . import __version__
from .data import bundled_model

EXIT_VALID, EXIT_INVALID, EXIT_USAGE = 0, 1, 2
UP_AXES = ("x", "y", "z", "-x", "-y", "-z")
MAX_PICTURE_SIDE = 4096


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text}'") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def _option_type(option):
    """The argparse type of an option of :data:`warpcage.options.OPTIONS` that the command line reads
    as a number: the text as ``option.text``, then the option's own check, worded as the API words
    it (argparse names the flag)."""
    kind = "a number" if option.text is float else "a whole number"

    def parse(text: str):
        from .mesh import InputError

        try:
            value = option.text(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {kind}, got '{text}'") from None
        try:
            return option.check(option.name, value)
        except InputError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(f"{option.name} ")) from None

    parse.__name__ = option.name  # argparse's "invalid <name> value" message, should it ever print it
    return parse


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return value


def _picture_size(text: str) -> tuple[int, int]:
    """``WxH`` in pixels, each side 1..MAX_PICTURE_SIDE."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(part.strip().isdigit() for part in parts):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels such as 800x600, got '{text}'")
    width, height = (int(part) for part in parts)
    if not (1 <= width <= MAX_PICTURE_SIDE and 1 <= height <= MAX_PICTURE_SIDE):
        raise argparse.ArgumentTypeError(f"each side must be 1..{MAX_PICTURE_SIDE} pixels, got '{text}'")
    return width, height


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="warpcage",
        description="Build verified cages for triangle meshes (Toth and Kunkli's method, on NVIDIA Warp).",
    )
    parser.add_argument("--version", action="version", version=f"warpcage {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_generate_parser(sub)
    _add_render_parser(sub)
    _add_batch_parser(sub)
    _add_verify_parser(sub)
    _add_deform_parser(sub)
    return parser


def _add_generate_parser(sub) -> None:
    gen = sub.add_parser(
        "generate",
        help="build a cage around a mesh",
        description=(
            "Build a closed cage around INPUT: decimate to about the asked size, offset along "
            "normals, remove intersections with the model by local splits, then verify. "
            "Exit 0: valid cage written; 1: no valid cage; 2: bad input or usage."
        ),
    )
    gen.add_argument("input", nargs="?", metavar="INPUT",
                     help="mesh file (OBJ, PLY, STL, OFF, GLB, ...); default: the bundled Spot model (CC0)")
    gen.add_argument("-o", "--output", required=True, metavar="CAGE",
                      help="where to write the cage (.obj, .ply, .stl, .off, or .usda/.usdc/.usd with usd-core); "
                          "for a list of sizes, a name with {level} (1: the finest), one file per level")
    _add_cage_options(gen)
    _add_device_option(gen)
    gen.add_argument("--report", metavar="REPORT.json", help="write the full report as JSON")
    gen.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    gen.set_defaults(run=_generate)


def _add_render_parser(sub) -> None:
    ren = sub.add_parser(
        "render",
        help="draw a model and its cage into a PNG picture",
        description=(
            "Draw MODEL opaque and CAGE translucent with its edges, in software (no display, no GPU), "
            "and write a PNG. Exit 0: picture written; 2: bad input or usage."
        ),
    )
    ren.add_argument("model", metavar="MODEL", help="the model's mesh file")
    ren.add_argument("cage", metavar="CAGE", help="the cage's mesh file, e.g. from 'warpcage generate'")
    ren.add_argument("-o", "--output", required=True, metavar="PICTURE.png", help="where to write the picture")
    ren.add_argument("--size", type=_picture_size, default=(800, 600), metavar="WxH",
                     help=f"picture size in pixels (default 800x600, at most {MAX_PICTURE_SIDE} each way)")
    ren.add_argument("--elev", type=_finite_float, default=20.0, metavar="DEGREES",
                     help="view angle above the plane normal to the up axis (default 20)")
    ren.add_argument("--azim", type=_finite_float, default=-35.0, metavar="DEGREES",
                     help="view angle around the up axis (default -35; 0 looks from the axis after --up "
                          "in the cycle x, y, z, e.g. from +z for --up y)")
    ren.add_argument("--up", choices=UP_AXES, default="y", help="the models' up axis (default y)")
    ren.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    ren.set_defaults(run=_render)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


def _quiet_warp() -> None:
    """Warp's start-up and kernel-loading messages off (warnings stay)."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING


def _fail(message: str, code: int) -> int:
    print(f"warpcage: error: {message}", file=sys.stderr)
    return code


def _progress(quiet: bool, terse: bool = False):
    """The progress callback of a command: each message indented on stderr, or nothing; ``terse``
    (a hierarchy or a distance search, many runs): without step 3's line per iteration."""

    def progress(message: str) -> None:
        if terse and re.match(r"(level \d+: |\[\d+ \w+\] )?iteration \d+:", message):
            return
        if not quiet:
            print(f"  {message}", file=sys.stderr, flush=True)

    return progress


def _generate(args) -> int:
    from .mesh import InputError, check_output_path, load_mesh
    from .outdir import make_folders, remove_empty

    source = args.input or bundled_model()
    options = {**_cage_options(args), "device": args.device}
    many = options.get("max_distance") is not None or any(isinstance(options.get(k), list)
                                                             for k in ("vertices", "faces"))
    progress = _progress(args.quiet, terse=many)  # many runs: no line per iteration of step 3
    made: list[str] = []  # output folders this run makes, removed again if it writes nothing there
    try:
        # everything that can be wrong with the command is found before the model is read
        paths = _level_paths(args.output, options)
        made = make_folders(paths + ([args.report] if args.report else []))
        for path in paths:
            check_output_path(path, source)
        if args.report:
            _check_report_path(args.report, source, args.output)
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING
        from .options import check_options
        from .pipeline import generate_cage

        check_options(**options)
        V, F = load_mesh(source)
        if not args.quiet:
            print(f"warpcage: {source} ({len(V)} vertices, {len(F)} faces)", file=sys.stderr)
            _warn_of_units(options.get("max_distance"), V)
        _load_kernels(options["device"], args.quiet)
        result = generate_cage(V, F, **options, progress=progress)
    except InputError as exc:
        remove_empty(made)
        return _fail(str(exc), EXIT_USAGE)
    except KeyboardInterrupt:
        remove_empty(made)
        return _fail("interrupted; nothing written", EXIT_INVALID)
    except Exception as exc:  # a bug: still one line, and nothing written
        remove_empty(made)
        return _fail(f"internal error ({_first_line(exc)}); nothing written", EXIT_INVALID)

    code = _write_cages(args, result, source, paths)
    remove_empty(made)  # only those still empty: nothing was written there
    return code


#: A ``--max-distance`` in model units above this share of the model's diagonal is worth a warning:
#: a percentage was likely meant.
UNITS_WARNING_SHARE = 0.1


def _warn_of_units(max_distance, V) -> None:
    """One line on stderr where ``--max-distance`` is in model units and over a tenth of the model's
    bounding-box diagonal (``2`` where ``2%`` was meant)."""
    from .geometry import bbox_diagonal
    from .options import BY_NAME

    max_distance = BY_NAME["max_distance"].check("max_distance", max_distance)  # "2" -> Distance(2, False)
    if max_distance is None or max_distance.percent:
        return
    diagonal = bbox_diagonal(V)
    share = max_distance.fraction(diagonal) if diagonal > 0 else math.inf
    if share > UNITS_WARNING_SHARE:
        print(f"warpcage: warning: --max-distance {max_distance} is in model units, {100 * share:.0f}% of the "
              f"model's bounding-box diagonal ({diagonal:.4g}); write {max_distance}% for a share of the diagonal",
              file=sys.stderr)


def _load_kernels(device, quiet: bool) -> None:
    """Load the kernels on the run's device before the run, saying so in one line where Warp will
    compile them first (its kernel cache is cold: the first run after installing, about 16 s on a
    2-core CPU); where the cache cannot be looked at, the line comes once loading has taken a
    second. The library itself says nothing."""
    import threading

    from .device import kernels_compiled, load_kernels, resolve_device

    device = resolve_device(device)
    cuda = device.startswith("cuda")
    line = (f"warpcage: compiling the {'CUDA' if cuda else 'CPU'} kernels once (about {'3 min' if cuda else '16 s'}; "
            "later runs load them from Warp's cache)")
    compiled = True if quiet else kernels_compiled(device)
    if compiled is False:
        print(line, file=sys.stderr, flush=True)
    timer = threading.Timer(1.0, lambda: print(line, file=sys.stderr, flush=True)) if compiled is None else None
    if timer is not None:
        timer.daemon = True
        timer.start()
    try:
        load_kernels(device)
    finally:
        if timer is not None:
            timer.cancel()


def _level_paths(output: str, options: dict) -> list[str]:
    """The cage files of ``generate``: ``output`` itself, or for a list of sizes one per level, with
    ``{level}`` in ``output`` numbered from 1 (the finest)."""
    from .mesh import InputError

    sizes = options.get("vertices") if options.get("vertices") is not None else options.get("faces")
    if not isinstance(sizes, list):
        return [output]
    if "{level}" not in output:
        raise InputError(f"{len(sizes)} levels need one file each: put {{level}} in the output name, "
                         f"such as DIR/cage_{{level}}.obj")
    return [output.replace("{level}", str(level)) for level in range(1, len(sizes) + 1)]


def _write_cages(args, result, source: str, paths: list[str]) -> int:
    """``generate``'s output: the cage, one file per level of a hierarchy, or the cage a distance
    bound kept, written when valid (or with ``--keep-invalid`` whatever was made); the JSON report;
    exit 0 or 1."""
    from .mesh import save_mesh

    single = not (hasattr(result, "levels") or hasattr(result, "tries"))  # not a hierarchy, nor a search
    record = result.report if single else result
    cages = result.numpy() if hasattr(result, "levels") else [result.numpy()]
    record.record_input(source)
    written = paths[:len(cages)] if (result.valid or args.keep_invalid) else []
    try:
        for path, (V, F) in zip(written, cages):
            save_mesh(path, V, F, units_from=source)
        if single and written:
            record.output = os.path.abspath(written[0])
        if args.report:
            record.write(args.report)
    except OSError as exc:
        return _fail(f"could not write the output: {exc.strerror or exc}", EXIT_INVALID)
    if not args.quiet:
        print(record.summary())
    if not result.valid:
        kept = f"{'best attempt ' if single else ''}written to {', '.join(written)}" if written else "nothing written"
        status = f"no valid cage: {record.status}" if single else result.status
        print(f"warpcage: {status}; {kept}", file=sys.stderr)
        return EXIT_INVALID
    if not args.quiet:
        print(f"wrote {', '.join(written)}")
    return EXIT_VALID


def _render(args) -> int:
    from .mesh import InputError, check_arrays, check_writable, load_mesh

    try:
        if os.path.splitext(args.output)[1].lower() != ".png":
            raise InputError(f"the picture is written as PNG: name it *.png, not {args.output}")
        check_writable(args.output, [args.model, args.cage], what="picture")
        model = check_arrays(*load_mesh(args.model))
        cage = check_arrays(*load_mesh(args.cage))
        _check_cage_of(model[0], cage[0], args.cage)
    except InputError as exc:
        return _fail(str(exc), EXIT_USAGE)
    try:
        import numpy as np

        from .render import fit_camera, render, write_png

        width, height = args.size
        camera = fit_camera(np.concatenate([model[0], cage[0]]), width, height, up=args.up, elev=args.elev,
                            azim=args.azim)
        write_png(args.output, render(model, cage, camera))
    except KeyboardInterrupt:
        return _fail("interrupted; nothing written", EXIT_INVALID)
    except OSError as exc:
        return _fail(f"could not write the picture: {exc.strerror or exc}", EXIT_INVALID)
    except Exception as exc:  # a bug: still one line, and nothing written
        return _fail(f"internal error ({_first_line(exc)}); nothing written", EXIT_INVALID)
    if not args.quiet:
        print(f"wrote {args.output} ({width}x{height})")
    return EXIT_VALID


#: ``render``'s check that a cage belongs to its model: the model's bounding box inside the cage's,
#: to this share of the model's diagonal.
BOX_SLACK = 0.01


def _check_cage_of(model_V, cage_V, cage_path: str) -> None:
    """A cheap check that the cage is one of this model (not another model's): its bounding box
    holds the model's. Raises ``InputError`` in one line."""
    import numpy as np

    from .mesh import InputError

    low, high = model_V.min(axis=0), model_V.max(axis=0)
    diagonal = float(np.linalg.norm(high - low))
    short = float(max(np.max(cage_V.min(axis=0) - low), np.max(high - cage_V.max(axis=0)), 0.0))
    if short > BOX_SLACK * diagonal:
        share = 100 * short / diagonal
        raise InputError(f"{cage_path} does not enclose the model's bounding box (short by {share:.0f}% of its "
                         "diagonal): is it another model's cage?")


def _first_line(exc: BaseException) -> str:
    """``Type: first line of the message`` of an exception."""
    return f"{type(exc).__name__}: {(str(exc).strip().splitlines() or [''])[0]}"


def _add_deform_parser(sub) -> None:
    from .options import Choices

    dfm = sub.add_parser(
        "deform",
        help="move a model with its cage",
        description=(
            "Bind MODEL to CAGE by mean value or Green coordinates and write MODEL moved by the cage's "
            "new positions DEFORMED_CAGE (same vertices and faces as CAGE). Exit 0: written; 1: failed; "
            "2: bad input or usage."
        ),
    )
    dfm.add_argument("model", metavar="MODEL", help="the model's mesh file")
    dfm.add_argument("cage", metavar="CAGE", help="its closed cage, at rest")
    dfm.add_argument("deformed", nargs="+", metavar="DEFORMED_CAGE",
                     help="the cage moved: same vertex count and faces as CAGE; several poses (or one USD file "
                          "with time samples) make an animation, written as USD")
    dfm.add_argument("-o", "--output", required=True, metavar="OUT",
                     help="where to write the moved model; .usda/.usdc/.usd: a time-sampled animation, a frame a pose")
    dfm.add_argument("--fps", type=_positive_float, default=None, metavar="FPS",
                     help="frames per second of a USD animation (default USD's 24)")
    dfm.add_argument("--method", choices=Choices(_methods), default=None, metavar="METHOD",
                     help="mean value (mvc, default, or the --binding file's) or Green coordinates: one of %(choices)s")
    dfm.add_argument("--allow-outside", action="store_true",
                     help="bind model vertices outside the cage too (default: refuse, exit 2)")
    dfm.add_argument("--binding", metavar="FILE.npz",
                     help="read the binding from FILE.npz if it exists (same cage and model), "
                          "else bind and save it there")
    dfm.add_argument("--precision", choices=("float32", "float64"), default="float32",
                     help="weights in float32 (default: half the memory, mean value binding several times faster) "
                          "or float64")
    _add_device_option(dfm)
    dfm.set_defaults(run=_deform)


def _deform(args) -> int:
    from .mesh import InputError
    from .outdir import make_folders, remove_empty

    made: list[str] = []  # output folders made here, removed again if nothing is written there
    try:
        made = make_folders([args.output] + ([args.binding] if args.binding else []))
        _quiet_warp()
        from .deform import OUTSIDE_HINT, deform_files
        from .mesh import USD_FORMATS

        outside = "allow" if args.allow_outside else "raise"
        progress = _progress(quiet=False)
        if len(args.deformed) > 1 or os.path.splitext(args.output)[1].lower() in USD_FORMATS:
            from .animate import animate_files

            summary = animate_files(args.model, args.cage, args.deformed, args.output, method=args.method or "mvc",
                                    device=args.device, outside=outside, fps=args.fps)
        else:
            summary = deform_files(args.model, args.cage, args.deformed[0], args.output, method=args.method,
                                   device=args.device, outside=outside, binding_path=args.binding,
                                   precision=args.precision, progress=progress)
    except InputError as exc:  # bad input, or an unknown device
        remove_empty(made)
        from .deform import OUTSIDE_HINT

        message = str(exc).splitlines()[0].replace(OUTSIDE_HINT, "pass --allow-outside to bind them anyway")
        return _fail(message, EXIT_USAGE)
    except OSError as exc:
        remove_empty(made)
        return _fail(f"could not write the output: {exc.strerror or exc}", EXIT_INVALID)
    except Exception as exc:  # a bug: still one line, and nothing written
        remove_empty(made)
        return _fail(f"internal error ({_first_line(exc)}); nothing written", EXIT_INVALID)
    print(f"{summary}; wrote {args.output}")
    return EXIT_VALID


def _check_report_path(path: str, source: str, output: str) -> None:
    from .mesh import InputError, check_writable

    if os.path.abspath(path) == os.path.abspath(output):
        raise InputError("the report path is the cage's output path")
    check_writable(path, [source], what="report")


def _add_cage_options(parser: argparse.ArgumentParser) -> None:
    """The options of the cage itself, shared by ``generate`` and ``batch``: every option of
    :data:`warpcage.options.OPTIONS` with a flag (the device aside: each command words its own),
    and ``--keep-invalid``."""
    from .options import OPTIONS

    groups = {}
    for option in OPTIONS:
        if option.flag is None or option.name == "device":
            continue
        where = parser
        if option.group is not None:
            if option.group not in groups:
                groups[option.group] = parser.add_mutually_exclusive_group()
            where = groups[option.group]
        if option.default is True:  # a flag that turns it off
            where.add_argument(option.flag, dest=option.name, action="store_false", help=option.help)
        else:
            where.add_argument(option.flag, dest=option.name, default=option.default, metavar=option.metavar,
                               type=None if option.text is None else _option_type(option), choices=option.choices,
                               help=option.help)
    parser.add_argument("--keep-invalid", action="store_true",
                        help="write the best attempt even when it is not a valid cage")


def _add_device_option(parser: argparse.ArgumentParser, **wording) -> None:
    """``--device`` as :data:`warpcage.options.OPTIONS` declares it (``wording``: another metavar and help)."""
    from .options import BY_NAME

    device = BY_NAME["device"]
    parser.add_argument(device.flag, dest=device.name, default=device.default,
                        **{"metavar": device.metavar, "help": device.help, **wording})


def _cage_options(args) -> dict:
    """The keyword arguments of ``generate_cage`` that the command line gives (the device aside)."""
    from .options import OPTIONS

    return {option.name: getattr(args, option.name) for option in OPTIONS
            if option.flag is not None and option.name != "device"}


def _methods() -> tuple:
    from .deform import METHODS

    return METHODS


def _write_formats() -> tuple:
    from .mesh import WRITE_FORMATS

    return tuple(ext.lstrip(".") for ext in WRITE_FORMATS)


def _add_batch_parser(sub) -> None:
    from .options import Choices

    batch = sub.add_parser(
        "batch",
        help="build cages for many models",
        description=(
            "Build a cage for every model named by INPUTS, in parallel worker processes (or on a Dask "
            "cluster), writing OUTDIR/NAME.ply, OUTDIR/NAME.report.json, summary.csv and summary.md. "
            "A bad file, a crash or a timeout is recorded and the batch goes on. "
            "Exit 0: every model got a valid cage; 1: some did not; 2: bad usage."
        ),
    )
    batch.add_argument("inputs", nargs="+", metavar="INPUTS",
                       help="mesh files, folders (searched recursively), glob patterns, or .txt files listing paths")
    batch.add_argument("-o", "--output", required=True, metavar="OUTDIR",
                       help="folder for the cages and reports (made if missing)")
    batch.add_argument("--format", default="ply", choices=Choices(_write_formats), metavar="FORMAT",
                       help="cage file format: one of %(choices)s (default ply)")
    _add_cage_options(batch)
    batch.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                       help="worker processes (default: one per listed device, else one per core)")
    _add_device_option(batch, metavar="LIST",
                       help="Warp devices, comma-separated (cuda:0,cuda:1,cpu): workers are spread over them "
                            "(default: CUDA when present, else cpu)")
    batch.add_argument("--timeout-per-model", type=_positive_float, default=None, metavar="SECONDS",
                       help="stop a model's worker after this long and record a timeout (default: no limit)")
    batch.add_argument("--resume", action="store_true",
                       help="keep the models whose cage and report exist and whose input and options are unchanged")
    batch.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run on the Dask cluster at ADDRESS ('local': a LocalCluster of --workers processes)")
    batch.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    batch.set_defaults(run=_batch)


def _batch(args) -> int:
    from .batch import STATUSES, plan_jobs, run_batch
    from .inputs import gather_inputs, output_names
    from .mesh import InputError
    from .outdir import OutputLock, remove_leftovers
    from .summary import counts, write_summary

    _quiet_warp()
    try:  # every check before the output folder is made
        options = _checked_options(args)
        executor = _batch_executor(args)
        inputs = gather_inputs(args.inputs, exclude=os.path.abspath(args.output))
        outdir = _batch_outdir(args.output)
    except (InputError, ValueError) as exc:
        return _fail(str(exc).splitlines()[0], EXIT_USAGE)
    jobs = plan_jobs(inputs, output_names(inputs), outdir, options, args.format, args.keep_invalid)
    try:
        lock = OutputLock(outdir).acquire()  # one batch per folder; then what a killed one left goes
    except InputError as exc:
        return _fail(str(exc), EXIT_USAGE)
    try:
        remove_leftovers(outdir)
        rows = run_batch(jobs, executor, timeout=args.timeout_per_model, resume=args.resume, quiet=args.quiet)
        _, md_path = write_summary(rows, outdir)
    except KeyboardInterrupt:
        return _fail("interrupted; the models finished so far are in the output folder (--resume goes on)",
                     EXIT_INVALID)
    except RuntimeError as exc:
        return _fail(str(exc).splitlines()[0], EXIT_INVALID)
    except OSError as exc:
        return _fail(f"could not write the summary in {outdir}: {exc.strerror or exc}", EXIT_INVALID)
    finally:
        lock.release()
    tally = counts(rows)
    if not args.quiet:
        parts = ", ".join(f"{tally[s]} {s}" for s in STATUSES if tally.get(s))
        print(f"{len(rows)} models: {parts}; summary in {md_path}")
    return EXIT_VALID if tally.get("valid", 0) == len(rows) else EXIT_INVALID


def _batch_outdir(path: str) -> str:
    from .mesh import InputError

    if os.path.exists(path) and not os.path.isdir(path):
        raise InputError(f"output path exists and is not a folder: {path}")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise InputError(f"could not make the output folder {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise InputError(f"output folder is not writable: {path}")
    from .outdir import probe_write

    probe_write(path)  # read-only mounts and full disks, where permissions say yes
    return os.path.abspath(path)


def _checked_options(args) -> dict:
    """The cage options, checked once here rather than failing on every model."""
    from .options import resolved_options

    from .mesh import InputError

    options = _cage_options(args)
    resolved_options(options)
    if options.get("max_distance") is not None or any(isinstance(options.get(k), list) for k in ("vertices", "faces")):
        raise InputError("batch makes one cage of one size per model: a list of sizes and --max-distance are "
                         "for 'warpcage generate'")
    return options


def _batch_executor(args):
    from .batch import warm_up
    from .device import resolve_device
    from .executors import DaskExecutor, ProcessExecutor, default_workers

    devices = [d.strip() for d in args.device.split(",")] if args.device else [None]
    for device in devices:
        if device is not None:
            resolve_device(device)  # ValueError for an unknown device
    workers = args.workers or (len(devices) if args.device else default_workers())
    if args.scheduler is None:
        return ProcessExecutor([devices[i % len(devices)] for i in range(workers)], setup=warm_up)
    import importlib.util

    from .mesh import InputError

    if len(devices) > 1:  # a usage error first: it holds whatever is installed
        raise InputError("on a Dask cluster --device takes one device (tasks for cuda ask the resource GPU=1)")
    if importlib.util.find_spec("distributed") is None:
        raise InputError("--scheduler needs dask.distributed: pip install 'dask[distributed]' "
                         "(or '.[dask]' in warpcage's folder)")
    return DaskExecutor(args.scheduler, devices[0], workers, setup=warm_up)


def _add_verify_parser(sub) -> None:
    verify = sub.add_parser(
        "verify",
        help="check a cage against its model",
        description=(
            "Check that CAGE is a valid cage of MODEL: closed, edge- and vertex-manifold, outward, "
            "meeting neither the model nor itself, every model vertex inside. "
            "Exit 0: valid; 1: not valid; 2: a file could not be read."
        ),
    )
    verify.add_argument("model", metavar="MODEL", help="the model's mesh file")
    verify.add_argument("cage", metavar="CAGE", help="the cage's mesh file (made by any tool)")
    verify.add_argument("--device", default=None, metavar="DEVICE",
                        help="Warp device (default: CUDA when present, else cpu)")
    verify.add_argument("--json", action="store_true", help="print the verdict, counts and distances as JSON")
    verify.set_defaults(run=_verify)


def _verify(args) -> int:
    import json

    from .mesh import InputError
    from .verify_files import verify_files

    _quiet_warp()
    try:
        check = verify_files(args.model, args.cage, args.device)
    except (InputError, ValueError) as exc:
        return _fail(str(exc).splitlines()[0], EXIT_USAGE)
    if args.json:
        print(json.dumps({"model": os.path.abspath(args.model), "cage": os.path.abspath(args.cage),
                          "valid": check.valid,
                          "problems": check.problems(), "counts": check.counts, "distances": check.distances,
                          "winding_method": check.details.get("winding_method")}, indent=2))
    else:
        d = check.distances
        print(f"{'valid cage' if check.valid else 'NOT A VALID CAGE: ' + ', '.join(check.problems())}")
        print(f"distance model->cage max {d['model_to_cage_max']:.4f}, mean {d['model_to_cage_mean']:.4f}; "
              f"cage->model max {d['cage_to_model_max']:.4f} (of bbox diagonal)")
    return EXIT_VALID if check.valid else EXIT_INVALID


if __name__ == "__main__":
    sys.exit(main())
