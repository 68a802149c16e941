"""Command-line front end: ``warpcage generate`` and ``warpcage deform``.

Exit codes: 0 a valid cage was written; 1 no valid cage could be made (nothing is written at ``-o``
unless ``--keep-invalid``); 2 bad input or usage. Errors are one line, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from importlib import resources

EXIT_VALID, EXIT_INVALID, EXIT_USAGE = 0, 1, 2


def bundled_model() -> str:
    """Path of the model shipped with the package (Spot, by Keenan Crane, CC0 1.0)."""
    return str(resources.files("warpcage") / "data" / "spot.ply")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text}'") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="warpcage",
        description="Build verified cages for triangle meshes (Toth and Kunkli's method, on NVIDIA Warp).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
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
                     help="where to write the cage (.obj, .ply, .stl or .off)")
    size = gen.add_mutually_exclusive_group()
    size.add_argument("--vertices", type=_positive_int, metavar="N",
                      help="target vertex count of the initial cage (default 500)")
    size.add_argument("--faces", type=_positive_int, metavar="N", help="target face count of the initial cage")
    gen.add_argument("--weights", default="tight", metavar="W",
                     help="face-point weights: 'tight' (1/4 each), 'loose' (0.02,0.02,0.95,0.01) or a,b,c,d summing to 1")
    gen.add_argument("--max-steps", type=_positive_int, default=16, metavar="K",
                     help="push steps tried per local correction (default 16)")
    gen.add_argument("--max-iterations", type=_positive_int, default=200, metavar="K",
                     help="iterations of intersection removal (default 200)")
    gen.add_argument("--time-limit", type=_positive_float, default=None, metavar="SECONDS",
                     help="stop intersection removal after this long (default: no limit)")
    gen.add_argument("--no-tighten", dest="tighten", action="store_false",
                     help="keep the cage as step 3 left it (default: pull in vertices standing far out)")
    gen.add_argument("--device", default=None, metavar="DEVICE",
                     help="Warp device: cpu, cuda, cuda:0, ... (default: CUDA when present, else cpu)")
    gen.add_argument("--report", metavar="REPORT.json", help="write the full report as JSON")
    gen.add_argument("--keep-invalid", action="store_true",
                     help="write the best attempt at -o even when it is not a valid cage")
    gen.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")
    _add_deform_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "deform":
        return _deform(args)
    return _generate(args)


def _generate(args) -> int:
    from .mesh import InputError, check_output_path, load_mesh, save_mesh

    def fail(message: str, code: int) -> int:
        print(f"warpcage: error: {message}", file=sys.stderr)
        return code

    def progress(message: str) -> None:
        if not args.quiet:
            print(f"  {message}", file=sys.stderr, flush=True)

    source = args.input or bundled_model()
    try:
        check_output_path(args.output, source)
        if args.report:
            _check_report_path(args.report, source, args.output)
        V, F = load_mesh(source)
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING
        from .pipeline import generate_cage

        if not args.quiet:
            print(f"warpcage: {source} ({len(V)} vertices, {len(F)} faces)", file=sys.stderr)
        result = generate_cage(
            V, F, vertices=args.vertices, faces=args.faces, weights=args.weights, max_steps=args.max_steps,
            max_iterations=args.max_iterations, time_limit=args.time_limit, device=args.device,
            tighten=args.tighten, progress=progress,
        )
    except InputError as exc:
        return fail(str(exc), EXIT_USAGE)
    except ValueError as exc:  # e.g. an unknown device
        return fail(str(exc).splitlines()[0], EXIT_USAGE)
    except KeyboardInterrupt:
        return fail("interrupted; nothing written", EXIT_INVALID)
    except Exception as exc:  # a bug: still one line, and nothing written
        first_line = (str(exc).strip().splitlines() or [""])[0]
        return fail(f"internal error ({type(exc).__name__}: {first_line}); nothing written", EXIT_INVALID)

    report = result.report
    report.input["path"] = os.path.abspath(source)
    V_out, F_out = result.numpy()
    try:
        if result.valid or args.keep_invalid:
            save_mesh(args.output, V_out, F_out)
            report.output = os.path.abspath(args.output)
        if args.report:
            report.write(args.report)
    except OSError as exc:
        return fail(f"could not write the output: {exc.strerror or exc}", EXIT_INVALID)
    if not args.quiet:
        print(report.summary())
    if not result.valid:
        written = f"best attempt written to {args.output}" if args.keep_invalid else "nothing written"
        print(f"warpcage: no valid cage: {report.status}; {written}", file=sys.stderr)
        return EXIT_INVALID
    if not args.quiet:
        print(f"wrote {args.output}")
    return EXIT_VALID


def _add_deform_parser(sub) -> None:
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
    dfm.add_argument("deformed", metavar="DEFORMED_CAGE", help="the cage moved: same vertex count and faces as CAGE")
    dfm.add_argument("-o", "--output", required=True, metavar="OUT", help="where to write the moved model")
    dfm.add_argument("--method", choices=("mvc", "green"), default="mvc",
                     help="mean value (mvc, default) or Green coordinates")
    dfm.add_argument("--allow-outside", action="store_true",
                     help="bind model vertices outside the cage too (default: refuse, exit 2)")
    dfm.add_argument("--device", default=None, metavar="DEVICE",
                     help="Warp device: cpu, cuda, cuda:0, ... (default: CUDA when present, else cpu)")


def _deform(args) -> int:
    from .mesh import InputError

    try:
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING
        from .deform import deform_files

        summary = deform_files(args.model, args.cage, args.deformed, args.output, method=args.method,
                               device=args.device, outside="allow" if args.allow_outside else "raise")
    except (InputError, ValueError) as exc:  # bad input, or an unknown device
        print(f"warpcage: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"warpcage: error: could not write the output: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_INVALID
    except Exception as exc:  # a bug: still one line, and nothing written
        first_line = (str(exc).strip().splitlines() or [""])[0]
        print(f"warpcage: error: internal error ({type(exc).__name__}: {first_line}); nothing written", file=sys.stderr)
        return EXIT_INVALID
    print(f"{summary}; wrote {args.output}")
    return EXIT_VALID


def _check_report_path(path: str, source: str, output: str) -> None:
    from .mesh import InputError

    if os.path.abspath(path) == os.path.abspath(output):
        raise InputError("the report path is the cage's output path")
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise InputError(f"report path is a directory: {path}")
    if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
        raise InputError(f"report folder does not exist or is not writable: {folder}")
    if os.path.exists(path) and os.path.samefile(path, source):
        raise InputError("report path is the input file")


if __name__ == "__main__":
    sys.exit(main())
