"""Tests of `side-vf` (planner.side_vf): a path about a virtual centre beside the target.

CI runs the shortened closed loop of tests/planner/closed_loop.py on every scenario of
both profiles (about 15 s of CPU) and the side cases below; `--runslow` runs the full
standard suite, seeds 0-2, the figures the README reports."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from planner.api import Measurement, Planner, TargetEstimate
from planner.control import CoreConfig
from planner.errors import ConfigError
from planner.models import FIXEDWING, MULTICOPTER, UavState, VehicleProfile, get_profile
from planner.scenarios import SCENARIOS, make_scenario
from planner.side import angle_diff_deg, parse_side
from planner.side_vf import SideVfPlanner
from planner.simulation import SimConfig, run_simulation

from tests.planner.closed_loop import simulate

PROFILES = (FIXEDWING, MULTICOPTER)
NO_MEAS = Measurement.missing(0.0, "unit test")


def _est(t_s: float, east_m: float = 0.0, north_m: float = 0.0, ve: float = 0.0,
         vn: float = 0.0, pos_var_m2: float = 1.0) -> TargetEstimate:
    return TargetEstimate(t_s, east_m, north_m, ve, vn, pos_var_m2, True, False, 0.0)


def test_protocol_and_registered() -> None:
    from planner.registry import make_planner, planner_has_side
    pl = make_planner("side-vf", FIXEDWING, side="sw")
    assert isinstance(pl, Planner) and isinstance(pl, SideVfPlanner)
    assert pl.name == "side-vf" and pl.status.mode == "acquire"
    assert pl.side == parse_side("sw") and planner_has_side("side-vf")
    assert not planner_has_side("ctppa")


@pytest.mark.parametrize("kw", [
    {"side": "sideways"}, {"side": "sw:1"}, {"margin_frac": -0.1}, {"margin_frac": 2.0},
    {"turn_frac": 0.0}, {"fill_frac": math.nan}, {"hysteresis_deg": 0.0},
    {"slew_speed_frac": 1.0}, {"families": "spiral"}, {"families": ""},
    {"direction": 0}, {"guard": "yes"}, {"heading_gain_1_s": -1.0},
    {"field_length_m": 0.0}, {"guard_horizon_s": math.inf}, {"tilt_max_deg": 90.0},
])
def test_bad_parameters(kw: dict) -> None:
    with pytest.raises(ConfigError):
        SideVfPlanner(FIXEDWING, **kw)


# --- the hot path ------------------------------------------------------------------

finite = st.floats(min_value=-1e5, max_value=1e5, allow_nan=False, allow_infinity=False)
anything = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=150, deadline=None)
@given(prof=st.sampled_from(PROFILES), ue=finite, un=finite, psi=finite,
       v=st.floats(0.0, 40.0), te=finite, tn=finite, vte=st.floats(-30, 30),
       vtn=st.floats(-30, 30), dt=st.floats(0.0, 10.0),
       side=st.sampled_from(("auto", "sw", "left", "behind", "around")))
def test_property_bounded_and_finite(prof, ue, un, psi, v, te, tn, vte, vtn, dt,
                                     side) -> None:
    pl = SideVfPlanner(prof, side=side)
    for k in range(4):
        t = 100.0 + k * dt
        cmd = pl.step(UavState(t, ue + k, un, psi, v),
                      _est(t, te, tn, vte * (1 - k), vtn), NO_MEAS)
        case = (prof.name, side, k, cmd)
        assert math.isfinite(cmd.heading_rate_rad_s), case
        assert abs(cmd.heading_rate_rad_s) <= prof.u_max_rad_s, case
        assert math.isfinite(cmd.speed_m_s), case
        assert prof.min_speed_m_s <= cmd.speed_m_s <= prof.max_speed_m_s, case
        assert math.isfinite(cmd.yaw_rad), case


@settings(max_examples=150, deadline=None)
@given(prof=st.sampled_from(PROFILES), ue=anything, un=anything, psi=anything, v=anything,
       te=anything, tn=anything, vte=anything, vtn=anything)
@example(prof=FIXEDWING, ue=1e308, un=-1e308, psi=0.0, v=18.0, te=-1e308, tn=1e308,
         vte=0.0, vtn=1e308)
def test_property_nonfinite_input_never_propagates(prof, ue, un, psi, v, te, tn, vte,
                                                   vtn) -> None:
    pl = SideVfPlanner(prof)
    for k in range(3):
        cmd = pl.step(UavState(float(k), ue, un, psi, v),
                      TargetEstimate(float(k), te, tn, vte, vtn, 1.0, True, False, 0.0),
                      NO_MEAS)
        assert math.isfinite(cmd.heading_rate_rad_s)
        assert abs(cmd.heading_rate_rad_s) <= prof.u_max_rad_s
        assert math.isfinite(cmd.speed_m_s)


def test_no_estimate_holds_the_heading() -> None:
    pl = SideVfPlanner(MULTICOPTER)
    cmd = pl.step(UavState(0.0, 0.0, 0.0, 1.0, 5.0), TargetEstimate.invalid(0.0), NO_MEAS)
    assert cmd.heading_rate_rad_s == 0.0 and pl.status.mode == "acquire"


# --- the geometry: the path beside the target ----------------------------------------

def _ideal(profile: VehicleProfile, side: str, duration_s: float, target_speed_frac: float,
           start_bearing_deg: float = 225.0, set_side_at: tuple[float, str] | None = None,
           start_range_m: float | None = None, start_heading_deg: float = 0.0):
    """A perfect estimate and the exact kinematics (eq. 4 with the planner's u): the
    target straight north at target_speed_frac v; the UAV starts at the band's centre
    (or start_range_m) on start_bearing_deg, heading start_heading_deg. Returns
    (planner, ranges, views)."""
    from planner.models import step_uav
    pl = SideVfPlanner(profile, side=side)
    d = profile.band_centre_m if start_range_m is None else start_range_m
    b = math.radians(start_bearing_deg)
    uav = UavState(0.0, d * math.sin(b), d * math.cos(b), math.radians(start_heading_deg),
                   profile.cruise_speed_m_s)
    vt = target_speed_frac * profile.cruise_speed_m_s
    dt = 0.05
    rng, view = [], []
    for k in range(int(round(duration_s / dt))):
        t = k * dt
        if set_side_at is not None and abs(t - set_side_at[0]) < 0.5 * dt:
            pl.set_side(set_side_at[1])
        tn = vt * t
        cmd = pl.step(uav, _est(t, 0.0, tn, 0.0, vt), NO_MEAS)
        assert abs(cmd.heading_rate_rad_s) <= profile.u_max_rad_s
        uav = step_uav(uav, profile, cmd.heading_rate_rad_s, cmd.speed_m_s, dt)
        rng.append(math.hypot(uav.east_m, uav.north_m - vt * (t + dt)))
        view.append(math.degrees(math.atan2(uav.east_m, uav.north_m - vt * (t + dt))) % 360)
    return pl, np.array(rng), np.array(view)


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
@pytest.mark.parametrize("frac", [0.0, 0.3, 0.6])
def test_ideal_loop_keeps_band_and_side(profile: VehicleProfile, frac: float) -> None:
    """With a perfect estimate the UAV stays in the band and on the side it started on
    (auto: 225°), within the sector the band allows."""
    dur = 300.0 if profile is FIXEDWING else 120.0
    pl, rng, view = _ideal(profile, "auto", dur, frac)
    tail = slice(len(rng) // 3, None)
    dev = np.array([angle_diff_deg(v, 225.0) for v in view[tail]])
    case = (profile.name, frac, pl.family, rng[tail].min(), rng[tail].max(), dev.min(),
            dev.max())
    assert profile.d_min_m <= rng[tail].min() and rng[tail].max() <= profile.d_max_m, case
    assert np.all(np.abs(dev) <= 50.0), case
    assert pl.status.circles_planned == 1, case


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
def test_set_side_in_flight_moves_round_the_shorter_way(profile: VehicleProfile) -> None:
    """A new world side set in flight, 100° clockwise of the current one: the centre moves
    round clockwise (the shorter way), the band holds, the UAV ends in the new sector."""
    dur = 600.0 if profile is FIXEDWING else 200.0
    t_set = 100.0 if profile is FIXEDWING else 40.0
    pl, rng, view = _ideal(profile, "az:225", dur, 0.2, set_side_at=(t_set, "az:325"))
    k = int(t_set / 0.05)
    sig = np.unwrap(np.radians(view[k:]))
    case = (profile.name, rng.min(), rng.max(), math.degrees(sig[-1] - sig[0]))
    assert profile.d_min_m <= rng[k:].min() and rng[k:].max() <= profile.d_max_m, case
    # clockwise: the view azimuth rises from 225° to about 325°, not down through 125°
    assert 50.0 < math.degrees(sig[-1] - sig[0]) < 150.0, case
    assert abs(angle_diff_deg(view[-1], 325.0)) < 40.0, case
    assert pl.status.circles_planned == 2 and pl.status.transfers_flown == 1, case


def test_around_orbits_the_target() -> None:
    pl, rng, view = _ideal(MULTICOPTER, "around", 120.0, 0.0)
    turned = np.degrees(np.abs(np.unwrap(np.radians(view))[-1] - math.radians(view[0])))
    assert turned > 360.0, turned
    assert MULTICOPTER.d_min_m <= rng[600:].min() and rng[600:].max() <= MULTICOPTER.d_max_m


# --- closed loop: the project's simulation (noisy, delayed sensor, estimator) ----------

#: The one shortened case whose view leaves the sector: in this noise realization the
#: fixed wing's first seconds (the estimate's velocity still settling) end at the band's
#: inner edge, the guard turns it away round the target and the centre follows it back
#: (README, "Beyond seeds 0-2": the transients between paths).
_KNOWN_VIEW_SHORTFALL = {("fixedwing", "random")}


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_closed_loop_band_and_side(profile: VehicleProfile, scenario: str) -> None:
    m = simulate(SideVfPlanner, profile, scenario)
    case = (f"{profile.name}/{scenario}: band {m['rd_in_band_frac']:.4f} "
            f"({m['rd_min_m']:.0f}-{m['rd_max_m']:.0f} m), view spread "
            f"{m['view_spread_deg']:.0f}°, u max {m['heading_rate_max_deg_s']:.1f}°/s")
    assert m["rd_in_band_frac"] >= 0.999, case
    assert m["heading_rate_max_deg_s"] <= math.degrees(profile.u_max_rad_s) + 1e-9, case
    if (profile.name, scenario) in _KNOWN_VIEW_SHORTFALL:
        assert m["view_spread_deg"] > 100.0, "fixed: drop it from _KNOWN_VIEW_SHORTFALL"
        pytest.xfail(f"known shortfall: {case}")
    assert m["view_spread_deg"] <= 100.0, case


def _run(profile: VehicleProfile, scenario: str, seed: int, side: str,
         duration_s: float | None = None) -> dict:
    track = make_scenario(scenario, profile, seed=seed, duration_s=duration_s)
    cfg = SimConfig(profile=profile, duration_s=track.duration_s)
    core = CoreConfig(profile, "side-vf", {"side": side}, dt_s=cfg.dt_s,
                      estimator=cfg.estimator)
    return run_simulation(core, track, cfg, np.random.default_rng(seed)).metrics


@pytest.mark.parametrize("prof_name, scenario, side, want", [
    ("fixedwing", "straight", "w", 270.0), ("fixedwing", "turn", "s", 180.0),
    ("multicopter", "straight", "s", 180.0), ("multicopter", "turn", "w", 270.0),
    ("multicopter", "random", "sw±25", 225.0)])
def test_world_side_centre(prof_name: str, scenario: str, side: str, want: float) -> None:
    """A world side 45° from where the UAV starts (225°), reached by a move round the
    target (the standard durations; the README has the whole grid): the band holds and
    the view's mean is within 15° of the side asked."""
    profile = get_profile(prof_name)
    m = _run(profile, scenario, 0, side)
    case = (profile.name, side, m["rd_in_band_frac"], m["view_mean_deg"],
            m["view_spread_deg"])
    assert m["rd_in_band_frac"] >= 0.999, case
    assert abs(angle_diff_deg(m["view_mean_deg"], want)) <= 15.0, case


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
def test_course_side_behind(profile: VehicleProfile) -> None:
    """Behind a target on a straight course: seen from behind (course-relative mean near
    180°) in a sector under 100°."""
    m = _run(profile, "straight", 0, "behind")
    case = (profile.name, m["rd_in_band_frac"], m["view_course_mean_deg"],
            m["view_course_spread_deg"])
    assert m["rd_in_band_frac"] >= 0.999, case
    assert abs(angle_diff_deg(m["view_course_mean_deg"], 180.0)) <= 15.0, case
    assert m["view_course_spread_deg"] <= 100.0, case


# --- the standard suite (slow): the README's figures ---------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("prof_name", ["fixedwing", "multicopter"])
@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_standard_suite(prof_name: str, scenario: str, seed: int) -> None:
    profile = get_profile(prof_name)
    m = _run(profile, scenario, seed, "auto")
    case = (f"{prof_name}/{scenario} seed {seed}: band {m['rd_in_band_frac']:.4f}, view "
            f"spread {m['view_spread_deg']:.1f}°")
    assert m["rd_in_band_frac"] >= 0.999, case
    assert m["view_spread_deg"] <= 100.0, case
    assert m["heading_rate_max_deg_s"] <= math.degrees(profile.u_max_rad_s) + 1e-9, case


def _fly_in_wind(wind_e: float, wind_n: float, duration_s: float = 300.0,
                 target_speed_frac: float = 0.3):
    """A fixed wing as PX4 flies one: its airspeed along the nose, turned at the
    planner's rate, plus the wind over the ground; the telemetry's heading is the course,
    its speed the ground speed, its yaw the nose. The target straight north."""
    p = FIXEDWING
    pl = SideVfPlanner(p)
    va, d = p.cruise_speed_m_s, p.band_centre_m
    e, n, yaw = -d, 0.0, 0.0
    vt = target_speed_frac * va
    dt, rng = 0.05, []
    for k in range(int(round(duration_s / dt))):
        t = k * dt
        ge, gn = va * math.sin(yaw) + wind_e, va * math.cos(yaw) + wind_n
        uav = UavState(t, e, n, math.atan2(ge, gn), math.hypot(ge, gn), 120.0, yaw)
        cmd = pl.step(uav, _est(t, 0.0, vt * t, 0.0, vt), NO_MEAS)
        yaw += cmd.heading_rate_rad_s * dt
        e, n = e + ge * dt, n + gn * dt
        rng.append(math.hypot(e, n - vt * (t + dt)))
    return pl, np.array(rng)


@pytest.mark.parametrize("wind", [4.0, 8.0, 10.0])
@pytest.mark.parametrize("target_frac", [0.0, 0.3, 0.5])
def test_a_fixed_wing_estimates_the_wind_and_its_guard_flies_in_it(wind: float,
                                                                    target_frac: float) -> None:
    """The ground velocity less the airspeed along the nose: the wind, low-passed; the
    band's guard predicts turns in it (the downwind half of a turn is faster). Without it
    (the guard at the ground speed, as before) a 10 m/s wind with the target at 0.3 v
    left the band for 9 % of the time (max range 609 m). Without a yaw (the pure
    simulation) the estimate stays 0."""
    pl, rng = _fly_in_wind(wind, 0.0, 300.0, target_frac)
    we, wn = pl.wind
    assert abs(we - wind) < 0.5 and abs(wn) < 0.5, pl.wind
    p = FIXEDWING
    settled = rng[int(60 / 0.05):]
    assert np.mean((settled >= p.d_min_m) & (settled <= p.d_max_m)) >= 0.99
    calm = SideVfPlanner(p)
    calm.step(UavState(0.0, -400.0, 0.0, 0.0, p.cruise_speed_m_s), _est(0.0, 0, 0, 0, 0), NO_MEAS)
    calm.step(UavState(0.05, -400.0, 0.9, 0.0, p.cruise_speed_m_s), _est(0.05, 0, 0, 0, 0),
              NO_MEAS)
    assert calm.wind == (0.0, 0.0)


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
@pytest.mark.parametrize("rho", [0.2, 0.4, 0.7])
@pytest.mark.parametrize("beta_deg", [-60.0, -30.0, 45.0, 80.0])
def test_a_mirrored_path_is_fitted_as_the_mirror_image(profile: VehicleProfile, rho: float,
                                                       beta_deg: float) -> None:
    """A mirrored path (a loop flown the other way round) about a line of sight at -β is
    the mirror image of the path as generated about β: the same family and scale, the
    opposite tilt. The table's support functions are not mirror-symmetric (a loop at
    ρ > 0 leans), so a fit that forgets the mirror sizes the wrong shape."""
    beta = math.radians(beta_deg)
    a, b = SideVfPlanner(profile), SideVfPlanner(profile)
    a.mirror, b.mirror = 1, -1
    a._choose_shape(rho, beta, profile.cruise_speed_m_s, 0.0)
    b._choose_shape(rho, -beta, profile.cruise_speed_m_s, 0.0)
    assert b.family == a.family
    assert b.tilt_rad == pytest.approx(-a.tilt_rad, abs=1e-12)
    assert b._scale_target == pytest.approx(a._scale_target, rel=1e-12)


def test_the_table_paths_are_not_mirror_symmetric() -> None:
    """What the test above guards against: h(φ) ≠ h(-φ) for the loop at ρ > 0."""
    from planner.relative_paths import LOOP, shape_table
    h = shape_table().support_at(LOOP, 0.4)
    assert np.max(np.abs(h - np.roll(h[::-1], 1))) > 0.3


# --- the multicopter's speed barrier on the band -----------------------------------------

def _barrier(pl: SideVfPlanner, r: float, psi_deg: float, closing: float = 0.0,
             pos_var: float = 0.0) -> float:
    """The barrier's speed (5 m/s asked) for a UAV due north of the target at range r,
    heading ψ, the target moving north (towards the UAV) at `closing` m/s."""
    return pl._barrier_speed(5.0, math.radians(psi_deg), 0.0, r, r, 0.0, closing, pos_var)


def test_the_barrier_is_a_multicopters_only() -> None:
    assert SideVfPlanner(MULTICOPTER).barrier and not SideVfPlanner(FIXEDWING).barrier
    assert not SideVfPlanner(MULTICOPTER, barrier=False).barrier
    with pytest.raises(ConfigError):
        SideVfPlanner(MULTICOPTER, barrier="yes")


def test_the_barrier_slows_a_uav_flying_out_near_the_outer_edge() -> None:
    pl = SideVfPlanner(MULTICOPTER)
    m = pl.barrier_margin_m                                  # 0.15 of 15 m
    assert m == pytest.approx(2.25)
    # far from the edges, or flying along the edge: the speed asked
    assert _barrier(pl, 30.0, 0.0) == 5.0
    assert _barrier(pl, 44.0, 90.0) == 5.0
    # flying straight out 3 m inside the margin: ṙ = v ≤ α h = 1/s × 3 m
    assert _barrier(pl, 45.0 - m - 3.0, 0.0) == pytest.approx(3.0)
    # at 60° from the line of sight, v cos 60° ≤ α h
    assert _barrier(pl, 45.0 - m - 1.0, 60.0) == pytest.approx(2.0)
    # a target coming towards the UAV lets it fly out faster by its radial speed
    assert _barrier(pl, 45.0 - m - 1.0, 0.0, closing=1.0) == pytest.approx(2.0)
    # and one moving away makes it slower
    assert _barrier(pl, 45.0 - m - 3.0, 0.0, closing=-1.0) == pytest.approx(2.0)
    # never below 0.3 v (the heading is the course: a stopped UAV cannot turn)
    assert _barrier(pl, 45.0, 0.0) == pytest.approx(1.5)
    # the estimate's uncertainty widens the margin by 2 σ, to 3 m_b at most
    assert _barrier(pl, 45.0 - m - 3.0, 0.0, pos_var=0.25) == pytest.approx(2.0)
    # (σ = 10 m: the margin is 3 m_b = 6.75 m, so 2.5 m of room are left here)
    assert _barrier(pl, 45.0 - m - 7.0, 0.0, pos_var=100.0) == pytest.approx(2.5)


def test_the_barrier_slows_a_uav_flying_in_unless_the_target_closes_fast() -> None:
    pl = SideVfPlanner(MULTICOPTER)
    m = pl.barrier_margin_m
    # flying straight in 2 m outside the inner margin: v ≤ α h = 2 m/s
    assert _barrier(pl, 15.0 + m + 2.0, 180.0) == pytest.approx(2.0)
    # a target moving away lets it fly in faster
    assert _barrier(pl, 15.0 + m + 0.5, 180.0, closing=-2.0) == pytest.approx(2.5)
    # a target closing at 3 m/s: no speed keeps the range, and a slow UAV would turn
    # away slowly: the speed asked (the path and the guard turn it)
    assert _barrier(pl, 15.0 + m + 2.0, 180.0, closing=3.0) == 5.0
    assert pl.barrier_steps == 2


def test_a_multicopter_entering_anywhere_well_inside_the_band_stays_in_it() -> None:
    """Started 7-8 m or more inside the band's edges (22-38 m), at any bearing, heading at
    the target, away from it or across, the target at rest or walking: the entry onto the
    first path (its point chosen with the turn onto it predicted), the guard near the
    edges and the speed barrier keep the range in the band. Without them (the parent of
    the barrier's commit) 3 of these 144 starts left it (7 of 960 on a finer grid), all
    turned away from a walking target, out to 46.1 m."""
    p = MULTICOPTER
    bad = []
    for r0 in (22.0, 30.0, 38.0):
        for brg in range(0, 360, 60):
            for off in (0.0, 90.0, -90.0, 180.0):
                for frac in (0.0, 0.3):                     # at rest, walking at 1.5 m/s
                    # heading `off` from straight at the target
                    _, rng, _ = _ideal(p, "auto", 30.0, frac, brg, start_range_m=r0,
                                       start_heading_deg=brg + 180.0 + off)
                    if rng.min() < p.d_min_m or rng.max() > p.d_max_m:
                        bad.append((r0, brg, off, frac, round(rng.min(), 1),
                                    round(rng.max(), 1)))
    assert not bad, bad
