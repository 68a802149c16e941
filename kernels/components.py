"""Connected components of a triangle mesh's vertices, on the device.

Label propagation by hooking and pointer jumping (Shiloach and Vishkin, 1982): every vertex points
at a smaller-or-equal vertex of its component; each round hooks the larger of two labels that an
edge joins onto the smaller, then jumps pointers until every vertex points at a root. A few rounds
suffice on meshes, each of them one launch over the faces and a few over the vertices.
"""

import warp as wp


@wp.func
def _hook(parent: wp.array(dtype=wp.int32), a: wp.int32, b: wp.int32, changed: wp.array(dtype=wp.int32)):
    pa = parent[a]
    pb = parent[b]
    if pa != pb:
        wp.atomic_min(parent, wp.max(pa, pb), wp.min(pa, pb))
        changed[0] = 1


@wp.kernel
def hook_faces(
    tris: wp.array(dtype=wp.vec3i),
    parent: wp.array(dtype=wp.int32),
    changed: wp.array(dtype=wp.int32),
):
    """Hook the labels joined by each of a face's three edges; ``changed[0]`` is set if any differ."""
    t = tris[wp.tid()]
    _hook(parent, t[0], t[1], changed)
    _hook(parent, t[1], t[2], changed)
    _hook(parent, t[2], t[0], changed)


@wp.kernel
def jump_pointers(parent: wp.array(dtype=wp.int32), changed: wp.array(dtype=wp.int32)):
    """One pointer-jumping step: each vertex points at its parent's parent."""
    i = wp.tid()
    grand = parent[parent[i]]
    if grand != parent[i]:
        parent[i] = grand
        changed[0] = 1
