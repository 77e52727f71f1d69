"""Faults through the real MAVSDK and UDP: each ends in a clear error or state, with no
unhandled exception and nothing left running (the fixtures check ports and tasks)."""

from __future__ import annotations

import asyncio
import time

import pytest

from t3p_mission.link import (
    BadUrlError,
    CommandDeniedError,
    CommandTimeoutError,
    ConnectTimeoutError,
    EventKind,
    FlightMode,
    HealthTimeoutError,
    LinkState,
    NotConnectedError,
    OffboardDeniedError,
    OffboardInactiveError,
    OffboardState,
    VelocitySetpoint,
)
from t3p_mission.link.mavsdk_link import MavsdkLink
from t3p_mission.simvehicle import Faults, Px4Mode
from tests.integration.conftest import TEST_ALT_M, free_udp_port, land_and_disarm, take_off

pytestmark = [pytest.mark.integration]

SP = VelocitySetpoint(1.0, 0.0, 0.0, 0.0)


async def _mission_loop(link: MavsdkLink, stop: asyncio.Event,
                        sent: list[float]) -> OffboardInactiveError | None:
    """What the mission's control loop does: stream at 20 Hz until told to stop or
    the link says offboard has ended (the error is the loop's result, not a crash)."""
    try:
        while not stop.is_set():
            await link.send_setpoint(SP)
            sent.append(time.monotonic())
            await asyncio.sleep(0.05)
    except OffboardInactiveError as exc:
        return exc
    return None


async def _fly_offboard(link: MavsdkLink) -> None:
    await take_off(link)
    await link.start_offboard(SP)
    await link.wait_for(lambda t: t.flight_mode == FlightMode.OFFBOARD, 2.0, "offboard")


def _kinds(link: MavsdkLink) -> list[EventKind]:
    return [e.kind for e in link.event_log]


async def _link_drop(vehicle, link, drop_s: float) -> None:
    await _fly_offboard(link)
    stop, sent = asyncio.Event(), []
    loop_task = asyncio.create_task(_mission_loop(link, stop, sent))
    await asyncio.sleep(0.5)
    t_drop = time.monotonic()
    vehicle.drop_link(drop_s)
    # the vehicle's own failsafe: no setpoint for COM_OF_LOSS_T (1 s) -> COM_OBL_RC_ACT
    # 0, Position mode: the multicopter brakes and hovers
    await asyncio.sleep(drop_s + 0.2)
    failsafe = [m for m in vehicle.mode_history if m.monotonic_s > t_drop]
    assert failsafe and failsafe[0].mode == Px4Mode.POSCTL, failsafe
    assert "offboard setpoints lost" in failsafe[0].reason
    assert 0.9 < failsafe[0].monotonic_s - t_drop < 1.5
    # the link saw the loss and reports it; the mission loop ended with a clear error
    err = await asyncio.wait_for(loop_task, 1.0)
    assert isinstance(err, OffboardInactiveError)
    assert err.state == OffboardState.LINK_LOST
    assert EventKind.LINK_LOST in _kinds(link)
    await link.wait_for(lambda t: t.link_state == LinkState.CONNECTED, 8.0, "link back")
    assert EventKind.LINK_RESTORED in _kinds(link)
    # back: the link does not resume offboard by itself; MAVSDK's re-sent setpoints must
    # not pull the vehicle back either (PX4's fallback clears when setpoints return)
    await asyncio.sleep(1.0)
    assert vehicle.mode == Px4Mode.POSCTL, vehicle.mode_history[-3:]
    assert all(m.mode != Px4Mode.OFFBOARD for m in vehicle.mode_history
               if m.monotonic_s > t_drop), vehicle.mode_history[-4:]
    with pytest.raises(OffboardInactiveError):
        await link.send_setpoint(SP)
    # the mission decides: land
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_link_drop_2s_holds_and_does_not_resume(vehicle_and_link) -> None:
    await _link_drop(*vehicle_and_link, 2.0)


@pytest.mark.timeout(75)
async def test_link_drop_10s_holds_and_does_not_resume(vehicle_and_link) -> None:
    await _link_drop(*vehicle_and_link, 10.0)


@pytest.mark.timeout(60)
async def test_offboard_denied_at_start(vehicle_factory, link_factory) -> None:
    vehicle = await vehicle_factory(faults=Faults(deny_offboard=True))
    link = await link_factory(vehicle.config.port)
    await link.wait_healthy(5.0)
    await take_off(link)
    with pytest.raises(OffboardDeniedError, match="DENIED"):
        await link.start_offboard(SP)
    assert link.offboard_state == OffboardState.INACTIVE
    with pytest.raises(OffboardInactiveError):
        await link.send_setpoint(SP)
    assert vehicle.mode == Px4Mode.LOITER
    # MAVSDK no longer re-sends the first setpoint
    await asyncio.sleep(0.2)
    n = vehicle.setpoints_received
    await asyncio.sleep(0.5)
    assert vehicle.setpoints_received == n
    # switched off at run time: offboard works
    vehicle.set_deny_offboard(False)
    await link.start_offboard(SP)
    assert link.offboard_state == OffboardState.ACTIVE
    await link.stop_offboard()
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_pilot_takes_over(vehicle_and_link) -> None:
    vehicle, link = vehicle_and_link
    await _fly_offboard(link)
    stop, sent = asyncio.Event(), []
    loop_task = asyncio.create_task(_mission_loop(link, stop, sent))
    await asyncio.sleep(0.5)
    vehicle.pilot_takeover()
    err = await asyncio.wait_for(loop_task, 2.0)
    assert isinstance(err, OffboardInactiveError)
    assert err.state == OffboardState.LEFT_BY_VEHICLE
    assert "POSCTL" in err.reason
    assert EventKind.OFFBOARD_LEFT in _kinds(link)
    # the link does not fight the pilot: no hold command, the vehicle stays in POSCTL
    await asyncio.sleep(1.0)
    assert vehicle.mode == Px4Mode.POSCTL
    assert vehicle.mode_history[-1].reason == "pilot"
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_control_loop_stall_watchdog_holds_within_1s(vehicle_and_link) -> None:
    vehicle, link = vehicle_and_link
    await _fly_offboard(link)
    stop, sent = asyncio.Event(), []
    loop_task = asyncio.create_task(_mission_loop(link, stop, sent))
    await asyncio.sleep(1.0)
    stop.set()  # the control loop stalls (MAVSDK goes on re-sending the last setpoint)
    assert await loop_task is None
    t_last = sent[-1]
    await asyncio.sleep(1.5)
    after = [m for m in vehicle.mode_history if m.monotonic_s > t_last]
    assert after, "vehicle never left offboard"
    assert after[0].mode == Px4Mode.LOITER
    assert after[0].reason == "command", "held by the link's watchdog, not the vehicle's failsafe"
    assert after[0].monotonic_s - t_last < 1.0
    assert link.offboard_state == OffboardState.WATCHDOG_HOLD
    assert EventKind.WATCHDOG_HOLD in _kinds(link)
    with pytest.raises(OffboardInactiveError, match="WATCHDOG_HOLD"):
        await link.send_setpoint(SP)
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_watchdog_fires_when_the_event_loop_blocks(link_factory) -> None:
    """A blocking control loop freezes the app's event loop; the watchdog thread still
    stops offboard. The vehicle runs in its own thread so it keeps flying meanwhile."""
    from t3p_mission.simvehicle.runner import VehicleThread
    from tests.integration.conftest import assert_udp_port_free, make_config

    with VehicleThread(make_config(free_udp_port())) as vt:
        link = await link_factory(vt.vehicle.config.port)
        await link.wait_healthy(5.0)
        await _fly_offboard(link)
        for _ in range(10):
            await link.send_setpoint(SP)
            await asyncio.sleep(0.05)
        t_last = time.monotonic()
        time.sleep(1.5)  # noqa: ASYNC251 - the point: the loop is blocked
        after = [m for m in vt.vehicle.mode_history if m.monotonic_s > t_last]
        assert after and after[0].mode == Px4Mode.LOITER and after[0].reason == "command"
        assert after[0].monotonic_s - t_last < 1.0
        await asyncio.sleep(0.1)
        assert link.offboard_state == OffboardState.WATCHDOG_HOLD
        await land_and_disarm(link)
        await link.close()
        own = vt.vehicle.local_port
    assert own is not None
    assert_udp_port_free(own)


@pytest.mark.timeout(60)
async def test_delayed_acks(vehicle_and_link) -> None:
    vehicle, link = vehicle_and_link
    link.command_timeout_s = 6.0
    vehicle.set_ack_delay(0.3)  # slow but answered: commands succeed
    t0 = time.monotonic()
    await link.arm()
    assert time.monotonic() - t0 >= 0.3
    vehicle.set_ack_delay(20.0)  # never answered in time: a clear timeout
    t0 = time.monotonic()
    with pytest.raises(CommandTimeoutError):
        await link.land()           # on the ground: nothing in the telemetry says "done"
    assert time.monotonic() - t0 < 7.0
    # the takeoff after an answered arm: unanswered, but the telemetry shows it
    t0 = time.monotonic()
    await link.takeoff(3.0)
    assert time.monotonic() - t0 < 7.0
    vehicle.set_ack_delay(0.0)
    await link.wait_for(lambda t: t.in_air, 5.0, "in air (the command itself arrived)")
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_takeoff_and_arm_sent_again_on_a_lossy_radio(vehicle_and_link) -> None:
    """MAVSDK sends a command 4 times before TIMEOUT; 6 lost arms and 6 lost takeoffs
    outlast one call each, and the link's retries fly (issue 14's lost injection)."""
    from pymavlink.dialects.v20 import common as M
    vehicle, link = vehicle_and_link
    vehicle.lose_commands(M.MAV_CMD_COMPONENT_ARM_DISARM, 6)
    vehicle.lose_commands(M.MAV_CMD_NAV_TAKEOFF, 6)
    await take_off(link)
    assert vehicle.commands_lost == 12
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_a_lost_answer_to_a_command_carried_out(vehicle_and_link, caplog) -> None:
    """The command arrives every time but its answers are lost: MAVSDK reports TIMEOUT
    with the command done. It is never sent again (a late answer would pass for the new
    one's): an unanswered arm is an error, and the vehicle is disarmed; a takeoff after an
    answered arm stands on the telemetry."""
    from pymavlink.dialects.v20 import common as M
    vehicle, link = vehicle_and_link
    vehicle.lose_acks(M.MAV_CMD_COMPONENT_ARM_DISARM, 4)
    with pytest.raises(CommandTimeoutError, match="did it but did not answer"):
        await link.arm()
    assert vehicle.acks_lost == 4 and link.latest().armed
    await link.disarm()
    await link.wait_for(lambda t: not t.armed, 5.0, "disarmed")
    await link.arm()
    vehicle.lose_acks(M.MAV_CMD_NAV_TAKEOFF, 4)
    with caplog.at_level("WARNING", logger="t3p_mission.link.mavsdk_link"):
        await link.takeoff(TEST_ALT_M)
    assert vehicle.acks_lost == 8
    assert any("no answer, but the vehicle shows it done" in r.getMessage()
               for r in caplog.records), [r.getMessage() for r in caplog.records]
    await link.wait_for(lambda t: t.in_air and t.relative_altitude_m > TEST_ALT_M - 0.5,
                        15.0, "climbed")
    await land_and_disarm(link)


@pytest.mark.timeout(60)
async def test_takeoff_lost_every_time_is_a_bounded_timeout(vehicle_and_link) -> None:
    from pymavlink.dialects.v20 import common as M
    vehicle, link = vehicle_and_link
    link.command_retries = 2
    await link.arm()
    vehicle.lose_commands(M.MAV_CMD_NAV_TAKEOFF, 1000)
    t0 = time.monotonic()
    with pytest.raises(CommandTimeoutError, match="no answer to 3 tries"):
        await link.takeoff(3.0)
    assert time.monotonic() - t0 < 3 * link.command_timeout_s
    assert 9 <= vehicle.commands_lost <= 16   # 3 calls of MAVSDK's 4 sends
    assert not link.latest().in_air
    await link.disarm()


@pytest.mark.timeout(60)
async def test_gps_lost_at_start_then_in_flight(vehicle_factory, link_factory) -> None:
    vehicle = await vehicle_factory(faults=Faults(gps_lost=True))
    link = await link_factory(vehicle.config.port)
    with pytest.raises(HealthTimeoutError, match="global_position_ok"):
        await link.wait_healthy(1.5)
    with pytest.raises(CommandDeniedError):
        await link.arm()
    vehicle.set_gps_lost(False)
    await link.wait_healthy(5.0)
    await _fly_offboard(link)
    stop, sent = asyncio.Event(), []
    loop_task = asyncio.create_task(_mission_loop(link, stop, sent))
    await asyncio.sleep(0.3)
    vehicle.set_gps_lost(True)  # failsafe: the vehicle lands by itself
    err = await asyncio.wait_for(loop_task, 2.0)
    assert err is not None and err.state == OffboardState.LEFT_BY_VEHICLE
    assert "LAND" in err.reason
    await link.wait_for(lambda t: not t.in_air, 20.0, "failsafe landing")
    await link.disarm()


@pytest.mark.timeout(30)
async def test_connect_errors(vehicle_factory) -> None:
    port = free_udp_port()
    link = MavsdkLink()
    with pytest.raises(NotConnectedError):
        await link.arm()
    with pytest.raises(BadUrlError, match="0.0.0.0"):
        await link.connect(f"udpin://:{port}", 1, 1.0)
    with pytest.raises(BadUrlError):
        await link.connect(f"http://127.0.0.1:{port}", 1, 1.0)
    t0 = time.monotonic()
    with pytest.raises(ConnectTimeoutError, match="system id 1"):
        await link.connect(f"udpin://127.0.0.1:{port}", 1, 1.0)
    assert time.monotonic() - t0 < 3.0
    # a vehicle with another system id is not taken for ours
    vehicle = await vehicle_factory(port=port, system_id=7)
    with pytest.raises(ConnectTimeoutError, match=r"heard only system\(s\) \[7\]"):
        await link.connect(f"udpin://127.0.0.1:{vehicle.config.port}", 1, 1.5)
    await link.close()
    assert link.link_state == LinkState.CLOSED


@pytest.mark.timeout(60)
@pytest.mark.parametrize("how", ["cancelled", "crashed"])
async def test_every_exit_leaves_offboard_stopped_and_holding(vehicle_factory, how: str) -> None:
    """The mission task dies mid-offboard (cancelled, or an error of its own): the link's
    `async with` stops offboard, the vehicle holds, MAVSDK stops sending, the port frees."""
    from tests.integration.conftest import assert_udp_port_free

    vehicle = await vehicle_factory()
    port = vehicle.config.port
    started = asyncio.Event()

    async def mission() -> None:
        async with MavsdkLink() as link:
            await link.connect(f"udpin://127.0.0.1:{port}", 1, 5.0)
            await link.wait_healthy(5.0)
            await _fly_offboard(link)
            started.set()
            for i in range(10_000):
                await link.send_setpoint(SP)
                await asyncio.sleep(0.05)
                if how == "crashed" and i == 10:
                    raise RuntimeError("a bug in the mission")

    task = asyncio.create_task(mission())
    await asyncio.wait_for(started.wait(), 20.0)
    await asyncio.sleep(0.3)
    if how == "cancelled":
        task.cancel()
    t_end = time.monotonic()
    with pytest.raises(asyncio.CancelledError if how == "cancelled" else RuntimeError):
        await task
    assert vehicle.mode == Px4Mode.LOITER
    last = vehicle.mode_history[-1]
    assert last.reason == "command" and last.monotonic_s - t_end < 1.0
    n = vehicle.setpoints_received
    await asyncio.sleep(0.5)
    assert vehicle.setpoints_received == n, "MAVSDK still streaming after the link closed"
    assert_udp_port_free(port)
