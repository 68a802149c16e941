"""Warp kernels of warpcage, installed as ``warpcage.kernels``.

- :mod:`.offset`: face points, vertex normals and offsets (step 2 of the method);
- :mod:`.intersect`: float64 segment/triangle predicates, BVH queries and candidate evaluation;
- :mod:`.winding`: generalized winding numbers and closest points for containment and distances;
- :mod:`.components`: connected components of a mesh by hooking and pointer jumping;
- :mod:`.arrays`: precision conversions, index ranges and bounds, so that data goes up once.

Kernels run on whatever device the caller chose with ``wp.ScopedDevice``.
"""
