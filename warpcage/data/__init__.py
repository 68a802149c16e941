"""Data shipped with the package: the model Spot (by Keenan Crane, CC0 1.0; see ``LICENSE-spot.txt``)."""

from __future__ import annotations

from importlib import resources


def bundled_model() -> str:
    """Path of the model shipped with the package, ``spot.ply`` (2930 vertices, 5856 faces).

    ``warpcage generate`` uses it when no input is given.
    """
    return str(resources.files(__name__) / "spot.ply")
