"""After a deformation: is the deformed cage still a cage? Inverted and self-intersecting faces.

A cage moved by hand (or by a simulation) can fold: a vertex dragged through the opposite side
turns faces inside out and makes the surface cross itself, and the deformation of the model
inside it stops meaning anything there. :func:`check_deformed_cage` reports it as a small record,
and prints nothing:

- **inverted faces**: a face whose normal (its corners in the rest cage's outward order) points
  into the deformed cage: a point just off the face's centroid along that normal has a generalized
  winding number of magnitude 1/2 or more in the deformed cage (exact, float64), where an outward
  face has 0. A whole cage turned inside out (a reflection) has every face inverted; a cage folded
  over itself has the faces that another part of it now covers.
- **self-intersecting faces**: faces crossing another face that is not a neighbour
  (:func:`warpcage.queries.self_hits`, the BVH query the cage verification uses).
- **degenerate faces**: faces of zero area in the deformed cage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import bbox_diagonal, face_normals, signed_volume
from .mesh import InputError
from .queries import exact_winding, self_hits

#: The probe point's distance off the face, relative to the face's size (the root of its area).
PROBE_OFFSET = 1e-4


@dataclass
class CageCheck:
    """What :func:`check_deformed_cage` found.

    Attributes
    ----------
    inverted_faces : (k,) int array
        Faces whose normal points into the deformed cage.
    self_intersecting_faces : (k,) int array
        Faces crossing a non-neighbouring face.
    degenerate_faces : (k,) int array
        Faces of zero area.
    volume_ratio : float
        The deformed cage's signed volume over the rest cage's (negative: turned inside out).
    """

    inverted_faces: np.ndarray
    self_intersecting_faces: np.ndarray
    degenerate_faces: np.ndarray
    volume_ratio: float

    @property
    def ok(self) -> bool:
        """No inverted, self-intersecting or degenerate face."""
        return not (len(self.inverted_faces) or len(self.self_intersecting_faces) or len(self.degenerate_faces))

    @property
    def problems(self) -> str:
        """The problems in words (``""`` when :attr:`ok`), e.g. ``"4 inverted faces, 6 self-intersecting faces"``."""
        parts = [(len(self.inverted_faces), "inverted"), (len(self.self_intersecting_faces), "self-intersecting"),
                 (len(self.degenerate_faces), "degenerate")]
        return ", ".join(f"{count} {what} face{'s' if count != 1 else ''}" for count, what in parts if count)


def check_deformed_cage(binding, new_cage_V, device: str | None = None) -> CageCheck:
    """Check the cage of ``binding`` (a :class:`~warpcage.deform.Binding`) moved to
    ``new_cage_V`` ``(c, 3)`` against its rest orientation, on ``device`` (default the binding's).

    Raises
    ------
    InputError
        ``new_cage_V`` of the wrong shape or not finite; a binding without its rest cage.
    """
    if binding.cage_V is None:
        raise InputError("this binding does not hold its rest cage; bind it again to check deformed cages")
    V = np.asarray(new_cage_V.numpy() if hasattr(new_cage_V, "numpy") else new_cage_V, dtype=np.float64)
    V = V.reshape(-1, 3) if V.ndim == 1 and V.size % 3 == 0 else V
    if V.shape != binding.cage_V.shape or not np.isfinite(V).all():
        raise InputError(f"the deformed cage must be ({len(binding.cage_V)}, 3) finite coordinates, "
                         f"got shape {V.shape}")
    F = binding.cage_F.numpy().astype(np.int64)  # outward at rest
    device = device or binding.device
    normals, areas = face_normals(V, F)
    degenerate = areas <= 1e-14 * bbox_diagonal(V) ** 2
    probes = V[F].mean(axis=1) + PROBE_OFFSET * np.sqrt(np.maximum(areas, 0.0))[:, None] * normals
    winding = exact_winding(probes, V, F, device=device)
    inverted = (np.abs(winding) >= 0.5) & ~degenerate
    hits = self_hits(V, F, device=device)
    rest = signed_volume(binding.cage_V, F)
    return CageCheck(np.flatnonzero(inverted), np.flatnonzero(hits >= 0), np.flatnonzero(degenerate),
                     float(signed_volume(V, F) / rest))
