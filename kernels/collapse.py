"""Kernels of the parallel quadric edge collapse (:mod:`warpcage.warp_decimate`).

The mesh is a closed, consistently oriented manifold whose faces die in place (``alive``) and whose
removed vertices stay unreferenced until the driver compacts them. A round:

1. ``vertex -> faces`` lists of the living faces (:class:`Surface`: a stable radix sort of the
   corners by vertex, then :func:`star_offsets`), so every gather visits its faces in index order;
2. per edge, met once as its half-edge from the lower to the higher vertex index, the cost of its
   collapse (:func:`edge_costs`): the quadric error at the optimal position (a 3x3 solve of the
   summed quadrics of its two ends), or where that is not valid at the best valid one of the
   midpoint and the two ends; a position is valid where no face around the edge turns over or
   becomes a sliver, and the edge is a candidate only where the link condition holds (its ends
   share exactly two neighbours);
3. an independent set of the candidates under a cost threshold: each vertex takes the least
   ``(cost, half-edge)`` key of its edges (:func:`vertex_best`), then the least over its ring
   (:func:`ring_best`), and an edge is taken where it is the least of both its ends' rings
   (:func:`select_edges`): two taken edges are never in one face's reach, so their collapses
   commute;
4. the collapses applied (:func:`collapse_edges`, :func:`remap_faces`, :func:`restore_remap`): the
   lower end moves to the chosen position and takes the other's quadric, the two faces on the edge
   die; the next round costs again only the edges with an end next to a moved vertex
   (:func:`spread_marks`).

Every decision is a pure function of the arrays (no float atomics), so a run gives the same mesh on
every device and every time.
"""

import warp as wp

from .quality import SIN_MIN_ANGLE, is_sliver

NO_COST = wp.constant(wp.float64(1.0e300))  # the cost of a half-edge that is not a candidate
HISTOGRAM_BINS = 2048  # bins of the costs' histogram, over log2(cost) in [HISTOGRAM_LOG2_LOW, + BINS / PER_UNIT)
HISTOGRAM_LOG2_LOW = -120.0
HISTOGRAM_PER_UNIT = 16.0
LOG2_LOW = wp.constant(wp.float64(HISTOGRAM_LOG2_LOW))
PER_UNIT = wp.constant(wp.float64(HISTOGRAM_PER_UNIT))


@wp.struct
class Surface:
    """The mesh being decimated, and its ``vertex -> faces`` lists.

    Attributes
    ----------
    points : (n,) positions, float64
    tris : (m,) faces; a dead face keeps its last corners
    alive : (m,) 1 for a living face, 0 for one removed by a collapse
    star_offsets : (n + 1,) the living faces of vertex ``v`` are ``star_faces[star_offsets[v]:star_offsets[v + 1]]``
    star_faces : (3 m,) face indices, by vertex then by face index (dead faces' entries past the end)
    """

    points: wp.array(dtype=wp.vec3d)
    tris: wp.array(dtype=wp.vec3i)
    alive: wp.array(dtype=wp.int32)
    star_offsets: wp.array(dtype=wp.int32)
    star_faces: wp.array(dtype=wp.int32)


@wp.struct
class Quadrics:
    """Per vertex, the error quadric ``x^T A x + 2 b.x + c`` of the planes of the faces merged into it."""

    A: wp.array(dtype=wp.mat33d)
    b: wp.array(dtype=wp.vec3d)
    c: wp.array(dtype=wp.float64)


@wp.struct
class Limits:
    """What a collapse must respect.

    flip_cos : a face's new normal must make a cosine above this (at least 0) with its old one
    quality : faces of a lower quality (twice the area over the longest edge squared, 0.866 for an
        equilateral triangle) make the collapse dearer, its error over their quality
    floor : the least error of a collapse (flat regions: ties are broken by quality, then index)
    regulariser : weight of each vertex's point quadric, times its faces' area (the optimal position
        of a flat region stays near the edge)
    """

    flip_cos: wp.float64
    quality: wp.float64
    floor: wp.float64
    regulariser: wp.float64


@wp.struct
class Choices:
    """Per half-edge ``h = 3 f + k`` (from corner ``k`` of face ``f`` to the next): its collapse's
    cost (``NO_COST`` when it is not a candidate), the position of the vertex left, and whether the
    round takes it."""

    cost: wp.array(dtype=wp.float64)
    target: wp.array(dtype=wp.vec3d)
    taken: wp.array(dtype=wp.int32)


@wp.kernel
def corner_keys(surface: Surface, dead_key: int, out_keys: wp.array(dtype=wp.int32),
                out_values: wp.array(dtype=wp.int32)):
    """Key (the vertex, or ``dead_key`` for a dead face) and value (the face) of corner ``3 f + k``,
    to sort into the ``vertex -> faces`` lists."""
    f = wp.tid()
    t = surface.tris[f]
    for k in range(3):
        key = dead_key
        if surface.alive[f] == 1:
            key = t[k]
        out_keys[3 * f + k] = key
        out_values[3 * f + k] = f


@wp.kernel
def star_offsets(sorted_keys: wp.array(dtype=wp.int32), count: int, out_offsets: wp.array(dtype=wp.int32)):
    """``out_offsets[v]``: the first sorted corner whose key is at least ``v`` (a binary search)."""
    v = wp.tid()
    low = int(0)
    high = count
    while low < high:
        mid = (low + high) / 2
        if sorted_keys[mid] < v:
            low = mid + 1
        else:
            high = mid
    out_offsets[v] = low


@wp.func
def plane_quadric(a: wp.vec3d, b: wp.vec3d, c: wp.vec3d) -> wp.mat33d:
    """``area * n n^T`` of the face (a, b, c) (its unit normal ``n``)."""
    n = wp.cross(b - a, c - a)
    double_area = wp.length(n)
    if double_area <= wp.float64(0.0):
        return wp.mat33d()
    return wp.outer(n, n) * (wp.float64(0.5) / double_area)


@wp.kernel
def vertex_quadrics(surface: Surface, limits: Limits, out: Quadrics):
    """Each vertex's quadric: the area-weighted plane quadrics of its faces, plus ``limits.regulariser``
    times their area of the point quadric at the vertex."""
    v = wp.tid()
    A = wp.mat33d()
    b = wp.vec3d()
    c = wp.float64(0.0)
    area = wp.float64(0.0)
    for j in range(surface.star_offsets[v], surface.star_offsets[v + 1]):
        t = surface.tris[surface.star_faces[j]]
        p = surface.points[t[0]]
        n = wp.cross(surface.points[t[1]] - p, surface.points[t[2]] - p)
        double_area = wp.length(n)
        if double_area > wp.float64(0.0):
            face_area = wp.float64(0.5) * double_area
            unit = n / double_area
            d = -wp.dot(unit, p)
            A += wp.outer(unit, unit) * face_area
            b += unit * (d * face_area)
            c += d * d * face_area
            area += face_area
    x = surface.points[v]
    w = limits.regulariser * area
    A += wp.identity(3, dtype=wp.float64) * w
    b -= x * w
    c += wp.dot(x, x) * w
    out.A[v] = A
    out.b[v] = b
    out.c[v] = c


@wp.func
def quadric_error(A: wp.mat33d, b: wp.vec3d, c: wp.float64, x: wp.vec3d) -> wp.float64:
    """``x^T A x + 2 b.x + c``, at least 0."""
    return wp.max(wp.dot(x, A * x) + wp.float64(2.0) * wp.dot(b, x) + c, wp.float64(0.0))


@wp.func
def shares_vertex(surface: Surface, v: int, x: int) -> bool:
    """Whether ``x`` is a corner of a living face of ``v`` (a neighbour of ``v``, or ``v``)."""
    found = bool(False)
    for j in range(surface.star_offsets[v], surface.star_offsets[v + 1]):
        t = surface.tris[surface.star_faces[j]]
        if t[0] == x or t[1] == x or t[2] == x:
            found = True
    return found


@wp.func
def next_corner(t: wp.vec3i, v: int) -> int:
    """The corner after ``v`` in the face ``t``."""
    if t[0] == v:
        return t[1]
    if t[1] == v:
        return t[2]
    return t[0]


@wp.func
def star_size(surface: Surface, v: int) -> int:
    """The number of living faces around ``v`` (its valence, on a closed manifold)."""
    return surface.star_offsets[v + 1] - surface.star_offsets[v]


@wp.func
def link_holds(surface: Surface, u: int, w: int) -> bool:
    """Whether collapsing the edge (u, w) keeps a closed manifold: ``u`` and ``w`` share exactly two
    neighbours (the apexes of the edge's two faces), the vertex left has at least three neighbours
    and so has each apex (checked again as edges are taken: :func:`apexes_keep_valence`)."""
    if star_size(surface, u) + star_size(surface, w) - 4 < 3:
        return False
    common = int(0)
    for j in range(surface.star_offsets[u], surface.star_offsets[u + 1]):
        x = next_corner(surface.tris[surface.star_faces[j]], u)  # each neighbour of u once
        if x != w:
            if shares_vertex(surface, w, x):
                common += 1
                if star_size(surface, x) < 4:
                    return False
    return common == 2


@wp.func
def apexes_keep_valence(surface: Surface, u: int, w: int) -> bool:
    """Whether both apexes of the edge (u, w) (the third corners of its two faces) keep at least
    three neighbours when it collapses. Checked again as edges are taken: it is the one part of an
    edge's cost that a collapse two rings away changes, where the edge is not costed again."""
    for j in range(surface.star_offsets[u], surface.star_offsets[u + 1]):
        t = surface.tris[surface.star_faces[j]]
        if t[0] == w or t[1] == w or t[2] == w:
            apex = t[0] + t[1] + t[2] - u - w
            if star_size(surface, apex) < 4:
                return False
    return True


@wp.func
def fan_quality(surface: Surface, u: int, w: int, p: wp.vec3d, limits: Limits) -> wp.float64:
    """The least quality of the faces around ``u`` and ``w`` once both are at ``p`` (the two faces on
    the edge left out), or -1 where one of them turns over or becomes a sliver (a face that was
    one already may stay one: the model's own slivers do not stop the collapses around them)."""
    worst = wp.float64(1.0)
    for side in range(2):
        v = u
        if side == 1:
            v = w
        for j in range(surface.star_offsets[v], surface.star_offsets[v + 1]):
            t = surface.tris[surface.star_faces[j]]
            on_edge = (t[0] == u or t[1] == u or t[2] == u) and (t[0] == w or t[1] == w or t[2] == w)
            if not on_edge:
                a = surface.points[t[0]]
                b = surface.points[t[1]]
                c = surface.points[t[2]]
                old_a = a
                old_b = b
                old_c = c
                old = wp.cross(b - a, c - a)
                if t[0] == v:
                    a = p
                elif t[1] == v:
                    b = p
                else:
                    c = p
                new = wp.cross(b - a, c - a)
                if turns_over(new, old, limits.flip_cos):
                    return wp.float64(-1.0)
                longest = wp.max(wp.max(wp.length_sq(b - a), wp.length_sq(c - b)), wp.length_sq(a - c))
                quality = wp.length(new) / longest
                # the smallest angle's sine is at least the quality: only a face of quality under the
                # sliver limit's sine may be a sliver (is_sliver, the one test, decides)
                if quality <= SIN_MIN_ANGLE:
                    if is_sliver(a, b, c) and not is_sliver(old_a, old_b, old_c):
                        return wp.float64(-1.0)
                worst = wp.min(worst, quality)
    return worst


@wp.func
def turns_over(new: wp.vec3d, old: wp.vec3d, flip_cos: wp.float64) -> bool:
    """Whether a face's normal ``new`` makes a cosine of at most ``flip_cos`` (at least 0) with its
    ``old`` one (without square roots)."""
    d = wp.dot(new, old)
    return d <= wp.float64(0.0) or d * d <= flip_cos * flip_cos * wp.length_sq(new) * wp.length_sq(old)


@wp.func
def priority(error: wp.float64, quality: wp.float64, limits: Limits) -> wp.float64:
    """The cost of a valid collapse: its error (at least ``limits.floor``), divided by the quality
    of its worst face where that is below ``limits.quality``."""
    e = wp.max(error, limits.floor)
    if quality < limits.quality:
        return e / quality
    return e


@wp.func
def solve_position(A: wp.mat33d, b: wp.vec3d, fallback: wp.vec3d) -> wp.vec3d:
    """The minimiser ``-A^-1 b`` of a quadric, or ``fallback`` where ``A`` is near singular."""
    scale = (A[0, 0] + A[1, 1] + A[2, 2]) / wp.float64(3.0)
    det = wp.determinant(A)
    if not (scale > wp.float64(0.0)) or wp.abs(det) <= wp.float64(1.0e-9) * scale * scale * scale:
        return fallback
    return -(wp.inverse(A) * b)


@wp.kernel
def edge_costs(surface: Surface, quadrics: Quadrics, limits: Limits, dirty: wp.array(dtype=wp.int32), first: int,
               out: Choices):
    """Half-edge ``h = first + tid``: for a living face's half-edge from the lower vertex index to
    the higher, the cost and the position of the least costly valid collapse; else ``NO_COST``.
    Only half-edges with a ``dirty`` end are costed again (the others' costs still hold)."""
    h = first + wp.tid()
    f = h / 3
    k = h - 3 * f
    out.taken[h] = 0
    if surface.alive[f] == 0:
        out.cost[h] = NO_COST
        return
    t = surface.tris[f]
    u = t[k]
    w = t[(k + 1) % 3]
    if dirty[u] == 0 and dirty[w] == 0:
        return
    out.cost[h] = NO_COST
    if u > w or not link_holds(surface, u, w):
        return
    A = quadrics.A[u] + quadrics.A[w]
    b = quadrics.b[u] + quadrics.b[w]
    c = quadrics.c[u] + quadrics.c[w]
    pu = surface.points[u]
    pw = surface.points[w]
    middle = (pu + pw) * wp.float64(0.5)
    best_at = solve_position(A, b, middle)
    quality = fan_quality(surface, u, w, best_at, limits)
    best = NO_COST
    if quality >= wp.float64(0.0):
        best = priority(quadric_error(A, b, c, best_at), quality, limits)
    else:  # the optimal position turns a face over or makes a sliver: the best valid one of the others
        for option in range(3):
            p = middle
            if option == 1:
                p = pu
            elif option == 2:
                p = pw
            quality = fan_quality(surface, u, w, p, limits)
            if quality >= wp.float64(0.0):
                cost = priority(quadric_error(A, b, c, p), quality, limits)
                if cost < best:
                    best = cost
                    best_at = p
    out.cost[h] = best
    out.target[h] = best_at


@wp.kernel
def cost_histogram(cost: wp.array(dtype=wp.float64), out_bins: wp.array(dtype=wp.int32)):
    """Count each candidate's cost into its bin of log2(cost) (``HISTOGRAM_BINS`` bins)."""
    e = cost[wp.tid()]
    if e >= NO_COST:
        return
    at = 0
    if e > wp.float64(0.0):
        at = int(wp.floor((wp.log2(e) - LOG2_LOW) * PER_UNIT))
    wp.atomic_add(out_bins, wp.clamp(at, 0, HISTOGRAM_BINS - 1), 1)


@wp.func
def before(cost_a: wp.float64, edge_a: int, cost_b: wp.float64, edge_b: int) -> bool:
    """Whether the key ``(cost_a, edge_a)`` orders before ``(cost_b, edge_b)`` (-1: no edge, last)."""
    if edge_b < 0:
        return edge_a >= 0
    if edge_a < 0:
        return False
    return cost_a < cost_b or (cost_a == cost_b and edge_a < edge_b)


@wp.kernel
def vertex_best(surface: Surface, cost: wp.array(dtype=wp.float64), threshold: wp.float64,
                out_cost: wp.array(dtype=wp.float64), out_edge: wp.array(dtype=wp.int32)):
    """Each vertex's least ``(cost, half-edge)`` among its candidate edges at most ``threshold``
    (each edge of the vertex is met once: as the half-edge from its lower end, in one of its faces)."""
    v = wp.tid()
    best = NO_COST
    edge = int(-1)
    for j in range(surface.star_offsets[v], surface.star_offsets[v + 1]):
        f = surface.star_faces[j]
        t = surface.tris[f]
        for k in range(3):
            if t[k] == v or t[(k + 1) % 3] == v:
                h = 3 * f + k
                e = cost[h]
                if e <= threshold and before(e, h, best, edge):
                    best = e
                    edge = h
    out_cost[v] = best
    out_edge[v] = edge


@wp.kernel
def ring_best(surface: Surface, cost: wp.array(dtype=wp.float64), edge: wp.array(dtype=wp.int32),
              out_edge: wp.array(dtype=wp.int32)):
    """The least key of :func:`vertex_best` over the vertex and its neighbours."""
    v = wp.tid()
    best = cost[v]
    best_edge = edge[v]
    for j in range(surface.star_offsets[v], surface.star_offsets[v + 1]):
        t = surface.tris[surface.star_faces[j]]
        for k in range(3):
            x = t[k]
            if before(cost[x], edge[x], best, best_edge):
                best = cost[x]
                best_edge = edge[x]
    out_edge[v] = best_edge


@wp.kernel
def select_edges(surface: Surface, ring_edge: wp.array(dtype=wp.int32), out: Choices):
    """Take half-edge ``h`` where it is the least key of both its ends' rings (and its apexes keep
    their valence)."""
    h = wp.tid()
    if out.cost[h] >= NO_COST:
        return
    f = h / 3
    k = h - 3 * f
    t = surface.tris[f]
    u = t[k]
    w = t[(k + 1) % 3]
    if ring_edge[u] == h and ring_edge[w] == h and apexes_keep_valence(surface, u, w):
        out.taken[h] = 1


@wp.kernel
def collapse_edges(surface: Surface, quadrics: Quadrics, choices: Choices, edges: wp.array(dtype=wp.int32),
                   out_remap: wp.array(dtype=wp.int32), out_moved: wp.array(dtype=wp.int32)):
    """Collapse each taken half-edge ``(u, w)`` of ``edges`` into ``u``: ``u`` moves to the chosen
    position and takes ``w``'s quadric; ``out_remap[w] = u``, ``out_moved[u] = 1``."""
    h = edges[wp.tid()]
    f = h / 3
    k = h - 3 * f
    t = surface.tris[f]
    u = t[k]
    w = t[(k + 1) % 3]
    surface.points[u] = choices.target[h]
    quadrics.A[u] = quadrics.A[u] + quadrics.A[w]
    quadrics.b[u] = quadrics.b[u] + quadrics.b[w]
    quadrics.c[u] = quadrics.c[u] + quadrics.c[w]
    out_remap[w] = u
    out_moved[u] = 1


@wp.kernel
def spread_marks(surface: Surface, marks: wp.array(dtype=wp.int32), out_marks: wp.array(dtype=wp.int32)):
    """``out_marks`` 1 at every corner of a living face with a marked corner (start it at 0): the
    marks grown by one ring. From the moved vertices: every edge whose cost a round's collapses
    may have changed has an end marked (its faces, their corners' positions, its ends' neighbours)."""
    f = wp.tid()
    if surface.alive[f] == 0:
        return
    t = surface.tris[f]
    if marks[t[0]] == 1 or marks[t[1]] == 1 or marks[t[2]] == 1:
        for k in range(3):
            out_marks[t[k]] = 1


@wp.kernel
def remap_faces(surface: Surface, remap: wp.array(dtype=wp.int32)):
    """Each living face's corners through ``remap``; a face left with a repeated corner dies."""
    f = wp.tid()
    if surface.alive[f] == 0:
        return
    t = surface.tris[f]
    a = remap[t[0]]
    b = remap[t[1]]
    c = remap[t[2]]
    if a == b or b == c or c == a:
        surface.alive[f] = 0  # its corners kept as they were: restore_remap reads them
    else:
        surface.tris[f] = wp.vec3i(a, b, c)


@wp.kernel
def restore_remap(surface: Surface, edges: wp.array(dtype=wp.int32), remap: wp.array(dtype=wp.int32)):
    """``remap[w] = w`` again for the removed end of each collapsed half-edge (read from a face that
    was on the edge: its corners are as they were before the remap, it being dead)."""
    h = edges[wp.tid()]
    f = h / 3
    k = h - 3 * f
    w = surface.tris[f][(k + 1) % 3]
    remap[w] = w


@wp.kernel
def taken_list(taken: wp.array(dtype=wp.int32), positions: wp.array(dtype=wp.int32),
               out_edges: wp.array(dtype=wp.int32)):
    """The taken half-edges in index order (``positions``: the inclusive scan of ``taken``)."""
    h = wp.tid()
    if taken[h] == 1:
        out_edges[positions[h] - 1] = h
