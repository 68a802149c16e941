"""The envelope start: closed, manifold, outward, clear of the model and around it, on every kind
of triangle set (open, multi-part and overlapping, non-manifold, flat, hollow); its shell made on
the device (welding, outer sheets) is the one the host's numpy steps make. On every Warp device."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from warpcage.device import device_mesh
from warpcage.envelope import (GRID_SHIFT, MAX_SHELL_VERTICES, VERTICES_PER_CELL_AREA, envelope, envelope_scale,
                               level_set, outer_sheets, outer_sheets_on_device, shell, weld_coincident,
                               weld_on_device)
from warpcage.geometry import total_area
from warpcage.mesh import load_mesh
from warpcage.mesh import clean_mesh, signed_volume
from warpcage.queries import faces_hitting, nearest_on
from warpcage.topology import is_closed_manifold
from warpcage.queries import exact_winding

from synthetic import INPUTS, box, hollow_sphere, icosphere

pytestmark = pytest.mark.every_device


@pytest.mark.parametrize("name", INPUTS)
def test_envelope_is_a_closed_shell_around_the_model(name, device):
    V, F, _ = clean_mesh(*INPUTS[name]())
    model = device_mesh(V, F, winding=True, device=device)
    EV, EF, record = envelope(model, V, F, 150)
    assert record["closed"] and is_closed_manifold(EF, len(EV))
    assert signed_volume(EV, EF) > 0
    assert not np.any(faces_hitting(model, EV, EF, np.arange(len(EF))) >= 0)
    assert np.all(exact_winding(V, EV, EF) > 0.5)
    # every vertex of the shell stands the clearance away from the model, within a grid cell
    diag = np.linalg.norm(V.max(axis=0) - V.min(axis=0))
    distance = np.linalg.norm(nearest_on(model, EV, with_sign=False)[0] - EV, axis=1) / diag
    assert np.all(np.abs(distance - record["clearance"]) <= record["cell"])


def test_cavity_is_filled(device):
    V, F = hollow_sphere()
    EV, EF, record = envelope(device_mesh(V, F, winding=True, device=device), V, F, 150)
    assert record["inner_sheets_dropped"] >= 1
    assert np.linalg.norm(EV, axis=1).min() > 0.95  # nothing left inside the outer sphere


def test_outer_sheets_drops_a_nested_box(device):
    V, F = box((-2, -2, -2), (2, 2, 2))
    V2, F2 = box((-1, -1, -1), (1, 1, 1))
    V3, F3 = box((5, 5, 5), (6, 6, 6))  # apart, kept
    V, F = np.concatenate([V3, V, V2]), np.concatenate([F3, F + 8, F2 + 16])
    kept_V, kept_F, dropped = outer_sheets(V, F)
    assert dropped == 1 and len(kept_F) == 24
    assert kept_V.max() == 6 and kept_V.min() == -2
    points, tris, on_device = outer_sheets_on_device(wp.array(V, dtype=wp.vec3d, device=device),
                                                     wp.array(F.astype(np.int32), dtype=wp.vec3i, device=device))
    assert on_device == dropped
    np.testing.assert_array_equal(points.numpy(), kept_V)
    np.testing.assert_array_equal(tris.numpy(), kept_F)


def host_shell(verts: wp.array, tris: wp.array):
    """The shell as the host made it before the device did: weld, outer sheets, outward."""
    V, F = weld_coincident(verts.numpy().astype(np.float64), tris.numpy().astype(np.int64).reshape(-1, 3))
    V, F, dropped = outer_sheets(V, F)
    if signed_volume(V, F) < 0:
        F = F[:, ::-1].copy()
    return V, F, dropped


def model_level_set(V, F, target, device):
    """The raw level set of ``envelope(..., target)`` on ``device``, as the envelope makes it, and
    the model's ``DeviceMesh`` (signed where the model is closed, as the pipeline has it)."""
    V, F, record = clean_mesh(V, F)
    model = device_mesh(V, F, winding=True, device=device)
    model.signed = record.closed
    low, high = V.min(axis=0), V.max(axis=0)
    scale = envelope_scale(total_area(V, F), high - low, target)
    margin = scale.clearance + 2.0 * scale.cell
    return (*level_set(model, low - margin - GRID_SHIFT * scale.cell, high + margin, scale), model)


@pytest.mark.parametrize("name", INPUTS)
def test_device_shell_is_the_host_shell(name, device):
    """With the model (a closed one's inner sheets dropped by its winding number) or without it."""
    verts, tris, model = model_level_set(*INPUTS[name](), 150, device)
    want_V, want_F, want_dropped = host_shell(verts, tris)
    for V, F, dropped in (shell(verts, tris), shell(verts, tris, model)):
        np.testing.assert_array_equal(V, want_V)  # vertex for vertex, face for face
        np.testing.assert_array_equal(F, want_F)
        assert dropped == want_dropped
    assert (dropped > 0) == (name == "hollow") or name == "overlapping"  # the cavity's sheets go


@pytest.mark.parametrize("name, target", [("bunny", 500), ("rabbit_parts", 300), ("three_holes", 2000)])
def test_device_shell_of_shared_models(name, target, device, models_dir):
    verts, tris, model = model_level_set(*load_mesh(models_dir / f"{name}.ply"), target, device)
    want = host_shell(verts, tris)
    for got in (shell(verts, tris), shell(verts, tris, model)):
        for part, expected in zip(got, want):
            np.testing.assert_array_equal(part, expected)


def test_weld_on_device_is_the_host_weld(device):
    """Coincident points merged in the host's order (rows sorted by their bytes: ``-0.0`` and
    ``0.0`` stay apart, as the host's byte comparison keeps them), collapsed faces dropped."""
    V, F = icosphere(2)
    rng = np.random.default_rng(0)
    copies = rng.choice(len(V), size=40, replace=False)
    V = np.concatenate([V, V[copies], [[0.0, 0.0, 2.0], [-0.0, 0.0, 2.0]]])
    F = np.concatenate([F, [[len(V) - 2, len(V) - 1, 0]]])
    remap = np.arange(len(V))
    remap[copies] = len(V) - 42 + np.arange(40)
    F = remap[F]
    F = np.concatenate([F, [[copies[0], remap[copies[0]], 1]]])  # collapses once welded
    want_V, want_F = weld_coincident(V, F)
    assert len(want_V) < len(V) and len(want_F) == len(F) - 1
    points, faces = weld_on_device(wp.array(V, dtype=wp.vec3d, device=device),
                                   wp.array(F.astype(np.int32), dtype=wp.vec3i, device=device))
    np.testing.assert_array_equal(points.numpy(), want_V)
    np.testing.assert_array_equal(faces.numpy(), want_F)


def test_scale_follows_the_target_size(device):
    coarse = envelope_scale(1.0, np.ones(3), 100)
    fine = envelope_scale(1.0, np.ones(3), 400)
    assert fine.cell == pytest.approx(coarse.cell / 2) and fine.clearance == pytest.approx(coarse.clearance / 2)
    assert coarse.clearance >= 0.5 * np.sqrt(3.0) * coarse.cell  # no model point lies further from a grid corner
    huge = envelope_scale(1.0, np.ones(3), 1_000_000)  # the shell stays bounded in size
    assert VERTICES_PER_CELL_AREA / huge.cell ** 2 <= 1.01 * MAX_SHELL_VERTICES


def test_sliver_repair_keeps_a_closed_manifold(device):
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


def _pinched_fan(bend: float):
    """A hexagon fan whose centre is pulled almost onto the edge of two ring vertices (its faces
    slivers), folded along the line through the centre parallel to that edge, ``z = bend * (distance
    from the line)``."""
    ring = np.array([[np.cos(a), np.sin(a), 0.0] for a in np.radians(np.arange(0, 360, 60))])
    centre = 0.97 * 0.5 * (ring[0] + ring[1])
    V = np.vstack([centre, ring])
    across = np.array([np.cos(np.radians(30.0)), np.sin(np.radians(30.0)), 0.0])  # the edge runs at 120 degrees
    V[:, 2] = bend * np.abs((V - centre) @ across)
    F = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    return V, F


def test_relaxation_moves_a_flat_sliver_vertex_and_keeps_a_crease():
    """Relaxed in its tangent plane, a vertex on a flat region opens its slivers; one on a crease
    (its faces' normals 90 degrees apart) stays where it is: moved, it would leave the surface."""
    from warpcage.flips import relax_slivers
    from warpcage.geometry import smallest_angles

    V, F = _pinched_fan(bend=0.0)
    relaxed, moved = relax_slivers(V, F)
    assert moved > 0 and not np.allclose(relaxed[0], V[0])
    assert smallest_angles(relaxed, F).min() > smallest_angles(V, F).min()
    V, F = _pinched_fan(bend=1.0)
    relaxed, _ = relax_slivers(V, F)
    assert np.array_equal(relaxed[0], V[0])
