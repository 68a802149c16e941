"""Connectivity of triangle meshes on ``(V, F)`` arrays, vectorised with numpy.

The local edits of step 3 are all *fans*: a set of faces is replaced by triangles ``(x, y, apex)``
over directed pairs ``(x, y)``. Splitting an edge (two faces into four), splitting a face (one into
three) and moving a vertex (its star, re-made around the new position) are each one fan, and a fan
built from a closed, consistently oriented mesh keeps it closed and oriented.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def directed_edges(F: np.ndarray) -> np.ndarray:
    """The ``(3m, 2)`` directed edges, edge ``k`` of face ``f`` at row ``k * m + f``."""
    return np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])


class HalfEdges:
    """Lookup from a directed edge ``(a, b)`` to the face holding it."""

    def __init__(self, F: np.ndarray, num_vertices: int):
        self.m = len(F)
        self.n = int(num_vertices)
        keys = self._keys(directed_edges(F))
        self.order = np.argsort(keys, kind="stable")
        self.sorted_keys = keys[self.order]

    def _keys(self, edges: np.ndarray) -> np.ndarray:
        return edges[:, 0].astype(np.int64) * self.n + edges[:, 1].astype(np.int64)

    def face_of(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Face holding directed edge ``(a[i], b[i])``, or -1."""
        keys = self._keys(np.stack([a, b], axis=1))
        pos = np.clip(np.searchsorted(self.sorted_keys, keys), 0, max(len(self.sorted_keys) - 1, 0))
        found = self.sorted_keys[pos] == keys
        return np.where(found, self.order[pos] % self.m, -1)


def pair_keys(pairs: np.ndarray) -> tuple[np.ndarray, int]:
    """One int64 key per row of ``pairs`` (k, 2) of non-negative ints, and the base used; sorting
    and counting 1D keys is much faster than ``np.unique(..., axis=0)``."""
    base = int(pairs.max(initial=0)) + 1
    return pairs[:, 0].astype(np.int64) * base + pairs[:, 1], base


def paired_edges(F: np.ndarray, num_vertices: int) -> tuple[np.ndarray, ...]:
    """The edges that exactly two faces hold, once each way: per edge the face ``f`` holding it as
    ``(a, b)`` with ``a < b``, the face ``g`` holding ``(b, a)``, and ``a``, ``b`` (four ``(k,)``
    int arrays). One sort of the undirected edges' keys, whose runs of two are the pairs (for every
    edge of a mesh, cheaper than a :class:`HalfEdges` lookup of each twin)."""
    edges = directed_edges(F)
    keys = np.minimum(edges[:, 0], edges[:, 1]) * int(num_vertices) + np.maximum(edges[:, 0], edges[:, 1])
    order = np.argsort(keys)  # which of a pair comes first does not matter: they are put in order below
    keys = keys[order]
    starts = np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]]))
    runs = np.diff(np.concatenate([starts, [len(keys)]]))
    first, second = order[starts[runs == 2]], order[starts[runs == 2] + 1]
    opposite = edges[first, 0] == edges[second, 1]
    first, second = first[opposite], second[opposite]
    forward = edges[first, 0] < edges[first, 1]
    first, second = np.where(forward, first, second), np.where(forward, second, first)
    m = len(F)
    return first % m, second % m, edges[first, 0], edges[first, 1]


def edge_counts(F: np.ndarray, directed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Distinct edges ``(k, 2)`` of the faces and how many faces hold each; undirected edges
    have the smaller index first."""
    edges = directed_edges(F) if directed else np.sort(directed_edges(F), axis=1)
    keys, base = pair_keys(edges)
    unique, counts = np.unique(keys, return_counts=True)
    return np.stack(np.divmod(unique, base), axis=1), counts


def unique_edges(F: np.ndarray) -> np.ndarray:
    """Undirected edges ``(k, 2)``, each once, smaller index first."""
    return edge_counts(F)[0]


def vertex_face_csr(F: np.ndarray, num_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """Incident faces per vertex: ``faces[offsets[v]:offsets[v + 1]]``, in face order."""
    corners = F.reshape(-1)
    order = np.argsort(corners, kind="stable")
    counts = np.bincount(corners, minlength=num_vertices)
    offsets = np.zeros(num_vertices + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    return offsets, order // 3


@dataclass
class Fans:
    """A batch of fans. Fan ``s`` replaces faces ``replaced[replaced_offsets[s]:...]`` by the
    triangles ``(x, y, apex)`` for ``pairs[pair_offsets[s]:...]``; ``apex_vertex[s]`` is the moved
    vertex, or -1 for a new one."""

    kind: np.ndarray  # (s,) int: 0 vertex move, 1 edge split, 2 face split
    apex_vertex: np.ndarray  # (s,) int
    replaced_offsets: np.ndarray  # (s + 1,)
    replaced: np.ndarray  # (r,) face indices
    pair_offsets: np.ndarray  # (s + 1,)
    pairs: np.ndarray  # (p, 2) vertex indices
    start: np.ndarray  # (s, 3) where the apex starts (before any push)

    def __len__(self) -> int:
        return len(self.kind)

    def vertices(self) -> tuple[np.ndarray, np.ndarray]:
        """(fan index, vertex) for every vertex a fan touches: its pairs and its moved apex."""
        fan_of_pair = np.repeat(np.arange(len(self)), np.diff(self.pair_offsets))
        fans = np.concatenate([fan_of_pair, fan_of_pair, np.flatnonzero(self.apex_vertex >= 0)])
        verts = np.concatenate([self.pairs[:, 0], self.pairs[:, 1], self.apex_vertex[self.apex_vertex >= 0]])
        return fans, verts

    def subset(self, keep: np.ndarray) -> "Fans":
        keep = np.asarray(keep, dtype=np.int64)
        rep_idx = _ranges(self.replaced_offsets, keep)
        pair_idx = _ranges(self.pair_offsets, keep)
        return Fans(
            kind=self.kind[keep],
            apex_vertex=self.apex_vertex[keep],
            replaced_offsets=_offsets(np.diff(self.replaced_offsets)[keep]),
            replaced=self.replaced[rep_idx],
            pair_offsets=_offsets(np.diff(self.pair_offsets)[keep]),
            pairs=self.pairs[pair_idx],
            start=self.start[keep],
        )


def _offsets(counts: np.ndarray) -> np.ndarray:
    out = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=out[1:])
    return out


def _ranges(offsets: np.ndarray, which: np.ndarray) -> np.ndarray:
    """Concatenation of ``arange(offsets[i], offsets[i + 1])`` for ``i`` in ``which``."""
    begin = offsets[which]
    counts = offsets[which + 1] - begin
    if counts.sum() == 0:
        return np.zeros(0, dtype=np.int64)
    starts = np.repeat(begin - _offsets(counts)[:-1], counts)
    return starts + np.arange(counts.sum())


def concat_fans(*batches: Fans) -> Fans:
    batches = [b for b in batches if len(b)]
    if not batches:
        return empty_fans()
    return Fans(
        kind=np.concatenate([b.kind for b in batches]),
        apex_vertex=np.concatenate([b.apex_vertex for b in batches]),
        replaced_offsets=_offsets(np.concatenate([np.diff(b.replaced_offsets) for b in batches])),
        replaced=np.concatenate([b.replaced for b in batches]),
        pair_offsets=_offsets(np.concatenate([np.diff(b.pair_offsets) for b in batches])),
        pairs=np.concatenate([b.pairs for b in batches]),
        start=np.concatenate([b.start for b in batches]),
    )


def empty_fans() -> Fans:
    z = np.zeros(0, dtype=np.int64)
    return Fans(z, z, np.zeros(1, np.int64), z, np.zeros(1, np.int64), np.zeros((0, 2), np.int64), np.zeros((0, 3)))


def edge_split_fans(V: np.ndarray, F: np.ndarray, half: HalfEdges, edges: np.ndarray) -> Fans:
    """Fans splitting each edge ``(a, b)`` and its two faces into four around a new vertex that
    starts at the mean of the two faces' four vertices (the paper's rule)."""
    a, b = edges[:, 0], edges[:, 1]
    f1 = half.face_of(a, b)
    f2 = half.face_of(b, a)
    c = _third_vertex(F[f1], a, b)
    d = _third_vertex(F[f2], b, a)
    k = len(edges)
    pairs = np.stack([np.stack([c, a], 1), np.stack([a, d], 1), np.stack([d, b], 1), np.stack([b, c], 1)], 1)
    return Fans(
        kind=np.full(k, 1),
        apex_vertex=np.full(k, -1),
        replaced_offsets=np.arange(k + 1) * 2,
        replaced=np.stack([f1, f2], 1).reshape(-1),
        pair_offsets=np.arange(k + 1) * 4,
        pairs=pairs.reshape(-1, 2),
        start=(V[a] + V[b] + V[c] + V[d]) / 4.0,
    )


def face_split_fans(V: np.ndarray, F: np.ndarray, faces: np.ndarray) -> Fans:
    """Fans splitting each face into three around a new vertex at its vertex mean."""
    t = F[faces]
    k = len(faces)
    pairs = np.stack([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]], 1)
    return Fans(
        kind=np.full(k, 2),
        apex_vertex=np.full(k, -1),
        replaced_offsets=np.arange(k + 1),
        replaced=np.asarray(faces, dtype=np.int64),
        pair_offsets=np.arange(k + 1) * 3,
        pairs=pairs.reshape(-1, 2),
        start=V[t].mean(axis=1),
    )


def vertex_move_fans(V: np.ndarray, F: np.ndarray, vertices: np.ndarray) -> Fans:
    """Fans re-making the star of each vertex around a moved position."""
    offsets, incident = vertex_face_csr(F, len(V))
    vertices = np.asarray(vertices, dtype=np.int64)
    star_idx = _ranges(offsets, vertices)
    faces = incident[star_idx]
    owner = np.repeat(vertices, offsets[vertices + 1] - offsets[vertices])
    t = F[faces]
    # rotate each star face so that the moved vertex comes last: (x, y, v)
    corner = np.argmax(t == owner[:, None], axis=1)
    x = t[np.arange(len(t)), (corner + 1) % 3]
    y = t[np.arange(len(t)), (corner + 2) % 3]
    counts = offsets[vertices + 1] - offsets[vertices]
    return Fans(
        kind=np.zeros(len(vertices), dtype=np.int64),
        apex_vertex=vertices,
        replaced_offsets=_offsets(counts),
        replaced=faces,
        pair_offsets=_offsets(counts),
        pairs=np.stack([x, y], 1),
        start=V[vertices].copy(),
    )


def _third_vertex(t: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    is_other = (t != a[:, None]) & (t != b[:, None])
    return t[np.arange(len(t)), np.argmax(is_other, axis=1)]


def apply_fans(V: np.ndarray, F: np.ndarray, fans: Fans, apex: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Replace the fans' faces by their triangles with the apex at ``apex`` (s, 3).

    Fans must not share replaced faces. Returns the new ``V``, ``F`` and a boolean mask over the new
    faces marking those the fans created (the only ones whose status can have changed).
    """
    new_vertex = fans.apex_vertex < 0
    apex_ids = fans.apex_vertex.copy()
    apex_ids[new_vertex] = len(V) + np.arange(int(new_vertex.sum()))
    V_out = np.concatenate([V, apex[new_vertex]])
    V_out[fans.apex_vertex[~new_vertex]] = apex[~new_vertex]
    keep = np.ones(len(F), dtype=bool)
    keep[fans.replaced] = False
    pair_apex = np.repeat(apex_ids, np.diff(fans.pair_offsets))
    created = np.concatenate([fans.pairs, pair_apex[:, None]], axis=1)
    F_out = np.concatenate([F[keep], created]).astype(F.dtype)
    changed = np.zeros(len(F_out), dtype=bool)
    changed[keep.sum():] = True
    return V_out, F_out, changed


def vertex_fan_count(F: np.ndarray, num_vertices: int) -> np.ndarray:
    """Number of separate face fans around each vertex of a closed, edge-manifold mesh
    (1 everywhere on a manifold mesh; 0 for unreferenced vertices)."""
    m = len(F)
    # corner (f, k) of vertex F[f, k]; its successor around the vertex is the corner of the same
    # vertex in the face across the edge leaving it backwards, F[f, k-1] -> F[f, k].
    half = HalfEdges(F, num_vertices)
    k = np.repeat(np.arange(3)[None, :], m, axis=0).reshape(-1)
    f = np.repeat(np.arange(m), 3)
    v = F[f, k]
    prev = F[f, (k + 2) % 3]
    g = half.face_of(v, prev)
    if np.any(g < 0):
        raise ValueError("mesh is not closed")
    k_next = np.argmax(F[g] == v[:, None], axis=1)
    successor = g * 3 + k_next
    corner_id = f * 3 + k
    label = corner_id.copy()
    order = np.empty_like(successor)
    order[corner_id] = successor
    label_by_corner = np.empty_like(label)
    label_by_corner[corner_id] = label
    step = order
    # pointer doubling: each corner ends with the smallest corner id of its cycle. After t rounds a
    # label is the least of the 2^t corners from it on; where a round changes none, the windows from
    # every corner of a cycle agree, so each is the cycle's least (a fan of k faces takes log2 k rounds)
    for _ in range(int(np.ceil(np.log2(max(m * 3, 2)))) + 1):
        lower = np.minimum(label_by_corner, label_by_corner[step])
        if np.array_equal(lower, label_by_corner):
            break
        label_by_corner, step = lower, step[step]
    # one cycle (fan) per corner that is its cycle's least; a cycle stays at one vertex
    roots = label_by_corner == np.arange(3 * m)
    return np.bincount(F.reshape(-1)[roots], minlength=num_vertices)


def is_closed_oriented(F: np.ndarray) -> bool:
    """Every edge in exactly two faces, once in each direction (true of no faces at all).

    Equivalently: no edge joins a vertex to itself, no directed edge appears twice, and the
    directed edges reversed are the same set. Two sorts of ``3m`` keys, where counting undirected and
    directed edges takes four.
    """
    if len(F) == 0:
        return True
    E = directed_edges(np.asarray(F, dtype=np.int64))
    if np.any(E[:, 0] == E[:, 1]):  # a face with a repeated vertex: its edge (a, a) is its own reverse
        return False
    base = int(E.max()) + 1
    forward = np.sort(E[:, 0] * base + E[:, 1])
    if np.any(forward[1:] == forward[:-1]):
        return False
    return bool(np.array_equal(forward, np.sort(E[:, 1] * base + E[:, 0])))


def is_closed_manifold(F: np.ndarray, num_vertices: int) -> bool:
    """At least 4 faces, every edge in exactly two faces and once in each direction, and one fan
    of faces around every referenced vertex."""
    if len(F) < 4 or not is_closed_oriented(F):
        return False
    return bool(np.all(vertex_fan_count(F, num_vertices)[np.unique(F)] == 1))
