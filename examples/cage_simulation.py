"""A Warp simulation moves a cage, and the detailed model follows it on the device every frame.

The cage around Spot (built by ``warpcage.generate_cage``) is a soft body: its vertices are
particles joined by springs along the cage's edges and across each edge's two faces, and held
near their rest shape by shape matching (Mueller et al. 2005). It falls onto the ground, squashes
and sags. Every step runs in Warp kernels; after each frame, ``warpcage.deform`` moves the model's
vertices with the particles in one kernel launch, straight from the simulation's ``wp.vec3``
array (on CUDA the whole frame, steps and deformation, is one captured graph). Only the renderer
reads positions back to the host.

Usage::

    python examples/cage_simulation.py                       # writes deform.png here
    python examples/cage_simulation.py --out-dir frames/ --frames 12 --device cuda:0   # frames/deform.png too
    python examples/cage_simulation.py --sheet docs/images/deform.png   # the picture of docs/deformation.md

It prints where it wrote each file.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import warp as wp

import warpcage
from warpcage import render
from warpcage.data import bundled_model
from warpcage.render import write_png

GRAVITY = 9.81
DT = 1.0 / 1200.0


@wp.kernel
def _moments(x: wp.array(dtype=wp.vec3), q: wp.array(dtype=wp.vec3), total: wp.array(dtype=wp.vec3),
             covariance: wp.array(dtype=wp.mat33)):
    i = wp.tid()
    wp.atomic_add(total, 0, x[i])
    wp.atomic_add(covariance, 0, wp.outer(x[i], q[i]))


@wp.kernel
def _springs(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), pairs: wp.array(dtype=wp.vec2i),
             rest: wp.array(dtype=float), stiffness: float, damping: float, forces: wp.array(dtype=wp.vec3)):
    s = wp.tid()
    i = pairs[s][0]
    j = pairs[s][1]
    d = x[j] - x[i]
    length = wp.length(d)
    n = d / length
    f = (stiffness * (length - rest[s]) / rest[s] + damping * wp.dot(v[j] - v[i], n)) * n
    wp.atomic_add(forces, i, f)
    wp.atomic_sub(forces, j, f)


@wp.kernel
def _shape_matching(x: wp.array(dtype=wp.vec3), q: wp.array(dtype=wp.vec3), total: wp.array(dtype=wp.vec3),
                    covariance: wp.array(dtype=wp.mat33), stiffness: float, forces: wp.array(dtype=wp.vec3)):
    """Pull each particle towards the rest shape turned by the best-fit rotation (Mueller et al. 2005)."""
    i = wp.tid()
    centre = total[0] / float(x.shape[0])
    U = wp.mat33()
    sigma = wp.vec3()
    V = wp.mat33()
    wp.svd3(covariance[0], U, sigma, V)
    R = U * wp.transpose(V)
    if wp.determinant(R) < 0.0:
        R = U * wp.diag(wp.vec3(1.0, 1.0, -1.0)) * wp.transpose(V)
    wp.atomic_add(forces, i, stiffness * (R * q[i] + centre - x[i]))


@wp.kernel
def _integrate(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), forces: wp.array(dtype=wp.vec3),
               mass: float, ground: float, contact: float, friction: float, dt: float):
    i = wp.tid()
    f = forces[i] + wp.vec3(0.0, -GRAVITY * mass, 0.0)
    p = x[i]
    if p[1] < ground:  # penalty contact with the ground, damped, pushing only; and friction
        normal = wp.max(contact * (ground - p[1]) - 2.0 * wp.sqrt(contact * mass) * v[i][1], 0.0)
        f += wp.vec3(-friction * v[i][0], normal, -friction * v[i][2])
    v[i] = v[i] + dt * f / mass
    x[i] = p + dt * v[i]
    forces[i] = wp.vec3(0.0, 0.0, 0.0)


def spring_pairs(F: np.ndarray) -> np.ndarray:
    """Vertex pairs ``(k, 2)``: every edge of the closed mesh ``F``, and the two vertices opposite
    each edge (bending springs)."""
    edges = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    opposite = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    order = np.lexsort((edges.max(1), edges.min(1)))  # each undirected edge twice, side by side
    bending = opposite[order].reshape(-1, 2)
    return np.concatenate([np.unique(np.sort(edges, axis=1), axis=0), bending])


class SoftCage:
    """The cage's vertices as particles of a soft body, on the current device: springs along the
    edges and across them, and shape matching that keeps the whole near its rest shape."""

    SHAPE_STIFFNESS = 2.0  # N/m per particle, towards the matched rest shape
    SPRING_STIFFNESS, SPRING_DAMPING = 10.0, 0.05  # N per unit strain; N s/m along the spring
    FRICTION = 0.05  # N s/m per particle on the ground
    DROP = 0.5  # m from the lowest vertex to the ground

    def __init__(self, V: np.ndarray, F: np.ndarray, total_mass: float = 1.0):
        self.x = wp.array(V, dtype=wp.vec3)
        self.v = wp.zeros(len(V), dtype=wp.vec3)
        self.forces = wp.zeros(len(V), dtype=wp.vec3)
        self.q = wp.array(V - V.mean(0), dtype=wp.vec3)  # rest shape about its centre
        self.total = wp.zeros(1, dtype=wp.vec3)
        self.covariance = wp.zeros(1, dtype=wp.mat33)
        pairs = spring_pairs(F)
        self.pairs = wp.array(pairs.astype(np.int32), dtype=wp.vec2i)
        self.rest = wp.array(np.linalg.norm(V[pairs[:, 1]] - V[pairs[:, 0]], axis=1), dtype=float)
        self.mass = total_mass / len(V)
        self.contact = 2.0e4 * self.mass  # ground stiffness per particle
        self.ground = float(V[:, 1].min()) - self.DROP

    def step(self, dt: float = DT):
        self.total.zero_()
        self.covariance.zero_()
        n = self.x.shape[0]
        wp.launch(_moments, dim=n, inputs=[self.x, self.q, self.total, self.covariance])
        wp.launch(_shape_matching, dim=n,
                  inputs=[self.x, self.q, self.total, self.covariance, self.SHAPE_STIFFNESS, self.forces])
        wp.launch(_springs, dim=self.pairs.shape[0], inputs=[self.x, self.v, self.pairs, self.rest,
                                                            self.SPRING_STIFFNESS, self.SPRING_DAMPING, self.forces])
        wp.launch(_integrate, dim=n,
                  inputs=[self.x, self.v, self.forces, self.mass, self.ground, self.contact, self.FRICTION, dt])


def simulate(V, F, cage_V, cage_F, frames: int, steps: int, method: str, device: str):
    """Model and cage positions ``[(model_V, cage_V), ...]`` at each frame, the binding, and the
    ground's height."""
    with wp.ScopedDevice(device):
        binding = warpcage.bind(V, cage_V, cage_F, method=method)
        body = SoftCage(cage_V, cage_F)
        model = wp.empty(len(V), dtype=wp.vec3)

        def frame():
            for _ in range(steps):
                body.step()
            warpcage.deform(binding, body.x, out=model)  # one launch, no copy to the host

        graph = None
        if wp.get_device().is_cuda:
            frame()  # compile the kernels before capturing
            body = SoftCage(cage_V, cage_F)
            warpcage.deform(binding, body.x, out=model)
            with wp.ScopedCapture() as capture:
                frame()
            graph = capture.graph
        warpcage.deform(binding, body.x, out=model)
        out = [(model.numpy().astype(np.float64), body.x.numpy().astype(np.float64))]
        for _ in range(frames - 1):
            wp.capture_launch(graph) if graph is not None else frame()
            out.append((model.numpy().astype(np.float64), body.x.numpy().astype(np.float64)))
        return out, binding, body.ground


def with_floor(image: np.ndarray, row: int) -> np.ndarray:
    """The picture with the background below ``row`` greyed: the ground, behind the model."""
    out = image.copy()
    below = np.zeros(image.shape[:2], dtype=bool)
    below[max(row, 0):] = True
    background = np.all(image[..., :3] > 0.999, axis=-1) & below
    out[background, :3] = 0.92
    return out


def contact_sheet(images: list[np.ndarray], columns: int) -> np.ndarray:
    """The pictures in rows of ``columns``, left to right then top to bottom, on white."""
    h, w, c = images[0].shape
    rows = -(-len(images) // columns)
    sheet = np.ones((rows * h, min(columns, len(images)) * w, c))
    for k, image in enumerate(images):
        r, q = divmod(k, columns)
        sheet[r * h:(r + 1) * h, q * w:(q + 1) * w] = image
    return sheet


def main(argv: list[str] | None = None) -> list[str]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=8, help="frames in the sequence (default 8)")
    parser.add_argument("--steps", type=int, default=96, help="simulation steps of 1/1200 s per frame (default 96)")
    parser.add_argument("--size", type=int, default=300, help="height and width of a frame in pixels (default 300)")
    parser.add_argument("--cage-vertices", type=int, default=100, help="target size of Spot's cage (default 100)")
    parser.add_argument("--method", choices=("mvc", "green"), default="mvc", help="coordinates (default mvc)")
    parser.add_argument("--out-dir", default=None, help="also write each frame there as frame_XX.png")
    parser.add_argument("--sheet", default=None,
                        help="the frames side by side (default deform.png in --out-dir, else in the current folder)")
    parser.add_argument("--device", default=None, help="Warp device (default: CUDA when present, else cpu)")
    args = parser.parse_args(argv)

    device = warpcage.device.resolve_device(args.device)
    V, F = warpcage.load_mesh(bundled_model())
    cage = warpcage.generate_cage(V, F, vertices=args.cage_vertices, device=device)
    cage_V, cage_F = cage.numpy()
    frames, binding, ground = simulate(V, F, cage_V, cage_F, args.frames, args.steps, args.method, device)
    print(f"{len(V)} model vertices bound to a {len(cage_V)}-vertex cage by {args.method} "
          f"({binding.nbytes / 2**20:.1f} MiB on {device}); {args.frames} frames")

    everything = np.concatenate([np.concatenate(pair) for pair in frames])
    camera = render.fit_camera(everything, args.size, args.size, up="y", elev=10.0, azim=-70.0)
    centre = everything.mean(0)
    floor_row = int(camera.project(np.array([[centre[0], ground, centre[2]]]))[0, 1])
    images, written = [], []
    for k, (model_V, moved_cage) in enumerate(frames):
        image = render.render((model_V, F), (moved_cage, cage_F), camera, supersample=2)
        images.append(with_floor(image, floor_row))
        if args.out_dir:
            Path(args.out_dir).mkdir(parents=True, exist_ok=True)
            written.append(str(Path(args.out_dir) / f"frame_{k:02d}.png"))
            write_png(written[-1], image)
    sheet = args.sheet or str(Path(args.out_dir or ".") / "deform.png")
    write_png(sheet, contact_sheet(images, columns=4))
    if written:
        print(f"wrote {len(written)} frames to {args.out_dir}")
    print(f"wrote {sheet}")
    return written


if __name__ == "__main__":
    main()
