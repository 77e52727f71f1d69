"""Issue 15, speed: a multicopter that speeds up for fast targets (up to PX4's
MPC_XY_VEL_MAX, 12 m/s by default), and a target faster than the UAV can hold reported."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.control import ControlCore, CoreConfig
from planner.models import FIXEDWING, MULTICOPTER
from planner.registry import DEFAULT_PLANNER, SIDE_PLANNER
from planner.scenarios import FAST_SCENARIOS, Leg, _integrate_legs
from planner.simulation import SimConfig, run_simulation


#: the planners that follow fast targets and report one too fast: fly's default (side-vf,
#: the one that keeps a viewing side) and acs-vf, the default before it
FAST_PLANNERS = sorted({DEFAULT_PLANNER, SIDE_PLANNER, "acs-vf"})


def _run(profile, track, seed=0, planner=SIDE_PLANNER, params=None):
    cfg = SimConfig(profile=profile, duration_s=track.duration_s)
    core = CoreConfig(profile, planner, dict(params or {}), dt_s=cfg.dt_s,
                      estimator=cfg.estimator)
    return run_simulation(core, track, cfg, np.random.default_rng(seed))


def test_multicopter_top_speed_is_px4_default() -> None:
    assert MULTICOPTER.max_speed_m_s == 12.0 and MULTICOPTER.cruise_speed_m_s == 5.0
    assert FIXEDWING.min_speed_m_s == FIXEDWING.max_speed_m_s == FIXEDWING.cruise_speed_m_s


def test_core_takes_the_vehicle_speed_limit() -> None:
    core = ControlCore(CoreConfig(MULTICOPTER))
    assert not core.limit_speed(15.0)                  # above the profile's: nothing
    assert not core.limit_speed(math.nan)
    assert core.limit_speed(10.0)
    assert core.planner.profile.max_speed_m_s == 10.0
    assert core.config.speed_limit_m_s == 10.0 and core.profile.max_speed_m_s == 10.0
    assert core.planner.profile.cruise_speed_m_s == 5.0


@pytest.mark.slow
@pytest.mark.parametrize("name", list(FAST_SCENARIOS))
def test_fast_scenarios_hold_the_band_and_a_side(name: str) -> None:
    """`simulate --profile multicopter --scenario cyclist|runner-fast` (default planner,
    seed 0): the band held 99 % of the time, one viewing side, nothing too fast."""
    from t3p_mission.simrun import Case, run_case
    m = run_case(Case(SIDE_PLANNER, "multicopter", scenario=name, seed=0))
    assert m["rd_in_band_frac"] >= 0.99, m
    assert m["view_spread_deg"] <= 60.0, m
    assert m["target_too_fast_s"] == 0.0, m
    assert m["mean_speed_m_s"] > 0.8 * FAST_SCENARIOS[name], m   # it kept up


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("name", list(FAST_SCENARIOS))
@pytest.mark.parametrize("planner", FAST_PLANNERS)
def test_fast_targets_are_followed(planner: str, name: str, seed: int) -> None:
    """fly's default planner and side-vf chase a cyclist (8 m/s) and a fast runner
    (10 m/s). Without the chase acs-vf looped round each bend at speed and held the band
    0.86 and 0.65 of the time; side-vf, before its chase led the estimate and it slowed
    down about a target at rest, fell to 0.937 (runner-fast, seed 0) as the target sped
    up from rest."""
    from t3p_mission.simrun import Case, run_case
    m = run_case(Case(planner, "multicopter", scenario=name, seed=seed))
    assert m["rd_in_band_frac"] >= 0.99, m
    assert m["target_too_fast_s"] == 0.0, m
    assert m["mean_speed_m_s"] > 0.8 * FAST_SCENARIOS[name], m


def _start_from_rest(rest_s: float = 20.0):
    """A runner at rest for rest_s, then away at 1 m/s² to 10 m/s, straight on."""
    return _integrate_legs("runner from rest", [Leg(rest_s, 0.0), Leg(60.0, 10.0)], 1.0, 0.02)


def _first_chase(params: dict) -> tuple[float, float]:
    """side-vf about _start_from_rest: (the target's true speed when the chase began, the
    time in band)."""
    track = _start_from_rest()
    cfg = SimConfig(profile=MULTICOPTER, duration_s=track.duration_s)
    core = ControlCore(CoreConfig(MULTICOPTER, SIDE_PLANNER, params, dt_s=cfg.dt_s,
                                  estimator=cfg.estimator))
    began = [math.nan]

    def on_step(k, uav, meas, out, tgt):
        if core.planner.chasing and began[0] != began[0]:
            began[0] = math.hypot(tgt.vel_east_m_s, tgt.vel_north_m_s)

    res = run_simulation(core, track, cfg, np.random.default_rng(0), on_step=on_step)
    return began[0], res.metrics["rd_in_band_frac"]


def test_side_vf_chases_a_target_speeding_up_from_rest_in_time() -> None:
    """The estimate's speed lags a target speeding up at 1 m/s² by 1-2 s: on its speed
    alone the chase begins when the target runs at 6.05 m/s (measured); led 4 s ahead, at
    3.35 m/s, before the target reaches the chase's 4 m/s."""
    v_lead, band = _first_chase({})
    v_late, _ = _first_chase({"chase_lead_s": 0.0})
    assert v_lead < 4.0 < v_late, (v_lead, v_late)
    assert band >= 0.99


def test_side_vf_flies_slower_about_a_target_at_rest() -> None:
    """About a target at rest a multicopter flies its path at rest_speed_frac (0.5) of
    the cruise, a little faster as the estimate's noise gives the target a speed (the
    speed ramps to the cruise at 0.15 of it); the fixed wing keeps its airspeed."""
    from planner.scenarios import make_scenario
    v0 = MULTICOPTER.cruise_speed_m_s
    track = make_scenario("stationary", MULTICOPTER, seed=0, duration_s=60.0)
    for params, lo, hi in (({}, 0.5, 0.6), ({"rest_speed_frac": 1.0}, 1.0, 1.0)):
        res = _run(MULTICOPTER, track, params=params)
        v = res.traces["speed_cmd_m_s"][res.traces["t_s"] > 10.0]
        # (the band barrier may slow it further, never speed it up)
        assert lo * v0 - 1e-9 <= np.median(v) <= hi * v0 + 1e-9, (params, np.median(v))
        assert v.max() <= max(hi, 0.8) * v0 + 1e-9, (params, v.max())
        assert res.metrics["rd_in_band_frac"] == 1.0
    track = make_scenario("stationary", FIXEDWING, seed=0, duration_s=120.0)
    assert np.allclose(_run(FIXEDWING, track).traces["speed_cmd_m_s"],
                       FIXEDWING.cruise_speed_m_s)


@pytest.mark.parametrize("scenario", ["straight-fast", "stop-and-go", "random"])
def test_acs_vf_chases_only_fast_targets(scenario: str) -> None:
    """The standard scenarios' targets (at most 0.7 of the cruise speed) are never
    chased: the flight is the same, bit for bit, with the chase switched off."""
    from planner.scenarios import make_scenario
    track = make_scenario(scenario, MULTICOPTER, seed=1)
    a = _run(MULTICOPTER, track, planner="acs-vf")
    b = _run(MULTICOPTER, track, planner="acs-vf", params={"chase": False})
    for key in ("uav_east_m", "uav_north_m", "speed_cmd_m_s", "heading_rate_rad_s"):
        assert np.array_equal(a.traces[key], b.traces[key]), key
    # and a runner is: the chase changes that flight
    from planner.scenarios import make_scenario as mk
    fast = mk("runner-fast", MULTICOPTER, seed=1)
    c = _run(MULTICOPTER, fast, planner="acs-vf")
    d = _run(MULTICOPTER, fast, planner="acs-vf", params={"chase": False})
    assert c.metrics["rd_in_band_frac"] >= 0.99 > d.metrics["rd_in_band_frac"]


@pytest.mark.parametrize("planner", FAST_PLANNERS)
def test_too_fast_target_is_reported_then_cleared(planner: str) -> None:
    """15 m/s for 40 s (above the multicopter's 12), then 4 m/s: reported for about
    the time it was too fast, cleared when it slowed; the UAV flew its top speed then."""
    track = _integrate_legs("sprint", [Leg(40.0, 15.0), Leg(60.0, 4.0)], 1.0, 0.1)
    res = _run(MULTICOPTER, track, planner=planner)
    too = res.metrics["target_too_fast_s"]
    # the truth: above the top speed for 43 s (it starts at 15 m/s), below 0.95 of it
    # (where the report clears) 0.6 s later; the planners judge a low-passed estimate,
    # which lags by up to 2 s (acs-vf: 1 s low-pass)
    ts = np.arange(0.0, track.duration_s, 0.05)
    speed = np.array([track.state_at(t).speed_m_s for t in ts])
    top = MULTICOPTER.max_speed_m_s
    above_s = 0.05 * np.count_nonzero(speed > top)
    until_s = 0.05 * (np.nonzero(speed > 0.95 * top)[0].max() + 1)
    assert 0.6 * above_s <= too <= until_s + 2.0, (too, above_s, until_s)
    assert not res.status.target_too_fast
    v = res.traces["uav_speed_m_s"]
    t = res.traces["t_s"]
    assert np.max(v) <= MULTICOPTER.max_speed_m_s + 1e-6
    assert np.median(v[(t > 15.0) & (t < 40.0)]) > 0.95 * MULTICOPTER.max_speed_m_s


@pytest.mark.parametrize("planner", FAST_PLANNERS)
def test_slow_targets_are_not_reported(planner: str) -> None:
    track = _integrate_legs("walk", [Leg(60.0, 2.0)], 0.5, 0.1)
    res = _run(MULTICOPTER, track, planner=planner)
    assert res.metrics["target_too_fast_s"] == 0.0


@pytest.mark.parametrize("planner", FAST_PLANNERS)
def test_fixed_wing_reports_a_target_faster_than_its_airspeed(planner: str) -> None:
    track = _integrate_legs("fast car", [Leg(30.0, 8.0), Leg(90.0, 22.0), Leg(60.0, 8.0)],
                            1.5, 0.1)
    res = _run(FIXEDWING, track, planner=planner)
    assert 50.0 < res.metrics["target_too_fast_s"] < 100.0
    assert not res.status.target_too_fast
    assert np.allclose(res.traces["uav_speed_m_s"], FIXEDWING.cruise_speed_m_s)


@pytest.mark.slow
@pytest.mark.parametrize("planner", FAST_PLANNERS)
def test_gpx_car_is_reported_too_fast(data_dir, planner: str) -> None:
    """The GPX car drives 21-26 m/s for about 35 s (above 12 m/s for 71 s): that part
    cannot be held by a 12 m/s multicopter; it must be reported, not hidden."""
    from t3p_mission.simrun import Case, run_case
    path = data_dir / "gpx" / "around-visnjan-with-car.gpx"
    if not path.exists():
        pytest.skip(f"{path} absent")
    m = run_case(Case(planner, "multicopter", track_path=str(path), seed=0))
    assert m["target_too_fast_s"] >= 30.0, m


def test_acs_vf_keeps_the_chase_on_a_repeated_telemetry_sample() -> None:
    """In flight a control period may come before the next telemetry sample: the same
    UAV state again, no time gone by. A chase must go on (it flew Frew's orbit field for
    that one period before), with the command of the sample's first step."""
    from planner.acs_vf import AcsVfPlanner
    from planner.api import Measurement, TargetEstimate
    from planner.models import UavState

    pl = AcsVfPlanner(MULTICOPTER)
    cmds = []
    for i in range(100):                     # 5 s: a target at 9 m/s, the UAV beside it
        t = 0.05 * i
        uav = UavState(t, 9.0 * t + 30.0, 0.0, 0.3, 9.0)
        est = TargetEstimate(t, 9.0 * t, 0.0, 9.0, 0.0, 1.0, True, False, 0.0)
        cmds.append(pl.step(uav, est, Measurement.missing(t, "test")))
    assert pl.chasing
    again = pl.step(uav, est, Measurement.missing(t, "test"))
    assert pl.chasing
    assert (again.heading_rate_rad_s, again.speed_m_s) == (cmds[-1].heading_rate_rad_s,
                                                            cmds[-1].speed_m_s)
