"""Render PNG pictures of a cage around a model, for the README and the documentation pages.

The pictures are drawn by a small software rasteriser written with numpy (z-buffer, per-pixel
Lambert shading, order-independent transparency, supersampled anti-aliasing), so they render
headless on a CPU-only machine with no display; matplotlib (Agg) only lays out the panels and
their captions and writes the PNG. The model is drawn opaque and shaded, the cage as a
translucent surface with dark edges so that the model shows through it. Edges on the far side
of the cage are drawn lighter than those on the near side, and the model hides what is behind it.

Usage
-----
Render one picture::

    python scripts/render_figure.py                       # the bundled Spot, 300 vertices, tight
    python scripts/render_figure.py hand_smpl --vertices 600 --out docs/images/hand_cage.png
    python scripts/render_figure.py path/to/model.ply --weights loose --elev 20 --azim -30

Compare the two weight presets side by side::

    python scripts/render_figure.py spot --compare --out docs/images/spot_tight_loose.png

Regenerate every picture of the README and the documentation (``docs/images/spot_cage.png``,
``docs/images/hand_cage.png`` and ``docs/images/spot_tight_loose.png``)::

    python scripts/render_figure.py --all

``MODEL`` is a path to a mesh file, ``spot`` for the model bundled with the package, or the name
of a file in the models folder (``hand_smpl`` for ``hand_smpl.ply``). The models folder is read
from the environment variable ``WARPCAGE_MODELS``; it defaults to ``../shared/models`` relative to
the repository root.

Views are given as ``--elev`` (degrees above the horizontal plane) and ``--azim`` (degrees around
the up axis, 0 looking at the model from its +z side, positive turning the camera towards +x),
with ``--up`` naming the model's up axis and ``--roll`` turning the picture in its plane;
``--shadow`` sets the opacity of a soft shadow on the ground below the cage. Known models have a
preset view; the options override it.

Each picture is cropped to what it shows (at most ``--size``, 1600x1000 by default) and carries a
caption with the cage's vertex and face counts and whether it passed verification. Pictures on
white are stored as RGB PNG, or with a 256-colour palette when that would exceed ``--max-kb``.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from warpcage.data import bundled_model  # noqa: E402
from warpcage.render import Camera, axis_vector, fit_camera, render  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import REPO_ROOT, models_folder  # noqa: E402

IMAGES = REPO_ROOT / "docs" / "images"

TEXT_COLOR = "#1f2328"
MUTED_TEXT_COLOR = "#59636e"

#: Heights in pixels of a panel's title (two lines) and caption, and the room between panels.
TITLE_PX, CAPTION_PX, GAP_PX = 84, 44, 40

#: Preset view of known models: up axis, elevation, azimuth, roll (degrees), ground shadow opacity.
VIEWS = {
    "spot": dict(up="y", elev=15.0, azim=-135.0, roll=0.0, shadow=0.16),
    "hand_smpl": dict(up="y", elev=15.0, azim=160.0, roll=90.0, shadow=0.0),
    "hook": dict(up="y", elev=25.0, azim=-35.0, roll=0.0, shadow=0.0),
}
DEFAULT_VIEW = dict(up="y", elev=20.0, azim=-35.0, roll=0.0, shadow=0.0)

#: Display names of known models.
NAMES = {"spot": "Spot", "hand_smpl": "SMPL hand", "hook": "Hook"}


# --------------------------------------------------------------------------------------------
# Models, cages and figures
# --------------------------------------------------------------------------------------------


def resolve_model(model: str | None) -> tuple[Path, str]:
    """The file of a model argument, and its short name.

    Parameters
    ----------
    model : str or None
        A path, ``"spot"`` or None for the bundled model, or a file name (with or without
        ``.ply``) in :func:`models_folder`.

    Returns
    -------
    path : Path
    name : str
        The file name without its suffix.

    Raises
    ------
    FileNotFoundError
        When no such file exists.
    """
    if model in (None, "spot"):
        return Path(bundled_model()), "spot"
    path = Path(model)
    if path.is_file():
        return path, path.stem
    for candidate in (models_folder() / model, models_folder() / f"{model}.ply"):
        if candidate.is_file():
            return candidate, candidate.stem
    raise FileNotFoundError(f"no model '{model}' (not a file, nor in {models_folder()})")


@dataclass
class Scene:
    """A model, the cage made around it and how it was made.

    Parameters
    ----------
    name : str
        Short name of the model.
    model : (V, F)
        The model.
    cage : (V, F)
        The cage.
    valid : bool
        Whether the cage passed verification.
    weights : str
        Weights asked for.
    seconds : float
        Time taken by :func:`warpcage.generate_cage`.
    """

    name: str
    model: tuple[np.ndarray, np.ndarray]
    cage: tuple[np.ndarray, np.ndarray]
    valid: bool
    weights: str
    seconds: float

    @property
    def label(self) -> str:
        """Display name of the model."""
        return NAMES.get(self.name, self.name.replace("_", " "))


def make_scene(model: str | None, vertices: int, weights: str, device: str) -> Scene:
    """Load a model and build its cage.

    Parameters
    ----------
    model : str or None
        See :func:`resolve_model`.
    vertices : int
        Target vertices of the initial cage.
    weights : str
        ``"tight"``, ``"loose"`` or four numbers ``"a,b,c,d"``.
    device : str
        Warp device.

    Returns
    -------
    Scene
    """
    import warp as wp

    wp.config.quiet = True  # older Warp
    wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
    import warpcage

    path, name = resolve_model(model)
    V, F = warpcage.load_mesh(path)
    tic = time.perf_counter()
    result = warpcage.generate_cage(V, F, vertices=vertices, weights=weights, device=device)
    seconds = time.perf_counter() - tic
    CV, CF = result.numpy()
    return Scene(name, (np.asarray(V, np.float64), np.asarray(F, np.int64)), (CV, CF), bool(result.valid),
                 weights, seconds)


def _view(name: str, args: argparse.Namespace) -> dict:
    """The preset view of a model, with what the command line sets instead."""
    view = dict(VIEWS.get(name, DEFAULT_VIEW))
    for key in ("up", "elev", "azim", "roll", "shadow"):
        if getattr(args, key, None) is not None:
            view[key] = getattr(args, key)
    return view


def _caption(scene: Scene, model: bool = True) -> str:
    """One line on the cage (and, with ``model``, the model): counts and verdict."""
    cv, cf = scene.cage
    verdict = "valid" if scene.valid else "NOT valid"
    cage = f"cage {len(cv):,} vertices, {len(cf):,} faces · {verdict}"
    if not model:
        return cage
    return f"{scene.label} ({len(scene.model[1]):,} faces)  ·  {scene.weights} {cage}"


def _save(fig, out: Path, transparent: bool, max_kb: float) -> None:
    """Write a figure as PNG.

    On white the picture is stored as RGB, and as a 256-colour palette (median cut, dithered)
    when RGB takes more than ``max_kb`` kilobytes; a transparent picture is stored as RGBA.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    if transparent:
        fig.savefig(out, dpi=100, transparent=True, pil_kwargs={"optimize": True})
    else:
        from PIL import Image

        fig.canvas.draw()
        image = Image.fromarray(np.ascontiguousarray(np.asarray(fig.canvas.buffer_rgba())[..., :3]))
        image.save(out, optimize=True)
        if out.stat().st_size > max_kb * 1024:
            image.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.FLOYDSTEINBERG).save(
                out, optimize=True)
    plt.close(fig)


def _layout(images: list[np.ndarray], titles: list[str], captions: list[str], out: Path,
            transparent: bool, max_kb: float) -> None:
    """Place rendered panels side by side, each with a title above and a caption below, and save.

    A title may hold a second line (after ``"\\n"``), drawn smaller as a subtitle.
    """
    h = max(im.shape[0] for im in images)
    top = TITLE_PX if any(titles) else 0
    bottom = CAPTION_PX if any(captions) else 0
    W = sum(im.shape[1] for im in images) + GAP_PX * (len(images) - 1)
    H = h + top + bottom
    fig = plt.figure(figsize=(W / 100, H / 100), dpi=100)
    fig.patch.set_facecolor("white")
    x = 0
    for image, title, caption in zip(images, titles, captions):
        w = image.shape[1]
        y = bottom + (h - image.shape[0]) // 2
        ax = fig.add_axes((x / W, y / H, w / W, image.shape[0] / H))
        ax.imshow(image, interpolation="none")
        ax.set_axis_off()
        centre = (x + w / 2) / W
        if title:
            head, _, sub = title.partition("\n")
            fig.text(centre, 1 - 30 / H, head, ha="center", va="center", fontsize=20, color=TEXT_COLOR,
                     fontweight="bold")
            if sub:
                fig.text(centre, 1 - 62 / H, sub, ha="center", va="center", fontsize=14, color=MUTED_TEXT_COLOR)
        if caption:
            fig.text(centre, (bottom * 0.5) / H, caption, ha="center", va="center", fontsize=14,
                     color=MUTED_TEXT_COLOR)
        x += w + GAP_PX
    _save(fig, out, transparent, max_kb)


def _camera_for(scenes: list[Scene], view: dict, width: int, height: int, fov: float) -> Camera:
    """One camera framing every cage of ``scenes`` (and their ground shadow, if drawn)."""
    points = np.concatenate([s.cage[0] for s in scenes])
    if view.get("shadow", 0) > 0:
        u = axis_vector(view["up"])
        points = np.concatenate([points, points - ((points @ u) - (points @ u).min())[:, None] * u[None]])
    return fit_camera(points, width, height, fov=fov, **{k: view[k] for k in ("up", "elev", "azim", "roll")})


def _render_scene(scene: Scene, camera: Camera, view: dict, supersample: int, smooth: bool,
                  background) -> np.ndarray:
    """:func:`render` of a scene with the view's shadow."""
    if view.get("shadow", 0.0) > 0:
        dark = view["shadow"] * ground_shadow(*scene.model, scene.cage[0], camera, view["up"])
        background = shadowed_background(background, dark)
    return render(scene.model, scene.cage, camera, supersample=supersample, smooth=smooth, background=background)


def _blur(image: np.ndarray, radius: int, passes: int = 3) -> np.ndarray:
    """Repeated box blur of a 2-D array (close to a Gaussian of ``radius * sqrt(passes / 3)``)."""
    if radius < 1:
        return image
    for axis in (0, 1):
        for _ in range(passes):
            pad = [(0, 0), (0, 0)]
            pad[axis] = (radius + 1, radius)
            c = np.cumsum(np.pad(image, pad, mode="edge"), axis=axis)
            image = (np.take(c, np.arange(2 * radius + 1, c.shape[axis]), axis=axis)
                     - np.take(c, np.arange(0, c.shape[axis] - 2 * radius - 1), axis=axis)) / (2 * radius + 1)
    return image


def ground_shadow(V: np.ndarray, F: np.ndarray, ground: np.ndarray, camera: Camera, up: str) -> np.ndarray:
    """Soft shadow of ``(V, F)`` flattened onto the plane below the points ``ground`` along ``up``.

    Parameters
    ----------
    V : (n, 3) array
    F : (m, 3) int array
        The mesh that casts the shadow.
    ground : (k, 3) array
        Points above the ground: the plane passes through the lowest of them along ``up``.
    camera : Camera
        The view; the shadow is given on its canvas.
    up : str
        The up axis, normal to the ground.

    Returns
    -------
    (height, width) array
        Shadow strength, 0..1.
    """
    u = axis_vector(up)
    level = float((ground @ u).min())
    flat = V - ((V @ u) - level)[:, None] * u[None]
    mask = render((flat, F), None, camera, supersample=1, smooth=False, background=(0.0, 0.0, 0.0, 0.0))[..., 3]
    radius = max(1, int(0.012 * min(camera.width, camera.height)))
    return np.clip(_blur(mask, radius), 0, 1)


def shadowed_background(background, dark: np.ndarray) -> np.ndarray:
    """A background colour darkened by a shadow, as the picture :func:`render` takes for ``background``.

    Parameters
    ----------
    background : RGBA tuple
    dark : (height, width) array
        Shadow strength, 0..1: black of that opacity over the background.

    Returns
    -------
    (height, width, 4) array
        RGBA, not premultiplied.
    """
    rgb, a = np.asarray(background[:3], dtype=np.float64), float(background[3])
    alpha = dark + (1 - dark) * a
    colour = (rgb * a)[None, None] * (1 - dark)[..., None] / np.maximum(alpha, 1e-300)[..., None]
    return np.concatenate([colour, alpha[..., None]], axis=-1)


def crop_box(image: np.ndarray, background, pad: int) -> tuple[int, int, int, int]:
    """Rows and columns ``(r0, r1, c0, c1)`` holding everything that is not background, plus ``pad``.

    Parameters
    ----------
    image : (h, w, 4) array
        RGBA picture, as from :func:`render`.
    background : RGBA tuple
        The background it was rendered on; when transparent, only alpha is looked at.
    pad : int
        Border kept around the content, in pixels.
    """
    background = np.asarray(background, dtype=np.float64)
    if background[3] == 0:
        diff = image[..., 3] > 1e-3
    else:
        diff = np.abs(image - background[None, None]).max(-1) > 1e-3
    rows, cols = np.flatnonzero(diff.any(1)), np.flatnonzero(diff.any(0))
    if len(rows) == 0:
        return 0, image.shape[0], 0, image.shape[1]
    return (max(rows[0] - pad, 0), min(rows[-1] + 1 + pad, image.shape[0]),
            max(cols[0] - pad, 0), min(cols[-1] + 1 + pad, image.shape[1]))


def figure_single(scene: Scene, view: dict, out: Path, *, size=(1600, 1000), supersample: int = 3,
                  fov: float = 20.0, title: str | None = None, transparent: bool = False,
                  smooth: bool = True, max_kb: float = 560) -> tuple[int, int]:
    """Render one scene to a PNG, cropped to what it shows, with a caption.

    Parameters
    ----------
    scene : Scene
    view : dict
        ``up``, ``elev``, ``azim``, ``roll`` (see :func:`look_rotation`) and ``shadow``
        (opacity of the ground shadow, see :func:`ground_shadow`).
    out : Path
        PNG to write.
    size : (int, int)
        Largest picture size in pixels; the picture is cropped to its content.
    supersample, smooth : see :func:`render`
    fov : float
        Field of view, see :func:`fit_camera`.
    title : str, optional
        Text above the picture; none by default.
    transparent : bool
        Transparent background instead of white.
    max_kb : float
        Largest file in kilobytes stored in full colour; a larger one is stored with a 256-colour palette.

    Returns
    -------
    (int, int)
        Width and height of the written picture.
    """
    width, height = size
    title_px, caption_px = (TITLE_PX if title else 0), CAPTION_PX
    camera = _camera_for([scene], view, width, height - title_px - caption_px, fov)
    background = (1.0, 1.0, 1.0, 0.0 if transparent else 1.0)
    image = _render_scene(scene, camera, view, supersample, smooth, background)
    r0, r1, c0, c1 = crop_box(image, background, pad=int(0.03 * min(width, height)))
    image = image[r0:r1, c0:c1]
    _layout([image], [title or ""], [_caption(scene)], out, transparent, max_kb)
    return image.shape[1], image.shape[0] + title_px + caption_px


def figure_compare(scenes: list[Scene], view: dict, out: Path, *, size=(1600, 1000), supersample: int = 3,
                   fov: float = 20.0, transparent: bool = False, smooth: bool = True,
                   max_kb: float = 560) -> tuple[int, int]:
    """Render cages of the same model side by side, on one scale, each titled by its weights.

    Parameters
    ----------
    scenes : list of Scene
        Same model, different cages.
    view : dict
        See :func:`figure_single`.
    out : Path
        PNG to write.
    size : (int, int)
        Largest size of the whole figure in pixels; the panels are cropped to their content.
    supersample, fov, transparent, smooth, max_kb : see :func:`figure_single`

    Returns
    -------
    (int, int)
        Width and height of the written picture.
    """
    width, height = size
    panel = ((width - GAP_PX * (len(scenes) - 1)) // len(scenes), height - TITLE_PX - CAPTION_PX)
    camera = _camera_for(scenes, view, *panel, fov)  # one camera for all panels, so sizes compare
    background = (1.0, 1.0, 1.0, 0.0 if transparent else 1.0)
    images = [_render_scene(s, camera, view, supersample, smooth, background) for s in scenes]
    boxes = np.array([crop_box(im, background, pad=int(0.03 * min(panel))) for im in images])
    r0, r1 = boxes[:, 0].min(), boxes[:, 1].max()
    c0, c1 = boxes[:, 2].min(), boxes[:, 3].max()
    images = [im[r0:r1, c0:c1] for im in images]
    titles = [_weights_title(s.weights) for s in scenes]
    _layout(images, titles, [_caption(s, model=False) for s in scenes], out, transparent, max_kb)
    return (c1 - c0) * len(images) + GAP_PX * (len(images) - 1), (r1 - r0) + TITLE_PX + CAPTION_PX


def _weights_title(weights: str) -> str:
    """Title of a panel: the preset's name, and the four weights on a second line."""
    import warpcage.offset

    w = warpcage.offset.parse_weights(weights)
    numbers = ", ".join(f"{x:g}" for x in w)
    name = f"{weights.capitalize()} weights" if weights in warpcage.offset.WEIGHT_PRESETS else "Custom weights"
    return f"{name}\nw = ({numbers})"


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def _report(out: Path, scenes: list[Scene], size: tuple[int, int]) -> None:
    """Print what a written picture shows."""
    cages = "; ".join(f"{s.weights} cage {len(s.cage[0])} vertices, {len(s.cage[1])} faces, "
                      f"{'valid' if s.valid else 'NOT valid'} ({s.seconds:.1f} s)" for s in scenes)
    print(f"{out} [{size[0]}x{size[1]}, {out.stat().st_size / 1024:.0f} KB]: {scenes[0].name}: {cages}")


def render_all(options: dict, device: str) -> list[Path]:
    """Regenerate the pictures of the README and the documentation under ``docs/images``.

    Parameters
    ----------
    options : dict
        Keyword arguments for :func:`figure_single` and :func:`figure_compare`.
    device : str
        Warp device for building the cages.

    Returns
    -------
    list of Path
        The files written: ``spot_cage.png`` (bundled model, 300 vertices, tight),
        ``hand_cage.png`` (``hand_smpl``, 600 vertices, tight) and ``spot_tight_loose.png``
        (the tight and loose presets side by side).
    """
    made = []
    spot = make_scene("spot", 300, "tight", device)
    out = IMAGES / "spot_cage.png"
    _report(out, [spot], figure_single(spot, VIEWS["spot"], out, **options))
    made.append(out)

    hand = make_scene("hand_smpl", 600, "tight", device)
    out = IMAGES / "hand_cage.png"
    _report(out, [hand], figure_single(hand, VIEWS["hand_smpl"], out, **options))
    made.append(out)

    loose = make_scene("spot", 300, "loose", device)
    out = IMAGES / "spot_tight_loose.png"
    _report(out, [spot, loose], figure_compare([spot, loose], VIEWS["spot"], out, **options))
    made.append(out)
    return made


def parse_args(argv=None) -> argparse.Namespace:
    """Parse the command line (see the module's docstring)."""
    parser = argparse.ArgumentParser(description="Render a cage around a model to a PNG.")
    parser.add_argument("model", nargs="?", default=None,
                        help="mesh file, 'spot' (bundled; the default) or a name in $WARPCAGE_MODELS")
    parser.add_argument("--vertices", type=int, default=300, help="target cage vertices (default 300)")
    parser.add_argument("--weights", default="tight", help="tight, loose, or four numbers a,b,c,d (default tight)")
    parser.add_argument("--out", type=Path, default=None, help="PNG to write (default docs/images/MODEL_cage.png)")
    parser.add_argument("--compare", action="store_true", help="tight and loose cages side by side")
    parser.add_argument("--all", action="store_true", help="regenerate every picture of the docs")
    parser.add_argument("--elev", type=float, default=None, help="degrees above the horizontal")
    parser.add_argument("--azim", type=float, default=None, help="degrees around the up axis")
    parser.add_argument("--roll", type=float, default=None, help="degrees the picture turns in its plane")
    parser.add_argument("--up", default=None, choices=["x", "y", "z", "-x", "-y", "-z"], help="the model's up axis")
    parser.add_argument("--shadow", type=float, default=None, help="opacity of a ground shadow (0: none)")
    parser.add_argument("--fov", type=float, default=20.0, help="field of view in degrees (default 20)")
    parser.add_argument("--size", default="1600x1000", help="largest picture size WxH (default 1600x1000)")
    parser.add_argument("--supersample", type=int, default=3, help="anti-aliasing samples per axis (default 3)")
    parser.add_argument("--flat", action="store_true", help="shade the model's triangles flat")
    parser.add_argument("--title", default=None, help="title above the picture")
    parser.add_argument("--transparent", action="store_true", help="transparent background")
    parser.add_argument("--max-kb", type=float, default=560,
                        help="store a larger picture with a 256-colour palette (default 560)")
    parser.add_argument("--device", default="cpu", help="Warp device for building the cages (default cpu)")
    args = parser.parse_args(argv)
    try:
        size = tuple(int(x) for x in args.size.lower().split("x"))
        if len(size) != 2 or min(size) < 64:
            raise ValueError
    except ValueError:
        parser.error(f"--size must be WxH (at least 64x64), got '{args.size}'")
    args.size = size
    if not 0 < args.fov < 120:
        parser.error("--fov must be between 0 and 120 degrees")
    if args.supersample < 1:
        parser.error("--supersample must be at least 1")
    return args


def main(argv=None) -> int:
    """Entry point; returns the exit status."""
    args = parse_args(argv)
    options = dict(size=args.size, supersample=args.supersample, fov=args.fov, transparent=args.transparent,
                   smooth=not args.flat, max_kb=args.max_kb)
    if args.all:
        render_all(options, args.device)
        return 0
    try:
        _, name = resolve_model(args.model)
    except FileNotFoundError as error:
        print(error, file=sys.stderr)
        return 2
    view = _view(name, args)
    if args.compare:
        out = args.out or IMAGES / f"{name}_tight_loose.png"
        scenes = [make_scene(args.model, args.vertices, w, args.device) for w in ("tight", "loose")]
        size = figure_compare(scenes, view, out, **options)
    else:
        out = args.out or IMAGES / f"{name}_cage.png"
        scenes = [make_scene(args.model, args.vertices, args.weights, args.device)]
        size = figure_single(scenes[0], view, out, title=args.title, **options)
    _report(out, scenes, size)
    return 0


if __name__ == "__main__":
    sys.exit(main())
