"""Warp kernels of warpcage, installed as ``warpcage.kernels``.

- :mod:`.offset`: face points, vertex normals and offsets (step 2 of the method);
- :mod:`.intersect`: float64 segment/triangle predicates, BVH queries and candidate evaluation;
- :mod:`.winding`: generalized winding numbers and closest points for containment and distances;
- :mod:`.components`: connected components of a mesh by hooking and pointer jumping;
- :mod:`.arrays`: precision conversions, index ranges and bounds, so that data goes up once;
- :mod:`.coordinates`: mean value and Green coordinates of points in a cage, and the deformation
  they define (``@wp.func`` helpers for user kernels);
- :mod:`.envelope`: the unsigned distance to the model at grid points (the envelope start);
- :mod:`.quality`: the smallest angle of a triangle and the sliver test;
- :mod:`.meshes`: :class:`~.meshes.MeshView`, a mesh on the device as one kernel argument.

A kernel that reads a mesh takes its ``MeshView`` (``model``, ``cage``), not its BVH id, points,
faces and padding one by one. The host code launches every kernel on the device of its arrays and
says so (``device=`` in every ``wp.launch``).
"""
