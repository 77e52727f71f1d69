"""Whole missions through the real MAVSDK 4, real UDP and the simulated PX4-like vehicle,
with the synthetic camera rendering the target through the real ArUco detector.

Truth for the checks is sampled here, independently of the mission: the vehicle's true
state (`SimVehicle.true_state()`) and the true target (`SimVehicle.target_state()`).
Wall clock throughout (MAVSDK's timers are wall clock), so each test is a real flight.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from planner.registry import DEFAULT_PLANNER
from t3p_mission.config import MissionConfig, config_from_dict
from t3p_mission.mission.flight import FlightSpec, run_flight
from t3p_mission.mission.runner import Mission
from t3p_mission.mission.states import MissionState
from t3p_mission.recording import read_recording
from t3p_mission.simvehicle import Px4Mode

pytestmark = [pytest.mark.integration]

#: Test heartbeat (Hz): shortens every MAVSDK wait (DESIGN.md section 6).
HEARTBEAT_HZ = 10.0


def test_config(**sections: dict) -> MissionConfig:
    data: dict[str, dict] = {"sim": {"heartbeat_hz": HEARTBEAT_HZ}}
    for k, v in sections.items():
        data.setdefault(k, {}).update(v)
    return config_from_dict(data)


test_config.__test__ = False  # type: ignore[attr-defined]


@dataclass
class Sample:
    t_s: float
    state: MissionState
    range_m: float
    setpoints_received: int
    #: the nose's angle off the line of sight to the target (deg): photography
    nose_off_deg: float = math.nan


@dataclass
class Flight:
    summary: dict
    mission: Mission
    vehicle: Any
    samples: list[Sample] = field(default_factory=list)

    def states(self) -> list[tuple[str, str]]:
        return [(t["from"], t["to"]) for t in self.summary["transitions"]]


async def fly(cfg: MissionConfig, duration_s: float, tmp_path: Path,
              script: Callable[[Mission, Any], Any] | None = None) -> Flight:
    """Fly one mission; sample the truth at 10 Hz; run `script(mission, vehicle)` (a
    coroutine function) alongside for fault injection."""
    ready: asyncio.Future = asyncio.get_running_loop().create_future()
    samples: list[Sample] = []

    def on_ready(m: Mission, v: Any) -> None:
        ready.set_result((m, v))

    flight = asyncio.create_task(run_flight(FlightSpec(
        cfg, duration_s=duration_s, record_path=tmp_path / "flight.mcap", on_ready=on_ready)))
    mission, vehicle = await asyncio.wait_for(asyncio.shield(ready), 10.0)

    async def sampler() -> None:
        while True:
            vt = vehicle.true_state()
            tgt = vehicle.target_state(vt.t_s)
            # (3) l = hypot(dx, dy) from the true vehicle to the true target
            dx, dy = tgt.east_m - vt.east_m, tgt.north_m - vt.north_m
            rng = math.hypot(dx, dy)
            off = math.degrees(math.remainder(math.atan2(dx, dy) - vt.yaw_rad, 2 * math.pi))
            samples.append(Sample(vt.t_s, mission.state, rng, vehicle.setpoints_received, off))
            await asyncio.sleep(0.1)

    side = [asyncio.create_task(sampler())]
    if script is not None:
        side.append(asyncio.create_task(script(mission, vehicle)))
    try:
        summary = await flight
    finally:
        for t in side:
            t.cancel()
        await asyncio.gather(*side, return_exceptions=True)
    return Flight(summary, mission, vehicle, samples)


async def wait_state(mission: Mission, state: MissionState, timeout_s: float) -> None:
    async def poll() -> None:
        while mission.state != state:
            await asyncio.sleep(0.05)
    await asyncio.wait_for(poll(), timeout_s)


def in_band_after_acquisition(samples: list[Sample], d_min: float, d_max: float,
                              t_from: float = -math.inf) -> tuple[float, int]:
    tracked = [s for s in samples if s.t_s >= t_from and s.state in
               (MissionState.TRACK, MissionState.COAST, MissionState.LOITER)]
    first = next((i for i, s in enumerate(tracked) if d_min <= s.range_m <= d_max), None)
    if first is None:
        return 0.0, 0
    rest = tracked[first:]
    return sum(d_min <= s.range_m <= d_max for s in rest) / len(rest), len(rest)


@pytest.mark.slow    # CI flies the same 60 s flight through the CLI: test_foxglove_flight
@pytest.mark.timeout(150)
async def test_60s_flight_moving_target_stays_in_band(tmp_path: Path) -> None:
    # the default planner (side-vf). ctppa (the paper's planner) leaves the band in its
    # first transfer on the simulated multicopter (92-93 % in band over 60 s measured)
    cfg = test_config(sim={"scenario": "straight"})
    assert cfg.planner.name == DEFAULT_PLANNER == "side-vf"
    f = await fly(cfg, 62.0, tmp_path)
    s = f.summary
    frac, n = in_band_after_acquisition(f.samples, 15.0, 45.0)
    tracked_s = n * 0.1
    ranges = [x.range_m for x in f.samples if x.state == MissionState.TRACK]
    print(f"in band {frac:.3f} over {tracked_s:.0f} s, range {min(ranges):.1f}..{max(ranges):.1f} m; "
          f"summary metrics {s['metrics']}; latency {s['latency_ms_median']:.1f}/"
          f"{s['latency_ms_p99']:.1f} ms; setpoints {s['setpoint_rate_hz']:.2f} Hz")
    assert tracked_s >= 55.0, f"tracked only {tracked_s:.0f} s: {f.states()}"
    assert frac >= 0.95, f"in band only {frac:.3f} of the time"
    # the target really moved (a straight walk at 1.5 m/s), and the vehicle followed it
    tgt = f.vehicle.target_state()
    assert math.hypot(tgt.east_m, tgt.north_m - 30.0) > 60.0
    assert ("acquire", "track") in f.states()
    assert ("track", "coast") not in f.states(), "target lost in a clean flight"
    # photography: the multicopter keeps its nose (camera) on the target while circling
    off = sorted(abs(x.nose_off_deg) for x in f.samples if x.state == MissionState.TRACK)
    p90 = off[int(0.9 * (len(off) - 1))]
    print(f"nose off the line of sight: median {off[len(off) // 2]:.1f}°, p90 {p90:.1f}°")
    assert p90 < 15.0, f"camera off the target by {p90:.1f}° (p90)"
    assert s["metrics"]["rd_in_band_frac"] >= 0.95
    assert 19.0 < s["setpoint_rate_hz"] < 21.0
    assert s["final_flight_mode"] == "RETURN_TO_LAUNCH" and s["finish_action"] == "return"
    # the recording holds every control step, replayable
    rec = read_recording(s["recording"])
    assert len(rec.channel("control")) >= 0.95 * 62.0 * 20
    assert rec.control_settings["planner"] == DEFAULT_PLANNER


@pytest.mark.timeout(90)
async def test_target_hidden_5s_coasts_then_reacquires(tmp_path: Path) -> None:
    cfg = test_config(planner={"name": "lgvf"}, timeouts={"coast_s": 3.0, "lost_timeout_s": 20.0})
    marks: dict[str, float] = {}

    async def hide(m: Mission, v: Any) -> None:
        await wait_state(m, MissionState.TRACK, 30.0)
        await asyncio.sleep(5.0)
        marks["hide"] = v.true_state().t_s
        m.scene.hidden = True
        await asyncio.sleep(5.0)
        m.scene.hidden = False
        marks["show"] = v.true_state().t_s

    f = await fly(cfg, 24.0, tmp_path, hide)
    st = f.states()
    print(st, marks)
    assert "show" in marks, "the flight ended before the target came back"
    tr = f.summary["transitions"]
    # the loss the hiding caused (a loaded machine may drop a visible target for a
    # second before: that coast ends back in track, and is not this one)
    i = next(k for k, t in enumerate(tr) if (t["from"], t["to"]) == ("track", "coast")
             and t["t_s"] >= marks["hide"])
    assert st[i + 1] == ("coast", "loiter"), st
    assert st[i + 2] == ("loiter", "track"), st
    t_coast, t_loiter, t_back = tr[i]["t_s"], tr[i + 1]["t_s"], tr[i + 2]["t_s"]
    # lost after lost_after_s (1 s) of no detection, loiter coast_s (3 s) after losing it
    assert 0.8 < t_coast - marks["hide"] < 1.6, (t_coast, marks)
    assert 2.7 < t_loiter - marks["hide"] < 3.8, (t_loiter, marks)
    assert 0.0 < t_back - marks["show"] < 1.0, (t_back, marks)
    # setpoints kept flowing while the target was hidden (coasting, then loitering)
    hidden = [x for x in f.samples if marks["hide"] <= x.t_s <= marks["show"]]
    assert hidden[-1].setpoints_received - hidden[0].setpoints_received > 0.8 * 20 * 5
    # ... and tracking went on in band after re-acquisition
    frac, n = in_band_after_acquisition(f.samples, 15.0, 45.0, t_from=marks["show"] + 1.0)
    assert n > 50 and frac >= 0.9, (frac, n)
    assert f.summary["end_reason"] == "duration reached"


@pytest.mark.timeout(90)
async def test_target_lost_longer_than_timeout_returns_to_launch(tmp_path: Path) -> None:
    cfg = test_config(planner={"name": "lgvf"},
                      timeouts={"coast_s": 2.0, "lost_timeout_s": 5.0})
    marks: dict[str, float] = {}

    async def hide(m: Mission, v: Any) -> None:
        await wait_state(m, MissionState.TRACK, 30.0)
        await asyncio.sleep(3.0)
        marks["hide"] = v.true_state().t_s
        m.scene.hidden = True

    f = await fly(cfg, 60.0, tmp_path, hide)
    st = f.states()
    print(st, f.summary["end_reason"])
    assert st[-2:] == [("loiter", "finish"), ("finish", "done")], st
    assert f.summary["end_reason"] == "target lost" and f.summary["finish_action"] == "return"
    t_finish = f.summary["transitions"][-2]["t_s"]
    assert 4.8 < t_finish - marks["hide"] < 6.0
    assert f.summary["final_flight_mode"] == "RETURN_TO_LAUNCH"
    assert f.vehicle.mode == Px4Mode.RTL


@pytest.mark.timeout(90)
async def test_pilot_mode_change_stops_commanding(tmp_path: Path) -> None:
    cfg = test_config(planner={"name": "lgvf"})
    marks: dict[str, Any] = {}

    async def takeover(m: Mission, v: Any) -> None:
        await wait_state(m, MissionState.TRACK, 30.0)
        await asyncio.sleep(3.0)
        marks["n_hist"] = len(v.mode_history)
        v.pilot_takeover()

    f = await fly(cfg, 60.0, tmp_path, takeover)
    st = f.states()
    print(st, f.summary["end_reason"])
    assert ("track", "pilot") in st and st[-1] == ("pilot", "done")
    assert f.summary["end_reason"] == "pilot took over"
    after = f.vehicle.mode_history[marks["n_hist"]:]
    assert after[0].mode == Px4Mode.POSCTL and after[0].reason == "pilot"
    assert all(m.reason != "command" for m in after), f"the app commanded after the pilot: {after}"
    assert f.vehicle.mode == Px4Mode.POSCTL
    # the mission said so
    rec = read_recording(f.summary["recording"])
    assert any("pilot" in d.get("message", "") for _, d in rec.channel("event")), \
        [d for _, d in rec.channel("event")][-5:]


@pytest.mark.timeout(60)
async def test_stalled_app_is_held_by_the_watchdog_and_ends_holding(tmp_path: Path) -> None:
    """The event loop blocks for 0.8 s mid-track (longer than the 0.5 s setpoint
    watchdog): the link holds the vehicle, and the mission ends in hold, not fighting it."""
    import time

    cfg = test_config(planner={"name": "lgvf"})

    async def stall(m: Mission, v: Any) -> None:
        await wait_state(m, MissionState.TRACK, 30.0)
        await asyncio.sleep(2.0)
        time.sleep(0.8)                       # blocks the whole loop, on purpose

    f = await asyncio.wait_for(fly(cfg, 60.0, tmp_path, stall), 50.0)
    st = f.states()
    print(st, f.summary["end_reason"])
    assert st[-2:] == [("track", "finish"), ("finish", "done")], st
    assert f.summary["end_reason"] == "setpoint watchdog"
    assert f.summary["final_flight_mode"] == "HOLD"
    assert f.vehicle.mode == Px4Mode.LOITER


@pytest.mark.timeout(60)
async def test_link_loss_in_flight_then_restored_returns(tmp_path: Path) -> None:
    """The link drops for 2.5 s mid-track: the mission stops commanding (the vehicle's own
    offboard-loss failsafe holds it), and once the link is back it returns to launch;
    offboard is never resumed."""
    cfg = test_config(planner={"name": "lgvf"}, timeouts={"link_restore_s": 10.0})

    async def drop(m: Mission, v: Any) -> None:
        await wait_state(m, MissionState.TRACK, 30.0)
        await asyncio.sleep(2.0)
        v.drop_link(2.5)

    f = await asyncio.wait_for(fly(cfg, 60.0, tmp_path, drop), 50.0)
    st = f.states()
    print(st, f.summary["end_reason"])
    # with telemetry gone, measurements cannot be matched to a pose either, so the
    # 1.0 s target-lost timer (track -> coast) races the 1.5 s link-loss timer: either
    # flying state may be the one the link loss interrupts
    assert (("track", "link_lost") in st or ("coast", "link_lost") in st) \
        and st[-1] == ("link_lost", "done"), st
    assert f.summary["end_reason"] == "link lost"
    assert f.summary["final_flight_mode"] == "RETURN_TO_LAUNCH"
    assert f.vehicle.mode == Px4Mode.RTL
    reasons = [m.reason for m in f.vehicle.mode_history]
    assert "command" in reasons[-1:], f.vehicle.mode_history[-3:]
