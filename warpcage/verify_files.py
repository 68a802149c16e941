"""Checking a cage file against a model file: the full verification, for cages from anywhere."""

from __future__ import annotations

import os

from .mesh import check_arrays, clean_mesh, load_mesh
from .verify import Verification


def verify_files(model_path: str | os.PathLike, cage_path: str | os.PathLike,
                 device: str | None = None) -> Verification:
    """Run :func:`warpcage.verify.verify_cage` on the cage in ``cage_path`` around the model in
    ``model_path``.

    The model is cleaned as :func:`warpcage.generate_cage` cleans it (exact duplicates merged,
    zero-area faces dropped, a closed inside-out model re-oriented); the cage is checked as it is.

    Raises
    ------
    InputError
        Either file is missing or unreadable, or is not a valid triangle mesh.
    ValueError
        An unknown or unavailable device.
    """
    from .device import device_mesh, resolve_device, use_device
    from .verify import verify_cage

    model_V, model_F, _ = clean_mesh(*load_mesh(model_path))
    cage_V, cage_F = check_arrays(*load_mesh(cage_path))
    with use_device(resolve_device(device)):
        model = device_mesh(model_V, model_F, winding=True)
        return verify_cage(cage_V, cage_F, model_V, model_F, model)
