"""The link against the PX4-like vehicle through the real MAVSDK 4 and UDP: what a real
autopilot sends, asks and expects (issue 14) - telemetry rates on a radio link with
loss, position + velocity setpoints, offboard entry with a prestream and retries,
parameters, attitude / gimbal / home telemetry, modes read as PX4 means them,
STATUSTEXT and failsafe events."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from planner.models import FIXEDWING
from t3p_mission.link import (
    EventKind,
    FlightMode,
    OffboardDeniedError,
    OffboardState,
    PositionVelocitySetpoint,
    VelocitySetpoint,
)
from t3p_mission.link.errors import TelemetryRateError
from t3p_mission.link.types import TelemetryRates
from t3p_mission.simvehicle import Faults, Px4Mode
from tests.integration.conftest import land_and_disarm, take_off

pytestmark = [pytest.mark.integration]

SP = VelocitySetpoint(1.0, 0.0, 0.0, 0.0)


def _kinds(link) -> list[EventKind]:
    return [e.kind for e in link.event_log]


@pytest.mark.timeout(60)
async def test_radio_rates_with_loss_get_the_position_rate_the_mission_needs(
        vehicle_factory, link_factory) -> None:
    """PX4's telemetry radio sends LOCAL_POSITION_NED at 1 Hz; with 10 % of the packets
    lost each way that is a position older than 2 s every couple of minutes. The link
    asks for 20 Hz at connect and measures what arrives."""
    vehicle = await vehicle_factory(streams="normal", heartbeat_hz=1.0, loss_fraction=0.1,
                                    loss_seed=3)
    link = await link_factory(vehicle.config.port, timeout_s=10.0)
    await link.wait_healthy(15.0)
    rates = await link.verify_rates()
    print("measured", {k: round(v, 1) for k, v in rates.items()}, link.rate_results)
    assert rates["position_velocity_ned"] > 14.0          # 20 Hz less 10 %
    assert rates["attitude"] > 14.0
    assert vehicle.streams.rate_hz(32) == pytest.approx(20.0)    # what it was asked
    assert link.rate_results["position_velocity_ned"] == "ok"
    # the longest gap between positions over 5 s stays far below the 2 s stale limit
    t0 = time.monotonic()
    last, gap = link.latest().position_t_s, 0.0
    while time.monotonic() - t0 < 5.0:
        await asyncio.sleep(0.02)
        t = link.latest().position_t_s
        if t != last:
            gap, last = max(gap, t - last), t
    assert gap < 0.5, gap
    assert EventKind.TELEMETRY_RATE_LOW not in _kinds(link)


@pytest.mark.timeout(60)
async def test_a_link_that_does_not_ask_cannot_fly_on_pxs_radio_defaults(
        vehicle_factory, link_factory) -> None:
    vehicle = await vehicle_factory(streams="normal", heartbeat_hz=2.0)
    link = await link_factory(vehicle.config.port, timeout_s=10.0, rates=None)
    await link.wait_healthy(15.0)                  # no rate judgement without a request
    link.rates = TelemetryRates(window_s=3.0)
    # PX4's 1 Hz, counted over a 3 s window: 2 to 4 messages (0.7-1.3 Hz) as arrivals
    # fall either side of its edges (the suite measured 0.7 once, loaded)
    with pytest.raises(TelemetryRateError, match=r"LOCAL_POSITION_NED arrives at [01]\.\d Hz") \
            as info:
        await link.verify_rates()
    assert info.value.rates_hz["position_velocity_ned"] == pytest.approx(1.0, abs=0.4)
    # and one that asks too little is told so too
    link2 = await link_factory(vehicle.config.port, timeout_s=10.0,
                               rates=TelemetryRates(position_velocity_ned_hz=2.0))
    with pytest.raises(TelemetryRateError, match="below the 5 Hz"):
        await link2.wait_healthy(15.0)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("with_acc", [False, True])
async def test_position_velocity_setpoints_reach_the_vehicle_as_sent(
        vehicle_and_link, with_acc: bool) -> None:
    vehicle, link = vehicle_and_link
    await take_off(link)
    got = []
    vehicle.setpoint_listener = got.append
    sp = PositionVelocitySetpoint(3.0, -2.0, -6.0, 1.5, -0.5, -0.2, 30.0,
                                  *((0.3, 0.1, 0.0) if with_acc else (None, None, None)))
    await link.start_offboard(sp)
    for _ in range(20):
        await link.send_setpoint(sp)
        await asyncio.sleep(0.05)
    rec = got[-1]
    # MAVSDK: set_position_velocity_ned ignores accelerations and yaw rate,
    # set_position_velocity_acceleration_ned only the yaw rate (offboard_impl.cpp)
    assert rec.type_mask == (0b1000_0000_0000 if with_acc else 0b1001_1100_0000)
    assert rec.pos_ned_m == pytest.approx((3.0, -2.0, -6.0), abs=1e-5)
    assert rec.vel_ned_m_s == pytest.approx((1.5, -0.5, -0.2), abs=1e-5)
    assert math.degrees(rec.yaw_rad) == pytest.approx(30.0, abs=1e-3)
    if with_acc:
        assert rec.acc_ned_m_s2 == pytest.approx((0.3, 0.1, 0.0), abs=1e-5)
        assert rec.kind == "position+velocity+acceleration"
    else:
        assert rec.acc_ned_m_s2 is None and rec.kind == "position+velocity"
    await link.stop_offboard()
    await land_and_disarm(link)


@pytest.mark.slow            # CI time: test_fixedwing_px4 flies path setpoints end to end
@pytest.mark.timeout(90)
async def test_a_px4_fixed_wing_follows_a_circle_of_position_velocity_setpoints(
        vehicle_factory, link_factory) -> None:
    """The setpoint type the fixed wing needs, end to end: an airborne fixed wing (it
    starts loitering) flies a 250 m circle from MAVSDK's set_position_velocity_ned."""
    vehicle = await vehicle_factory(profile=FIXEDWING, fixedwing_offboard="px4",
                                    takeoff_alt_m=100.0, wind_east_m_s=4.0)
    link = await link_factory(vehicle.config.port)
    await link.wait_healthy(5.0)
    tel = link.latest()
    assert tel.armed and tel.in_air and tel.flight_mode == FlightMode.HOLD
    ce, cn, radius, v = 0.0, 300.0, 250.0, FIXEDWING.cruise_speed_m_s

    def setpoint() -> PositionVelocitySetpoint:
        t = link.latest()
        e, n, _u = t.position_hpcs
        angle = math.atan2(e - ce, n - cn)
        sp = PositionVelocitySetpoint.on_circle(ce, cn, radius, angle, v, 100.0)
        # no acceleration: PX4 before PR #27582 feeds its curvature forward the wrong way
        return PositionVelocitySetpoint(sp.north_m, sp.east_m, sp.down_m, sp.vel_north_m_s,
                                        sp.vel_east_m_s, sp.vel_down_m_s, sp.yaw_deg)

    await link.start_offboard(setpoint())
    errs = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60.0:
        await link.send_setpoint(setpoint())
        if time.monotonic() - t0 > 35.0:
            b = vehicle.body
            errs.append(abs(math.hypot(b.north_m - cn, b.east_m - ce) - radius))
        await asyncio.sleep(0.05)
    print(f"cross-track over the last 25 s: max {max(errs):.1f} m")
    assert vehicle.mode == Px4Mode.OFFBOARD
    assert max(errs) < 10.0
    await link.stop_offboard()


@pytest.mark.timeout(60)
async def test_offboard_entry_streams_first_then_retries_a_temporary_rejection(
        vehicle_and_link) -> None:
    vehicle, link = vehicle_and_link
    await take_off(link)
    got = []
    vehicle.setpoint_listener = got.append
    vehicle.reject_offboard(2)
    t0 = time.monotonic()
    await link.start_offboard(SP)
    assert link.offboard_state == OffboardState.ACTIVE
    assert link.offboard_attempts == 3
    entered = next(m for m in vehicle.mode_history if m.mode == Px4Mode.OFFBOARD)
    before = [r for r in got if r.recv_monotonic_s < entered.monotonic_s]
    # PX4 checks for a setpoint within COM_OF_LOSS_T: the link streamed ~1 s first
    assert before[-1].recv_monotonic_s - before[0].recv_monotonic_s > 0.9
    assert entered.monotonic_s - t0 > 1.9       # the prestream plus two 0.5 s retries
    await link.stop_offboard()
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_offboard_denied_after_the_retries_or_at_once_when_denied(
        vehicle_factory, link_factory) -> None:
    vehicle = await vehicle_factory()
    link = await link_factory(vehicle.config.port, offboard_retries=2)
    await link.wait_healthy(5.0)
    await take_off(link)
    vehicle.reject_offboard(100)
    with pytest.raises(OffboardDeniedError, match="TEMPORARILY_REJECTED after 3 attempt"):
        await link.start_offboard(SP)
    assert link.offboard_attempts == 3
    assert link.offboard_state == OffboardState.INACTIVE
    assert any(e.kind == EventKind.STATUS_TEXT and "Offboard is currently not available"
               in e.detail for e in link.event_log)
    vehicle.reject_offboard(0)
    vehicle.set_deny_offboard(True)          # a hard refusal: no retry
    n = link.offboard_attempts
    with pytest.raises(OffboardDeniedError, match="result 2 after 1 attempt"):
        await link.start_offboard(SP)
    assert link.offboard_attempts == n + 1
    assert vehicle.mode == Px4Mode.LOITER


@pytest.mark.timeout(60)
async def test_read_params(vehicle_factory, link_factory) -> None:
    vehicle = await vehicle_factory(params={"COM_OBL_RC_ACT": 5, "GF_MAX_HOR_DIST": 400.0})
    link = await link_factory(vehicle.config.port)
    await link.wait_healthy(5.0)
    names = ["COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RC_IN_MODE", "NAV_LOITER_RAD",
             "GF_MAX_HOR_DIST", "MNT_MODE_IN", "NO_SUCH_PARAM"]
    t0 = time.monotonic()
    got = await link.read_params(names, int_names={"COM_RC_IN_MODE", "MNT_MODE_IN"})
    print(f"read {len(names)} parameters in {time.monotonic() - t0:.1f} s",
          {k: (r.value, r.error) for k, r in got.items()})
    assert got["COM_OF_LOSS_T"].value == pytest.approx(1.0) and not got["COM_OF_LOSS_T"].is_int
    # an INT32 read as a float first: MAVSDK says WRONG_TYPE, the link reads it as an int
    assert got["COM_OBL_RC_ACT"].value == 5 and got["COM_OBL_RC_ACT"].is_int
    assert got["COM_RC_IN_MODE"].value == 3
    assert got["MNT_MODE_IN"].value == -1
    assert got["GF_MAX_HOR_DIST"].value == pytest.approx(400.0)
    assert got["NAV_LOITER_RAD"].value == pytest.approx(80.0)
    missing = got["NO_SUCH_PARAM"]
    assert missing.value is None and not missing.ok and missing.error
    vehicle.set_param("COM_OBL_RC_ACT", 4)         # changed in flight: read anew
    again = await link.read_params(["COM_OBL_RC_ACT"], int_names={"COM_OBL_RC_ACT"})
    assert again["COM_OBL_RC_ACT"].value == 4


@pytest.mark.timeout(60)
async def test_a_parameter_changed_in_flight_is_an_event(vehicle_factory, link_factory) -> None:
    """Another ground station sets a parameter: PX4 sends the changed value out on every
    link, and the link says so (PARAM_CHANGED, with the name and the decoded value), for
    an INT32 and a float; its own reads' answers and a value sent again are no change."""
    vehicle = await vehicle_factory()
    link = await link_factory(vehicle.config.port)
    await link.wait_healthy(5.0)
    await link.read_params(["COM_OBL_RC_ACT", "COM_OF_LOSS_T"], int_names={"COM_OBL_RC_ACT"})
    await asyncio.sleep(0.3)
    assert not [e for e in link.event_log if e.kind == EventKind.PARAM_CHANGED]
    vehicle.set_param("COM_OBL_RC_ACT", 6)
    vehicle.set_param("COM_OF_LOSS_T", 10.0)
    vehicle.set_param("COM_OF_LOSS_T", 10.0)       # the same value again: no change
    vehicle.set_param("NAV_LOITER_RAD", 150.0)     # never read: a change all the same
    for _ in range(40):
        got = [e.param for e in link.event_log if e.kind == EventKind.PARAM_CHANGED]
        if len(got) >= 3:
            break
        await asyncio.sleep(0.05)
    assert got == [("COM_OBL_RC_ACT", 6.0), ("COM_OF_LOSS_T", 10.0),
                   ("NAV_LOITER_RAD", 150.0)], got
    ev = next(e for e in link.event_log if e.kind == EventKind.PARAM_CHANGED)
    assert ev.detail == "COM_OBL_RC_ACT = 6 (was 0)", ev.detail


@pytest.mark.timeout(60)
async def test_attitude_gimbal_and_home_telemetry_and_gimbal_streaming(
        vehicle_factory, link_factory) -> None:
    vehicle = await vehicle_factory(gimbal=True, gimbal_tilt_deg=-10.0,
                                    origin_offset_ned_m=(-20.0, 0.0, 0.0))
    link = await link_factory(vehicle.config.port)
    await link.wait_healthy(5.0)
    ids = await link.gimbal_ids(5.0)
    assert ids == [1]
    await take_off(link)
    # stream the pointing at 20 Hz: no ack per update
    for _ in range(40):
        await link.stream_gimbal(1, -45.0, 30.0)
        await asyncio.sleep(0.05)
    assert link.gimbal_setpoints_sent == 40
    truth = vehicle.true_gimbal()
    assert (math.degrees(truth.pitch_rad), math.degrees(truth.yaw_rad)) == \
        pytest.approx((-45.0, 30.0), abs=0.5)
    await asyncio.sleep(0.3)
    tel = link.latest()
    assert (tel.gimbal_pitch_deg, tel.gimbal_yaw_deg) == pytest.approx((-45.0, 30.0), abs=1.0)
    assert math.isfinite(tel.gimbal_t_s) and math.isfinite(tel.attitude_t_s)
    # the multicopter's attitude: hovering level, yaw from ATTITUDE
    assert abs(tel.roll_deg) < 2.0 and abs(tel.pitch_deg) < 2.0
    assert tel.yaw_deg == pytest.approx(math.degrees(vehicle.body.yaw_rad), abs=1.0)
    # home: set at arming 20 m north of the EKF origin
    assert tel.home_north_m == pytest.approx(20.0, abs=0.1)
    assert tel.position_from_home_ned[0] == pytest.approx(0.0, abs=0.3)
    assert tel.home_latitude_deg == pytest.approx(vehicle.config.home_lat_deg, abs=1e-6)
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_a_banking_fixed_wing_reports_its_roll(vehicle_factory, link_factory) -> None:
    vehicle = await vehicle_factory(profile=FIXEDWING, fixedwing_offboard="px4",
                                    takeoff_alt_m=80.0)
    link = await link_factory(vehicle.config.port)
    await link.wait_healthy(5.0)
    await asyncio.sleep(3.0)       # on its loiter circle
    tel = link.latest()
    assert tel.roll_deg == pytest.approx(math.degrees(vehicle.body.roll_rad), abs=1.5)
    assert tel.roll_deg > 15.0


async def _stream_while_active(link, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end and link.offboard_state == OffboardState.ACTIVE:
        await link.send_setpoint(SP)
        await asyncio.sleep(0.05)


@pytest.mark.timeout(60)
async def test_modes_as_px4_means_them(vehicle_and_link) -> None:
    """ORBIT is POSCTL sub mode 1 and TERMINATION is MANUAL with system_status
    FLIGHT_TERMINATION: MAVSDK shows them as POSCTL and MANUAL, the link as they are."""
    vehicle, link = vehicle_and_link
    await take_off(link)
    vehicle.pilot_takeover(Px4Mode.ORBIT)
    tel = await link.wait_for(lambda t: t.flight_mode == FlightMode.ORBIT, 3.0, "orbit")
    assert tel.flight_mode == FlightMode.ORBIT
    vehicle.set_param("COM_OBL_RC_ACT", 6)
    await link.start_offboard(SP)
    # the uplink fails (telemetry still comes down): PX4's offboard loss terminates
    vehicle.drop_uplink(5.0)
    await _stream_while_active(link, 4.0)
    assert link.offboard_state == OffboardState.LEFT_BY_VEHICLE
    await link.wait_for(lambda t: t.flight_mode == FlightMode.TERMINATION, 2.0, "termination")
    assert any(e.kind == EventKind.STATUS_TEXT and "Failsafe activated" in e.detail
               for e in link.event_log)
    await link.wait_for(lambda t: not t.in_air, 10.0, "fallen")


@pytest.mark.timeout(60)
async def test_an_offboard_loss_failsafe_is_told_apart_from_a_pilot(vehicle_and_link) -> None:
    """The uplink fails for 3 s while telemetry still arrives (no link loss for the
    app): the vehicle fails safe into Position mode, and the link says it was a
    failsafe (HEARTBEAT system_status CRITICAL, "Failsafe activated"), not a pilot. When
    the uplink returns nothing pulls the vehicle back into offboard."""
    vehicle, link = vehicle_and_link
    await take_off(link)
    await link.start_offboard(SP)
    await _stream_while_active(link, 0.5)
    vehicle.drop_uplink(3.0)
    await _stream_while_active(link, 3.0)
    assert link.offboard_state == OffboardState.LEFT_BY_VEHICLE
    assert "POSCTL (failsafe)" in link.offboard_reason
    assert link.latest().failsafe
    fs = [e for e in link.event_log if e.kind == EventKind.FAILSAFE]
    assert fs and "Failsafe activated" in fs[0].detail
    assert EventKind.LINK_LOST not in _kinds(link)
    await asyncio.sleep(2.0)         # the uplink is back
    assert vehicle.mode == Px4Mode.POSCTL
    # the pilot (or t3p) takes it from there: the failsafe clears
    vehicle.pilot_takeover(Px4Mode.POSCTL)
    await link.wait_for(lambda t: not t.failsafe, 3.0, "failsafe cleared")
    assert EventKind.FAILSAFE_CLEARED in _kinds(link)
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_a_short_drop_is_ridden_through_or_ends_in_the_failsafe(vehicle_and_link) -> None:
    """A 1.2 s drop both ways: PX4 fails safe after 1 s, and the first re-sent setpoint
    after the drop clears the fallback (PX4 returns to OFFBOARD). Whether a POSCTL
    heartbeat reaches the app before that is a race of a few milliseconds: either the app
    never sees a mode change and streams on, or it sees the failsafe as a failsafe, stops,
    silences MAVSDK, and the vehicle stays in Position mode. Never: the app believes it
    streams while the vehicle is elsewhere, or the vehicle flies a stale setpoint."""
    vehicle, link = vehicle_and_link
    await take_off(link)
    await link.start_offboard(SP)
    await _stream_while_active(link, 0.5)
    vehicle.drop_link(1.2)
    await _stream_while_active(link, 3.0)
    assert "failsafe: offboard setpoints lost" in [m.reason for m in vehicle.mode_history]
    if link.offboard_state == OffboardState.ACTIVE:
        assert vehicle.mode == Px4Mode.OFFBOARD
        await link.stop_offboard()
    else:
        assert link.offboard_state == OffboardState.LEFT_BY_VEHICLE
        assert "failsafe" in link.offboard_reason
        await asyncio.sleep(1.5)
        assert vehicle.mode == Px4Mode.POSCTL
    print("outcome:", link.offboard_state, link.offboard_reason)
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_a_booting_vehicle_becomes_healthy_and_its_rates_are_judged_after_the_fix(
        vehicle_factory, link_factory) -> None:
    vehicle = await vehicle_factory(boot_s=2.5, ack_latency_s=0.03, faults=Faults())
    link = await link_factory(vehicle.config.port)
    t0 = time.monotonic()
    await link.wait_healthy(10.0)
    assert time.monotonic() - t0 > 1.5
    assert link.measured_rates_hz()["position_velocity_ned"] > 15.0
    t0 = time.monotonic()
    await link.arm()
    assert time.monotonic() - t0 >= 0.03
    await link.disarm()
