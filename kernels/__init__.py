"""Warp kernels of warpcage, installed as ``warpcage.kernels``.

- :mod:`.offset`: face points, vertex normals and offsets (step 2 of the method);
- :mod:`.intersect`: float64 segment/triangle predicates, BVH queries and candidate evaluation;
- :mod:`.winding`: generalized winding numbers and closest points for containment and distances;
- :mod:`.coordinates`: mean value and Green coordinates of points in a cage, and the deformation
  they define (``@wp.func`` helpers for user kernels).

Kernels run on whatever device the caller chose with ``wp.ScopedDevice``.
"""
