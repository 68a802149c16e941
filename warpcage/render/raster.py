"""A small software renderer of a model and its cage: numpy only, headless, no display.

z-buffer, per-pixel Lambert shading, order-independent transparency and supersampled
anti-aliasing. The model is drawn opaque and shaded, the cage as a translucent surface with dark
edges so that the model shows through it; edges on the far side of the cage are drawn lighter than
those on the near side, and the model hides what is behind it.

>>> camera = fit_camera(np.concatenate([model_V, cage_V]), 800, 600)
>>> image = render((model_V, model_F), (cage_V, cage_F), camera)   # (600, 800, 4) RGBA in [0, 1]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import face_cross

#: Colours of the picture (RGB, 0..1).
MODEL_COLOR = np.array([0.70, 0.80, 0.94])
CAGE_COLOR = np.array([0.98, 0.58, 0.20])
EDGE_COLOR = np.array([0.12, 0.14, 0.20])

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


def axis_vector(name: str) -> np.ndarray:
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
    u = axis_vector(up)
    k = "xyz".index(up.lstrip("+-").lower())
    front = axis_vector("xyz"[(k + 1) % 3]) * np.sign(u.sum())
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


def render(model: tuple[np.ndarray, np.ndarray], cage: tuple[np.ndarray, np.ndarray] | None, camera: Camera, *,
           supersample: int = 3, smooth: bool = True, cage_alpha: float = 0.12, cage_back_alpha: float = 0.07,
           edge_width: float = 1.5, back_edge_width: float = 1.0, edge_alpha: float = 0.9,
           back_edge_alpha: float = 0.35, background=(1.0, 1.0, 1.0, 1.0), strip_pixels: int = 1 << 20) -> np.ndarray:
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
    background : RGBA tuple, or (height, width, 4) array
        Colour behind everything (alpha 0 gives a transparent picture), or a picture of the
        canvas's size to draw over (RGBA, not premultiplied, values in 0..1).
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
    if back.ndim == 1:
        back_premult = np.append(back[:3] * back[3], back[3])
    elif back.shape != (camera.height, camera.width, 4):
        raise ValueError(f"a background picture must be ({camera.height}, {camera.width}, 4), got {back.shape}")
    else:
        back_premult = np.concatenate([back[..., :3] * back[..., 3:], back[..., 3:]], axis=-1)

    MV, MF = np.asarray(model[0], np.float64), np.asarray(model[1], np.int64)
    S = cam.project(MV)
    model_tris = _Triangles(S, MF, W)
    view_V = cam.view(MV)
    raw = face_cross(view_V, MF)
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
        cn = _normalize(face_cross(cam.view(CV), CF)) * np.where(front, 1.0, -1.0)[:, None]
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
        if back_premult.ndim == 1:
            under = np.tile(back_premult, (npix, 1))
        else:  # the picture's rows of this strip, each pixel repeated over its samples
            under = np.repeat(np.repeat(back_premult[row0 // ss: row1 // ss], ss, 0), ss, 1).reshape(-1, 4)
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
