"""The coarsest cage within a distance of the model: a search over cage sizes.

``generate_cage(V, F, max_distance="2%")`` (or a number, in model units) looks for the cage with
the fewest faces, to within :data:`CLOSE_ENOUGH`, whose largest model-to-cage distance is at most
the bound. The distance is measured on the verified cage at the model's vertices and at its face
centroids (:func:`surface_points`, taken once for the whole search), so a model of large flat
triangles is not judged at its corners alone.

The search (:func:`next_size`) reuses each try's result for the next guess: a cage's distance
falls about as the square root of its size (the cage's edge length, and the paper's offset with
it), so the first tries step by that law from the starting guess (the size given, else the default
500 vertices), at most :data:`MAX_STEP` times at once, until one passes and one fails; then the
bracket is narrowed by interpolating log distance against log size, until the smallest passing
size is within 10% of the largest failing one. The distance is not monotonic in the size, so the
sizes below are then tried on a ladder a tenth apart, a few steps down (:func:`_probe_below`). A
size given with the bound is the first guess. The
largest size tried is the model's own (the pipeline then offsets the model itself, its tightest
cage); where even that is too far, the bound cannot be met and the closest cage is returned with
``met`` False.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from .device import as_numpy_F, as_numpy_V, device_mesh, vec3d_array
from .geometry import bbox_diagonal
from .mesh import InputError, atomic_write, clean_mesh, mesh_arrays
from .options import DEFAULT_VERTICES, MIN_CAGE_SIZE, check_options
from .queries import nearest_on

CLOSE_ENOUGH = 1.1  # the search ends when the smallest passing size is within this factor of the largest failing
MAX_STEP = 8.0  # no try is more than this many times larger (or smaller) than the one it follows
MIN_STEP = 1.5  # ... nor, before the bound is bracketed, closer than this factor
EXPONENT = 0.5  # distance ~ size ** -EXPONENT, the law of the first steps
PROBES = 6  # sizes tried below the smallest passing one, a tenth apart, once the bracket is closed
MAX_TRIES = 20


@dataclass
class Try:
    """One size tried: the size asked (in the search's ``kind``), the cage's final counts, whether
    it is a valid cage, its largest distance from the model (a fraction of the bounding-box
    diagonal, at vertices and face centroids; infinite for no valid cage), its seconds, and of them
    ``setup_seconds``, its pipeline's ``load`` and ``bvh`` stages (cleaning the model and building
    its BVH again: what keeping them between tries would save)."""

    size: int
    vertices: int
    faces: int
    valid: bool
    distance: float
    seconds: float
    setup_seconds: float = 0.0

    def passes(self, bound: float) -> bool:
        return self.valid and self.distance <= bound


@dataclass
class BoundResult:
    """The result of a search for the coarsest cage within ``max_distance`` of the model.

    cage : CageResult
        The cage kept: the passing try with the fewest faces; where none passes, the valid cage
        closest to the model (else the last try).
    asked : str
        The bound as given (``"2%"``, or a length in model units).
    max_distance : float
        The bound as a fraction of the model's bounding-box diagonal.
    kind : str
        What the sizes count: ``"vertices"`` or ``"faces"``.
    met : bool
        The cage kept is valid and within the bound.
    distance : float
        The kept cage's largest distance from the model (fraction of the diagonal; infinite when no
        try gave a valid cage).
    tries : list of Try
        Every size tried, in order.
    seconds : float
        The whole search.
    """

    cage: object
    asked: str
    max_distance: float
    kind: str
    met: bool
    distance: float
    tries: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def valid(self) -> bool:
        """A valid cage within the bound was found."""
        return self.met and self.cage.valid

    @property
    def V(self):
        return self.cage.V

    @property
    def F(self):
        return self.cage.F

    @property
    def report(self):
        """The kept cage's report."""
        return self.cage.report

    @property
    def status(self) -> str:
        if self.valid:
            return "valid"
        closest = self.distance
        reached = (f"the closest valid cage is {100 * closest:.3g}% of the diagonal from the model, at "
                   f"{self.cage.report.final_cage.get('faces')} faces" if math.isfinite(closest)
                   else "no size tried gave a valid cage")
        parts = self.cage.report.input.get("components") or 1
        floor = (f" (the model has {parts} parts: its vertices inside other parts lie deep inside any cage of "
                 f"the whole, which no size brings nearer)" if parts > 1 and math.isfinite(closest) else "")
        return (f"no cage within {self.asked} ({100 * self.max_distance:.3g}% of the diagonal): {reached}{floor}; "
                f"sizes tried {', '.join(str(t.size) for t in self.tries)} {self.kind}")

    def numpy(self) -> tuple[np.ndarray, np.ndarray]:
        return self.cage.numpy()

    def record_input(self, path) -> None:
        self.cage.report.record_input(path)

    def to_dict(self) -> dict:
        """The kept cage's report, with ``distance_bound``: the bound, whether it was met, the distance
        reached and every size tried."""
        out = self.cage.report.to_dict()
        out["status"] = out["status"] if self.valid else self.status
        out["distance_bound"] = {
            "asked": self.asked, "max_distance": self.max_distance, "met": self.met,
            "distance": self.distance if math.isfinite(self.distance) else None,
            "kind": self.kind, "seconds": round(self.seconds, 4),
            "tried": [{**asdict(t), "distance": t.distance if math.isfinite(t.distance) else None,
                       "seconds": round(t.seconds, 4), "setup_seconds": round(t.setup_seconds, 4)}
                      for t in self.tries],
        }
        return out

    def write(self, path) -> None:
        """The JSON report, written atomically."""
        atomic_write(path, lambda: (json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n").encode("utf-8"))

    def summary(self) -> str:
        tried = ", ".join(f"{t.size} ({100 * t.distance:.2f}%)" if t.valid else f"{t.size} (invalid)"
                          for t in self.tries)
        return (f"{self.cage.report.summary()}\ndistance bound {self.asked}: "
                f"{'met' if self.met else 'NOT MET'}, distance {100 * self.distance:.3g}% of the diagonal; "
                f"{self.kind} tried: {tried}; {self.seconds:.2f} s")

    def __repr__(self) -> str:
        return (f"BoundResult(met={self.met}, distance={self.distance:.4g}, faces="
                f"{self.cage.report.final_cage.get('faces')}, tries={len(self.tries)})")


def cage_within(generate, V, F, options: dict) -> BoundResult:
    """The coarsest cage whose largest distance from the model is at most ``options["max_distance"]``.

    Parameters
    ----------
    generate : callable
        The one-cage pipeline, :func:`warpcage.generate_cage` (which calls this function for a
        ``max_distance``, and passes itself: this module does not import the pipeline).
    V, F : arrays
        The model, as :func:`warpcage.generate_cage` takes it.
    options : dict
        Every keyword argument of :func:`warpcage.generate_cage`; ``vertices`` or ``faces``, when
        given, is the first guess; ``time_limit`` covers the whole search (no try begins once it
        is spent).

    Returns
    -------
    BoundResult

    Raises
    ------
    InputError
        Bad options, or an initial cage (it has one size).
    """
    o = check_options(**options)
    if o.initial_cage is not None:
        raise InputError("max_distance searches over sizes: an initial cage has one")
    tic = time.perf_counter()
    V, F = mesh_arrays(V, F)
    model_V, model_F, _ = clean_mesh(as_numpy_V(V), as_numpy_F(F))
    diag = bbox_diagonal(model_V)
    bound = o.max_distance.fraction(diag)
    kind = "faces" if o.faces is not None else "vertices"
    largest = len(model_F) if kind == "faces" else len(model_V)
    size = min(max(o.faces or o.vertices or DEFAULT_VERTICES, MIN_CAGE_SIZE), largest)
    points = surface_points(model_V, model_F)
    points = (points, vec3d_array(points, o.device))  # on the device once, for every try's distance
    say = o.progress or (lambda message: None)
    tries, results = [], {}
    while size is not None:
        left = None if o.time_limit is None else o.time_limit - (time.perf_counter() - tic)
        if tries and left is not None and left <= 0:
            say(f"time limit of {o.time_limit:g} s spent: no further size tried")
            break
        say(f"distance bound: trying {size} {kind}")
        start = time.perf_counter()
        result = generate(V, F, **{**options, "max_distance": None, "vertices": None, "faces": None, kind: size,
                                   "time_limit": None if left is None else max(left, 1e-3),
                                   "progress": lambda message, size=size: say(f"[{size} {kind}] {message}")})
        tries.append(_measure(result, size, points, diag, o.device, time.perf_counter() - start))
        results[size] = result
        say(f"distance bound: {size} {kind}: " + (f"{100 * tries[-1].distance:.3g}% of the diagonal"
                                                  if tries[-1].valid else "no valid cage"))
        size = next_size(tries, bound, largest) if len(tries) < MAX_TRIES else None
    kept = _kept(tries, bound)
    return BoundResult(results[kept.size], str(o.max_distance), bound, kind, kept.passes(bound), kept.distance,
                       tries, time.perf_counter() - tic)


def surface_points(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Where the model's distance to a cage is measured: its vertices and face centroids ``(n + m, 3)``."""
    return np.concatenate([V, V[F].mean(axis=1)])


def _measure(result, size: int, points: tuple, diag: float, device, seconds: float) -> Try:
    """The :class:`Try` of one run; ``points``: the model's :func:`surface_points`, on the host and
    on ``device``."""
    cage_V, cage_F = result.numpy()
    distance = math.inf
    if result.valid:
        host, on_device = points
        nearest = nearest_on(device_mesh(cage_V, cage_F, device=device), on_device, with_sign=False,
                             normals=False)[0]
        distance = float(np.linalg.norm(nearest - host, axis=1).max() / diag)
    setup = sum(result.report.seconds.get(stage, 0.0) for stage in ("load", "bvh"))
    return Try(size, len(cage_V), len(cage_F), bool(result.valid), distance, seconds, setup)


def next_size(tries: list[Try], bound: float, largest: int) -> int | None:
    """The next size to try after ``tries``, or None when the search is done.

    Done: the smallest passing size is within :data:`CLOSE_ENOUGH` of the largest failing size
    below it (or is the smallest size there is) and the ladder below it is done
    (:func:`_probe_below`), or the largest size (``largest``, the model's) fails.
    """
    passing = [t for t in tries if t.passes(bound)]
    hi = min(passing, key=lambda t: t.size) if passing else None
    failing = [t for t in tries if not t.passes(bound) and (hi is None or t.size < hi.size)]
    lo = max(failing, key=lambda t: t.size) if failing else None
    tried = {t.size for t in tries}
    if hi is None:  # too far everywhere so far: grow
        if lo.size >= largest:
            return None
        guess = lo.size * _ratio(lo, bound, 1.1)
        size = min(max(guess, lo.size * MIN_STEP), lo.size * MAX_STEP, largest)
    elif lo is None:  # within the bound everywhere so far: shrink
        if hi.size <= MIN_CAGE_SIZE:
            return None
        guess = hi.size * _ratio(hi, bound, 0.9)
        size = max(min(guess, hi.size / MIN_STEP), hi.size / MAX_STEP, MIN_CAGE_SIZE)
    elif hi.size <= CLOSE_ENOUGH * lo.size:  # bracketed to within 10%: look below it
        return _probe_below(tries, hi, bound)
    else:  # bracketed: narrow it
        size = _between(lo, hi, bound)
    size = int(round(size))
    if size in tried:  # rounding met an earlier try: halve the bracket instead
        size = int(round(math.sqrt(lo.size * hi.size))) if lo and hi else None
    return None if size is None or size in tried else size


def _probe_below(tries: list[Try], hi: Try, bound: float) -> int | None:
    """The next untried size of the ladder ``hi.size / CLOSE_ENOUGH**j``, ``j = 1..PROBES``, or None.

    A cage's distance is not monotonic in its size: one feature of the model decides the largest
    distance, and the decimation follows it at some sizes and not at others (spot at 2%: 398
    vertices pass, 438 fail, 482 pass). So a closed bracket is checked below on a ladder a tenth
    apart; a size that passes there becomes the new ``hi`` and the ladder starts again from it. It
    stops after ``PROBES`` steps without a pass (a single far try is no reason to stop: fandisk at
    1.5% is 3.4% from the model at 2338 vertices and within the bound at 2214 down to 1830); a
    ladder size already covered by a try within half a step counts as tried.
    """
    half_step = math.log(CLOSE_ENOUGH) / 2
    for j in range(1, PROBES + 1):
        size = int(round(hi.size / CLOSE_ENOUGH ** j))
        if size < MIN_CAGE_SIZE:
            return None
        if not any(abs(math.log(t.size / size)) < half_step for t in tries):
            return size
    return None


def _ratio(t: Try, bound: float, margin: float) -> float:
    """The factor on ``t``'s size that brings its distance to ``bound`` by distance ~ size^-EXPONENT,
    times ``margin``; a factor of 2 where the try gave no valid cage."""
    if not math.isfinite(t.distance) or t.distance <= 0:
        return 2.0
    return margin * (t.distance / bound) ** (1.0 / EXPONENT)


def _between(lo: Try, hi: Try, bound: float) -> float:
    """A size strictly inside the bracket ``(lo, hi)``: where log distance, interpolated linearly in
    log size between them, meets the bound, kept off the ends by a fifth of the bracket (in log)."""
    a, b = math.log(lo.size), math.log(hi.size)
    where = 0.5
    if math.isfinite(lo.distance) and lo.distance > bound >= hi.distance > 0:
        where = (math.log(lo.distance) - math.log(bound)) / (math.log(lo.distance) - math.log(hi.distance))
    return math.exp(a + min(max(where, 0.2), 0.8) * (b - a))


def _kept(tries: list[Try], bound: float) -> Try:
    """The passing try with the fewest faces; else the valid one closest to the model; else the last."""
    passing = [t for t in tries if t.passes(bound)]
    if passing:
        return min(passing, key=lambda t: (t.faces, t.size))
    valid = [t for t in tries if t.valid]
    return min(valid, key=lambda t: t.distance) if valid else tries[-1]
