"""Render PNG pictures of a cage around a model, for the README.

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

Regenerate every picture of the README (``docs/images/spot_cage.png``,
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
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
BUNDLED = REPO / "warpcage" / "data" / "spot.ply"
IMAGES = REPO / "docs" / "images"

#: Colours of the picture (RGB, 0..1).
MODEL_COLOR = np.array([0.70, 0.80, 0.94])
CAGE_COLOR = np.array([0.98, 0.58, 0.20])
EDGE_COLOR = np.array([0.12, 0.14, 0.20])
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
# Camera
# --------------------------------------------------------------------------------------------


@dataclass
class Camera:
    """A pinhole camera looking at a point, and how its picture maps to pixels.

    Parameters
    ----------
    eye : (3,) array
        Camera position.
    rotation : (3, 3) array
        World-to-view rotation; rows are the view's right, up and backward axes.
    focal : float
        Pixels per unit of ``x / depth`` in the picture.
    center : (2,) array
        Picture coordinates ``(x / depth, y / depth)`` that map to the middle of the canvas.
    width, height : int
        Canvas size in pixels.
    """

    eye: np.ndarray
    rotation: np.ndarray
    focal: float
    center: np.ndarray
    width: int
    height: int

    def view(self, P: np.ndarray) -> np.ndarray:
        """Points in view coordinates (x right, y up, z towards the camera)."""
        return (np.asarray(P, dtype=np.float64) - self.eye) @ self.rotation.T

    def project(self, P: np.ndarray) -> np.ndarray:
        """Pixel coordinates and inverse depth of points.

        Parameters
        ----------
        P : (n, 3) array
            Points in world coordinates.

        Returns
        -------
        (n, 3) array
            Column, row (both in pixels, from the top-left corner) and ``1 / depth``.
        """
        Q = self.view(P)
        inv = 1.0 / np.maximum(-Q[:, 2], 1e-12)
        x = Q[:, 0] * inv
        y = Q[:, 1] * inv
        col = self.width / 2 + (x - self.center[0]) * self.focal
        row = self.height / 2 - (y - self.center[1]) * self.focal
        return np.column_stack([col, row, inv])

    def scaled(self, factor: int) -> "Camera":
        """The same view on a canvas ``factor`` times larger in each direction."""
        return Camera(self.eye, self.rotation, self.focal * factor, self.center,
                      self.width * factor, self.height * factor)


def _axis(name: str) -> np.ndarray:
    """Unit vector of an axis name such as ``"y"`` or ``"-z"``."""
    sign = -1.0 if name.startswith("-") else 1.0
    index = "xyz".index(name.lstrip("+-").lower())
    vector = np.zeros(3)
    vector[index] = sign
    return vector


def look_rotation(up: str, elev: float, azim: float, roll: float) -> tuple[np.ndarray, np.ndarray]:
    """Direction from the target to the camera, and the world-to-view rotation.

    Parameters
    ----------
    up : str
        The model's up axis, ``"x"``, ``"y"``, ``"z"`` or one of them negated.
    elev, azim, roll : float
        Degrees above the plane normal to ``up``, around ``up`` (0 on the side of the axis
        after ``up`` in the cycle x, y, z; for ``up="y"`` that is +z, turning towards +x),
        and of the picture in its plane.

    Returns
    -------
    direction : (3,) array
    rotation : (3, 3) array
    """
    u = _axis(up)
    k = "xyz".index(up.lstrip("+-").lower())
    front = _axis("xyz"[(k + 1) % 3]) * np.sign(u.sum())
    side = np.cross(u, front)
    e, a = np.radians(elev), np.radians(azim)
    direction = np.cos(e) * (np.cos(a) * front + np.sin(a) * side) + np.sin(e) * u
    back = direction / np.linalg.norm(direction)
    right = np.cross(u, back)
    if np.linalg.norm(right) < 1e-9:  # looking straight down the up axis
        right = side
    right /= np.linalg.norm(right)
    upv = np.cross(back, right)
    r = np.radians(roll)
    right, upv = np.cos(r) * right + np.sin(r) * upv, -np.sin(r) * right + np.cos(r) * upv
    return back, np.vstack([right, upv, back])


def fit_camera(points: np.ndarray, width: int, height: int, *, up: str = "y", elev: float = 20.0,
               azim: float = -35.0, roll: float = 0.0, fov: float = 20.0, margin: float = 0.04) -> Camera:
    """A camera that frames ``points`` on a ``width`` x ``height`` canvas.

    Parameters
    ----------
    points : (n, 3) array
        What must be in the picture (the cage's vertices are enough: the cage encloses the model).
    width, height : int
        Canvas size in pixels.
    up, elev, azim, roll : see :func:`look_rotation`
    fov : float
        Field of view in degrees of the bounding sphere; small values approach a parallel view.
    margin : float
        Empty border as a fraction of the canvas's smaller side.

    Returns
    -------
    Camera
    """
    points = np.asarray(points, dtype=np.float64)
    lo, hi = points.min(0), points.max(0)
    target = (lo + hi) / 2
    radius = np.linalg.norm(hi - lo) / 2
    direction, rotation = look_rotation(up, elev, azim, roll)
    eye = target + direction * radius / np.sin(np.radians(fov) / 2)
    camera = Camera(eye, rotation, 1.0, np.zeros(2), width, height)
    Q = camera.view(points)
    xy = Q[:, :2] / -Q[:, 2:3]
    lo2, hi2 = xy.min(0), xy.max(0)
    room = np.array([width, height]) - 2 * margin * min(width, height)
    camera.focal = float(np.min(room / np.maximum(hi2 - lo2, 1e-12)))
    camera.center = (lo2 + hi2) / 2
    return camera


# --------------------------------------------------------------------------------------------
# Rasteriser
# --------------------------------------------------------------------------------------------


class _Triangles:
    """Projected triangles, set up to be scanned strip by strip.

    Barycentric coordinates and inverse depth are affine functions of the pixel centre in the
    picture; their coefficients are found once here.

    Parameters
    ----------
    S : (n, 3) array
        Projected vertices (column, row, inverse depth), as from :meth:`Camera.project`.
    F : (m, 3) int array
        Triangles.
    width : int
        Canvas width in pixels.
    """

    def __init__(self, S: np.ndarray, F: np.ndarray, width: int):
        A, B, C = S[F[:, 0]], S[F[:, 1]], S[F[:, 2]]
        xs = np.stack([A[:, 0], B[:, 0], C[:, 0]], 1)
        ys = np.stack([A[:, 1], B[:, 1], C[:, 1]], 1)
        self.width = width
        self.x0 = np.clip(np.floor(xs.min(1) - 0.5), 0, width).astype(np.int64)
        self.x1 = np.clip(np.ceil(xs.max(1) - 0.5), -1, width - 1).astype(np.int64)
        self.y0 = np.floor(ys.min(1) - 0.5).astype(np.int64)
        self.y1 = np.ceil(ys.max(1) - 0.5).astype(np.int64)
        area = (B[:, 0] - A[:, 0]) * (C[:, 1] - A[:, 1]) - (B[:, 1] - A[:, 1]) * (C[:, 0] - A[:, 0])
        self.area = area
        self.ok = np.abs(area) > 1e-9
        inv_area = np.where(self.ok, 1.0 / np.where(self.ok, area, 1.0), 0.0)
        coef = []
        for P, Q in ((B, C), (C, A)):  # l0 from edge BC, l1 from edge CA
            cx = (P[:, 1] - Q[:, 1]) * inv_area
            cy = (Q[:, 0] - P[:, 0]) * inv_area
            c0 = (P[:, 0] * Q[:, 1] - P[:, 1] * Q[:, 0]) * inv_area
            coef.append((c0, cx, cy))
        (self.a0, self.ax, self.ay), (self.b0, self.bx, self.by) = coef
        za, zb, zc = A[:, 2] - C[:, 2], B[:, 2] - C[:, 2], C[:, 2]
        self.d0 = zc + za * self.a0 + zb * self.b0
        self.dx = za * self.ax + zb * self.bx
        self.dy = za * self.ay + zb * self.by

    def fragments(self, row0: int, row1: int, chunk: int = 1 << 19):
        """Pixels of rows ``row0 <= row < row1`` that the triangles cover, in chunks.

        Parameters
        ----------
        row0, row1 : int
            The strip of the canvas.
        chunk : int
            About how many candidate pixels (of the triangles' bounding boxes) to handle at once.

        Yields
        ------
        pixel : (k,) int64 array
            ``(row - row0) * width + column`` of each covered pixel.
        inv_depth : (k,) float array
            Inverse depth there (linear in the picture, exact for a pinhole camera).
        face : (k,) int64 array
            Which triangle covers it.
        bary : (k, 3) float array
            Barycentric coordinates of the pixel's centre in the projected triangle.
        """
        ya = np.maximum(self.y0, row0)
        bh = np.minimum(self.y1, row1 - 1) - ya + 1
        bw = self.x1 - self.x0 + 1
        count = np.where(self.ok & (bh > 0) & (bw > 0), bw * np.maximum(bh, 0), 0)
        order = np.flatnonzero(count)
        start = 0
        while start < len(order):
            cum = np.cumsum(count[order[start:start + chunk]])
            stop = start + max(1, int(np.searchsorted(cum, chunk, side="right")))
            faces = order[start:stop]
            start = stop
            n = count[faces]
            face = np.repeat(faces, n)
            local = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
            w = bw[face]
            col = self.x0[face] + local % w
            row = ya[face] + local // w
            px, py = col + 0.5, row + 0.5
            l0 = self.a0[face] + self.ax[face] * px + self.ay[face] * py
            l1 = self.b0[face] + self.bx[face] * px + self.by[face] * py
            l2 = 1.0 - l0 - l1
            inside = (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
            face, px, py = face[inside], px[inside], py[inside]
            bary = np.column_stack([l0[inside], l1[inside], l2[inside]])
            inv_depth = self.d0[face] + self.dx[face] * px + self.dy[face] * py
            yield (row[inside] - row0) * self.width + col[inside], inv_depth, face, bary


def _segment_fragments(S: np.ndarray, E: np.ndarray, width: int, height: int, half_width: np.ndarray):
    """Anti-aliased pixels of thick line segments.

    Parameters
    ----------
    S : (n, 3) array
        Projected vertices (column, row, inverse depth).
    E : (k, 2) int array
        Segments.
    width, height : int
        Canvas size.
    half_width : (k,) array
        Half the line width of each segment, in pixels.

    Returns
    -------
    pixel, inv_depth, segment, coverage : arrays
        The covered pixels (``row * width + column``, sorted), the inverse depth there, which
        segment, and the fraction of the pixel the line covers.
    """
    P0, P1 = S[E[:, 0]], S[E[:, 1]]
    d = P1[:, :2] - P0[:, :2]
    major = np.abs(d[:, 0]) >= np.abs(d[:, 1])  # walk along columns (True) or along rows
    out = []
    for walk_cols in (True, False):
        ids = np.flatnonzero(major == walk_cols)
        if len(ids) == 0:
            continue
        u, v = (0, 1) if walk_cols else (1, 0)
        a, b, hw = P0[ids], P1[ids], half_width[ids]
        lo = np.minimum(a[:, u], b[:, u])
        hi = np.maximum(a[:, u], b[:, u])
        s0 = np.floor(lo - hw - 1).astype(np.int64)
        steps = np.ceil(hi + hw + 1).astype(np.int64) - s0 + 1
        du = b[:, u] - a[:, u]
        slope = (b[:, v] - a[:, v]) / np.where(np.abs(du) > 1e-12, du, 1.0)
        across = np.ceil(hw * np.sqrt(1 + slope ** 2) + 1.5).astype(np.int64)
        rows = 2 * across + 1
        n = steps * rows
        seg = np.repeat(np.arange(len(ids)), n)
        local = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
        su = s0[seg] + local // rows[seg]
        centre = a[seg, v] + slope[seg] * (np.clip(su + 0.5, lo[seg], hi[seg]) - a[seg, u])
        sv = np.floor(centre).astype(np.int64) - across[seg] + local % rows[seg]
        col, row = (su, sv) if walk_cols else (sv, su)
        keep = (col >= 0) & (col < width) & (row >= 0) & (row < height)
        seg, col, row = seg[keep], col[keep], row[keep]
        pa, dd = a[seg], b[seg, :2] - a[seg, :2]
        rel = np.column_stack([col + 0.5, row + 0.5]) - pa[:, :2]
        t = np.clip((rel * dd).sum(1) / np.maximum((dd ** 2).sum(1), 1e-12), 0.0, 1.0)
        dist = np.hypot(rel[:, 0] - t * dd[:, 0], rel[:, 1] - t * dd[:, 1])
        coverage = np.clip(hw[seg] + 0.5 - dist, 0.0, 1.0)
        keep = coverage > 0
        inv_depth = pa[:, 2] + t * (b[seg, 2] - pa[:, 2])
        out.append((row[keep] * width + col[keep], inv_depth[keep], ids[seg[keep]], coverage[keep]))
    if not out:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64), np.zeros(0)
    pixel, inv_depth, segment, coverage = (np.concatenate(parts) for parts in zip(*out))
    order = np.argsort(pixel, kind="stable")
    return pixel[order], inv_depth[order], segment[order], coverage[order]


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)


#: Lights in view coordinates (x right, y up, z towards the camera): direction to the light, intensity.
LIGHTS = [(np.array([-0.4, 0.7, 0.6]), 0.66), (np.array([0.8, 0.2, 0.5]), 0.30),
          (np.array([0.2, -0.5, 0.4]), 0.12)]
AMBIENT = 0.35
SPECULAR = 0.08
SHININESS = 40.0


def _lambert(normals: np.ndarray) -> np.ndarray:
    """Diffuse light (ambient plus Lambert terms of :data:`LIGHTS`) on view-space unit normals."""
    light = np.full(len(normals), AMBIENT)
    for direction, intensity in LIGHTS:
        light += intensity * np.clip(normals @ _normalize(direction), 0.0, None)
    return light


def _face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])


def _composite(pixel, inv_depth, rgb, alpha, npix):
    """Blend translucent fragments front to back in every pixel.

    Returns
    -------
    colour : (npix, 3) array
        Premultiplied colour of the fragments.
    transmit : (npix,) array
        Fraction of what lies behind them that shows through.
    """
    order = np.lexsort((-inv_depth, pixel))
    pixel, rgb, alpha = pixel[order], rgb[order], alpha[order]
    log_t = np.log1p(-alpha)
    cum = np.cumsum(log_t)
    starts = np.ones(len(pixel), dtype=bool)
    starts[1:] = pixel[1:] != pixel[:-1]
    first = np.maximum.accumulate(np.where(starts, np.arange(len(pixel)), 0))
    weight = np.exp(cum - log_t - (cum[first] - log_t[first])) * alpha  # transmittance before, times alpha
    colour = np.column_stack([np.bincount(pixel, weights=weight * rgb[:, k], minlength=npix) for k in range(3)])
    transmit = np.exp(np.bincount(pixel, weights=log_t, minlength=npix))
    return colour, transmit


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


def _ground_shadow(V: np.ndarray, F: np.ndarray, ground: np.ndarray, camera: Camera, up: str) -> np.ndarray:
    """Soft shadow of ``(V, F)`` flattened onto the plane below ``ground`` along ``up``, on the canvas.

    Returns
    -------
    (height, width) array
        Shadow strength, 0..1.
    """
    u = _axis(up)
    level = float((ground @ u).min())
    flat = V - ((V @ u) - level)[:, None] * u[None]
    mask = np.zeros(camera.width * camera.height)
    for pixel, *_ in _Triangles(camera.project(flat), F, camera.width).fragments(0, camera.height):
        mask[pixel] = 1.0
    radius = max(1, int(0.012 * min(camera.width, camera.height)))
    return np.clip(_blur(mask.reshape(camera.height, camera.width), radius), 0, 1)


def render(model: tuple[np.ndarray, np.ndarray], cage: tuple[np.ndarray, np.ndarray] | None, camera: Camera, *,
           supersample: int = 3, smooth: bool = True, cage_alpha: float = 0.12, cage_back_alpha: float = 0.07,
           edge_width: float = 1.5, back_edge_width: float = 1.0, edge_alpha: float = 0.9,
           back_edge_alpha: float = 0.35, background=(1.0, 1.0, 1.0, 1.0), shadow: float = 0.0, up: str = "y",
           strip_pixels: int = 1 << 20) -> np.ndarray:
    """Render a model and the cage around it.

    Parameters
    ----------
    model : (V, F)
        The model's vertices (n, 3) and triangles (m, 3); drawn opaque and shaded.
    cage : (V, F) or None
        The cage; drawn translucent with dark edges.
    camera : Camera
        The view and the canvas size of the result.
    supersample : int
        Samples per pixel along each direction (anti-aliasing).
    smooth : bool
        Interpolate the model's vertex normals (True) or shade each triangle flat.
    cage_alpha, cage_back_alpha : float
        Opacity of cage triangles facing the camera and facing away.
    edge_width, back_edge_width : float
        Line width in pixels of cage edges on the near side and on the far side of the cage.
    edge_alpha, back_edge_alpha : float
        Their opacity.
    background : RGBA tuple
        Colour behind everything; alpha 0 gives a transparent picture.
    shadow : float
        Opacity of a soft shadow of the model on the ground below the cage; 0 draws none.
    up : str
        The up axis (see :func:`look_rotation`), normal to that ground.
    strip_pixels : int
        About how many samples to render at once: the canvas is drawn in strips of rows.

    Returns
    -------
    (height, width, 4) float array
        RGBA, not premultiplied, values in 0..1.
    """
    ss = supersample
    cam = camera.scaled(ss)
    W, H = cam.width, cam.height
    back = np.asarray(background, dtype=np.float64)
    back_premult = np.append(back[:3] * back[3], back[3])

    MV, MF = np.asarray(model[0], np.float64), np.asarray(model[1], np.int64)
    S = cam.project(MV)
    model_tris = _Triangles(S, MF, W)
    view_V = cam.view(MV)
    raw = _face_normals(view_V, MF)
    facing = np.where(model_tris.area < 0, 1.0, -1.0)  # rows grow downwards: counter-clockwise is negative
    fn = _normalize(raw) * facing[:, None]  # towards the camera, also for open or flipped surfaces
    if smooth:
        vn = np.zeros_like(MV)
        for k in range(3):
            np.add.at(vn, MF[:, k], raw)
        vn = _normalize(vn)
    half = _normalize(_normalize(LIGHTS[0][0]) + np.array([0.0, 0.0, 1.0]))

    if cage is not None:
        CV, CF = np.asarray(cage[0], np.float64), np.asarray(cage[1], np.int64)
        S = cam.project(CV)
        cage_tris = _Triangles(S, CF, W)
        front = cage_tris.area < 0
        cn = _normalize(_face_normals(cam.view(CV), CF)) * np.where(front, 1.0, -1.0)[:, None]
        face_rgb = np.clip(CAGE_COLOR[None] * (0.35 + 0.75 * _lambert(cn)[:, None]), 0, 1)
        face_alpha = np.where(front, cage_alpha, cage_back_alpha)
        # edges: on the near side when a triangle beside them faces the camera
        E = np.sort(np.concatenate([CF[:, [0, 1]], CF[:, [1, 2]], CF[:, [2, 0]]]), axis=1)
        E, inverse = np.unique(E, axis=0, return_inverse=True)
        near = np.zeros(len(E), dtype=bool)
        np.logical_or.at(near, inverse.reshape(-1), np.tile(front, 3))
        hw = np.where(near, edge_width, back_edge_width) * ss / 2
        edge_pixel, edge_depth, seg, coverage = _segment_fragments(S, E, W, H, hw)
        edge_depth = edge_depth * (1 + 1e-5)  # drawn over the triangles they border
        edge_alpha_all = np.where(near, edge_alpha, back_edge_alpha)[seg] * coverage

    if shadow > 0:
        shadow_map = shadow * _ground_shadow(MV, MF, CV if cage is not None else MV, camera, up)

    out = np.empty((camera.height, camera.width, 4))
    rows = max(ss, (strip_pixels // W) // ss * ss)
    for row0 in range(0, H, rows):
        row1 = min(row0 + rows, H)
        npix = W * (row1 - row0)
        # the model: nearest triangle in each pixel, then shade it
        depth = np.zeros(npix)  # inverse depth of the model, 0 where none
        best_face = np.full(npix, -1, dtype=np.int64)
        best_bary = np.zeros((npix, 3))
        for pixel, inv_depth, face, bary in model_tris.fragments(row0, row1):
            nearer = inv_depth > depth[pixel]
            pixel, inv_depth, face, bary = pixel[nearer], inv_depth[nearer], face[nearer], bary[nearer]
            np.maximum.at(depth, pixel, inv_depth)
            won = inv_depth == depth[pixel]  # nearest so far; a later chunk may still win
            best_face[pixel[won]] = face[won]
            best_bary[pixel[won]] = bary[won]
        under = np.tile(back_premult, (npix, 1))
        if shadow > 0:
            dark = np.repeat(np.repeat(shadow_map[row0 // ss: row1 // ss], ss, 0), ss, 1).reshape(-1)
            under[:, :3] *= (1 - dark)[:, None]
            under[:, 3] = dark + (1 - dark) * under[:, 3]
        hit = np.flatnonzero(best_face >= 0)
        face = best_face[hit]
        if smooth:
            n = _normalize((best_bary[hit, :, None] * vn[MF[face]]).sum(1)) * facing[face, None]
            # keep the interpolated normal from turning away from the camera at the silhouette
            n = np.where(n[:, 2:3] < 0, fn[face], n)
        else:
            n = fn[face]
        specular = SPECULAR * np.clip(n @ half, 0, 1) ** SHININESS
        under[hit, :3] = np.clip(MODEL_COLOR[None] * _lambert(n)[:, None] + specular[:, None], 0, 1)
        under[hit, 3] = 1.0

        result = under
        if cage is not None:
            pixels, depths, rgbs, alphas = [], [], [], []
            for pixel, inv_depth, face, _ in cage_tris.fragments(row0, row1):
                keep = inv_depth > depth[pixel]
                pixels.append(pixel[keep])
                depths.append(inv_depth[keep])
                rgbs.append(face_rgb[face[keep]])
                alphas.append(face_alpha[face[keep]])
            lo, hi = np.searchsorted(edge_pixel, [row0 * W, row1 * W])
            pixel = edge_pixel[lo:hi] - row0 * W
            keep = edge_depth[lo:hi] > depth[pixel]
            pixels.append(pixel[keep])
            depths.append(edge_depth[lo:hi][keep])
            rgbs.append(np.broadcast_to(EDGE_COLOR, (int(keep.sum()), 3)))
            alphas.append(edge_alpha_all[lo:hi][keep])
            colour, transmit = _composite(np.concatenate(pixels), np.concatenate(depths), np.concatenate(rgbs),
                                          np.clip(np.concatenate(alphas), 0.0, 0.999), npix)
            result = np.empty((npix, 4))
            result[:, :3] = colour + transmit[:, None] * under[:, :3]
            result[:, 3] = (1 - transmit) + transmit * under[:, 3]
        block = result.reshape((row1 - row0) // ss, ss, camera.width, ss, 4).mean((1, 3))
        out[row0 // ss: row1 // ss] = block
    rgb = out[..., :3] / np.maximum(out[..., 3:], 1e-12)
    return np.clip(np.concatenate([rgb, out[..., 3:]], axis=-1), 0, 1)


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


# --------------------------------------------------------------------------------------------
# Models, cages and figures
# --------------------------------------------------------------------------------------------


def models_folder() -> Path:
    """The models folder: ``$WARPCAGE_MODELS``, else ``../shared/models`` from the repository root."""
    return Path(os.environ.get("WARPCAGE_MODELS", REPO.parent / "shared" / "models"))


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
        return BUNDLED, "spot"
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
        u = _axis(view["up"])
        points = np.concatenate([points, points - ((points @ u) - (points @ u).min())[:, None] * u[None]])
    return fit_camera(points, width, height, fov=fov, **{k: view[k] for k in ("up", "elev", "azim", "roll")})


def _render_scene(scene: Scene, camera: Camera, view: dict, supersample: int, smooth: bool,
                  background) -> np.ndarray:
    """:func:`render` of a scene with the view's shadow."""
    return render(scene.model, scene.cage, camera, supersample=supersample, smooth=smooth, background=background,
                  shadow=view.get("shadow", 0.0), up=view["up"])


def figure_single(scene: Scene, view: dict, out: Path, *, size=(1600, 1000), supersample: int = 3,
                  fov: float = 20.0, title: str | None = None, transparent: bool = False,
                  smooth: bool = True, max_kb: float = 560) -> tuple[int, int]:
    """Render one scene to a PNG, cropped to what it shows, with a caption.

    Parameters
    ----------
    scene : Scene
    view : dict
        ``up``, ``elev``, ``azim``, ``roll`` (see :func:`look_rotation`) and ``shadow``
        (opacity of the ground shadow, see :func:`render`).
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
    """Regenerate the README's pictures under ``docs/images``.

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
    parser.add_argument("--all", action="store_true", help="regenerate every picture of the README")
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
