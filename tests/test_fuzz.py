"""Fuzzing :func:`warpcage.generate_cage` with hostile geometry (hypothesis, a small fixed budget).

Each example is a mesh of :mod:`fuzz_cases` (soups, slivers, coplanar sheets, duplicated,
overlapping and nested parts, a few triangles) at a scale from 1e-12 to 1e30, away from the origin.
``generate_cage`` must refuse it with a one-line ``InputError`` or return a result; a cage it calls
valid must pass the independent audit (:func:`warpcage.audit.audit_cage`): a false "valid" fails the
test. The examples are derandomized, so every run tries the same ones; ``scripts/fuzz.py`` runs many
more and records the tally in ``docs/benchmarks/fuzz/``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import TEST_DEVICE
from fuzz_cases import KINDS, judge, make_case

OPTIONS = {"vertices": 40, "device": TEST_DEVICE, "time_limit": 2.0}
FUZZ = settings(max_examples=80, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(kind=st.sampled_from(KINDS), seed=st.integers(0, 2**32 - 1),
       scale=st.sampled_from([0.0, -12.0, -6.0, 3.0, 12.0, 30.0]) | st.floats(-12, 30),
       shift=st.sampled_from([0.0, 1.0, 1e3]))
def test_generate_cage_refuses_or_answers_and_valid_means_valid(kind, seed, scale, shift):
    V, F = make_case(kind, seed, scale, shift, soup=10)
    outcome, detail = judge(V, F, **OPTIONS)
    assert outcome in ("valid", "invalid", "refused"), f"{kind} seed={seed} scale=1e{scale:g} shift={shift}: {detail}"


@FUZZ
@given(data=st.data())
def test_arbitrary_arrays_are_refused_in_one_line_or_answered(data):
    """Arrays as a user could pass them: NaN, Inf, out-of-range and negative indices, any shape."""
    n = data.draw(st.integers(0, 12))
    values = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.floats(-1e3, 1e3)
    V = np.array(data.draw(st.lists(st.tuples(values, values, values), min_size=n, max_size=n)),
                 dtype=np.float64).reshape(-1, 3)
    m = data.draw(st.integers(0, 8))
    F = np.array(data.draw(st.lists(st.tuples(*[st.integers(-2, n + 1)] * 3), min_size=m, max_size=m)),
                 dtype=np.int64).reshape(-1, 3)
    outcome, detail = judge(V, F, **OPTIONS)
    assert outcome in ("valid", "invalid", "refused"), f"V={V.tolist()} F={F.tolist()}: {detail}"


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_at_both_extreme_scales(kind):
    for scale in (-12.0, 30.0):
        V, F = make_case(kind, 7, scale, 1.0, soup=10)
        outcome, detail = judge(V, F, **OPTIONS)
        assert outcome in ("valid", "invalid", "refused"), f"{kind} at 1e{scale:g}: {detail}"


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the audit's trimesh volumes at 1e99 overflow, harmlessly
def test_found_coordinates_that_overflow_float64_are_refused():
    """Found by the fuzzing: finite coordinates near 1e300 crashed the clean-up (its flatness test
    overflowed to a LinAlgError); above 1e100 they are refused in one line."""
    V, F = make_case("broken", 1, 0.0, 0.0)
    assert np.abs(V).max() > 1e299
    outcome, detail = judge(V, F, **OPTIONS)
    assert outcome == "refused" and "beyond 1e+100" in detail
    V, F = make_case("slivers", 1, 99.0, 0.0)  # 1e99: still a cage
    assert judge(V, F, **OPTIONS)[0] == "valid"
