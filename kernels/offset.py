"""Step 2 of the method: face points (Eq. 4.2 of Toth and Kunkli), vertex normals and offsets.

Each vertex gathers over its incident faces through a CSR list (``vertex_faces``), not by atomic
scatter, so the result is bit-identical from run to run on every device.
"""

import warp as wp


@wp.kernel
def offset_vertices(
    points: wp.array(dtype=wp.vec3d),
    tris: wp.array(dtype=wp.vec3i),
    vertex_face_offsets: wp.array(dtype=wp.int32),
    vertex_faces: wp.array(dtype=wp.int32),
    weights: wp.vec4d,
    min_offset: wp.float64,
    out_normals: wp.array(dtype=wp.vec3d),
    out_distance: wp.array(dtype=wp.float64),
    out_points: wp.array(dtype=wp.vec3d),
):
    """v' = v + |v - v_a| n(v), with v_a the mean over incident faces of the face points
    p = w1 m_e1 + w2 m_e2 + w3 c + w4 v and n(v) the area-weighted unit vertex normal.

    The distance is at least ``min_offset`` times the mean length of the vertex's edges: on a flat,
    symmetric ring v_a falls on v, and a zero offset leaves the cage on the model."""
    i = wp.tid()
    v = points[i]
    half = wp.float64(0.5)
    third = wp.float64(1.0) / wp.float64(3.0)
    face_point_sum = wp.vec3d()
    normal_sum = wp.vec3d()
    edge_sum = wp.float64(0.0)
    begin = vertex_face_offsets[i]
    end = vertex_face_offsets[i + 1]
    for j in range(begin, end):
        t = tris[vertex_faces[j]]
        # the two other corners, in face order after v
        a = points[t[1]]
        b = points[t[2]]
        if t[1] == i:
            a = points[t[2]]
            b = points[t[0]]
        elif t[2] == i:
            a = points[t[0]]
            b = points[t[1]]
        edge_mid_a = (v + a) * half
        edge_mid_b = (v + b) * half
        centroid = (v + a + b) * third
        face_point_sum += weights[0] * edge_mid_a + weights[1] * edge_mid_b + weights[2] * centroid + weights[3] * v
        normal_sum += wp.cross(a - v, b - v)
        edge_sum += half * (wp.length(a - v) + wp.length(b - v))
    count = wp.float64(wp.max(end - begin, 1))
    mean_face_point = face_point_sum / count
    normal = wp.vec3d()
    length = wp.length(normal_sum)
    if length > wp.float64(0.0):
        normal = normal_sum / length
    distance = wp.max(wp.length(v - mean_face_point), min_offset * edge_sum / count)
    out_normals[i] = normal
    out_distance[i] = distance
    out_points[i] = v + distance * normal
