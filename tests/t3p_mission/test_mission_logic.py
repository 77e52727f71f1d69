"""The mission without sockets: its pure decisions (mission.decide), the state machine's
table, the simulated scene, and whole flights of the orchestration (mission.runner) on
the fake link that ships with the library, on virtual time, with the real control core.
The flights through MAVSDK are in tests/integration."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planner.api import Measurement
from planner.control import ControlCore, Setpoint, Steer
from planner.geometry import range_bearing_xy
from planner.models import MULTICOPTER, UavState
from planner.scenarios import make_scenario
from t3p_mission.clock import SimClock, VirtualClock
from t3p_mission.config import ConfigError, config_from_dict
from t3p_mission.link.errors import LinkError
from t3p_mission.link.fake import FakeLink, make_telemetry
from t3p_mission.link.types import EventKind, FlightMode, LinkState, OffboardState
from t3p_mission.mission.decide import (FinishAction, Rules, Watch, envelope_breach,
                                        flight_check, hands_off_reason, vehicle_check)
from t3p_mission.mission.flight import intrinsics_of, make_observer
from t3p_mission.mission.runner import Mission
from t3p_mission.mission.scene import SceneCamera, SimScene
from t3p_mission.mission.states import ALLOWED, MissionState, StateMachine
from vision.camera import CameraMount
from vision.pose import VehiclePose
from vision.synthetic import SyntheticRenderer
from vision.types import Frame, NoFrame

S = MissionState


# --- state machine -----------------------------------------------------------------------

@pytest.mark.parametrize("old", list(S))
def test_state_table_allows_only_listed_transitions(old: MissionState) -> None:
    for new in S:
        sm = StateMachine()
        sm.state = old
        seen = []
        sm.listeners.append(seen.append)
        if new is old:
            assert sm.go(1.0, new, "same") is None
        elif new in ALLOWED[old]:
            tr = sm.go(2.5, new, "why")
            assert sm.state is new and tr is not None and seen == [tr], (old, new)
            assert (tr.t_s, tr.old, tr.new, tr.reason) == (2.5, old, new, "why")
            assert sm.time_in_state(4.0) == pytest.approx(1.5)
        else:
            with pytest.raises(RuntimeError, match="not allowed"):
                sm.go(2.5, new, "bad")
            assert sm.state is old and seen == [], (old, new)


def test_every_state_reaches_done() -> None:
    # from every state there is a path to DONE: no state traps the app
    for start in S:
        seen, todo = {start}, [start]
        while todo:
            for nxt in ALLOWED[todo.pop()]:
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        assert S.DONE in seen, start


# --- scene -------------------------------------------------------------------------------

def test_scene_target_stands_then_follows_the_turned_track() -> None:
    track = make_scenario("straight", MULTICOPTER, duration_s=100.0)
    sc = SimScene(track, start_east_m=5.0, start_north_m=30.0, heading_rad=math.pi / 2)
    a = sc.target_at(10.0)
    assert (a.east_m, a.north_m, a.speed_m_s) == (5.0, 30.0, 0.0)
    sc.start_motion(10.0)
    sc.start_motion(50.0)                     # only the first start counts
    b = sc.target_at(30.0)
    want = track.state_at(20.0)
    # the track heads north (heading 0); turned by 90° it heads east from the start
    assert b.east_m == pytest.approx(5.0 + want.north_m, abs=1e-9)
    assert b.north_m == pytest.approx(30.0 - want.east_m, abs=1e-9)
    assert b.heading_rad == pytest.approx(math.pi / 2 + want.heading_rad)
    assert b.speed_m_s == pytest.approx(want.speed_m_s) and b.speed_m_s > 1.0


def _camera(hidden: bool, clock=None, **camera_kw):
    cfg = config_from_dict({})
    intr = intrinsics_of(cfg)
    track = make_scenario("stationary", MULTICOPTER, duration_s=10.0)
    sc = SimScene(track, start_east_m=0.0, start_north_m=30.0)
    sc.hidden = hidden
    pose = VehiclePose(0.0, 0.0, 20.0, 0.0, 0.0, 0.0)
    mount = CameraMount.from_deg(0.0, -math.degrees(math.atan2(20, 30)), 0.0, stabilised=True)
    t = [0.0]

    def pose_source():
        t[0] += 0.05
        return t[0], pose

    cam = SceneCamera(SyntheticRenderer(intr, np.random.default_rng(3), marker_size_m=3.0),
                      sc, pose_source, lambda: mount, clock=clock,
                      **({"fps": 20.0, "triggered": True} | camera_kw))
    return cfg, intr, cam, pose, mount


@pytest.mark.parametrize("hidden", [False, True])
def test_scene_camera_through_the_real_detector(hidden: bool) -> None:
    cfg, intr, cam, pose, mount = _camera(hidden)
    obs = make_observer(cfg, intr)
    cam.open()
    hits = 0
    for _ in range(5):
        f = cam.read()
        assert isinstance(f, Frame)
        o = obs.observe(f, pose, cam.last_snapshot.mount)
        if o.detection.found:
            hits += 1
            m = o.measurement
            assert m.range_m == pytest.approx(30.0, abs=3 * math.sqrt(m.range_var_m2) + 0.3)
            assert abs(m.bearing_rad) < 3 * math.sqrt(m.bearing_var_rad2) + 0.01
            assert (m.uav_east_m, m.uav_north_m) == (0.0, 0.0)     # the pose it was taken from
    assert hits == (0 if hidden else 5)
    cam.close()
    assert isinstance(cam.read(), NoFrame)


def test_triggered_scene_camera_exposes_on_trigger_only() -> None:
    clock = SimClock()
    _, _, cam, _, _ = _camera(False, clock=clock)
    cam.wait_s = 0.3
    cam.open()
    try:
        assert isinstance(cam.read(), NoFrame), "a frame without a trigger"
        cam.trigger()
        f = cam.read()
        assert isinstance(f, Frame) and f.seq == 0
        assert isinstance(cam.read(), NoFrame), "the same frame handed over twice"
        cam.trigger()
        assert cam.read().seq == 1
    finally:
        cam.close()


# --- the pure decisions ------------------------------------------------------------------

def _rules(**sections) -> Rules:
    return Rules.of(config_from_dict(sections), duration_s=1000.0)


ENVELOPE_CASES = [
    # (north, east, up, vn, ve, breach substring or "")
    (0, 0, 20, 0, 0, ""),
    (200, 200, 20, 3, 3, ""),                    # 283 m from home, inside 300
    (250, 200, 20, 0, 0, "geofence"),
    (-310, 0, 20, 0, 0, "geofence"),
    (0, 0, 61, 0, 0, "altitude 61.0 m > 60"),
    (0, 0, 4, 0, 0, "altitude 4.0 m < 5"),
    (0, 0, 20, 13, 12.5, "ground speed"),        # 18.03 m/s > 18 (1.5 × 12 m/s)
    (0, 0, 20, 12, 12, ""),                      # 17.0 m/s
]


@pytest.mark.parametrize("n,e,u,vn,ve,want", ENVELOPE_CASES)
def test_envelope(n, e, u, vn, ve, want) -> None:
    env = config_from_dict({}).envelope()
    tel = make_telemetry(north_m=n, east_m=e, up_m=u, vel_north_m_s=vn, vel_east_m_s=ve)
    got = envelope_breach(env, tel)
    assert (want in got) if want else got == "", (n, e, u, vn, ve, got)


def _check(t, state, tel, rules, watch, steer=Steer.TRACK, used=False, time_in_state=0.0,
           stop=None):
    return flight_check(t, state, time_in_state, tel, steer, "", used, stop, "range 30 m",
                        rules, watch)


def test_envelope_breach_returns_after_grace() -> None:
    rules = _rules(safety={"grace_s": 0.5})
    far = make_telemetry(north_m=400.0)
    step = _check(1.0, S.TRACK, far, rules, Watch(0.0))
    assert step.finish is None and step.events == (("envelope", step.events[0][1]),)
    step = _check(1.6, S.TRACK, far, rules, step.watch)
    assert step.finish.action == FinishAction.RETURN and "geofence" in step.finish.reason
    assert step.finish.state == S.FINISH
    # back inside before the grace time: the clock restarts
    step = _check(1.2, S.TRACK, make_telemetry(), rules,
                  _check(1.0, S.TRACK, far, rules, Watch(0.0)).watch)
    assert math.isnan(step.watch.envelope_out_since_s) and step.finish is None


def test_interrupt_and_duration_end_the_flight() -> None:
    rules = _rules(mission={"on_interrupt": "return", "finish": "land"})
    tel = make_telemetry()
    assert _check(1.0, S.TRACK, tel, rules, Watch(0.0), stop="Ctrl-C").finish.action \
        == FinishAction.RETURN
    d = _check(1000.0, S.TRACK, tel, rules, Watch(0.0)).finish
    assert d.action == FinishAction.LAND and d.reason == "duration reached"


def test_lost_target_timing_through_the_real_core() -> None:
    """TRACK -> COAST after lost_after_s, -> LOITER after coast_s (the core decides),
    -> FINISH (return) after lost_timeout_s (the mission decides); the real core and the
    real decisions, period by period."""
    cfg = config_from_dict({"timeouts": {"lost_after_s": 1.0, "coast_s": 3.0,
                                         "lost_timeout_s": 8.0}})
    core = ControlCore(cfg.core_config())
    rules = Rules.of(cfg, 1000.0)
    watch, state, since = Watch(0.0), S.ACQUIRE, 0.0
    seq = []
    for k in range(0, 600):
        t = 0.05 * k
        uav = UavState(t, 0.0, 0.0, 0.0, 0.0, 20.0, 0.0)
        if k < 200:          # seen until t = 10 s
            l, th = range_bearing_xy(0.0, 0.0, 0.0, 30.0)
            m = Measurement(t, l, th, 0.01, 1e-6, uav_east_m=0.0, uav_north_m=0.0)
        else:
            m = Measurement.missing(t, "none")
        out = core.step(t, uav, m)
        step = flight_check(t, state, t - since, make_telemetry(t), out.steer, out.transition,
                            out.measurement_used, None, "range 30 m", rules, watch)
        watch = step.watch
        if step.finish is not None:
            seq.append((round(t, 2), "finish", step.finish.action))
            break
        if step.state is not None:
            state, since = step.state, t
            seq.append((round(t, 2), state.value))
    assert [s[1] for s in seq] == ["track", "coast", "loiter", "finish"], seq
    # the last measurement used at 9.95 s
    assert seq[1][0] == pytest.approx(11.0) and seq[2][0] == pytest.approx(13.0)
    assert seq[3][0] == pytest.approx(18.0) and seq[3][2] == FinishAction.RETURN


@pytest.mark.parametrize("age_s,lands", [(0.0, False), (1.0, False), (1.9, False),
                                          (2.1, True), (30.0, True), (math.inf, True)])
def test_stale_position_in_offboard_lands(age_s: float, lands: bool) -> None:
    """The link keeps the last good position when positions stop (GPS lost) while the
    rest of the telemetry flows: past timeouts.position_stale_s (2 s) the mission stops
    steering from it and lands; before that it flies on."""
    t = 100.0
    tel = make_telemetry(t, position_t_s=t - age_s if math.isfinite(age_s) else math.nan)
    fin = vehicle_check(t, tel, OffboardState.ACTIVE, True, _rules())
    if lands:
        assert fin.action == FinishAction.LAND and fin.reason == "position lost"
        assert fin.state == S.FINISH and "no vehicle position" in fin.why
    else:
        assert fin is None
    # on the ground and in the climb the vehicle flies itself: nothing checked
    assert vehicle_check(t, tel, OffboardState.INACTIVE, False, _rules()) is None


@pytest.mark.parametrize("offboard,action,state", [
    (OffboardState.LEFT_BY_VEHICLE, FinishAction.HANDS_OFF, S.PILOT),
    (OffboardState.LINK_LOST, FinishAction.LINK_LOST, S.LINK_LOST),
    (OffboardState.WATCHDOG_HOLD, FinishAction.HOLD, S.FINISH),
    (OffboardState.INACTIVE, FinishAction.HOLD, S.FINISH)])
def test_leaving_offboard(offboard, action, state) -> None:
    fin = vehicle_check(1.0, make_telemetry(1.0, mode=FlightMode.POSCTL), offboard, True,
                        _rules())
    assert (fin.action, fin.state) == (action, state)


def test_position_stale_must_outlast_a_link_loss() -> None:
    with pytest.raises(ConfigError, match="position_stale_s must be longer"):
        config_from_dict({"timeouts": {"link_loss_s": 2.0, "position_stale_s": 2.0}})


@pytest.mark.parametrize("mode,want", [
    (FlightMode.POSCTL, "pilot took over"), (FlightMode.MANUAL, "pilot took over"),
    (FlightMode.LAND, "the vehicle left offboard for LAND: a failsafe or a ground station"),
    (FlightMode.HOLD, "the vehicle left offboard for HOLD: a failsafe or a ground station")])
def test_hands_off_reason_names_who_took_the_vehicle(mode, want) -> None:
    assert hands_off_reason(mode, "offboard") == want


# --- whole flights on the fake link --------------------------------------------------------

def _flight(link: FakeLink | None = None, duration_s: float = 5.0, **sections):
    cfg = config_from_dict({"timeouts": {"acquire_s": 3.0, "link_restore_s": 1.0},
                            "camera": {"mount": {"gimbal": False}}, **sections})
    clock = link.clock if link is not None else VirtualClock()
    link = link or FakeLink(clock, make_telemetry(mode=FlightMode.HOLD, armed=True,
                                                  offboard_state=OffboardState.INACTIVE))
    m = Mission(cfg, link, clock, ControlCore(cfg.core_config()), duration_s=duration_s)
    return m, link


async def test_a_flight_without_a_target_returns_after_the_acquire_timeout() -> None:
    """Airborne and armed: no takeoff; the core's first step starts offboard; setpoints
    flow at the control rate on virtual time; no target within acquire_s: return."""
    m, link = _flight()
    s = await m.run()
    assert link.calls[:3] == ["wait_healthy", "read_params", "start_offboard"], link.calls
    assert link.calls[-2:] == ["stop_offboard", "return_to_launch"], link.calls
    assert s["end_reason"] == "target never seen" and s["finish_action"] == "return"
    assert all(isinstance(sp, Setpoint) for sp in link.setpoints)
    # 3 s of acquire at 20 Hz, plus the first
    assert 58 <= len(link.setpoints) <= 64, len(link.setpoints)
    assert s["setpoint_rate_hz"] == pytest.approx(20.0, rel=1e-3)
    assert [t["to"] for t in s["transitions"]] == ["preflight", "takeoff", "acquire",
                                                  "finish", "done"]


async def test_a_pilot_switch_in_flight_is_hands_off() -> None:
    link = FakeLink(VirtualClock(), make_telemetry(mode=FlightMode.HOLD,
                                                   offboard_state=OffboardState.INACTIVE))
    m, _ = _flight(link)

    async def pilot():
        await link.clock.sleep(1.0)
        link.set_telemetry(replace(link.latest(), flight_mode=FlightMode.POSCTL))
        link.set_offboard_state(OffboardState.LEFT_BY_VEHICLE)

    import asyncio
    s, _ = await asyncio.gather(m.run(), pilot())
    assert s["end_reason"] == "pilot took over" and s["state"] == "done"
    # no command of any kind after the takeover
    assert link.calls == ["wait_healthy", "read_params", "start_offboard"], link.calls
    assert m.state == S.DONE and any(t["to"] == "pilot" for t in s["transitions"])


async def test_a_flight_ending_with_the_link_lost_does_not_report_a_stale_mode() -> None:
    """Found by the campaign (link_loss_30s): the mission said "vehicle in OFFBOARD" (its
    last telemetry) while the vehicle's failsafe held it in LOITER. With the link lost at
    the end, the mode is reported unknown, and nothing is commanded."""
    import asyncio
    link = FakeLink(VirtualClock(), make_telemetry(mode=FlightMode.HOLD,
                                                   offboard_state=OffboardState.INACTIVE))
    m, _ = _flight(link)

    async def lose():
        await link.clock.sleep(1.0)
        link.set_link_state(LinkState.LOST)
        link.set_offboard_state(OffboardState.LINK_LOST)

    s, _ = await asyncio.gather(m.run(), lose())
    assert s["final_flight_mode"] == "" and s["finish_action"] == "link_lost"
    assert "unknown (link lost; last seen OFFBOARD)" in s["transitions"][-1]["reason"]
    assert link.calls == ["wait_healthy", "read_params", "start_offboard"], link.calls


CLIMBS = [
    # (telemetry (height, mode) in order, the mission's verdict)
    ([(0.0, "POSCTL"), (1.0, "TAKEOFF"), (5.0, "TAKEOFF"), (6.0, "POSCTL"), (6.0, "POSCTL")],
     "pilot"),
    # near the top: the old wait took POSCTL above 18.5 m for a finished takeoff
    ([(1.0, "TAKEOFF"), (18.0, "TAKEOFF"), (19.0, "POSCTL")], "pilot"),
    ([(1.0, "TAKEOFF"), (8.0, "TAKEOFF"), (8.0, "LAND")], "pilot"),          # a failsafe
    # found by the fault campaign (gps_loss in the climb): PX4's land without a position
    # reads as DESCEND; the wait did not know it and ran out its 90 s
    ([(1.0, "TAKEOFF"), (4.0, "TAKEOFF"), (4.0, "DESCEND")], "pilot"),
    ([(1.0, "TAKEOFF"), (4.0, "TAKEOFF"), (4.0, "TERMINATION")], "pilot"),
    # a stale manual mode before the takeoff shows is not a takeover
    ([(0.0, "POSCTL"), (0.5, "TAKEOFF"), (10.0, "TAKEOFF"), (19.6, "HOLD")], "climbed"),
    ([(0.5, "TAKEOFF"), (19.6, "HOLD")], "climbed"),
]


@pytest.mark.parametrize("seq,want", CLIMBS)
async def test_a_pilot_switch_during_the_climb_ends_the_takeoff_hands_off(seq, want) -> None:
    """Found by the campaign (pilot_takeover in the climb): the mission waited out the
    90 s takeoff timeout, then commanded hold over the pilot's POSCTL (or, near the top,
    took the pilot's POSCTL for a finished takeoff and started offboard over the pilot)."""
    link = FakeLink(VirtualClock(), make_telemetry(up_m=0.0, mode=FlightMode.HOLD, armed=False,
                                                   offboard_state=OffboardState.INACTIVE))
    link.climb_script = [make_telemetry(up_m=up, mode=FlightMode[mode],
                                        offboard_state=OffboardState.INACTIVE)
                         for up, mode in seq]
    m, _ = _flight(link, duration_s=0.5)
    s = await m.run()
    assert link.calls[:4] == ["wait_healthy", "read_params", "arm", "takeoff"], link.calls
    if want == "pilot":
        assert s["finish_action"] == "none" and len(link.calls) == 4, link.calls
        assert any(t["to"] == "pilot" for t in s["transitions"])
    else:
        assert link.calls[4] == "start_offboard", link.calls


async def test_a_mission_failing_on_the_ground_disarms_the_vehicle() -> None:
    """Found by the campaign (acks delayed from the start): the arm timed out although the
    vehicle armed; the mission's finish commanded hold and left it armed on the ground."""
    link = FakeLink(VirtualClock(), make_telemetry(up_m=0.0, mode=FlightMode.HOLD, armed=True,
                                                   in_air=False,
                                                   offboard_state=OffboardState.INACTIVE))
    link.fail["arm"] = LinkError("arm failed: TIMEOUT")
    m, _ = _flight(link)
    s = await m.run()
    assert link.calls == ["wait_healthy", "read_params", "arm", "disarm"], link.calls
    assert not link.latest().armed and s["state"] == "done"


async def test_link_events_emitted_at_the_end_reach_the_recording(tmp_path) -> None:
    """Found by the campaign (loop_stall): the watchdog's hold is queued while the loop is
    blocked; the control task saw the hold first and ended the TaskGroup, so the events
    task never recorded it. The mission drains the link's event log at the end."""
    import asyncio

    from t3p_mission.recording import Recorder, read_recording
    link = FakeLink(VirtualClock(), make_telemetry(mode=FlightMode.HOLD,
                                                   offboard_state=OffboardState.INACTIVE))
    link.emit(EventKind.CONNECTED, "before the flight")
    rec = Recorder(tmp_path / "r.mcap")
    cfg = config_from_dict({"camera": {"mount": {"gimbal": False}}})
    m = Mission(cfg, link, link.clock, ControlCore(cfg.core_config()), recorder=rec,
                duration_s=5.0)

    async def watchdog():
        await link.clock.sleep(1.0)
        # the hold and the mode change, with no loop turn for the events task between
        link.set_offboard_state(OffboardState.WATCHDOG_HOLD)
        link.emit(EventKind.WATCHDOG_HOLD, "b", deliver=False)
        link.emit(EventKind.MODE_CHANGED, "HOLD", deliver=False)

    await asyncio.gather(m.run(), watchdog())
    rec.close()
    kinds = [d["kind"] for _, d in read_recording(tmp_path / "r.mcap").channel("event")]
    links = [k for k in kinds if k.startswith("link.")]
    assert links[:1] == ["link.offboard_started"], kinds
    assert "link.watchdog_hold" in links and "link.mode_changed" in links, kinds
    assert "link.connected" not in links            # before the flight: not this flight's
    assert len(links) == len(set(links)), kinds     # each once


async def test_every_setpoint_of_a_flight_replays_exactly(tmp_path) -> None:
    """Acquire, the first setpoint included, and every later period: the recording's
    control channel holds every core step a flight made, and replay repeats them."""
    from t3p_mission.recording import Recorder, read_recording
    from t3p_mission.replay import replay
    cfg = config_from_dict({"timeouts": {"acquire_s": 2.0},
                            "camera": {"mount": {"gimbal": True}}})
    link = FakeLink(VirtualClock(), make_telemetry(mode=FlightMode.HOLD,
                                                   offboard_state=OffboardState.INACTIVE))
    rec = Recorder(tmp_path / "f.mcap")
    rec.record_control_settings(cfg.core_config().to_dict())
    m = Mission(cfg, link, link.clock, ControlCore(cfg.core_config()), recorder=rec,
                duration_s=5.0)
    await m.run()
    rec.close()
    r = read_recording(tmp_path / "f.mcap")
    # every setpoint sent is a recorded step; the last step decided the finish (no
    # target in acquire_s) and its setpoint was not sent
    assert len(r.channel("control")) == len(link.setpoints) + 1
    sent = [msg["output"]["setpoint"] for _, msg in r.channel("control")][:-1]
    assert [sp["vel_east_m_s"] for sp in sent] == [sp.vel_east_m_s for sp in link.setpoints]
    res = replay(r)
    assert res.identical and res.steps == len(link.setpoints) + 1
    # the camera pointing (a gimbal searching) is in it too
    assert all(msg["output"]["camera"] is not None for _, msg in r.channel("control"))


# --- a vehicle that does not fly what it is sent ---------------------------------------

def _follow_run(fixed_wing: bool, obey: bool, seconds: float = 30.0, lag_s: float = 0.5,
                seed: int = 0):
    """Feed FollowCheck a vehicle that follows the commands (with a first-order lag) or
    flies its own loiter; returns (time it fired or None, reason)."""
    from planner.geometry import wrap_pi
    from t3p_mission.mission.decide import FollowCheck
    rng = np.random.default_rng(seed)
    u_max = 0.2 if fixed_wing else 1.0
    fc = FollowCheck(fixed_wing, u_max)
    dt, psi, u_act = 0.05, 0.3, 0.0
    ve = vn = 0.0
    for k in range(int(seconds / dt)):
        t = k * dt
        u_cmd = u_max * math.sin(0.05 * t + seed) * (0.9 if k % 400 < 300 else -0.5)
        vsp = (5.0 * math.sin(0.1 * t), 5.0 * math.cos(0.1 * t))
        if obey:
            u_act += (u_cmd - u_act) * dt / lag_s
            ve += (vsp[0] - ve) * dt / 0.3
            vn += (vsp[1] - vn) * dt / 0.3
        else:
            u_act = 0.225            # PX4's own loiter at NAV_LOITER_RAD, not ours
            ve, vn = 0.0, 0.0        # a multicopter holding its position
        psi = wrap_pi(psi + u_act * dt + rng.normal(0, 0.002))
        why = fc.update(t, psi, u_cmd, vel_sp=vsp, vel=(ve, vn))
        if why:
            return t, why
    return None, ""


@pytest.mark.parametrize("fixed_wing", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_follow_check_never_fires_on_a_following_vehicle(fixed_wing, seed) -> None:
    t, why = _follow_run(fixed_wing, obey=True, seconds=120.0, seed=seed)
    assert t is None, why


@pytest.mark.parametrize("fixed_wing", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_follow_check_fires_on_a_vehicle_that_ignores_the_setpoints(fixed_wing, seed) -> None:
    """A vehicle flying its own loiter while the app commands other turns (or holding
    still while commanded to move): found once a window of disagreement has passed (a
    command that happens to match the loiter for a while delays it, by less than another
    window here)."""
    t, why = _follow_run(fixed_wing, obey=False, seed=seed)
    window = 10.0 if fixed_wing else 5.0
    assert t is not None and t <= 2.0 + 2 * window, (t, why)
    assert ("turn" in why) if fixed_wing else ("velocity" in why), why


@pytest.mark.parametrize("u_cmd,fires", [(0.0, False), (0.05, False), (0.07, True),
                                         (-0.15, True), (0.2, True)])
def test_follow_check_bound_on_a_straight_flying_fixed_wing(u_cmd, fires) -> None:
    """The aircraft flies straight whatever it is commanded: with a constant command the
    check fires exactly a grace time (2 s) and a window (10 s) in, when the mean
    disagreement exceeds 0.3 u_max (0.06 rad/s), and never below it."""
    from t3p_mission.mission.decide import FollowCheck
    fc = FollowCheck(True, 0.2)
    fired = None
    for k in range(600):
        t = 0.05 * k
        if fc.update(t, 0.4, u_cmd) and fired is None:
            fired = t
    if fires:
        assert fired == pytest.approx(12.0, abs=0.06), fired
    else:
        assert fired is None, fired


def _loiter_entry_run(obey: bool, step_deg: float = 57.0) -> tuple[float | None, str]:
    """A fixed wing tracking (ψ_c integrated from u, on a 0.5 rad leash), then the core's
    loiter: ψ_c set to the circle's tangent, a step of 57° (as the fault campaign's
    camera dropout showed), then turning with the circle; then tracking again. The
    aircraft turns toward ψ_c at up to u_max (`obey`), or flies straight."""
    from planner.geometry import wrap_pi
    from t3p_mission.mission.decide import FollowCheck
    fc = FollowCheck(True, 0.2)
    dt, psi, hc = 0.05, 1.2, 1.2
    for k in range(int(60.0 / dt)):
        t = k * dt
        loiter = 20.0 <= t < 40.0
        if loiter:
            u = -0.045
            hc = wrap_pi(hc + math.radians(step_deg)) if k == int(20.0 / dt) else \
                wrap_pi(hc + u * dt)
        else:
            u = -0.19 if t < 20.0 else 0.1
            hc = wrap_pi(hc + u * dt)
            err = wrap_pi(hc - psi)
            if abs(err) > 0.5:
                hc = wrap_pi(psi + math.copysign(0.5, err))
        why = fc.update(t, psi, u, heading_cmd_rad=hc, heading_is_set=loiter)
        if why:
            return t, why
        if obey:    # turn toward ψ_c, the roll response about 0.5 s
            psi = wrap_pi(psi + max(-0.2, min(0.2, wrap_pi(hc - psi) / 0.5)) * dt)
    return None, ""


def test_follow_check_restarts_at_a_step_of_the_commanded_heading() -> None:
    """Found by the fault campaign (camera_dropout on the fixed wing): entering the
    core's loiter stepped ψ_c by 57°; the check counted only Σ u·dt, so the aircraft
    turning to the new heading looked like one that turns on its own, and was held."""
    t, why = _loiter_entry_run(obey=True)
    assert t is None, why
    # a loiter entered 105-120° off (the fault campaign, a fixed wing on a lossy radio:
    # 9 s to turn to it, where the grace was 2 s): the grace covers the turn
    for step in (105.0, 120.0, -150.0):
        t, why = _loiter_entry_run(obey=True, step_deg=step)
        assert t is None, (step, why)
    # an aircraft that ignores every setpoint is still caught, in the loiter too
    t, why = _loiter_entry_run(obey=False)
    assert t is not None and "turn" in why, (t, why)


async def test_a_fixed_wing_that_does_not_turn_is_put_in_hold() -> None:
    """The fake vehicle flies north for ever whatever it is sent: the mission holds,
    and says why, a grace time and a window after offboard starts."""
    link = FakeLink(VirtualClock(), make_telemetry(up_m=120.0, vel_north_m_s=18.0,
                                                   mode=FlightMode.HOLD,
                                                   offboard_state=OffboardState.INACTIVE))
    m, _ = _flight(link, duration_s=120.0, vehicle={"profile": "fixedwing"},
                   timeouts={"acquire_s": 100.0})
    s = await m.run()
    assert s["end_reason"] == "the vehicle does not follow the setpoints", s["end_reason"]
    assert link.calls[-1] == "stop_offboard"            # PX4 holds when offboard stops
    t_off = next(t["t_s"] for t in s["transitions"] if t["to"] == "acquire")
    t_end = next(t["t_s"] for t in s["transitions"] if t["to"] == "finish")
    assert 12.0 <= t_end - t_off <= 12.2, (t_off, t_end)


# --- preflight: the vehicle's parameters, read before anything is commanded -------------

_PX4_DEFAULTS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "COM_RC_IN_MODE": 3,
                 "COM_RCL_EXCEPT": 0, "NAV_DLL_ACT": 0, "GF_ACTION": 2, "GF_MAX_HOR_DIST": 0.0,
                 "GF_MAX_VER_DIST": 0.0, "MNT_MODE_IN": -1, "MNT_MODE_OUT": 0,
                 "MPC_XY_VEL_MAX": 12.0, "FW_AIRSPD_TRIM": 15.0, "FW_R_LIM": 50.0}


async def test_preflight_warns_on_px4_defaults_and_flies() -> None:
    """PX4's default COM_OBL_RC_ACT (Position mode on an offboard loss) is a warning: the
    flight goes on, and the summary carries the table."""
    m, link = _flight()
    link.params = dict(_PX4_DEFAULTS)
    phases: list[str] = []
    m.on_phase = phases.append
    s = await m.run()
    assert "start_offboard" in link.calls
    assert "COM_OBL_RC_ACT" in s["preflight"]["warnings"] and not s["preflight"]["refused"]
    table = next(p for p in phases if p.startswith("preflight:"))
    assert "COM_OBL_RC_ACT" in table and "warning" in table and "Position mode" in table


@pytest.mark.parametrize("accepted", [False, True])
async def test_a_refused_parameter_stops_the_flight_before_any_command(accepted) -> None:
    """COM_OBL_RC_ACT = 6 (terminate on an offboard loss) is refused: no arm, no takeoff,
    no offboard, one reason that names it; accepted by name in the configuration, the
    flight goes on."""
    link = FakeLink(VirtualClock(), make_telemetry(up_m=0.0, mode=FlightMode.HOLD, armed=False,
                                                   offboard_state=OffboardState.INACTIVE))
    link.params = dict(_PX4_DEFAULTS, COM_OBL_RC_ACT=6)
    sections = {"safety": {"preflight_accept": ["COM_OBL_RC_ACT"]}} if accepted else {}
    m, _ = _flight(link, duration_s=0.5, **sections)
    link.climb_script = [make_telemetry(up_m=20.0, mode=FlightMode.HOLD,
                                        offboard_state=OffboardState.INACTIVE)]
    s = await m.run()
    if accepted:
        assert "arm" in link.calls and s["preflight"]["refused"] == []
        assert next(c for c in s["preflight"]["checks"]
                    if c["name"] == "COM_OBL_RC_ACT")["verdict"] == "accepted"
    else:
        assert link.calls == ["wait_healthy", "read_params"], link.calls
        assert s["preflight"]["refused"] == ["COM_OBL_RC_ACT"]
        assert s["end_reason"].startswith("preflight refused COM_OBL_RC_ACT = 6")
        assert s["finish_action"] == "none" and s["error"]


async def test_a_failsafe_position_mode_is_not_a_pilot() -> None:
    """PX4's offboard-loss failsafe reports POSCTL, with HEARTBEAT system_status
    CRITICAL: the mission says a failsafe took the vehicle, and sends nothing."""
    import asyncio
    link = FakeLink(VirtualClock(), make_telemetry(mode=FlightMode.HOLD,
                                                   offboard_state=OffboardState.INACTIVE))
    m, _ = _flight(link)

    async def failsafe():
        await link.clock.sleep(1.0)
        link.set_telemetry(replace(link.latest(), flight_mode=FlightMode.POSCTL, failsafe=True))
        link.set_offboard_state(OffboardState.LEFT_BY_VEHICLE)

    s, _ = await asyncio.gather(m.run(), failsafe())
    assert s["end_reason"] == "a failsafe took the vehicle out of offboard (POSCTL)"
    assert link.calls == ["wait_healthy", "read_params", "start_offboard"], link.calls


@pytest.mark.parametrize("falls_back", [True, False])
async def test_a_vehicle_back_in_offboard_after_its_failsafe_is_not_left_there(
        falls_back: bool) -> None:
    """Found by the campaign (link_loss_1s): PX4's offboard-loss fallback clears when a
    setpoint arrives again, so one MAVSDK re-sent before the link silenced it pulls the
    vehicle back into OFFBOARD with the mission hands off. The mission waits for it to
    fall back again (COM_OF_LOSS_T after the last setpoint), sending nothing; a vehicle
    that stays in OFFBOARD is nobody's, and is held."""
    import asyncio
    link = FakeLink(VirtualClock(), make_telemetry(mode=FlightMode.HOLD,
                                                   offboard_state=OffboardState.INACTIVE))
    m, _ = _flight(link)

    async def failsafe_then_back():
        await link.clock.sleep(1.0)
        link.set_telemetry(replace(link.latest(), flight_mode=FlightMode.POSCTL, failsafe=True))
        link.set_offboard_state(OffboardState.LEFT_BY_VEHICLE)
        await link.clock.sleep(0.3)
        link.set_telemetry(replace(link.latest(), flight_mode=FlightMode.OFFBOARD,
                                   failsafe=False))
        if falls_back:
            await link.clock.sleep(1.0)
            link.set_telemetry(replace(link.latest(), flight_mode=FlightMode.POSCTL,
                                       failsafe=True))

    s, _ = await asyncio.gather(m.run(), failsafe_then_back())
    assert s["end_reason"] == "a failsafe took the vehicle out of offboard (POSCTL)"
    if falls_back:
        assert link.calls == ["wait_healthy", "read_params", "start_offboard"], link.calls
        assert s["final_flight_mode"] == "POSCTL"
    else:
        assert link.calls == ["wait_healthy", "read_params", "start_offboard", "hold"], \
            link.calls
        assert s["final_flight_mode"] == "HOLD"


async def test_a_second_vehicle_with_the_same_id_refuses_the_flight() -> None:
    """Issue 17: two vehicles with one system id, seen before take-off (the link's
    DUPLICATE_SYSTEM): nothing is commanded, and the summary says why."""
    link = FakeLink(VirtualClock(), make_telemetry(up_m=0.0, mode=FlightMode.HOLD, armed=False,
                                                   offboard_state=OffboardState.INACTIVE))
    link.params = dict(_PX4_DEFAULTS)
    m, _ = _flight(link, duration_s=0.5)
    link.emit(EventKind.DUPLICATE_SYSTEM, "system id 1 also sends from 127.0.0.1:2")
    s = await m.run()
    assert link.calls == ["wait_healthy", "read_params"], link.calls
    assert s["refused"] and s["finish_action"] == "none"
    assert s["end_reason"] == ("two vehicles with one system id: system id 1 also sends "
                               "from 127.0.0.1:2")
    assert s["duplicate_system"] == "system id 1 also sends from 127.0.0.1:2"


async def test_a_second_vehicle_with_the_same_id_in_flight_holds() -> None:
    import asyncio
    link = FakeLink(VirtualClock(), make_telemetry(mode=FlightMode.HOLD,
                                                   offboard_state=OffboardState.INACTIVE))
    m, _ = _flight(link, duration_s=4.0, timeouts={"acquire_s": 100.0})

    async def second():
        await link.clock.sleep(2.0)
        link.emit(EventKind.DUPLICATE_SYSTEM, "system id 1 also sends from 127.0.0.1:2")

    s, _ = await asyncio.gather(m.run(), second())
    assert s["end_reason"].startswith("two vehicles with one system id"), s["end_reason"]
    assert s["finish_action"] == "hold" and not s["refused"]
    assert link.calls[-1] == "stop_offboard"            # PX4 holds when offboard stops
    t_end = next(t["t_s"] for t in s["transitions"] if t["to"] == "finish")
    assert t_end < 2.1 + 1.0, s["transitions"]


PARAM_CHANGES = [
    # (parameter, new value, profile, what the mission does)
    ("COM_OBL_RC_ACT", 5, "multicopter", "fly"),        # Hold: recovers by itself
    ("COM_OBL_RC_ACT", 6, "multicopter", "hold"),       # Terminate on a dropout
    ("COM_OF_LOSS_T", 10.0, "multicopter", "hold"),     # flies its last setpoint 10 s
    ("MPC_XY_VEL_MAX", 3.0, "multicopter", "hold"),     # below the cruise speed
    ("MPC_XY_VEL_MAX", 3.0, "fixedwing", "fly"),        # not used by a fixed wing
    ("FW_AIRSPD_TRIM", 24.0, "fixedwing", "hold"),      # 33 % off the planner's speed
    ("NAV_LOITER_RAD", 150.0, "multicopter", "fly"),    # not one preflight judges
]


@pytest.mark.parametrize("name,value,profile,want", PARAM_CHANGES)
async def test_a_parameter_changed_in_flight_is_judged_again(name, value, profile, want) -> None:
    """Found by the fault campaign's design (issue 14): preflight judged the parameters
    once; a ground station that changes one in flight (COM_OBL_RC_ACT to Terminate)
    made the next link dropout a crash, and the mission never knew. PX4 sends a changed
    value out; the link reports it; the mission judges it again: a refused value ends
    the flight holding, naming it; any other flies on, and the mission says so."""
    import asyncio
    fw = profile == "fixedwing"
    link = FakeLink(VirtualClock(), make_telemetry(
        mode=FlightMode.HOLD, offboard_state=OffboardState.INACTIVE,
        **({"up_m": 120.0, "vel_north_m_s": 18.0} if fw else {})))
    m, _ = _flight(link, duration_s=4.0, vehicle={"profile": profile},
                   timeouts={"acquire_s": 100.0})
    link.params = dict(_PX4_DEFAULTS, **({"FW_AIRSPD_TRIM": 18.0} if fw else {}))

    async def change():
        await link.clock.sleep(2.0)
        link.emit(EventKind.PARAM_CHANGED, f"{name} = {value:g}", param=(name, float(value)))

    recorder_events = []
    m._event = lambda kind, msg, **kw: recorder_events.append((kind, msg))  # noqa: SLF001
    s, _ = await asyncio.gather(m.run(), change())
    said = [msg for kind, msg in recorder_events if kind == "param"]
    assert len(said) == 1 and name in said[0], recorder_events
    if want == "hold":
        assert s["end_reason"].startswith(f"parameter changed in flight: {name}"), s
        assert s["finish_action"] == "hold" and said[0].endswith("; hold")
        assert link.calls[-1] == "stop_offboard"        # PX4 holds when offboard stops
        t_end = next(t["t_s"] for t in s["transitions"] if t["to"] == "finish")
        assert t_end < 2.1 + 1.0, s["transitions"]      # at once, well before the 4 s
    else:
        assert s["end_reason"] == "duration reached", s["end_reason"]
        assert said[0].endswith("flying on")


# --- the camera pose the projector uses: measured, never commanded ---------------------

async def test_without_a_gimbal_the_fixed_mount_is_used() -> None:
    """camera.mount.gimbal is on, but the vehicle reports no gimbal: the core still
    computes a pointing, and the projector must not use it: the mount is the
    configuration's, body-fixed (the vehicle's roll and pitch move the camera)."""
    cfg_mount = {"gimbal": True, "pan_deg": 0.0, "tilt_deg": -35.0}
    link = FakeLink(VirtualClock(), make_telemetry(mode=FlightMode.HOLD,
                                                   offboard_state=OffboardState.INACTIVE))
    m, _ = _flight(link, duration_s=2.0, camera={"mount": cfg_mount})
    await m.run()
    assert m.pointing.tilt_rad != pytest.approx(math.radians(-35.0))   # a pointing exists
    mount = m.mount
    assert (mount.pan_rad, mount.tilt_rad) == (0.0, pytest.approx(math.radians(-35.0)))
    assert mount.stabilised is False
    assert link.gimbal_commands == []


async def test_with_a_gimbal_its_measured_attitude_is_used_and_it_is_streamed() -> None:
    link = FakeLink(VirtualClock(), replace(
        make_telemetry(mode=FlightMode.HOLD, offboard_state=OffboardState.INACTIVE),
        gimbal_pitch_deg=-50.0, gimbal_yaw_deg=12.0), gimbals=(1,))
    m, _ = _flight(link, duration_s=2.0, camera={"mount": {"gimbal": True}})
    await m.run()
    mount = m.mount
    assert mount.stabilised is True
    assert math.degrees(mount.tilt_rad) == pytest.approx(-50.0)
    assert math.degrees(mount.pan_rad) == pytest.approx(12.0)
    # the core's pointing streamed every control period once the gimbal was found
    assert len(link.gimbal_commands) > 20 and {g for g, _, _ in link.gimbal_commands} == {1}


# --- the camera pipeline: a capture nobody waits for any more ---------------------------

async def test_a_capture_failing_after_the_pipeline_stopped_is_retrieved() -> None:
    """Found by the fault campaign (a detector raising, then a link loss ending the
    flight): the pipeline task was cancelled while a frame was in the worker thread;
    the detector then raised, and the future's exception was left to the garbage
    collector ("Future exception was never retrieved", an escaped exception)."""
    import asyncio
    import concurrent.futures
    import gc
    import threading
    import time as _time

    from t3p_mission.clock import WallClock
    from t3p_mission.mission.camera import CameraPipeline

    started = threading.Event()

    class Cam:
        def read(self):
            return Frame(0.0, np.zeros((8, 8, 3), np.uint8), "cam", 0)

    class Det:
        def detect(self, frame):
            started.set()
            _time.sleep(0.2)
            raise ValueError("detector got confused (test)")

    class Obs:
        detector = Det()

    loop = asyncio.get_running_loop()
    seen: list[dict] = []
    loop.set_exception_handler(lambda _l, ctx: seen.append(ctx))
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
    try:
        pipe = CameraPipeline(Cam(), Obs(), WallClock(), pose_at=lambda t: None,
                              mount=lambda: None, fps=20.0, frame_timeout_s=1.0,
                              triggered=False)

        async def on_capture(cap):
            return None

        task = asyncio.create_task(pipe.run(pool, on_capture))
        await asyncio.to_thread(started.wait, 2.0)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        del task                           # (its CancelledError holds the frame)
        await asyncio.sleep(0.4)           # the detector raises in the worker meanwhile
        gc.collect()
        await asyncio.sleep(0.05)
    finally:
        pool.shutdown(wait=True)
        loop.set_exception_handler(None)
    assert not seen, [c.get("message") for c in seen]


# --- the camera's timing -------------------------------------------------------------------

def test_triggered_scene_camera_hands_over_at_its_latency() -> None:
    """A frame rendered sooner waits for exposure + latency_s (the schedule's time when the
    trigger gives one), as a real camera's readout and transfer take a steady time."""
    from t3p_mission.clock import WallClock

    clock = WallClock()
    # 0.12 s: well above a 640x480 render here (about 20 ms), within 0.6 of a 4 fps period
    _, _, cam, _, _ = _camera(False, clock=clock, fps=4.0, latency_s=0.12)
    assert cam.latency_s == 0.12
    assert _camera(False, clock=clock, latency_s=0.12)[2].latency_s == pytest.approx(0.03)
    cam.wait_s = 1.0
    cam.open()
    try:
        for scheduled_ago in (0.0, 0.05):
            t0 = clock.now()
            cam.trigger(t0 - scheduled_ago if scheduled_ago else None)
            f = cam.read()
            t1 = clock.now()
            assert isinstance(f, Frame)
            due = t0 - scheduled_ago + 0.12
            assert t1 >= due - 2e-3, (t1 - t0, scheduled_ago)
            assert t1 < due + 0.5, (t1 - t0, scheduled_ago)
    finally:
        cam.close()


async def test_the_first_triggered_frame_continues_the_control_tick() -> None:
    """Exposed the camera's latency and a tenth of a period before the control period it
    should make, so its setpoint does not follow the tick's a few ms later."""
    import concurrent.futures

    from t3p_mission.mission.camera import TRIGGER_LEAD_FRAC, CameraPipeline
    from vision.types import Detection

    clock = SimClock(10.0)
    triggers: list[tuple[float, float]] = []

    class Cam:
        triggered = True
        latency_s = 0.03

        def trigger(self, t_s=None):
            triggers.append((clock.now(), t_s))

        def read(self):
            return Frame(clock.now(), np.zeros((8, 8, 3), np.uint8), "cam", len(triggers))

    class Obs:
        class detector:  # noqa: N801 - the observer's attribute
            @staticmethod
            def detect(frame):
                return Detection.none(frame.t_s, "nothing (test)", "test")

    class Enough(Exception):
        pass

    async def on_capture(cap):
        if len(triggers) >= 3:
            raise Enough

    pipe = CameraPipeline(Cam(), Obs(), clock, pose_at=lambda t: None, mount=lambda: None,
                          fps=20.0, frame_timeout_s=1.0, triggered=True)
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1)
    try:
        with pytest.raises(Enough):
            await pipe.run(pool, on_capture, first_step_s=10.05)
    finally:
        pool.shutdown(wait=True)
    first = 10.05 - 0.03 - TRIGGER_LEAD_FRAC * 0.05
    assert [t for t, _ in triggers] == pytest.approx([first, first + 0.05, first + 0.1])
    assert [s for _, s in triggers] == pytest.approx([first, first + 0.05, first + 0.1])


def test_paced_jitter_counts_only_frame_to_frame_intervals() -> None:
    from t3p_mission.mission.stats import LinkStats

    st = LinkStats()
    # a tick, two frames 50 ms apart, a missed frame (the tick 75 ms later), two frames
    for t, paced in ((0.0, False), (0.03, True), (0.08, True), (0.155, False),
                     (0.18, True), (0.23, True)):
        st.sent(t, None, None, paced=paced)
    f = st.figures()
    assert list(st.paced_intervals_s) == pytest.approx([0.05, 0.05])
    assert f["setpoint_jitter_paced_ms"] == pytest.approx(0.0, abs=1e-9)
    assert f["setpoint_jitter_ms"] > 15.0
    assert f["setpoints_sent"] == 6
