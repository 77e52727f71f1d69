"""Shared pieces of the fuzz suite: hypothesis profiles, float strategies, the contract.

Profiles (select with HYPOTHESIS_PROFILE, default `ci`):
- `ci`: a modest number of examples, derandomized (the same examples on every run), no
  example database, no deadline (the machine is shared): the whole tests/fuzz/ runs in
  well under a minute on one core;
- `fuzz`: 25 times as many examples (T3P_FUZZ_SCALE=N for N times), random (a new
  search each run): for a long campaign by hand, e.g.
  `HYPOTHESIS_PROFILE=fuzz python -m pytest tests/fuzz -q`. T3P_FUZZ_COUNTS=FILE
  writes the examples run per boundary as JSON.

The profiles are applied per test (`@fuzz(n)`, n = the ci profile's examples for that
test), never loaded globally, so other tests' own settings stay as they are.

The contract every boundary is held to (issue 7, "Bad input"): a bad input either raises
a project error (`planner.errors.T3pError`, usually `BadInputError`) with a one-line
message that names the problem, or is dropped with a logged reason; nothing else
escapes, and nothing non-finite is used downstream.
"""

from __future__ import annotations

import collections
import math
import os
from collections.abc import Callable
from typing import Any

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from planner.errors import T3pError

#: the fuzz profile runs this many times the ci profile's examples (T3P_FUZZ_SCALE)
FUZZ_SCALE = int(os.environ.get("T3P_FUZZ_SCALE", "25"))

settings.register_profile(
    "ci", derandomize=True, database=None, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                           HealthCheck.data_too_large, HealthCheck.filter_too_much])
settings.register_profile(
    "fuzz", derandomize=False, database=None, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                           HealthCheck.data_too_large, HealthCheck.filter_too_much])

PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
if PROFILE not in ("ci", "fuzz"):
    PROFILE = "ci"

#: examples run per boundary (module), printed at the end of the session (conftest.py)
EXAMPLES: collections.Counter[str] = collections.Counter()


def fuzz(ci_examples: int) -> settings:
    """The settings of one fuzz test: `ci_examples` under `ci`, FUZZ_SCALE times more
    under `fuzz`."""
    n = ci_examples * (FUZZ_SCALE if PROFILE == "fuzz" else 1)
    return settings(settings.get_profile(PROFILE), max_examples=n)


def count(boundary: str) -> None:
    EXAMPLES[boundary] += 1


# --- floats ---------------------------------------------------------------------------

#: the values that break numeric code: non-finite, signed zero, huge, tiny, negative
NASTY = (math.nan, -math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 1e154,
         -1e154, 5e-324, -5e-324, 1e-300, -1.0, 2.0**53, -(2.0**53))


def floats_any() -> st.SearchStrategy[float]:
    """Any float at all, with the nasty ones often."""
    return st.one_of(st.sampled_from(NASTY), st.floats(allow_nan=True, allow_infinity=True))


def floats_in(lo: float, hi: float, bad_weight: int = 1) -> st.SearchStrategy[float]:
    """Mostly good values in [lo, hi], sometimes any float (bad)."""
    good = st.floats(lo, hi, allow_nan=False, allow_infinity=False)
    return st.one_of(*([good] * 3), *([floats_any()] * bad_weight))


def finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


# --- the contract ---------------------------------------------------------------------

#: exceptions that must never escape a boundary: the bare Python ones a parser or a
#: calculation raises when it meets input it did not expect
BARE = (KeyError, TypeError, ValueError, IndexError, AttributeError, ZeroDivisionError,
        OverflowError, UnicodeDecodeError, RecursionError, AssertionError, LookupError,
        ArithmeticError)


def check_clear_error(exc: BaseException, *, names: tuple[str, ...] = ()) -> None:
    """A project error with a one-line, non-empty message (naming one of `names`, if
    given)."""
    assert isinstance(exc, T3pError), f"not a project error: {type(exc).__name__}: {exc}"
    msg = str(exc)
    assert msg.strip(), f"{type(exc).__name__} with an empty message"
    assert "\n" not in msg.strip(), f"message is not one line: {msg!r}"
    if names:
        assert any(n in msg for n in names), f"message {msg!r} names none of {names}"


def call_contract(fn: Callable[[], Any], *,
                  names: tuple[str, ...] = ()) -> tuple[Any, T3pError | None]:
    """Call fn; return (result, None), or (None, the project error it raised). Any other
    exception fails the test with the input shown by hypothesis."""
    try:
        return fn(), None
    except T3pError as exc:
        check_clear_error(exc, names=names)
        return None, exc
    except BARE as exc:  # pragma: no cover - this is the bug the suite looks for
        pytest.fail(f"bare {type(exc).__name__} escaped: {exc}")
