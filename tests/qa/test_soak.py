"""The pure-simulation soak of issue 7: 2 h of simulated flight against random manoeuvres
in the bounded-memory mode, memory measured after a warm-up and at the end."""

from __future__ import annotations

import json
import math

import pytest

from planner.registry import DEFAULT_PLANNER, planner_names
from t3p_mission.cli import main
from t3p_mission.qa.soak import GROWTH_LIMIT_MB, SimSoakSpec, run_sim_soak

#: A leak of one allocator block per 100 steps over 2 h (144 000 steps) would be 1 440
#: blocks: the bound is below that, and far above the few hundred a steady run drifts.
MAX_BLOCK_GROWTH = 1_000


def describe(r: dict) -> str:
    mem, m = r["memory"], r["metrics"]
    return (f"{r['planner']}: {r['simulated_s'] / 3600:.2f} h in {r['run_wall_s']:.1f} s; RSS "
            f"{mem['rss_start_mb']:.2f} -> {mem['rss_end_mb']:.2f} MB "
            f"(peak {mem['rss_peak_mb']:.2f},"
            f" growth {mem['rss_growth_mb']:+.3f}), traced {mem['traced_start_mb']:.3f} -> "
            f"{mem['traced_end_mb']:.3f} MB, blocks {mem['blocks_growth']:+d}; in band "
            f"{m.get('rd_in_band_frac', math.nan):.4f}, circles {m.get('circles')}, "
            f"transfers {m.get('transfers')}; checks {r['checks']}; error {r['error']}")


def assert_survived(r: dict) -> None:
    assert r["error"] is None, describe(r)
    assert r["checks"]["no_exception"] and r["checks"]["ran_full_duration"], describe(r)
    assert sum(r["non_finite_outputs"].values()) == 0, (r["non_finite_outputs"], describe(r))
    assert r["non_finite_metrics"] == [], describe(r)
    assert r["heading_rate_over_u_max"] == 0, describe(r)
    assert r["metrics"]["acquired"], describe(r)
    # the target really manoeuvred: every kind, and stops
    assert set(r["target"]["manoeuvres"]) == {"cruise", "turn", "stop", "u-turn", "sprint"}


@pytest.mark.timeout(300)
@pytest.mark.parametrize("planner", [
    DEFAULT_PLANNER, pytest.param("acs-vf", marks=pytest.mark.slow),
    pytest.param("ctppa", marks=pytest.mark.slow)])   # CI: the default (time)
def test_two_hour_soak_memory_flat(planner: str) -> None:
    # RSS and the allocator's block count (tracemalloc would make this 10-20x slower: its
    # traced size is checked on a shorter run below)
    r = run_sim_soak(SimSoakSpec(planner=planner, sim_hours=2.0, seed=0, trace_python=False))
    print(describe(r))
    assert_survived(r)
    assert r["simulated_s"] == pytest.approx(7200.0, abs=0.06)
    mem = r["memory"]
    assert mem["start_at_s"] >= 600.0 and mem["end_at_s"] == pytest.approx(7200.0, abs=0.06)
    assert mem["samples"] >= 30
    assert mem["rss_growth_mb"] < GROWTH_LIMIT_MB, describe(r)
    assert mem["blocks_growth"] < MAX_BLOCK_GROWTH, describe(r)
    assert r["passed"], describe(r)


@pytest.mark.timeout(300)
def test_soak_python_heap_flat_under_tracemalloc() -> None:
    # 10 simulated minutes under tracemalloc, measured from 4 min on: in the bounded mode
    # nothing is kept per step (the traced mode's arrays, 136 B a step, are allocated up
    # front, and its list of planner modes grows by a pointer a step)
    r = run_sim_soak(SimSoakSpec(planner="acs-vf", sim_hours=1 / 6, seed=1,
                                 warmup_s=240.0, trace_python=True))
    print(describe(r))
    assert_survived(r)
    mem = r["memory"]
    assert abs(mem["traced_growth_mb"]) < 0.2, describe(r)
    assert mem["traced_peak_mb"] < 5.0, describe(r)
    assert r["passed"], describe(r)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("planner", [
    p if p == "side-vf" else pytest.param(p, marks=pytest.mark.slow)
    for p in planner_names()])      # CI: the side planner (the default soaks 2 h above)
def test_every_planner_survives_manoeuvres(planner: str) -> None:
    # 15 simulated minutes each in CI; 2 h each behind --runslow
    r = run_sim_soak(SimSoakSpec(planner=planner, sim_hours=0.25, seed=2, warmup_s=300.0,
                                 trace_python=False))
    print(describe(r))
    assert_survived(r)
    assert r["memory"]["rss_growth_mb"] < GROWTH_LIMIT_MB, describe(r)


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("planner", planner_names())
def test_every_planner_two_hour_soak(planner: str) -> None:
    r = run_sim_soak(SimSoakSpec(planner=planner, sim_hours=2.0, seed=3, trace_python=False))
    print(describe(r))
    assert_survived(r)
    assert r["memory"]["rss_growth_mb"] < GROWTH_LIMIT_MB, describe(r)
    assert r["memory"]["blocks_growth"] < MAX_BLOCK_GROWTH, describe(r)


def test_soak_command_json(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["soak", "--sim-hours", "0.05", "--flight-minutes", "0", "--planner", "acs-vf",
               "--no-tracemalloc", "--seed", "4", "--json"])
    out = capsys.readouterr().out
    data = json.loads(out)
    assert rc == 0, data
    assert data["passed"] is True and data["flight"] is None
    (sim,) = data["simulation"]
    assert sim["planner"] == "acs-vf" and sim["seed"] == 4 and sim["bounded_memory"] is True
    assert sim["simulated_s"] == pytest.approx(180.0, abs=0.06)
    assert sim["memory"]["rss_start_mb"] > 0


@pytest.mark.parametrize("argv, message", [
    (["--sim-hours", "-1"], "--sim-hours must be >= 0"),
    (["--sim-hours", "nan"], "--sim-hours must be >= 0"),
    (["--flight-minutes", "-3"], "--flight-minutes must be >= 0"),
    (["--sim-hours", "0", "--flight-minutes", "0"], "nothing to do"),
    (["--planner", "nope"], "invalid choice"),
])
def test_soak_command_bad_input(argv: list[str], message: str,
                                capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["soak", *argv])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert message in err and "Traceback" not in err
