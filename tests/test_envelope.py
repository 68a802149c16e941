"""The envelope start: closed, manifold, outward, clear of the model and around it, on every kind
of triangle set (open, multi-part and overlapping, non-manifold, flat, hollow)."""

from __future__ import annotations

import numpy as np
import pytest

from warpcage.device import device_mesh
from warpcage.envelope import MAX_SHELL_VERTICES, VERTICES_PER_CELL_AREA, envelope, envelope_scale, outer_sheets
from warpcage.mesh import clean_mesh, signed_volume
from warpcage.queries import faces_hitting, nearest_on
from warpcage.topology import is_closed_manifold
from warpcage.queries import exact_winding

from synthetic import box, icosphere


def open_sphere():
    V, F = icosphere(3)
    F = F[V[F].mean(axis=1)[:, 2] < 0.6]  # a cap cut off: one boundary loop
    used, F = np.unique(F, return_inverse=True)
    return V[used], F.reshape(-1, 3)


def overlapping_spheres():
    V, F = icosphere(2)
    return np.concatenate([V, V * 0.7 + [0.9, 0.2, 0.0]]), np.concatenate([F, F + len(V)])


def book():
    """Three square pages on one spine: a non-manifold edge, every page open."""
    V = np.array([[0.0, 0, 0], [0, 0, 1], [1, 0, 0], [1, 0, 1], [-0.5, 0.87, 0], [-0.5, 0.87, 1],
                  [-0.5, -0.87, 0], [-0.5, -0.87, 1]])
    F = np.array([[0, 2, 3], [0, 3, 1], [0, 4, 5], [0, 5, 1], [0, 6, 7], [0, 7, 1]])
    return V, F


def sheet(n=12):
    """A flat square sheet of 2 n^2 triangles, tilted out of every coordinate plane."""
    u, v = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1), indexing="ij")
    V = np.stack([u, v, 0 * u], -1).reshape(-1, 3) @ np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a, b, c, d = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1
    return V, np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])


def single_triangle():
    return np.array([[0.0, 0, 0], [1, 0.5, 0.2], [0.3, 1, 0.7]]), np.array([[0, 1, 2]])


def hollow_sphere():
    """A closed shell with a cavity: the outer sphere outward, the inner one facing in."""
    V, F = icosphere(2)
    return np.concatenate([V, 0.6 * V]), np.concatenate([F, F[:, ::-1] + len(V)])


INPUTS = {"open": open_sphere, "overlapping": overlapping_spheres, "non-manifold": book, "flat": sheet,
          "single-triangle": single_triangle, "hollow": hollow_sphere}


@pytest.mark.parametrize("name", INPUTS)
def test_envelope_is_a_closed_shell_around_the_model(name):
    V, F, _ = clean_mesh(*INPUTS[name]())
    model = device_mesh(V, F, winding=True)
    EV, EF, record = envelope(model, V, F, 150)
    assert record["closed"] and is_closed_manifold(EF, len(EV))
    assert signed_volume(EV, EF) > 0
    assert not np.any(faces_hitting(model, EV, EF, np.arange(len(EF))) >= 0)
    assert np.all(exact_winding(V, EV, EF) > 0.5)
    # every vertex of the shell stands the clearance away from the model, within a grid cell
    diag = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    distance = np.linalg.norm(nearest_on(model, EV, with_sign=False)[0] - EV, axis=1) / diag
    assert np.all(np.abs(distance - record["clearance"]) <= record["cell"])


def test_cavity_is_filled():
    V, F = hollow_sphere()
    EV, EF, record = envelope(device_mesh(V, F, winding=True), V, F, 150)
    assert record["inner_sheets_dropped"] >= 1
    assert np.linalg.norm(EV, axis=1).min() > 0.95  # nothing left inside the outer sphere


def test_outer_sheets_drops_a_nested_box():
    V, F = box((-2, -2, -2), (2, 2, 2))
    V2, F2 = box((-1, -1, -1), (1, 1, 1))
    V3, F3 = box((5, 5, 5), (6, 6, 6))  # apart, kept
    kept_V, kept_F, dropped = outer_sheets(np.concatenate([V, V2, V3]), np.concatenate([F, F2 + 8, F3 + 16]))
    assert dropped == 1 and len(kept_F) == 24
    assert kept_V.max() == 6 and kept_V.min() == -2


def test_scale_follows_the_target_size():
    coarse = envelope_scale(1.0, np.ones(3), 100)
    fine = envelope_scale(1.0, np.ones(3), 400)
    assert fine.cell == pytest.approx(coarse.cell / 2) and fine.clearance == pytest.approx(coarse.clearance / 2)
    assert coarse.clearance >= 0.5 * np.sqrt(3.0) * coarse.cell  # no model point lies further from a grid corner
    huge = envelope_scale(1.0, np.ones(3), 1_000_000)  # the shell stays bounded in size
    assert VERTICES_PER_CELL_AREA / huge.cell ** 2 <= 1.01 * MAX_SHELL_VERTICES


def test_sliver_repair_keeps_a_closed_manifold():
    """Flips, collapses and relaxation on a closed mesh with caps (a vertex pulled almost onto the
    opposite edge of a face): still closed and manifold, with fewer slivers than before."""
    from warpcage.flips import remove_slivers
    from warpcage.geometry import smallest_angles

    V, F = icosphere(2)
    V = V.copy()
    for f in range(0, len(F), 37):
        a, b, c = F[f]
        V[a] = 0.97 * 0.5 * (V[b] + V[c]) + 0.03 * V[a]
    before = int((smallest_angles(V, F) < 5).sum())
    V2, F2, record = remove_slivers(V, F)
    assert before > 0 and record["flips"] > 0
    assert is_closed_manifold(F2, len(V2)) and signed_volume(V2, F2) > 0
    assert record["slivers_left"] < before
