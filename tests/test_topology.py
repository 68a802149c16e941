"""Fan edits keep the cage closed, manifold and oriented, with exact counts."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from warpcage.topology import (
    HalfEdges,
    apply_fans,
    concat_fans,
    edge_split_fans,
    face_split_fans,
    is_closed_oriented,
    unique_edges,
    vertex_face_csr,
    vertex_fan_count,
    vertex_move_fans,
)

from synthetic import box, icosphere, tetrahedron, torus


def assert_closed_oriented(V, F):
    mesh = trimesh.Trimesh(V, F, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert np.all(vertex_fan_count(F, len(V)) == 1)


@pytest.mark.parametrize("mesh", [tetrahedron, box, lambda: icosphere(1), lambda: torus(n_major=8, n_minor=6)])
def test_edge_splits(mesh):
    V, F = mesh()
    half = HalfEdges(F, len(V))
    edges = unique_edges(F)[:1]
    fans = edge_split_fans(V, F, half, edges)
    apex = fans.start + 0.01
    V2, F2, created = apply_fans(V, F, fans, apex)
    assert len(V2) == len(V) + 1 and len(F2) == len(F) + 2 and created.sum() == 4
    assert_closed_oriented(V2, F2)
    # the split edge is gone, the new vertex has four neighbours
    assert not any(set(edges[0]) <= set(t) for t in F2.tolist())
    assert (F2 == len(V)).sum() == 4


def test_face_split_and_move_batch_on_sphere():
    V, F = icosphere(2)
    # non-adjacent sites: faces 0 and a far one, and a vertex far from both
    far_face = int(np.argmin(V[F].mean(axis=1) @ V[F[0]].mean(axis=0)))
    fans = concat_fans(face_split_fans(V, F, np.array([0, far_face])))
    V2, F2, created = apply_fans(V, F, fans, fans.start * 1.05)
    assert len(V2) == len(V) + 2 and len(F2) == len(F) + 4 and created.sum() == 6
    assert_closed_oriented(V2, F2)
    moves = vertex_move_fans(V2, F2, np.array([5]))
    V3, F3, created = apply_fans(V2, F2, moves, V2[[5]] * 1.1)
    assert len(V3) == len(V2) and len(F3) == len(F2)
    assert created.sum() == np.count_nonzero((F2 == 5).any(axis=1))
    assert_closed_oriented(V3, F3)
    np.testing.assert_allclose(V3[5], V2[5] * 1.1)


def test_many_independent_edge_splits_at_once():
    V, F = icosphere(2)
    half = HalfEdges(F, len(V))
    edges = unique_edges(F)
    # greedily pick edges whose four vertices are untouched
    used, chosen = set(), []
    fans_all = edge_split_fans(V, F, half, edges)
    for s in range(len(edges)):
        verts = set(fans_all.pairs[4 * s:4 * s + 4].reshape(-1).tolist())
        if not verts & used:
            used |= verts
            chosen.append(s)
    fans = fans_all.subset(np.array(chosen))
    V2, F2, _ = apply_fans(V, F, fans, fans.start)
    assert len(V2) == len(V) + len(chosen) and len(F2) == len(F) + 2 * len(chosen)
    assert_closed_oriented(V2, F2)


def test_half_edges_and_csr():
    V, F = box()
    half = HalfEdges(F, len(V))
    faces = half.face_of(F[:, 0], F[:, 1])
    np.testing.assert_array_equal(faces, np.arange(len(F)))
    assert np.all(half.face_of(F[:, 1], F[:, 0]) >= 0)  # closed: every edge has a twin
    assert half.face_of(np.array([0]), np.array([7]))[0] == -1  # not an edge
    offsets, incident = vertex_face_csr(F, len(V))
    for v in range(len(V)):
        assert set(incident[offsets[v]:offsets[v + 1]].tolist()) == set(np.flatnonzero((F == v).any(axis=1)).tolist())


def test_vertex_fan_count_detects_pinched_vertex():
    """Two tetrahedra glued at one vertex: that vertex has two fans."""
    V1, F1 = tetrahedron()
    V2 = V1.copy() * -1.0  # mirrored through the origin, vertex 0 shared
    F2 = F1[:, ::-1] + 4
    V = np.concatenate([V1, V2])
    F = np.concatenate([F1, F2])
    F[F == 4] = 0
    fans = vertex_fan_count(F, len(V))
    assert fans[0] == 2
    assert np.all(fans[[1, 2, 3, 5, 6, 7]] == 1) and fans[4] == 0


def test_is_closed_oriented_agrees_with_edge_counts():
    from warpcage.topology import edge_counts

    rng = np.random.default_rng(3)
    V, F = icosphere(2)
    cases = {"closed": F, "flipped face": np.concatenate([F[:1, ::-1], F[1:]]), "hole": F[1:],
             "doubled face": np.concatenate([F, F[:1]]), "two copies": np.concatenate([F, F + len(V)]),
             "copy inside out": np.concatenate([F, F[:, ::-1]]), "empty": F[:0]}
    for _ in range(10):
        cases[f"random {_}"] = rng.integers(0, 6, size=(int(rng.integers(1, 12)), 3))
    for name, G in cases.items():
        expected = bool(np.all(edge_counts(G)[1] == 2) and np.all(edge_counts(G, directed=True)[1] == 1))
        assert is_closed_oriented(G) == expected, name
    assert is_closed_oriented(F) and not is_closed_oriented(F[1:])
