"""Metrics folded chunk by chunk (MetricsAccumulator, the bounded-memory mode of
run_simulation) against the same samples at once (compute_metrics), and the long
random-manoeuvre target of the soaks (make_manoeuvres)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.errors import BadInputError
from planner.metrics import METRIC_KEYS, compute_metrics
from planner.models import FIXEDWING, MULTICOPTER
from planner.registry import planner_names
from planner.scenarios import (MANOEUVRE_MAX_SPEED_RATIO, MANOEUVRES, make_manoeuvres,
                               make_scenario, manoeuvre_legs)
from planner.metrics import MetricsAccumulator
from planner.simulation import SimConfig, run_simulation

#: Angle percentiles: the same histogram in both, rotated about a circular mean whose
#: sums may differ in the last bit (the order of the additions): at most one 0.01° bin.
ANGLE_KEYS = tuple(k for k in METRIC_KEYS if k.startswith(("view_", "camera_")))


def assert_same_metrics(traced: dict, streamed: dict, label: str) -> None:
    assert set(traced) == set(streamed) == set(METRIC_KEYS), label
    for k in METRIC_KEYS:
        a, b = traced[k], streamed[k]
        if isinstance(a, bool) or isinstance(a, int):
            assert a == b, f"{label}: {k} traced {a} streamed {b}"
        elif math.isnan(a):
            assert math.isnan(b), f"{label}: {k} traced NaN streamed {b}"
        elif k in ANGLE_KEYS:
            assert b == pytest.approx(a, abs=0.0101), f"{label}: {k} traced {a} streamed {b}"
        else:
            # the same numbers, summed in another order
            assert b == pytest.approx(a, rel=1e-9, abs=1e-9), \
                f"{label}: {k} traced {a} streamed {b}"


def synthetic_traces(n: int, rng: np.random.Generator, acquire_at: int | None,
                     xt_nan_frac: float) -> dict[str, np.ndarray]:
    """A UAV circling a wandering target; out of the band [15, 45] m before
    `acquire_at` (never when None), inside it mostly after, with excursions."""
    t = np.arange(n) * 0.05
    te = np.cumsum(rng.normal(0, 0.1, n))
    tn = np.cumsum(rng.normal(0, 0.1, n))
    ang = np.cumsum(rng.uniform(0.0, 0.1, n))
    r = 30.0 + 12.0 * np.sin(0.01 * np.arange(n)) + rng.normal(0, 3.0, n)
    far = np.full(n, True) if acquire_at is None else np.arange(n) < acquire_at
    r = np.where(far, 80.0 + rng.uniform(0, 20, n), r)
    ue, un = te + r * np.sin(ang), tn + r * np.cos(ang)
    xt = rng.normal(0, 2.0, n)
    xt[rng.random(n) < xt_nan_frac] = np.nan
    return {"t_s": t, "uav_east_m": ue, "uav_north_m": un,
            "uav_heading_rad": rng.uniform(-math.pi, math.pi, n),
            "target_east_m": te, "target_north_m": tn,
            "heading_rate_rad_s": rng.uniform(-1.0, 1.0, n), "cross_track_m": xt,
            "step_ns": rng.lognormal(math.log(40e3), 0.5, n),
            "target_vel_east_m_s": rng.normal(0, 2.0, n),
            "target_vel_north_m_s": rng.normal(0, 2.0, n)}


CASES = [
    # (samples, chunk, acquire_at, NaN fraction of the cross-track, with step times)
    (1, 1, 0, 0.0, True),
    (2, 1, 1, 0.0, True),
    (10, 3, 0, 0.5, True),
    (500, 7, 0, 0.0, True),
    (500, 64, 333, 0.2, True),
    (2000, 100, 1500, 0.0, False),
    (2000, 2000, 10, 1.0, True),
    (3001, 512, None, 0.1, True),
    (20000, 4096, 4100, 0.05, True),
    (3000, 1, 0, 0.0, False),       # a chunk of one step (20 000 took 15 s for the same)
]


@pytest.mark.parametrize("n, chunk, acquire_at, xt_nan, steps", CASES)
def test_streaming_metrics_equal_compute_metrics(n, chunk, acquire_at, xt_nan, steps):
    rng = np.random.default_rng(n + chunk)
    tr = synthetic_traces(n, rng, acquire_at, xt_nan)
    kw = {k: v for k, v in tr.items() if k != "step_ns"}
    traced = compute_metrics(**kw, circles=3, transfers=2, d_min_m=15.0, d_max_m=45.0,
                             step_ns=tr["step_ns"] if steps else None)
    sm = MetricsAccumulator(15.0, 45.0)
    for lo in range(0, n, chunk):
        part = {k: v[lo:lo + chunk] for k, v in tr.items()}
        if not steps:
            del part["step_ns"]
        sm.add(**part)
    streamed = sm.result(3, 2)
    label = f"n={n} chunk={chunk} acquire_at={acquire_at} xt_nan={xt_nan} steps={steps}"
    assert_same_metrics(traced, streamed, label)
    assert traced["acquired"] is (acquire_at is not None), label


def test_accumulator_without_samples_refuses():
    with pytest.raises(ValueError, match="no samples"):
        MetricsAccumulator(15.0, 45.0).result(0, 0)


def test_accumulator_memory_does_not_grow():
    """Its arrays are sized at construction: folding 20 000 more samples in adds none."""
    rng = np.random.default_rng(0)
    sm = MetricsAccumulator(15.0, 45.0)
    sm.add(**synthetic_traces(100, rng, 0, 0.0))
    size0 = sum(v.nbytes for v in vars_arrays(sm))
    for _ in range(10):
        sm.add(**synthetic_traces(2000, rng, 0, 0.1))
    assert sum(v.nbytes for v in vars_arrays(sm)) == size0


def vars_arrays(obj):
    out = []
    for name in dir(obj):
        v = getattr(obj, name, None)
        if isinstance(v, np.ndarray):
            out.append(v)
        elif hasattr(v, "counts") and isinstance(v.counts, np.ndarray):
            out.append(v.counts)
    return out


def counting_timer(seed: int):
    """A deterministic step timer (ns): both runs of a pair see the same step times."""
    rng = np.random.default_rng(seed)
    now = [0]

    def timer() -> int:
        now[0] += int(rng.integers(1_000, 200_000))
        return now[0]
    return timer


@pytest.mark.parametrize("profile", [MULTICOPTER, FIXEDWING], ids=lambda p: p.name)
@pytest.mark.parametrize("planner", planner_names())
def test_bounded_mode_gives_the_traced_metrics(planner, profile):
    """A normal run (the `random` scenario, 300 s) in both modes, chunked so that the
    chunk boundaries fall anywhere, with the same step times."""
    track = make_scenario("random", profile, seed=3, duration_s=300.0)
    cfg = SimConfig(profile=profile, duration_s=300.0)
    runs = {}
    for keep in (True, False):
        chunks: list[tuple[int, int]] = []
        res = run_simulation(planner, track, cfg,
                             np.random.default_rng(5), step_timer=counting_timer(9),
                             keep_traces=keep, chunk_steps=777,
                             on_chunk=lambda cols, k_end: chunks.append((len(cols["t_s"]), k_end)))
        runs[keep] = (res, chunks)
    traced, streamed = runs[True][0], runs[False][0]
    assert_same_metrics(traced.metrics, streamed.metrics, f"{planner} {profile.name}")
    assert streamed.traces == {} and len(traced.traces["t_s"]) == 6001
    assert traced.status == streamed.status
    # on_chunk saw the same contiguous chunks, covering every step, in both modes
    assert runs[True][1] == runs[False][1]
    ends = [k for _, k in runs[True][1]]
    assert ends[-1] == 6001 and sum(m for m, _ in runs[True][1]) == 6001
    assert all(m == 777 for m, _ in runs[True][1][:-1])


def test_on_chunk_views_are_the_traces():
    profile = MULTICOPTER
    track = make_scenario("turn", profile, duration_s=60.0)
    seen: list[dict] = []

    def on_chunk(cols, k_end):
        seen.append({k: (list(v) if k in ("mode", "steer") else np.array(v))
                     for k, v in cols.items()}
                    | {"k_end": k_end})

    res = run_simulation("acs-vf", track,
                         SimConfig(profile=profile, duration_s=60.0), np.random.default_rng(1),
                         chunk_steps=500, on_chunk=on_chunk)
    lo = 0
    for c in seen:
        hi = c["k_end"]
        for k, v in res.traces.items():
            if k in ("mode", "steer"):
                assert c[k] == list(v[lo:hi])
            else:
                assert np.array_equal(c[k], v[lo:hi], equal_nan=True), (k, lo, hi)
        lo = hi
    assert lo == len(res.traces["t_s"])


def test_bad_chunk_size():
    with pytest.raises(BadInputError, match="chunk_steps"):
        run_simulation("acs-vf", make_scenario("turn", MULTICOPTER),
                       SimConfig(profile=MULTICOPTER, duration_s=10.0),
                       np.random.default_rng(0), chunk_steps=0)


# ---------------------------------------------------------------------- manoeuvres


@pytest.mark.parametrize("profile", [FIXEDWING, MULTICOPTER], ids=lambda p: p.name)
@pytest.mark.parametrize("seed", [0, 1, 7])
def test_manoeuvres_limits_and_variety(profile, seed):
    tr = make_manoeuvres(profile, seed=seed, duration_s=7200.0)
    label = f"{profile.name} seed {seed}"
    assert tr.duration_s == pytest.approx(7200.0, abs=0.11), label
    v = profile.cruise_speed_m_s
    assert tr.max_speed_m_s <= MANOEUVRE_MAX_SPEED_RATIO * v + 1e-9, label
    assert tr.max_speed_m_s >= 0.99 * MANOEUVRE_MAX_SPEED_RATIO * v, label    # sprints
    dt = np.diff(tr.t_s)
    accel = np.abs(np.diff(tr.speed_m_s)) / dt
    assert accel.max() <= (1.5 if profile is FIXEDWING else 0.5) + 1e-9, label
    step = np.hypot(np.diff(tr.east_m), np.diff(tr.north_m)) / dt
    assert np.all(step <= tr.max_speed_m_s + 1e-6), label
    # real stops (at rest for a while) and every kind of manoeuvre over 2 h
    assert np.mean(tr.speed_m_s < 1e-9) > 0.03, label
    legs = manoeuvre_legs(profile, np.random.default_rng(seed), 7200.0)
    kinds = {k for k, _ in legs}
    assert kinds == set(MANOEUVRES), label
    # U-turns reverse the course: the heading turns by π over each one
    h = np.unwrap(tr.heading_rad)
    t0 = 0.0
    checked = 0
    for kind, leg in legs:
        t1 = t0 + leg.duration_s
        if kind == "u-turn" and t1 < 7200.0:
            # the steps k of the leg: t0 <= 0.1 k < t1
            i0, i1 = math.ceil(t0 / 0.1 - 1e-9), math.ceil(t1 / 0.1 - 1e-9)
            if np.all(tr.speed_m_s[i0:i1] > 0):
                turned = abs(h[i1] - h[i0])
                assert turned == pytest.approx(math.pi, abs=1e-6), (label, t0, turned)
                checked += 1
        t0 = t1
    assert checked >= 3, label


def test_manoeuvres_deterministic_and_bad_input():
    a = make_manoeuvres(MULTICOPTER, seed=4, duration_s=600.0)
    b = make_manoeuvres(MULTICOPTER, seed=4, duration_s=600.0)
    c = make_manoeuvres(MULTICOPTER, seed=5, duration_s=600.0)
    assert np.array_equal(a.east_m, b.east_m) and not np.array_equal(a.east_m, c.east_m)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(BadInputError):
            make_manoeuvres(MULTICOPTER, duration_s=bad)
