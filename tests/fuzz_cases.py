"""Hostile geometry for the fuzz tests (``tests/test_fuzz.py``) and the longer run (``scripts/fuzz.py``).

:func:`make_case` builds one triangle mesh of a kind from a seed: random soups, needles and slivers,
coplanar sheets, duplicated and overlapping parts, nested shells, all at a scale from 1e-12 to 1e30
and away from the origin. Every case is small (at most a few thousand faces), so that a case costs a
fraction of a second.
"""

from __future__ import annotations

import numpy as np

from synthetic import box, icosphere, torus

KINDS = ("soup", "slivers", "coplanar", "duplicated", "overlapping", "nested", "jittered", "few", "broken")


def make_case(kind: str, seed: int, scale_exponent: float = 0.0, shift: float = 0.0,
              soup: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """One mesh ``(V (n, 3) float64, F (m, 3) int64)`` of ``kind``, scaled by ``10**scale_exponent``
    and moved by ``shift`` times its scale along (1, 1, 1); a soup has fewer than ``soup`` triangles
    (the costly kind: its envelope is searched for longest)."""
    rng = np.random.default_rng(seed)
    V, F = _soup(rng, soup) if kind == "soup" else _KINDS[kind](rng)
    scale = 10.0 ** scale_exponent
    return np.asarray(V, np.float64) * scale + shift * scale, np.asarray(F, np.int64)


def _soup(rng, most: int = 60):
    """Random triangles in a box: open, crossing each other, some of them tiny."""
    n = int(rng.integers(1, most))
    centres = rng.uniform(-1, 1, (n, 1, 3))
    sizes = 10.0 ** rng.uniform(-3, 0, (n, 1, 1))
    V = (centres + sizes * rng.normal(size=(n, 3, 3))).reshape(-1, 3)
    return V, np.arange(3 * n).reshape(-1, 3)


def _slivers(rng):
    """A closed shape whose triangles are needles and caps: vertices pushed to within 10^-k of
    their neighbours' edges, some faces of zero area."""
    V, F = icosphere(int(rng.integers(1, 3)))
    V = V.copy()
    k = rng.uniform(3, 12)
    for f in rng.choice(len(F), size=min(len(F), int(rng.integers(1, 12))), replace=False):
        a, b, c = V[F[f]]
        t = rng.uniform(0.1, 0.9)
        V[F[f][2]] = a + t * (b - a) + 10.0 ** -k * rng.normal(size=3)  # c onto the edge ab
    return V, F


def _coplanar(rng):
    """Triangles in one plane, overlapping, or a box with faces split and stacked on its sides."""
    if rng.random() < 0.5:
        n = int(rng.integers(1, 40))
        V = np.zeros((3 * n, 3))
        V[:, :2] = rng.uniform(-1, 1, (3 * n, 2))
        return V, np.arange(3 * n).reshape(-1, 3)
    V1, F1 = box()
    V2, F2 = box((0.0, 0.0, 0.0), (1.0, 1.0, rng.uniform(0.2, 1.0)))  # shares the bottom face and sides
    return np.concatenate([V1, V2]), np.concatenate([F1, F2 + len(V1)])


def _duplicated(rng):
    """A closed shape twice: exactly (same vertices, or welded faces twice) or a hair apart."""
    V, F = _closed(rng)
    how = rng.integers(3)
    if how == 0:
        return V, np.concatenate([F, F])  # every face twice on one set of vertices
    offset = 0.0 if how == 1 else 10.0 ** rng.uniform(-12, -4)
    return np.concatenate([V, V + offset]), np.concatenate([F, F + len(V)])


def _overlapping(rng):
    """Two to four closed parts crossing each other."""
    parts = [_closed(rng) for _ in range(int(rng.integers(2, 5)))]
    Vs, Fs, base = [], [], 0
    for V, F in parts:
        Vs.append(V * rng.uniform(0.3, 1.0) + rng.uniform(-0.5, 0.5, 3))
        Fs.append(F + base)
        base += len(V)
    return np.concatenate(Vs), np.concatenate(Fs)


def _nested(rng):
    """A shell inside another, the inner one nearly touching or flipped."""
    V, F = icosphere(2)
    inner = rng.uniform(0.5, 1.0 - 10.0 ** rng.uniform(-9, -2))
    Fi = F[:, ::-1] if rng.random() < 0.5 else F
    return np.concatenate([V, V * inner]), np.concatenate([F, Fi + len(V)])


def _jittered(rng):
    """A closed shape with noise up to the size of its triangles, so that it may cross itself."""
    V, F = _closed(rng)
    edge = np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1).mean()
    return V + rng.normal(scale=edge * rng.uniform(0, 1.5), size=V.shape), F


def _few(rng):
    """One triangle, two facing ones, a lone tetrahedron with a face missing or a flat quad."""
    choice = rng.integers(4)
    if choice == 0:
        return rng.normal(size=(3, 3)), np.array([[0, 1, 2]])
    if choice == 1:
        V = rng.normal(size=(3, 3))
        return V, np.array([[0, 1, 2], [0, 2, 1]])
    if choice == 2:
        V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
        return V, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2]])
    V = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    return V, np.array([[0, 1, 2], [0, 2, 3]])


def _broken(rng):
    """Arrays no mesh has: a NaN or infinite coordinate, an index out of range or negative, no faces,
    a face using one vertex thrice, or fewer than three vertices."""
    V, F = _closed(rng)
    V, F = V.copy(), F.copy()
    choice = rng.integers(6)
    if choice == 0:
        V[rng.integers(len(V)), rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf])
    elif choice == 1:
        F[rng.integers(len(F)), rng.integers(3)] = rng.choice([len(V), -1, 2**40])
    elif choice == 2:
        F = F[:0]
    elif choice == 3:
        F[rng.integers(len(F))] = rng.integers(len(V))
    elif choice == 4:
        V, F = V[:2], np.array([[0, 1, 1]])
    else:
        V = V * np.where(rng.random(V.shape) < 0.5, 1e300, 1.0)  # finite, but its extent overflows
    return V, F


def _closed(rng):
    choice = rng.integers(3)
    if choice == 0:
        return icosphere(int(rng.integers(1, 3)))
    if choice == 1:
        return torus(n_major=int(rng.integers(8, 24)), n_minor=int(rng.integers(6, 12)))
    lo = rng.uniform(-1, 0, 3)
    return box(lo, lo + rng.uniform(0.05, 1.5, 3))


_KINDS = {"soup": _soup, "slivers": _slivers, "coplanar": _coplanar, "duplicated": _duplicated,
          "overlapping": _overlapping, "nested": _nested, "jittered": _jittered, "few": _few,
          "broken": _broken}


OUTCOMES = ("valid", "invalid", "refused", "false_valid", "crash")


def judge(V, F, **options) -> tuple[str, str]:
    """Run :func:`warpcage.generate_cage` on one case and sort the outcome.

    Returns
    -------
    outcome : str
        "valid" (called valid, and the independent audit agrees), "invalid" (called invalid: said so),
        "refused" (a one-line :class:`warpcage.InputError`), "false_valid" (called valid, the audit
        disagrees) or "crash" (any other exception, or a refusal of more than one line).
    detail : str
        The refusal, the problems or the audit's findings, in one line.
    """
    from warpcage import generate_cage
    from warpcage.audit import audit_cage
    from warpcage.mesh import InputError

    try:
        result = generate_cage(V, F, **options)
    except InputError as exc:
        message = str(exc)
        return ("refused", message) if message and "\n" not in message else ("crash", f"refusal: {message!r}")
    except Exception as exc:  # the point is to catch everything
        return "crash", f"{type(exc).__name__}: {exc}".splitlines()[0]
    if not result.valid:
        return "invalid", result.report.status
    cage_V, cage_F = result.numpy()
    audit = audit_cage(cage_V, cage_F, V, F)
    if not audit["valid"]:
        return "false_valid", str({k: v for k, v in audit.items() if k != "valid"})
    return "valid", f"{len(cage_V)} vertices"
