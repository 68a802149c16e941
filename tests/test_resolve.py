"""Step 3 on small cases: intersections go, the cage stays closed, budgets stop it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import warp as wp

from warpcage.audit import audit_cage
from warpcage.device import device_cage, device_mesh
from warpcage.queries import faces_hitting, nearest_on
from warpcage import resolve
from warpcage.resolve import ResolveOptions, ResolveRecord, Stop, StopKind, independent_fans, resolve_intersections
from warpcage.geometry import face_normals
from warpcage.topology import HalfEdges, apply_fans, edge_split_fans, face_split_fans, unique_edges, vertex_move_fans

from synthetic import icosphere, perturbed_sphere

# kernel- and query-level tests: once per Warp device (tests/conftest.py)
pytestmark = pytest.mark.every_device


@pytest.fixture
def sphere_model():
    V, F = icosphere(3)
    return V, F, device_mesh(V, F, winding=True)


def test_inscribed_cage_is_pushed_clear(sphere_model):
    """A coarse icosphere with its vertices on the model: every face cuts through it at first."""
    V, F, model = sphere_model
    cage_V, cage_F = icosphere(1)
    assert np.all(faces_hitting(model, cage_V, cage_F, np.arange(len(cage_F))) >= 0)
    out_V, out_F, record = resolve_intersections(cage_V, cage_F, model)
    assert record.stopped.done and record.stopped == Stop(StopKind.DONE)
    assert record.remaining_faces == 0 and record.remaining_inside_vertices == 0
    assert record.edge_splits + record.face_splits + record.vertex_moves > 0
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    assert audit_cage(out_V, out_F, V, F)["valid"]


def test_vertex_inside_model_is_moved_out(sphere_model):
    V, F, model = sphere_model
    cage_V, cage_F = icosphere(1, radius=1.3)
    cage_V[0] *= 0.5 / 1.3  # one vertex deep inside the model
    assert nearest_on(model, cage_V[:1], with_sign=True)[2][0]
    out_V, out_F, record = resolve_intersections(cage_V, cage_F, model)
    assert record.initial_inside_vertices == 1
    assert record.remaining_inside_vertices == 0 and record.remaining_faces == 0
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    assert audit_cage(out_V, out_F, V, F)["valid"]


def test_clean_cage_is_left_alone(sphere_model):
    V, F, model = sphere_model
    cage_V, cage_F = icosphere(1, radius=1.3)
    out_V, out_F, record = resolve_intersections(cage_V, cage_F, model)
    assert record.iterations == 0 and record.stopped.done
    np.testing.assert_array_equal(out_V, cage_V)
    np.testing.assert_array_equal(out_F, cage_F)


def test_iteration_budget_stops_and_reports(sphere_model):
    V, F, model = sphere_model
    cage_V, cage_F = icosphere(1)
    out_V, out_F, record = resolve_intersections(cage_V, cage_F, model, ResolveOptions(max_iterations=1))
    assert record.iterations == 1 and record.stopped.kind is StopKind.ITERATIONS and not record.stopped.done
    assert record.as_dict()["stopped"] == "iteration budget"  # the report's text
    assert record.remaining_faces > 0
    mesh = trimesh.Trimesh(out_V, out_F, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent  # still a closed cage, only unfinished


def test_growth_budget(sphere_model):
    V, F, model = sphere_model
    cage_V, cage_F = icosphere(1)
    out_V, out_F, record = resolve_intersections(cage_V, cage_F, model, ResolveOptions(max_growth=1.0))
    assert record.stopped.kind is StopKind.GROWTH and record.iterations == 0
    assert record.as_dict()["stopped"] == "cage growth limit"
    np.testing.assert_array_equal(out_F, cage_F)


def test_blob_models():
    results = []
    for seed in range(3):
        V, F = perturbed_sphere(seed, subdivisions=3, amplitude=0.3)
        model = device_mesh(V, F, winding=True)
        cage_V, cage_F = icosphere(1, radius=float(np.linalg.norm(V, axis=1).mean()))
        out_V, out_F, record = resolve_intersections(cage_V, cage_F, model)
        assert record.stopped.done, (seed, record.as_dict())
        results.append((out_V, out_F, V, F))
    pytest.importorskip("pymeshlab", reason="the independent audit needs pymeshlab")
    for seed, (out_V, out_F, V, F) in enumerate(results):
        assert audit_cage(out_V, out_F, V, F)["valid"], seed


def test_independent_fans_share_no_vertex():
    V, F = icosphere(2)
    fans = edge_split_fans(V, F, HalfEdges(F, len(V)), unique_edges(F))
    chosen = independent_fans(fans, np.zeros(len(fans)), len(V), np.random.default_rng(0))
    picked = fans.subset(chosen)
    owner, verts = picked.vertices()
    pairs = np.unique(np.stack([owner, verts], 1), axis=0)
    _, counts = np.unique(pairs[:, 1], return_counts=True)
    assert np.all(counts == 1)
    assert len(chosen) >= 10
    # maximal: every fan left out touches a chosen one
    left = np.setdiff1d(np.arange(len(fans)), chosen)
    o, v = fans.vertices()
    touched = np.zeros(len(V), bool)
    touched[verts] = True
    blocked = np.zeros(len(fans), bool)
    np.logical_or.at(blocked, o, touched[v])
    assert blocked[left].all()


def test_a_fold_already_there_does_not_block_the_fans_beside_it(sphere_model):
    """A face folded over its neighbour (as the offset leaves on thin CAD spikes) is not the doing
    of a fan whose ring runs along it: small moves of the fan's vertex stay usable."""
    V, F, model = sphere_model
    cage_V, cage_F = icosphere(1, radius=1.3)
    p, q, r = cage_F[0]
    mid = (cage_V[p] + cage_V[q]) / 2
    # split face 0 at a point just beyond its edge (p, q), barely lifted: (p, q, m) folds back
    m = mid + 0.15 * (mid - cage_V[[p, q, r]].mean(axis=0)) + 0.01 * mid / np.linalg.norm(mid)
    cage_V, cage_F, _ = apply_fans(cage_V, cage_F, face_split_fans(cage_V, cage_F, np.array([0])), m[None])
    normals, _ = face_normals(cage_V, cage_F)
    half = HalfEdges(cage_F, len(cage_V))
    m = len(cage_V) - 1
    assert normals[half.face_of([p], [m])[0]] @ normals[half.face_of([m], [p])[0]] < -0.95  # the fold
    fans = vertex_move_fans(cage_V, cage_F, np.array([r]))
    out = cage_V[r] / np.linalg.norm(cage_V[r])
    hits, _, usable = resolve.test_candidates(device_cage(cage_V, cage_F), fans, fans.start, out[None] * 1e-3,
                                              np.ones(1), 1, model)
    assert not hits[0, 0] and usable[0, 0]


def test_fandisk_500_is_made_by_the_papers_method(models_dir, device):
    """fandisk's offset folds thin spikes; step 3 once stalled next to them ("no progress")."""
    pytest.importorskip("pymeshlab", reason="decimation and the independent audit need pymeshlab")
    import warpcage
    from warpcage.mesh import clean_mesh

    V, F = warpcage.load_mesh(models_dir / "fandisk.ply")
    result = warpcage.generate_cage(V, F, vertices=500, weights="tight", fallback=False, device=device)
    assert result.report.strategy == "paper" and result.valid, result.report.status
    assert result.report.resolve["stopped"] == "done"
    model_V, model_F, _ = clean_mesh(V, F)
    assert audit_cage(*result.numpy(), model_V, model_F)["valid"]


def test_device_arrays_in_give_device_arrays_out(sphere_model):
    V, F, model = sphere_model
    cage_V, cage_F = icosphere(1)
    out_V, out_F, record = resolve_intersections(cage_V, cage_F, model)
    dev_V, dev_F, dev_record = resolve_intersections(wp.array(cage_V, dtype=wp.vec3d),
                                                     wp.array(cage_F.astype(np.int32), dtype=wp.vec3i), model)
    assert isinstance(dev_V, wp.array) and dev_V.dtype == wp.vec3d and dev_F.dtype == wp.vec3i
    assert dev_V.device == model.points.device
    np.testing.assert_array_equal(dev_V.numpy(), out_V)
    np.testing.assert_array_equal(dev_F.numpy(), out_F)
    assert dev_record.transfers["start"]["uploads"] == 0  # the cage was on the device already


def test_each_iteration_sends_the_cage_once_and_builds_one_bvh(sphere_model):
    V, F, model = sphere_model
    cage_V, cage_F = icosphere(1)
    _, _, record = resolve_intersections(cage_V, cage_F, model)
    per = record.transfers["per_iteration"]
    assert record.iterations >= 2 and len(per["uploads"]) == record.iterations
    assert max(per["bvh_builds"]) <= 1 + record.undone  # a rebuild only where an edit is undone
    assert max(per["uploads"]) <= 10 and max(per["downloads"]) <= 10
    # the re-tests of the created faces (against the model, against the cage) read them on the device
    assert max(per["uploads"]) <= 7 + 2 * record.undone
    start = record.transfers["start"]
    assert start["uploads"] == 2 and start["bvh_builds"] == 1  # V and F, once


def test_stop_reasons_keep_the_reports_text():
    """The kinds of :class:`~warpcage.resolve.Stop` are the texts the reports have always had (batch
    --resume and the tests read them); a message says more where it is given."""
    assert [kind.value for kind in StopKind][:7] == ["done", "iteration budget", "cage growth limit", "time limit",
                                                   "no correction succeeds", "no progress", "no correction left to try"]
    stalled = Stop(StopKind.NO_PROGRESS, "no progress in 5 iterations")
    assert str(stalled) == "no progress in 5 iterations" and not stalled.done
    assert str(Stop(StopKind.TIME)) == "time limit" and Stop(StopKind.DONE).done
    assert ResolveRecord(stopped=stalled).as_dict()["stopped"] == "no progress in 5 iterations"
    assert ResolveRecord().as_dict()["stopped"] == ""


def test_resolve_options_defaults_are_the_declared_ones():
    from warpcage.options import DEFAULTS

    options = ResolveOptions()
    for name in ("max_steps", "max_iterations", "max_growth", "time_limit"):
        assert getattr(options, name) == DEFAULTS[name], name


def _state(faces: int = 10, problems: int = 1, **fields) -> resolve.ResolveState:
    """A step 3 state of a cage of ``faces`` faces with ``problems`` faces meeting the model."""
    from types import SimpleNamespace

    face_hit = np.where(np.arange(faces) < problems, 0, -1)
    none = np.full(faces, -1)
    return resolve.ResolveState(SimpleNamespace(F=np.zeros((faces, 3), dtype=np.int64)), face_hit, none,
                                np.zeros(4, dtype=bool), np.zeros(faces), np.zeros(faces), 1e-6,
                                fields.pop("face_limit", 100), fields.pop("began", 0.0), **fields)


def test_the_stop_tests_run_in_their_order():
    """Before an iteration: nothing left, then the iteration budget, the growth, the time; a state
    that passes them all goes on."""
    options = ResolveOptions(max_iterations=5, time_limit=None)

    def first(state, iterations):
        return resolve._first_stop(resolve.BEFORE_ITERATION, state, options, iterations)

    assert first(_state(problems=0, face_limit=1), 5).kind is StopKind.DONE
    assert first(_state(face_limit=1), 5).kind is StopKind.ITERATIONS
    assert first(_state(face_limit=1), 4).kind is StopKind.GROWTH
    assert first(_state(face_limit=11), 4) is None
    timed = ResolveOptions(time_limit=0.0)
    assert resolve._out_of_time(_state(began=-1.0), timed, 0).kind is StopKind.TIME
    assert resolve._out_of_time(_state(began=float("inf")), timed, 0) is None


def test_growth_stops_at_the_face_limit():
    options = ResolveOptions()
    assert resolve._grown(_state(faces=10, face_limit=11), options, 0) is None
    assert resolve._grown(_state(faces=10, face_limit=10), options, 0).kind is StopKind.GROWTH


def test_a_stall_stops_after_twice_max_failures_and_two_idle_iterations():
    limit = 2 * resolve.MAX_FAILURES + 2
    options = ResolveOptions()
    assert resolve._stalled(_state(stalled=limit), options, 0) is None
    assert resolve._stalled(_state(stalled=limit + 1), options, 0).kind is StopKind.STALLED


@pytest.mark.parametrize("patience", ["SHORT_PATIENCE", "NO_PROGRESS_ITERATIONS"])
def test_no_progress_stops_after_patience_iterations_without_a_new_low(patience):
    """``SHORT_PATIENCE`` (a start with another after it) and the default patience: ``patience``
    iterations past the last new low go on, one more stops, with the patience in its message."""
    from warpcage import pipeline

    patience = getattr(pipeline if patience == "SHORT_PATIENCE" else resolve, patience)
    options = ResolveOptions(patience=patience)
    state = _state(problems=3)
    state.note_problems(2)
    assert state.fewest == 3 and state.fewest_at == 2
    state.note_problems(7)  # as many problems: no new low
    assert state.fewest_at == 2
    assert resolve._no_progress(state, options, 2 + patience - 1) is None
    assert resolve._no_progress(state, options, 2 + patience) is None
    stop = resolve._no_progress(state, options, 2 + patience + 1)
    assert stop.kind is StopKind.NO_PROGRESS and str(stop) == f"no progress in {patience} iterations"
