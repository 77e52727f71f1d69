"""The link takes telemetry and mode only from the system it was configured for, through
the real MAVSDK, with other senders on the same UDP port.

tests/integration/test_link_parallel.py already shows two simulated vehicles on one port
with the link taking system 2's telemetry and commanding only it. Here, added to that:
- a rogue pymavlink sender (system 3) that floods the port with what would matter most if
  it were believed: heartbeats saying LAND and armed, in-air state, and a position
  hundreds of metres away, while the link flies system 1 in offboard with a second real
  vehicle (system 2) on the same port. A believed LAND would end offboard ("the vehicle
  switched to LAND"); a believed position would steer the planner;
- the rogue already talking before our vehicle appears: connect waits for system 1;
- a non-autopilot component of our own system (a gimbal, a camera) claiming a mode and
  arming: MAVSDK takes mode and arming from the autopilot component only;
- and, marked xfail (strict), what the link cannot filter: MAVSDK 4's telemetry takes
  position messages from any component of the configured system.
A sender with our own system and component id is indistinguishable without MAVLink 2
message signing; binding loopback (test_loopback.py) is what keeps it off the network.
"""

from __future__ import annotations

import asyncio
import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from t3p_mission.link import FlightMode, OffboardState, VelocitySetpoint
from t3p_mission.link.types import EventKind, Telemetry
from tests.integration.conftest import (  # noqa: F401 - fixtures used by name
    free_udp_port,
    land_and_disarm,
    link_factory,
    take_off,
    vehicle_factory,
)

pytestmark = [pytest.mark.integration]

#: The rogue's fake position: far from anything the real vehicles do in these tests.
ROGUE_NORTH_M, ROGUE_EAST_M, ROGUE_DOWN_M = 777.0, -888.0, -400.0
ROGUE_LAT_DEG, ROGUE_LON_DEG = 10.0, 20.0
ROGUE_HEADING_DEG = 123.0
#: PX4 custom mode LAND (main 4 AUTO, sub 6 LAND), DESIGN.md section 6.
PX4_LAND = (4 << 16) | (6 << 24)


async def rogue(port: int, stop: asyncio.Event, *, system_id: int, component_id: int = 1,
                rate_hz: float = 40.0) -> int:
    """Send a PX4-looking vehicle's heartbeat (armed, LAND) and position messages to
    `port` at `rate_hz` until `stop`; returns the number of rounds sent."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=system_id,
                                      source_component=component_id)
    m = conn.mav
    n = 0
    try:
        while not stop.is_set():
            t_ms = 1000 + n * 25
            m.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4,
                             mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                             | mav.MAV_MODE_FLAG_SAFETY_ARMED, PX4_LAND, mav.MAV_STATE_ACTIVE)
            m.global_position_int_send(t_ms, int(ROGUE_LAT_DEG * 1e7), int(ROGUE_LON_DEG * 1e7),
                                       900_000, 400_000, 500, -500, 0,
                                       int(ROGUE_HEADING_DEG * 100))
            m.local_position_ned_send(t_ms, ROGUE_NORTH_M, ROGUE_EAST_M, ROGUE_DOWN_M,
                                      5.0, -5.0, 0.0)
            m.attitude_send(t_ms, 0.0, 0.0, math.radians(ROGUE_HEADING_DEG), 0.0, 0.0, 0.0)
            m.extended_sys_state_send(mav.MAV_VTOL_STATE_UNDEFINED, mav.MAV_LANDED_STATE_IN_AIR)
            n += 1
            await asyncio.sleep(1.0 / rate_hz)
    finally:
        conn.close()
    return n


def _rogue_values(t: Telemetry) -> list[str]:
    """Which of the rogue's values a snapshot shows."""
    hits = []
    if abs(t.north_m - ROGUE_NORTH_M) < 50 or abs(t.east_m - ROGUE_EAST_M) < 50:
        hits.append(f"local position {t.north_m:.1f},{t.east_m:.1f}")
    if abs(t.latitude_deg - ROGUE_LAT_DEG) < 1 or abs(t.longitude_deg - ROGUE_LON_DEG) < 1:
        hits.append(f"global position {t.latitude_deg},{t.longitude_deg}")
    if t.flight_mode == FlightMode.LAND:
        hits.append("mode LAND")
    return hits


@pytest.mark.timeout(60)
async def test_rogue_and_second_vehicle_do_not_reach_the_link(vehicle_factory,
                                                              link_factory) -> None:
    v1 = await vehicle_factory(system_id=1)
    port = v1.config.port
    v2 = await vehicle_factory(port=port, system_id=2, start_north_m=50.0)
    link = await link_factory(port, system_id=1)
    await link.wait_healthy(5.0)
    stop = asyncio.Event()
    rogue_task = asyncio.create_task(rogue(port, stop, system_id=3))
    try:
        await take_off(link)
        sp = VelocitySetpoint(1.5, 0.0, 0.0, 0.0)
        await link.start_offboard(sp)
        seen: list[tuple[Telemetry, float, float]] = []
        for _ in range(50):  # 2.5 s of offboard at 20 Hz, with the rogue flooding
            await link.send_setpoint(sp)
            await asyncio.sleep(0.05)
            t, truth = link.latest(), v1.true_state()
            assert t is not None
            seen.append((t, truth.north_m, truth.east_m))
        assert link.offboard_state == OffboardState.ACTIVE, link.offboard_reason
        await link.stop_offboard()
    finally:
        stop.set()
        rounds = await rogue_task
    assert rounds > 50, "the rogue hardly sent anything: the test proves nothing"
    bad = [(t.t_s, _rogue_values(t)) for t, _, _ in seen if _rogue_values(t)]
    assert not bad, f"the rogue's telemetry reached the link: {bad[:5]}"
    # every snapshot is vehicle 1's own position, never vehicle 2's (50 m north of it):
    # 3 m allows the snapshot to lag the truth by up to 2 s of flight on a loaded machine
    off = [(t.t_s, t.north_m, n) for t, n, e in seen
           if math.hypot(t.north_m - n, t.east_m - e) > 3.0]
    assert not off, f"telemetry not from system 1: (t, link north, v1 north) {off[:5]}"
    assert all(t.armed and t.in_air for t, _, _ in seen)
    modes = {e.detail for e in link.event_log if e.kind == EventKind.MODE_CHANGED}
    assert "LAND" not in modes and "OFFBOARD" in modes, modes
    assert not [e for e in link.event_log if e.kind == EventKind.OFFBOARD_LEFT], link.event_log
    assert not v2.armed, "system 2 was commanded"
    await land_and_disarm(link)


@pytest.mark.timeout(30)
async def test_connect_waits_for_our_system_past_a_rogue(vehicle_factory,
                                                         link_factory) -> None:
    """The rogue (system 2, looks like a PX4 autopilot) talks first; the link asked for
    system 1 connects only when system 1 appears, and then shows system 1's data."""
    port = free_udp_port()
    stop = asyncio.Event()
    rogue_task = asyncio.create_task(rogue(port, stop, system_id=2))
    try:
        connecting = asyncio.create_task(link_factory(port, system_id=1, timeout_s=8.0))
        await asyncio.sleep(1.5)
        assert not connecting.done(), "connected to the rogue (system 2)"
        v1 = await vehicle_factory(port=port, system_id=1, start_north_m=-20.0)
        link = await connecting
        assert link.system_id == 1
        await link.wait_healthy(5.0)
        for _ in range(20):
            t = link.latest()
            assert t is not None and not _rogue_values(t), _rogue_values(t)
            assert t.north_m == pytest.approx(-20.0, abs=0.05)
            assert t.flight_mode == FlightMode.HOLD and not t.armed
            await asyncio.sleep(0.05)
        assert not v1.armed
    finally:
        stop.set()
        await rogue_task


@pytest.mark.timeout(30)
@pytest.mark.parametrize("component_id", [mav.MAV_COMP_ID_GIMBAL, mav.MAV_COMP_ID_CAMERA])
async def test_other_component_of_our_system_cannot_set_mode_or_arming(
        vehicle_factory, link_factory, component_id: int) -> None:
    v1 = await vehicle_factory(system_id=1)
    link = await link_factory(v1.config.port, system_id=1)
    await link.wait_healthy(5.0)
    stop = asyncio.Event()
    task = asyncio.create_task(rogue(v1.config.port, stop, system_id=1,
                                     component_id=component_id))
    try:
        snaps = []
        for _ in range(40):  # 2 s
            await asyncio.sleep(0.05)
            snaps.append(link.latest())
    finally:
        stop.set()
        rounds = await task
    assert rounds > 40
    assert all(s.flight_mode == FlightMode.HOLD for s in snaps), {s.flight_mode for s in snaps}
    assert not any(s.armed for s in snaps)
    assert "LAND" not in {e.detail for e in link.event_log if e.kind == EventKind.MODE_CHANGED}


@pytest.mark.xfail(strict=True, reason="MAVSDK 4's telemetry plugin takes position messages "
                   "from every component of the configured system and does not say which; "
                   "the link cannot tell the autopilot's from a gimbal's without a raw "
                   "MAVLink hook (reported as a known limitation)")
@pytest.mark.timeout(30)
async def test_other_component_of_our_system_cannot_set_position(vehicle_factory,
                                                                 link_factory) -> None:
    v1 = await vehicle_factory(system_id=1)
    link = await link_factory(v1.config.port, system_id=1)
    await link.wait_healthy(5.0)
    stop = asyncio.Event()
    task = asyncio.create_task(rogue(v1.config.port, stop, system_id=1,
                                     component_id=mav.MAV_COMP_ID_GIMBAL))
    try:
        snaps = []
        for _ in range(40):
            await asyncio.sleep(0.05)
            snaps.append(link.latest())
    finally:
        stop.set()
        await task
    bad = [_rogue_values(s) for s in snaps if _rogue_values(s)]
    assert not bad, bad[:3]
