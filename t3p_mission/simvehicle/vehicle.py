"""A PX4-like vehicle that speaks real MAVLink 2 over UDP (pymavlink), in-process.

It sends what MAVSDK 4 needs to fly a vehicle (DESIGN.md section 6): HEARTBEAT with PX4
custom modes from component 1, SYS_STATUS with sensor and pre-arm health bits,
HOME_POSITION, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE, GPS_RAW_INT,
EXTENDED_SYS_STATE, a COMMAND_ACK for every command and PARAM_VALUE answers (among
them `MIS_TAKEOFF_ALT`). It obeys arm/disarm (400), takeoff (22), land (21), return (20),
set mode (176: hold, offboard, takeoff, land, return, position), request message (512)
and message intervals (511), and SET_POSITION_TARGET_LOCAL_NED setpoints (velocity,
position, yaw, yaw rate; local or body frame).

Like PX4, switching to offboard needs a setpoint received in the last second, and a
setpoint stream that stops for `offboard_loss_s` (PX4 COM_OF_LOSS_T, 1 s) drops the
vehicle from offboard into hold.

The vehicle sends to `udpout:host:port` (a ground station listens there, e.g. MAVSDK on
`udpin://127.0.0.1:port`) from an ephemeral port on the local address the OS routes to
`host` from: 127.0.0.1 for the default loopback `host`, so nothing off the machine can
reach it; a non-loopback address only when `host` is one. It answers whoever talks to it. It runs as one asyncio task (`async with SimVehicle(cfg) as v:`, or
`await v.run()`), so tests inject faults at run time by plain method calls:
`drop_link(s)`, `set_deny_offboard()`, `set_ack_delay()`, `set_gps_lost()`,
`pilot_takeover()`. The physics uses the injected clock; MAVSDK's own timers run on the
wall clock, so a flight through MAVSDK needs the wall clock here too.

The true vehicle and target states (`true_state()`, `target_state()`) are plain method
calls for the app's synthetic camera; the target never goes on MAVLink.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import pymap3d
from pymavlink.dialects.v20 import common as mavlink

from planner.errors import ConfigError
from planner.geometry import heading_of, ned_to_hpcs, wrap_2pi, wrap_pi
from planner.models import MULTICOPTER, TargetState, UavState, VehicleProfile, clamp
from t3p_mission.clock import Clock, WallClock
from t3p_mission.simvehicle.dynamics import (
    HOLD_STILL,
    AirframeLimits,
    BodyState,
    Guidance,
    bank_angle_rad,
    loiter_turn_rate_rad_s,
    step_fixedwing,
    step_multicopter,
    velocity_to_point,
)
from t3p_mission.simvehicle.px4 import Px4Mode
from t3p_mission.simvehicle.target import TargetMotion, stationary_target

log = logging.getLogger(__name__)

_COMP_AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1
#: MAV_CMD_COMPONENT_ARM_DISARM param2 magic that forces a disarm in the air (PX4).
_FORCE_DISARM_MAGIC = 21196
#: Setpoint type_mask bits (POSITION_TARGET_TYPEMASK).
_IGNORE_POS = 0b0000_0000_0111
_IGNORE_VEL = 0b0000_0011_1000
_IGNORE_YAW = 0b0100_0000_0000
_IGNORE_YAW_RATE = 0b1000_0000_0000
_BODY_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED,
                mavlink.MAV_FRAME_BODY_FRD)
#: Sensors the vehicle reports in SYS_STATUS: the IMU, the baro, the GPS and the
#: pre-arm check bit MAVSDK reads `is_armable` from.
_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
_AIRBORNE_MODES = (Px4Mode.OFFBOARD, Px4Mode.LOITER, Px4Mode.RTL, Px4Mode.POSCTL,
                   Px4Mode.ALTCTL, Px4Mode.MANUAL, Px4Mode.TAKEOFF)
#: Within this height (m) of the takeoff altitude, the takeoff is complete (PX4 switches
#: to hold when the altitude is reached).
_TAKEOFF_DONE_M = 0.2
#: Within this horizontal distance (m) of home, RTL starts descending (multicopter).
_RTL_ARRIVED_M = 1.0


def _source_address(host: str, port: int) -> str:
    """The local address the OS sends from to reach `host:port` (a UDP `connect` sends
    nothing; it only picks the route): 127.0.0.1 for 127.0.0.1 or localhost."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise ConfigError(f"cannot resolve the ground station host {host!r}: {exc}") from exc
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_DGRAM) as s:
        try:
            s.connect(addr)
        except OSError as exc:
            raise ConfigError(f"no route to the ground station {host}:{port}: {exc}") from exc
        return str(s.getsockname()[0])


@dataclass(frozen=True, slots=True)
class Faults:
    """Faults switched on at start; each can also be changed at run time (methods of
    `SimVehicle`). The `*_at_s` ones are scheduled, in seconds after the vehicle starts:
    a link drop of `link_drop_for_s`, a pilot takeover into POSCTL."""

    deny_offboard: bool = False
    ack_delay_s: float = 0.0
    gps_lost: bool = False
    link_drop_at_s: float | None = None
    link_drop_for_s: float = 0.0
    pilot_takeover_at_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("ack_delay_s", "link_drop_for_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be finite and >= 0, got {v}")
        for name in ("link_drop_at_s", "pilot_takeover_at_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be finite and >= 0, got {v}")


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """Everything that makes one simulated vehicle. Units are in the names."""

    port: int
    profile: VehicleProfile = MULTICOPTER
    system_id: int = 1
    host: str = "127.0.0.1"
    #: PX4 sends 1 Hz; 5-10 Hz makes every MAVSDK wait shorter (DESIGN.md section 6).
    heartbeat_hz: float = 5.0
    #: Position, velocity and attitude stream rate (PX4 sends 30-50 Hz on onboard links).
    telemetry_hz: float = 20.0
    #: SYS_STATUS, EXTENDED_SYS_STATE, HOME_POSITION, GPS_RAW_INT rate.
    status_hz: float = 2.0
    physics_hz: float = 50.0
    #: PX4 SITL's default home (Zurich), AMSL metres.
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_amsl_m: float = 488.0
    start_north_m: float = 0.0
    start_east_m: float = 0.0
    start_yaw_rad: float = 0.0
    #: PX4 MIS_TAKEOFF_ALT default 2.5 m.
    takeoff_alt_m: float = 2.5
    #: PX4 RTL_RETURN_ALT default 60 m; 30 m keeps simulated returns short.
    rtl_alt_m: float = 30.0
    #: PX4 MPC_LAND_SPEED 0.7 m/s; 1.5 m/s keeps tests short.
    land_speed_m_s: float = 1.5
    #: PX4 COM_DISARM_LAND 2 s: disarm this long after touchdown (negative: never).
    disarm_after_land_s: float = 2.0
    #: PX4 COM_OF_LOSS_T 1 s: no setpoint for this long leaves offboard for hold.
    offboard_loss_s: float = 1.0
    wind_north_m_s: float = 0.0
    wind_east_m_s: float = 0.0
    limits: AirframeLimits = field(default_factory=AirframeLimits)
    faults: Faults = field(default_factory=Faults)

    def __post_init__(self) -> None:
        if not 0 < self.port < 65536:
            raise ConfigError(f"port must be 1..65535, got {self.port}")
        if not 1 <= self.system_id <= 254:
            raise ConfigError(f"system_id must be 1..254, got {self.system_id}")
        for name in ("heartbeat_hz", "telemetry_hz", "status_hz", "physics_hz",
                     "takeoff_alt_m", "rtl_alt_m", "land_speed_m_s", "offboard_loss_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be finite and > 0, got {v}")
        for name in ("home_lat_deg", "home_lon_deg", "home_alt_amsl_m", "start_north_m",
                     "start_east_m", "start_yaw_rad", "wind_north_m_s", "wind_east_m_s",
                     "disarm_after_land_s"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{name} must be finite")

    @property
    def loiter_radius_m(self) -> float:
        """Fixed-wing hold circle: PX4 NAV_LOITER_RAD 80 m, at least 1.2 R_min."""
        return max(80.0, 1.2 * self.profile.min_turn_radius_m)


@dataclass(frozen=True, slots=True)
class SetpointRecord:
    """One SET_POSITION_TARGET_LOCAL_NED as received, resolved to the local NED frame."""

    t_s: float
    recv_monotonic_s: float
    pos_ned_m: tuple[float, float, float] | None
    vel_ned_m_s: tuple[float, float, float] | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None


@dataclass(frozen=True, slots=True)
class ModeChange:
    """A flight-mode change with its cause (a command, a failsafe, the pilot)."""

    t_s: float
    monotonic_s: float
    mode: Px4Mode
    reason: str


@dataclass(frozen=True, slots=True)
class VehicleTruth:
    """The true vehicle state for the synthetic camera (HPCS metres and radians)."""

    t_s: float
    east_m: float
    north_m: float
    up_m: float
    vel_east_m_s: float
    vel_north_m_s: float
    vel_up_m_s: float
    yaw_rad: float
    armed: bool
    in_air: bool
    mode: str
    uav: UavState


class _Writer:
    """File-like sink that pymavlink writes encoded frames into."""

    def __init__(self, vehicle: SimVehicle) -> None:
        self._vehicle = vehicle

    def write(self, buf: bytes) -> None:
        self._vehicle._send_bytes(bytes(buf))


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, vehicle: SimVehicle) -> None:
        self._vehicle = vehicle
        self.closed: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.closed.done():
            self.closed.set_result(None)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self._vehicle._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while nobody listens yet: normal for udpout
        log.debug("udp error: %s", exc)


class SimVehicle:
    """The simulated PX4-like vehicle. See the module docstring."""

    def __init__(self, config: VehicleConfig, clock: Clock | None = None,
                 target: TargetMotion | None = None) -> None:
        self.config = config
        self._clock = clock or WallClock()
        self._mav = mavlink.MAVLink(_Writer(self), srcSystem=config.system_id,
                                    srcComponent=_COMP_AUTOPILOT)
        self._mav.robust_parsing = True
        self._transport: asyncio.DatagramTransport | None = None
        self._protocol: _Protocol
        self._remote = (config.host, config.port)
        self._task: asyncio.Task[None] | None = None
        self._pending_acks: set[asyncio.TimerHandle] = set()
        self.target_motion: TargetMotion = target or stationary_target()
        self.faults = config.faults
        self.setpoint_listener: Callable[[SetpointRecord], None] | None = None
        #: Sees every outgoing datagram (tests decode acks and telemetry from it).
        self.tap: Callable[[bytes], None] | None = None
        t0 = self._clock.now()
        self._t0 = t0
        self._body = BodyState(t0, config.start_north_m, config.start_east_m, 0.0,
                               yaw_rad=wrap_pi(config.start_yaw_rad), on_ground=True)
        self._armed = False
        self._mode = Px4Mode.LOITER
        self.mode_history: list[ModeChange] = [
            ModeChange(t0, time.monotonic(), Px4Mode.LOITER, "boot")]
        self._hold_ned: tuple[float, float, float] = (config.start_north_m,
                                                       config.start_east_m, 0.0)
        self._takeoff_target_m = config.takeoff_alt_m
        self._setpoint: SetpointRecord | None = None
        self._landed_at_s: float | None = None
        self._link_down_until_s = -math.inf
        self._params: dict[str, float] = {
            "MIS_TAKEOFF_ALT": config.takeoff_alt_m,
            "RTL_RETURN_ALT": config.rtl_alt_m,
            "COM_OF_LOSS_T": config.offboard_loss_s,
            "MPC_LAND_SPEED": config.land_speed_m_s,
            "NAV_LOITER_RAD": config.loiter_radius_m,
        }
        self._intervals_s: dict[int, float] = {}
        self._due_s: dict[str, float] = {}
        self.packets_in = 0
        self.packets_out = 0
        self.setpoints_received = 0

    # ------------------------------------------------------------------ lifecycle

    async def __aenter__(self) -> SimVehicle:
        await self.open()
        self._task = asyncio.create_task(self.run(), name=f"simvehicle:{self.config.port}")
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def open(self) -> None:
        """Open the UDP socket: an ephemeral port on the local address that reaches
        `host` (127.0.0.1 for a loopback `host`; binding `host` itself fails for a
        ground station on another machine)."""
        if self._transport is not None:
            return
        loop = asyncio.get_running_loop()
        transport, protocol = await loop.create_datagram_endpoint(
            lambda: _Protocol(self),
            local_addr=(_source_address(self.config.host, self.config.port), 0))
        self._transport = transport  # type: ignore[assignment]
        self._protocol = protocol
        log.info("sim vehicle %d (%s) sending to %s:%d", self.config.system_id,
                 self.config.profile.name, *self._remote)

    async def close(self) -> None:
        """Stop the task, cancel delayed acks and close the socket. Idempotent."""
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
        for h in self._pending_acks:
            h.cancel()
        self._pending_acks.clear()
        if self._transport is not None:
            self._transport.close()
            self._transport = None
            await self._protocol.closed  # the socket is really closed on return

    @property
    def local_port(self) -> int | None:
        """The vehicle's own (ephemeral) UDP port, once open."""
        if self._transport is None:
            return None
        return int(self._transport.get_extra_info("sockname")[1])

    async def run(self) -> None:
        """Physics and telemetry, until cancelled. Opens the socket if needed."""
        await self.open()
        dt = 1.0 / self.config.physics_hz
        next_tick = self._clock.now()
        while True:
            now = self._clock.now()
            self.step()
            next_tick += dt
            if next_tick < now:  # fell behind (a stalled loop): do not try to catch up
                next_tick = now + dt
            await self._clock.sleep(next_tick - self._clock.now())

    # ------------------------------------------------------------------ fault injection

    def drop_link(self, duration_s: float) -> None:
        """Drop every packet both ways for `duration_s` from now."""
        self._link_down_until_s = self._clock.now() + max(0.0, duration_s)
        log.info("fault: link down for %.1f s", duration_s)

    @property
    def link_up(self) -> bool:
        return self._clock.now() >= self._link_down_until_s

    def set_deny_offboard(self, deny: bool = True) -> None:
        self.faults = replace(self.faults, deny_offboard=deny)

    def set_ack_delay(self, delay_s: float) -> None:
        self.faults = replace(self.faults, ack_delay_s=delay_s)

    def set_gps_lost(self, lost: bool = True) -> None:
        self.faults = replace(self.faults, gps_lost=lost)
        log.info("fault: gps %s", "lost" if lost else "back")

    def pilot_takeover(self, mode: Px4Mode = Px4Mode.POSCTL) -> None:
        """The pilot flips the mode switch: the vehicle leaves offboard by itself."""
        self._set_mode(mode, "pilot")

    # ------------------------------------------------------------------ truth

    @property
    def mode(self) -> Px4Mode:
        return self._mode

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def body(self) -> BodyState:
        return self._body

    def true_state(self) -> VehicleTruth:
        b = self._body
        east, north, up = ned_to_hpcs(b.north_m, b.east_m, b.down_m)
        ve, vn, vu = ned_to_hpcs(b.vel_north_m_s, b.vel_east_m_s, b.vel_down_m_s)
        return VehicleTruth(b.t_s, east, north, up, ve, vn, vu, b.yaw_rad, self._armed,
                            not b.on_ground, self._mode.name, b.to_uav_state())

    def target_state(self, t_s: float | None = None) -> TargetState:
        """The true target at t_s (default: now, on the vehicle's clock)."""
        return self.target_motion(self._clock.now() if t_s is None else t_s)

    @property
    def last_setpoint(self) -> SetpointRecord | None:
        return self._setpoint

    # ------------------------------------------------------------------ flight logic

    def _set_mode(self, mode: Px4Mode, reason: str) -> None:
        if mode in (Px4Mode.LOITER, Px4Mode.POSCTL):
            self._hold_ned = self._stop_point()
        if mode == Px4Mode.LOITER and not self.config.profile.can_hover:
            self._hold_ned = self._loiter_centre()
        if mode is not self._mode:
            log.info("vehicle %d mode %s -> %s (%s)", self.config.system_id,
                     self._mode.name, mode.name, reason)
        self._mode = mode
        self.mode_history.append(ModeChange(self._clock.now(), time.monotonic(), mode, reason))

    def _stop_point(self) -> tuple[float, float, float]:
        """Where a braking multicopter comes to rest: v²/(2 a_max) ahead."""
        b = self._body
        v = b.ground_speed_m_s
        a = self.config.profile.accel_max_m_s2
        if v < 1e-6 or a <= 0:
            return (b.north_m, b.east_m, b.down_m)
        s = v * v / (2.0 * a)
        return (b.north_m + s * b.vel_north_m_s / v, b.east_m + s * b.vel_east_m_s / v,
                b.down_m)

    def _loiter_centre(self) -> tuple[float, float, float]:
        """Fixed wing: the centre of a clockwise circle through the current position."""
        b = self._body
        r = self.config.loiter_radius_m
        right = b.yaw_rad + 0.5 * math.pi
        return (b.north_m + r * math.cos(right), b.east_m + r * math.sin(right), b.down_m)

    def _offboard_guidance(self, now: float) -> Guidance:
        sp = self._setpoint
        if sp is None:
            return HOLD_STILL
        b = self._body
        lim = self.config.limits
        if sp.vel_ned_m_s is not None:
            vn, ve, vd = sp.vel_ned_m_s
            if sp.pos_ned_m is not None:  # position with velocity feed-forward
                pg = velocity_to_point(b, *sp.pos_ned_m, self.config.profile.max_speed_m_s, lim)
                vn, ve, vd = vn + pg.vel_north_m_s, ve + pg.vel_east_m_s, vd + pg.vel_down_m_s
            g = Guidance(vn, ve, vd, sp.yaw_rad, sp.yaw_rate_rad_s)
        elif sp.pos_ned_m is not None:
            pg = velocity_to_point(b, *sp.pos_ned_m, self.config.profile.max_speed_m_s, lim)
            g = replace(pg, yaw_rad=sp.yaw_rad, yaw_rate_rad_s=sp.yaw_rate_rad_s)
        else:
            g = Guidance(yaw_rad=sp.yaw_rad, yaw_rate_rad_s=sp.yaw_rate_rad_s)
        return g

    def _guidance(self, now: float) -> Guidance:
        """The flight-mode logic: what the airframe is asked to do this step."""
        cfg, b, lim = self.config, self._body, self.config.limits
        fw = not cfg.profile.can_hover
        mode = self._mode
        if not self._armed:
            return HOLD_STILL
        if mode == Px4Mode.OFFBOARD:
            return self._offboard_guidance(now)
        if mode == Px4Mode.TAKEOFF:
            vd = -lim.climb_max_m_s if b.altitude_m < self._takeoff_target_m else 0.0
            if fw:
                return Guidance(yaw_rad=b.yaw_rad, vel_down_m_s=vd)
            g = velocity_to_point(b, self._hold_ned[0], self._hold_ned[1],
                                  -self._takeoff_target_m, cfg.profile.cruise_speed_m_s, lim)
            return g
        if mode in (Px4Mode.LOITER, Px4Mode.POSCTL, Px4Mode.ALTCTL, Px4Mode.MANUAL,
                    Px4Mode.MISSION, Px4Mode.READY):
            if b.on_ground:
                return HOLD_STILL
            n, e, d = self._hold_ned
            if fw:
                vd = _height_rate(b.down_m, d, lim)
                if mode == Px4Mode.LOITER:
                    return Guidance(vel_down_m_s=vd, yaw_rate_rad_s=loiter_turn_rate_rad_s(
                        b, n, e, cfg.loiter_radius_m, cfg.profile.cruise_speed_m_s, lim))
                # the pilot flies straight and level, sticks centred
                return Guidance(yaw_rad=b.yaw_rad, vel_down_m_s=vd)
            return velocity_to_point(b, n, e, d, cfg.profile.cruise_speed_m_s, lim)
        if mode == Px4Mode.RTL:
            return self._rtl_guidance()
        if mode == Px4Mode.LAND:
            if fw:
                n, e, _d = self._hold_ned
                return Guidance(vel_down_m_s=cfg.land_speed_m_s,
                                yaw_rate_rad_s=loiter_turn_rate_rad_s(
                                    b, n, e, cfg.loiter_radius_m,
                                    cfg.profile.cruise_speed_m_s, lim))
            g = velocity_to_point(b, self._hold_ned[0], self._hold_ned[1], b.down_m,
                                  cfg.profile.cruise_speed_m_s, lim)
            return replace(g, vel_down_m_s=cfg.land_speed_m_s)
        return HOLD_STILL

    def _rtl_guidance(self) -> Guidance:
        cfg, b, lim = self.config, self._body, self.config.limits
        rtl_alt = self._params["RTL_RETURN_ALT"]
        dist = math.hypot(b.north_m, b.east_m)
        if not cfg.profile.can_hover:
            # fly home at the return altitude and circle there (PX4 fixed-wing RTL)
            vd = _height_rate(b.down_m, -rtl_alt, lim)
            if dist < 1.5 * cfg.loiter_radius_m:
                return Guidance(vel_down_m_s=vd, yaw_rate_rad_s=loiter_turn_rate_rad_s(
                    b, 0.0, 0.0, cfg.loiter_radius_m, cfg.profile.cruise_speed_m_s, lim))
            return Guidance(yaw_rad=heading_of(-b.east_m, -b.north_m), vel_down_m_s=vd)
        climb_to = -max(rtl_alt, b.altitude_m)
        if dist > _RTL_ARRIVED_M:
            if b.altitude_m < rtl_alt - 0.5:  # climb first, then fly home
                return velocity_to_point(b, b.north_m, b.east_m, climb_to,
                                         cfg.profile.cruise_speed_m_s, lim)
            return velocity_to_point(b, 0.0, 0.0, b.down_m, cfg.profile.cruise_speed_m_s, lim)
        g = velocity_to_point(b, 0.0, 0.0, b.down_m, cfg.profile.cruise_speed_m_s, lim)
        return replace(g, vel_down_m_s=cfg.land_speed_m_s)

    def _scheduled_faults(self, now: float) -> None:
        f = self.faults
        if f.link_drop_at_s is not None and now - self._t0 >= f.link_drop_at_s:
            self.faults = f = replace(f, link_drop_at_s=None)
            self.drop_link(f.link_drop_for_s)
        if f.pilot_takeover_at_s is not None and now - self._t0 >= f.pilot_takeover_at_s:
            self.faults = replace(f, pilot_takeover_at_s=None)
            self.pilot_takeover()

    def _step(self, now: float) -> None:
        cfg = self.config
        self._scheduled_faults(now)
        dt = now - self._body.t_s
        if dt <= 0:
            return
        dt = min(dt, 0.2)  # a stalled loop does not teleport the vehicle
        # failsafes, PX4-like
        if self._mode == Px4Mode.OFFBOARD and (
                self._setpoint is None or now - self._setpoint.t_s > cfg.offboard_loss_s):
            self._set_mode(Px4Mode.LOITER, "failsafe: offboard setpoints lost")
        if self.faults.gps_lost and not self._body.on_ground and self._mode in _AIRBORNE_MODES:
            self._set_mode(Px4Mode.LAND, "failsafe: position lost")
        g = self._guidance(now)
        was_in_air = not self._body.on_ground
        if cfg.profile.can_hover:
            body = step_multicopter(self._body, g, cfg.profile, cfg.limits, dt)
        else:
            flying = self._armed and (was_in_air or self._mode == Px4Mode.TAKEOFF)
            body = step_fixedwing(self._body, g, cfg.profile, cfg.limits, dt,
                                  cfg.wind_north_m_s, cfg.wind_east_m_s, flying=flying)
        self._body = replace(body, t_s=now)
        if self._mode == Px4Mode.TAKEOFF and self._body.altitude_m >= \
                self._takeoff_target_m - _TAKEOFF_DONE_M:
            self._set_mode(Px4Mode.LOITER, "takeoff complete")
        if self._mode == Px4Mode.RTL and cfg.profile.can_hover and was_in_air \
                and self._body.on_ground:
            self._set_mode(Px4Mode.LAND, "rtl: landed")
        if was_in_air and self._body.on_ground:
            self._landed_at_s = now
            log.info("vehicle %d touched down", cfg.system_id)
        if (self._armed and self._body.on_ground and self._landed_at_s is not None
                and cfg.disarm_after_land_s >= 0
                and now - self._landed_at_s >= cfg.disarm_after_land_s):
            self._armed = False
            self._landed_at_s = None
            log.info("vehicle %d auto-disarmed after landing", cfg.system_id)

    # ------------------------------------------------------------------ I/O

    def feed(self, data: bytes) -> None:
        """Take one datagram as if it came from the ground station (tests without a
        socket use this and `tap`)."""
        self._on_datagram(data, self._remote)

    def step(self) -> None:
        """One physics and telemetry step at the clock's current time (what `run`
        does every tick); for tests that drive a `SimClock` by hand."""
        now = self._clock.now()
        self._step(now)
        self._send_due(now)

    def _send_bytes(self, buf: bytes) -> None:
        if not self.link_up:
            return
        if self.tap is not None:
            self.tap(buf)
        if self._transport is None:
            return
        self.packets_out += 1
        self._transport.sendto(buf, self._remote)

    def _send(self, msg: mavlink.MAVLink_message) -> None:
        self._mav.send(msg)

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self.link_up:
            return
        self._remote = addr  # answer whoever talks to us, as PX4 does on its GCS link
        try:
            msgs = self._mav.parse_buffer(data) or []
        except mavlink.MAVError as exc:  # a corrupt datagram: drop it
            log.debug("bad datagram from %s: %s", addr, exc)
            return
        for msg in msgs:
            self.packets_in += 1
            try:
                self._handle(msg)
            except Exception:  # noqa: BLE001 - one bad message must not kill the vehicle
                log.exception("vehicle %d: error handling %s", self.config.system_id,
                              msg.get_type())

    def _for_me(self, msg: mavlink.MAVLink_message) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.config.system_id) and tc in (0, _COMP_AUTOPILOT)

    def _handle(self, msg: mavlink.MAVLink_message) -> None:
        mtype = msg.get_type()
        if mtype == "HEARTBEAT" or mtype == "BAD_DATA":
            return
        if not self._for_me(msg):
            return
        if mtype in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg)
        elif mtype == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_setpoint(msg)
        elif mtype == "PARAM_REQUEST_READ":
            self._on_param_read(msg)
        elif mtype == "PARAM_REQUEST_LIST":
            for i, name in enumerate(self._params):
                self._send_param(name, i)
        elif mtype == "PARAM_SET":
            self._on_param_set(msg)

    # ---- setpoints

    def _on_setpoint(self, msg: mavlink.MAVLink_message) -> None:
        now = self._clock.now()
        mask = msg.type_mask
        pos = None if mask & _IGNORE_POS == _IGNORE_POS else (msg.x, msg.y, msg.z)
        vel = None if mask & _IGNORE_VEL == _IGNORE_VEL else (msg.vx, msg.vy, msg.vz)
        yaw = None if mask & _IGNORE_YAW else msg.yaw
        yaw_rate = None if mask & _IGNORE_YAW_RATE else msg.yaw_rate
        raw = [v for t in (pos, vel) if t is not None for v in t]
        raw += [v for v in (yaw, yaw_rate) if v is not None]
        if not all(math.isfinite(v) for v in raw):   # before any math on them
            log.debug("non-finite setpoint dropped")
            return
        if yaw is not None:
            yaw = wrap_pi(yaw)
        if msg.coordinate_frame in _BODY_FRAMES:
            psi = self._body.yaw_rad
            c, s = math.cos(psi), math.sin(psi)
            if vel is not None:
                vel = (c * vel[0] - s * vel[1], s * vel[0] + c * vel[1], vel[2])
            if pos is not None:
                b = self._body
                pos = (b.north_m + c * pos[0] - s * pos[1],
                       b.east_m + s * pos[0] + c * pos[1], b.down_m + pos[2])
            if yaw is not None:
                yaw = wrap_pi(psi + yaw)
        elif msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_OFFSET_NED and pos is not None:
            b = self._body
            pos = (b.north_m + pos[0], b.east_m + pos[1], b.down_m + pos[2])
        vals = [v for t in (pos, vel) if t is not None for v in t]
        vals += [v for v in (yaw, yaw_rate) if v is not None]
        if not all(math.isfinite(v) for v in vals):
            log.debug("non-finite setpoint dropped")
            return
        rec = SetpointRecord(now, time.monotonic(), pos, vel, yaw, yaw_rate)
        self._setpoint = rec
        self.setpoints_received += 1
        if self.setpoint_listener is not None:
            self.setpoint_listener(rec)

    # ---- commands

    def _ack(self, msg: mavlink.MAVLink_message, command: int, result: int) -> None:
        ack = self._mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                           msg.get_srcComponent())
        delay = self.faults.ack_delay_s
        if delay <= 0:
            self._send(ack)
            return
        loop = asyncio.get_running_loop()
        handle: asyncio.TimerHandle

        def fire() -> None:
            self._pending_acks.discard(handle)
            self._send(ack)

        handle = loop.call_later(delay, fire)
        self._pending_acks.add(handle)

    def _on_command(self, msg: mavlink.MAVLink_message) -> None:
        cmd = msg.command
        p = (msg.param1, msg.param2, msg.param3, msg.param4,
             getattr(msg, "param5", getattr(msg, "x", 0)),
             getattr(msg, "param6", getattr(msg, "y", 0)),
             getattr(msg, "param7", getattr(msg, "z", 0)))
        result = self._command_result(cmd, p)
        log.debug("vehicle %d command %d %s -> %d", self.config.system_id, cmd, p, result)
        self._ack(msg, cmd, result)

    def _command_result(self, cmd: int, p: tuple[float, ...]) -> int:
        M = mavlink
        ok, denied = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED
        in_air = not self._body.on_ground
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]):
                return denied
            if p[0] >= 0.5:
                if self._armed:
                    return ok
                if not self._prearm_ok():
                    return denied
                self._armed = True
                self._landed_at_s = None
                log.info("vehicle %d armed", self.config.system_id)
                return ok
            if in_air and _int_param(p[1]) != _FORCE_DISARM_MAGIC:
                return denied
            self._armed = False
            log.info("vehicle %d disarmed", self.config.system_id)
            return ok
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return self._start_takeoff(p[6])
        if cmd == M.MAV_CMD_NAV_LAND:
            if in_air:
                self._set_mode(Px4Mode.LAND, "command")
            return ok
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if not in_air:
                return denied
            self._set_mode(Px4Mode.RTL, "command")
            return ok
        if cmd == M.MAV_CMD_DO_SET_MODE:
            main, sub = _int_param(p[1]), _int_param(p[2])
            if main is None or sub is None:
                return denied
            return self._on_set_mode(main, sub)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _int_param(p[0])
            if msg_id is None:
                return denied
            return ok if self._send_requested(msg_id) else M.MAV_RESULT_UNSUPPORTED
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_autopilot_version()
            return ok
        if cmd == M.MAV_CMD_GET_HOME_POSITION:
            self._send_home()
            return ok
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = _int_param(p[0]), p[1]
            if msg_id is None or not math.isfinite(interval_us):
                return denied
            if interval_us > 0:
                self._intervals_s[msg_id] = interval_us * 1e-6
            else:  # 0 = default, -1 = off: we keep the default rate either way
                self._intervals_s.pop(msg_id, None)
            return ok
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            return ok
        return M.MAV_RESULT_UNSUPPORTED

    def _prearm_ok(self) -> bool:
        return not self.faults.gps_lost

    def _start_takeoff(self, alt_amsl_m: float) -> int:
        if not self._armed or not self._body.on_ground:
            return mavlink.MAV_RESULT_DENIED
        if math.isfinite(alt_amsl_m) and alt_amsl_m > self.config.home_alt_amsl_m:
            self._takeoff_target_m = alt_amsl_m - self.config.home_alt_amsl_m
        else:
            self._takeoff_target_m = self._params["MIS_TAKEOFF_ALT"]
        b = self._body
        self._hold_ned = (b.north_m, b.east_m, -self._takeoff_target_m)
        self._mode = Px4Mode.TAKEOFF
        self.mode_history.append(ModeChange(self._clock.now(), time.monotonic(),
                                            Px4Mode.TAKEOFF, "command"))
        log.info("vehicle %d taking off to %.1f m", self.config.system_id,
                 self._takeoff_target_m)
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, main: int, sub: int) -> int:
        mode = Px4Mode.from_main_sub(main, sub)
        if mode is None or mode in (Px4Mode.MISSION, Px4Mode.READY):
            return mavlink.MAV_RESULT_UNSUPPORTED
        in_air = not self._body.on_ground
        if mode == Px4Mode.OFFBOARD:
            now = self._clock.now()
            if self.faults.deny_offboard or self.faults.gps_lost:
                return mavlink.MAV_RESULT_DENIED
            if self._setpoint is None or now - self._setpoint.t_s > self.config.offboard_loss_s:
                return mavlink.MAV_RESULT_DENIED  # PX4 needs a live setpoint stream first
            self._set_mode(mode, "command")
            return mavlink.MAV_RESULT_ACCEPTED
        if mode == Px4Mode.TAKEOFF:
            return self._start_takeoff(math.nan)
        if mode in (Px4Mode.LAND, Px4Mode.RTL) and not in_air:
            return mavlink.MAV_RESULT_DENIED if mode == Px4Mode.RTL else \
                mavlink.MAV_RESULT_ACCEPTED
        if mode in (Px4Mode.LOITER, Px4Mode.POSCTL, Px4Mode.RTL) and self.faults.gps_lost \
                and in_air:
            return mavlink.MAV_RESULT_DENIED
        self._set_mode(mode, "command")
        return mavlink.MAV_RESULT_ACCEPTED

    # ---- params

    def _send_param(self, name: str, index: int | None = None) -> None:
        names = list(self._params)
        idx = names.index(name) if index is None else index
        self._send(self._mav.param_value_encode(
            name.encode(), float(self._params[name]), mavlink.MAV_PARAM_TYPE_REAL32,
            len(names), idx))

    def _on_param_read(self, msg: mavlink.MAVLink_message) -> None:
        names = list(self._params)
        name = _param_name(msg.param_id)
        if msg.param_index >= 0 and msg.param_index < len(names):
            name = names[msg.param_index]
        if name in self._params:
            self._send_param(name)

    def _on_param_set(self, msg: mavlink.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        if name not in self._params or not math.isfinite(msg.param_value):
            return  # PX4 ignores unknown parameters; the sender times out
        self._params[name] = float(msg.param_value)
        log.info("vehicle %d param %s = %g", self.config.system_id, name, msg.param_value)
        self._send_param(name)

    # ---- telemetry

    def _send_requested(self, msg_id: int) -> bool:
        now = self._clock.now()
        senders: dict[int, Callable[[], None]] = {
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._send_home,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._send_autopilot_version,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._send_heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._send_sys_status,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._send_extended_state,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda: self._send_position(now),
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda: self._send_position(now),
        }
        fn = senders.get(msg_id)
        if fn is None:
            return False
        fn()
        return True

    def _period(self, msg_id: int, default_hz: float) -> float:
        return self._intervals_s.get(msg_id, 1.0 / default_hz)

    def _send_due(self, now: float) -> None:
        cfg = self.config
        schedule = (
            ("heartbeat", 1.0 / cfg.heartbeat_hz, self._send_heartbeat),
            ("position", self._period(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                      cfg.telemetry_hz), lambda: self._send_position(now)),
            ("attitude", self._period(mavlink.MAVLINK_MSG_ID_ATTITUDE, cfg.telemetry_hz),
             lambda: self._send_attitude(now)),
            ("status", 1.0 / cfg.status_hz, self._send_status),
        )
        for key, period, fn in schedule:
            due = self._due_s.get(key, now)
            if now >= due:
                fn()
                self._due_s[key] = max(due + period, now)

    def _time_boot_ms(self) -> int:
        return int(max(0.0, self._clock.now() - self._t0) * 1000) & 0xFFFFFFFF

    def _send_heartbeat(self) -> None:
        M = mavlink
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self._mode.value[0] == 4:  # AUTO modes, as pymavlink's px4_map
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED \
                | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self._armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        mav_type = M.MAV_TYPE_QUADROTOR if self.config.profile.can_hover else M.MAV_TYPE_FIXED_WING
        status = M.MAV_STATE_ACTIVE if not self._body.on_ground else M.MAV_STATE_STANDBY
        self._send(self._mav.heartbeat_encode(mav_type, M.MAV_AUTOPILOT_PX4, base,
                                              self._mode.custom_mode, status))

    def _send_status(self) -> None:
        self._send_sys_status()
        self._send_extended_state()
        self._send_home()
        self._send_gps_raw()

    def _send_sys_status(self) -> None:
        health = _SENSORS
        if self.faults.gps_lost:
            health &= ~(mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        # battery: 4S at 15.2 V, 80 % (fields in mV, cA, %)
        self._send(self._mav.sys_status_encode(_SENSORS, _SENSORS, health, 200, 15200, -1,
                                               80, 0, 0, 0, 0, 0, 0))

    def _send_extended_state(self) -> None:
        M = mavlink
        b = self._body
        if b.on_ground:
            landed = M.MAV_LANDED_STATE_ON_GROUND
        elif self._mode == Px4Mode.TAKEOFF:
            landed = M.MAV_LANDED_STATE_TAKEOFF
        elif self._mode == Px4Mode.LAND:
            landed = M.MAV_LANDED_STATE_LANDING
        else:
            landed = M.MAV_LANDED_STATE_IN_AIR
        self._send(self._mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed))

    def _send_home(self) -> None:
        cfg = self.config
        self._send(self._mav.home_position_encode(
            round(cfg.home_lat_deg * 1e7), round(cfg.home_lon_deg * 1e7),
            round(cfg.home_alt_amsl_m * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
            0.0, 0.0, 0.0, int(self._time_boot_ms() * 1000)))

    def _send_gps_raw(self) -> None:
        lat, lon, alt = self._geodetic()
        b = self._body
        if self.faults.gps_lost:
            self._send(self._mav.gps_raw_int_encode(self._time_boot_ms() * 1000, 0, 0, 0, 0,
                                                    65535, 65535, 65535, 65535, 0))
            return
        cog = round(math.degrees(wrap_2pi(b.course_rad)) * 100) % 36000
        self._send(self._mav.gps_raw_int_encode(
            self._time_boot_ms() * 1000, mavlink.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7),
            round(lon * 1e7), round(alt * 1000), 80, 120, round(b.ground_speed_m_s * 100),
            cog, 12))

    def _geodetic(self) -> tuple[float, float, float]:
        cfg, b = self.config, self._body
        lat, lon, alt = pymap3d.ned2geodetic(b.north_m, b.east_m, b.down_m, cfg.home_lat_deg,
                                             cfg.home_lon_deg, cfg.home_alt_amsl_m)
        return float(lat), float(lon), float(alt)

    def _send_position(self, now: float) -> None:
        if self.faults.gps_lost:
            return
        b = self._body
        tb = self._time_boot_ms()
        self._send(self._mav.local_position_ned_encode(
            tb, b.north_m, b.east_m, b.down_m, b.vel_north_m_s, b.vel_east_m_s, b.vel_down_m_s))
        lat, lon, alt = self._geodetic()
        hdg = round(math.degrees(wrap_2pi(b.yaw_rad)) * 100) % 36000
        self._send(self._mav.global_position_int_encode(
            tb, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            round(b.altitude_m * 1000), round(b.vel_north_m_s * 100),
            round(b.vel_east_m_s * 100), round(b.vel_down_m_s * 100), hdg))

    def _send_attitude(self, now: float) -> None:
        b = self._body
        roll = bank_angle_rad(b.ground_speed_m_s, b.yaw_rate_rad_s)
        self._send(self._mav.attitude_encode(self._time_boot_ms(), roll, 0.0, b.yaw_rad,
                                             0.0, 0.0, b.yaw_rate_rad_s))

    def _send_autopilot_version(self) -> None:
        M = mavlink
        caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
        # flight_sw_version 1.15.0 release (major<<24 | minor<<16 | patch<<8 | type 255)
        self._send(self._mav.autopilot_version_encode(
            caps, (1 << 24) | (15 << 16) | 255, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            self.config.system_id))


def _height_rate(down_m: float, target_down_m: float, lim: AirframeLimits) -> float:
    """Vertical speed (m/s, down) toward a target height, P-controlled and bounded."""
    return clamp(lim.position_gain_1_s * (target_down_m - down_m), -lim.climb_max_m_s,
                 lim.sink_max_m_s)


def _int_param(x: float) -> int | None:
    """A COMMAND_LONG float parameter that carries an integer (a mode, a message id), or
    None when it cannot be one (NaN, infinite, beyond 32 bits): the command is denied."""
    if not math.isfinite(x) or abs(x) >= 2**31:
        return None
    return int(x)


def _param_name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "ignore")
    return raw.split("\x00", 1)[0]
