"""A PX4-like vehicle that speaks real MAVLink 2 over UDP (pymavlink), in-process.

It sends what MAVSDK 4 needs to fly a vehicle (found by switching parts off one at a time) at PX4's stream
rates (`streams`: "normal", a telemetry radio's, the default, or "onboard", fast:
streams.py), answers MAV_CMD_SET_MESSAGE_INTERVAL and MAV_CMD_REQUEST_MESSAGE as PX4's
mavlink module does, PARAM_REQUEST_READ / _LIST / PARAM_SET with PX4's defaults
(params.py), obeys arm/disarm (400), takeoff (22), land (21), return (20), set mode (176),
orbit (34), the gimbal manager's commands (1000, 1001) and SET_POSITION_TARGET_LOCAL_NED
setpoints, and reports what PX4 reports with STATUSTEXT.

What it does as PX4 v1.15+/main does (each rule cites what it was read from):
- command results: a mode switch or an arming PX4 cannot do now is TEMPORARILY_REJECTED
  (Commander.cpp, DO_SET_MODE and ARM_DISARM: `main_ret == TRANSITION_DENIED`); a disarmed
  vehicle accepts any mode (UserModeIntention.cpp: `always_allow = force || !isArmed()`);
  offboard needs a setpoint received within COM_OF_LOSS_T; the Position, Altitude,
  Stabilized, Acro and Manual modes need manual control (an RC link: `rc_present`,
  mode_requirements.cpp);
- offboard loss: after COM_OF_LOSS_T without a setpoint, COM_OBL_RC_ACT (default 0 =
  Position mode: a multicopter brakes and hovers, a fixed wing flies straight on), reported
  as POSCTL with STATUSTEXT "Failsafe activated" and HEARTBEAT.system_status CRITICAL
  (failsafe.cpp `fromOffboardLossActParam`, framework.cpp `notifyUser`, HEARTBEAT.hpp).
  Without RC the manual modes cannot run and NAV_RCL_ACT acts (default Return;
  failsafe.cpp `checkModeFallback`). The fallback clears when setpoints come back: the
  vehicle returns to OFFBOARD unless the pilot or a ground station changed the mode;
- a fixed wing in offboard (`fixedwing_offboard = "px4"`): position + velocity (+
  acceleration) setpoints are a path (through the position, tangent to the velocity,
  curvature from the normal acceleration), a position alone is a loiter at NAV_LOITER_RAD,
  velocity-only and acceleration-only setpoints are ignored: the aircraft keeps its last
  bank and climb (FixedwingPositionControl.cpp / FixedWingModeManager.cpp
  `set_control_mode_current`: no position flag -> FW_POSCTRL_MODE_OTHER, no setpoint is
  published); airspeed is FW_AIRSPD_TRIM (fixedwing.py). `"velocity"` (the default for
  now) flies the velocity's direction, as the app's velocity setpoints expect;
- a fixed wing starts in the air, armed, loitering (launched by hand or catapult, then
  handed to the app), or on the ground with `ground_start`; its takeoff climbs along its
  heading to MIS_TAKEOFF_ALT, then holds (loiters);
- home is set at arming, the EKF origin at the first fix after boot (estimator.py);
- a boot delay (`boot_s`) before the sensors are healthy, acks after `ack_latency_s`.

The vehicle sends to `udpout:host:port` (a ground station listens there, e.g. MAVSDK on
`udpin://127.0.0.1:port`) from an ephemeral port on the local address the OS routes to
`host` from: 127.0.0.1 for the default loopback `host`, so nothing off the machine can
reach it; a non-loopback address only when `host` is one. It answers whoever talks to it.
It runs as one asyncio task (`async with SimVehicle(cfg) as v:`, or `await v.run()`), so
tests inject faults at run time by plain method calls: `drop_link(s)`, `drop_uplink(s)`,
`set_loss()`,
`set_deny_offboard()`, `reject_offboard(n)`, `lose_commands(id, n)`, `lose_acks(id, n)`,
`set_ack_delay()`,
`set_gps_lost()`,
`set_rc_present()`, `set_param()`, `ekf_reset()`, `pilot_takeover()`. The physics uses the
injected clock; MAVSDK's own timers run on the wall clock, so a flight through MAVSDK
needs the wall clock here too.

The true vehicle, gimbal and target states (`true_state()`, `true_gimbal()`,
`target_state()`) are plain method calls for the app's synthetic camera; the target never
goes on MAVLink.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import logging
import math
import random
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
from t3p_mission.simvehicle import fixedwing as fw
from t3p_mission.simvehicle.dynamics import (
    HOLD_STILL,
    AirframeLimits,
    BodyState,
    Guidance,
    loiter_turn_rate_rad_s,
    step_fixedwing,
    step_multicopter,
    velocity_to_point,
)
from t3p_mission.simvehicle.estimator import LocalFrame
from t3p_mission.simvehicle.gimbal import (
    GIMBAL_DEVICE_ID,
    GimbalManager,
    euler_to_quaternion,
    quaternion_to_euler,
)
from t3p_mission.simvehicle.params import (
    PX4_PARAM_BY_NAME,
    ParamStore,
    decode_value,
    encode_value,
)
from t3p_mission.simvehicle.px4 import Px4Mode
from t3p_mission.simvehicle.streams import GIMBAL_STREAMS, STREAM_MODES, StreamTable
from t3p_mission.simvehicle.target import TargetMotion, stationary_target

log = logging.getLogger(__name__)

M = mavlink
_COMP_AUTOPILOT = M.MAV_COMP_ID_AUTOPILOT1
#: MAV_CMD_COMPONENT_ARM_DISARM param2 magic that forces a disarm in the air (PX4).
_FORCE_DISARM_MAGIC = 21196
#: Setpoint type_mask bits (POSITION_TARGET_TYPEMASK).
_IGNORE_X, _IGNORE_Y, _IGNORE_Z = 1, 2, 4
_IGNORE_POS = 0b0000_0000_0111
_IGNORE_VEL = 0b0000_0011_1000
_IGNORE_ACC = 0b0001_1100_0000
_FORCE_SET = 0b0010_0000_0000
_IGNORE_YAW = 0b0100_0000_0000
_IGNORE_YAW_RATE = 0b1000_0000_0000
_BODY_FRAMES = (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD)
#: Sensors the vehicle reports in SYS_STATUS: the IMU, the baro, the GPS and the
#: pre-arm check bit MAVSDK reads `is_armable` from.
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK)
_AIRBORNE_MODES = (Px4Mode.OFFBOARD, Px4Mode.LOITER, Px4Mode.RTL, Px4Mode.POSCTL,
                   Px4Mode.ALTCTL, Px4Mode.MANUAL, Px4Mode.TAKEOFF, Px4Mode.ORBIT,
                   Px4Mode.STABILIZED, Px4Mode.ACRO)
#: Modes that need an estimated position (mode_requirements.cpp: local/global position).
_NEEDS_POSITION = (Px4Mode.LOITER, Px4Mode.RTL, Px4Mode.POSCTL, Px4Mode.ORBIT,
                   Px4Mode.MISSION, Px4Mode.TAKEOFF)
#: Within this height (m) of the takeoff altitude, the takeoff is complete (PX4 switches
#: to hold when the altitude is reached).
_TAKEOFF_DONE_M = 0.2
#: Within this horizontal distance (m) of home, RTL starts descending (multicopter).
_RTL_ARRIVED_M = 1.0
#: A STATUSTEXT that repeats (an invalid setpoint stream) goes out at most this often (s):
#: PX4 rate-limits its mavlink_log messages.
_STATUSTEXT_REPEAT_S = 2.0
#: Multicopter orbit (MAV_CMD_DO_ORBIT) defaults: PX4's orbit flight task uses 1 m/s and
#: the current distance when the command leaves them NaN.
_ORBIT_SPEED_M_S = 1.0
_FW_MODELS = ("px4", "velocity")
_CURVATURE_FF = ("inverted", "correct")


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
    a link drop of `link_drop_for_s`, a pilot takeover into POSCTL, an EKF reset that
    shifts the local position by `ekf_reset_ned_m`."""

    deny_offboard: bool = False
    #: answer the next N offboard switches TEMPORARILY_REJECTED (as PX4 does while it
    #: cannot run the mode), then accept
    offboard_rejections: int = 0
    ack_delay_s: float = 0.0
    gps_lost: bool = False
    link_drop_at_s: float | None = None
    link_drop_for_s: float = 0.0
    pilot_takeover_at_s: float | None = None
    ekf_reset_at_s: float | None = None
    ekf_reset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("ack_delay_s", "link_drop_for_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be finite and >= 0, got {v}")
        for name in ("link_drop_at_s", "pilot_takeover_at_s", "ekf_reset_at_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be finite and >= 0, got {v}")
        if not 0 <= self.offboard_rejections < 1000:
            raise ConfigError(f"offboard_rejections must be 0..999, got {self.offboard_rejections}")
        if len(self.ekf_reset_ned_m) != 3 or not all(math.isfinite(v) for v in
                                                      self.ekf_reset_ned_m):
            raise ConfigError("ekf_reset_ned_m must be three finite numbers")


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """Everything that makes one simulated vehicle. Units are in the names."""

    port: int
    profile: VehicleProfile = MULTICOPTER
    system_id: int = 1
    host: str = "127.0.0.1"
    #: PX4 sends 1 Hz; 5-10 Hz makes every MAVSDK wait shorter (its timeouts count heartbeats).
    heartbeat_hz: float = 5.0
    #: "normal" (PX4's telemetry-radio rates: LOCAL_POSITION_NED 1 Hz, ...; a ground
    #: station asks for more, as the link does) or "onboard" (fast: position and attitude
    #: at telemetry_hz, status at status_hz): streams.py. "normal" by measurement: the
    #: link's rate request flies the 45 s multicopter mission 100 % in band either way
    #: (also with 10 % loss), latencies within the run-to-run spread
    streams: str = "normal"
    #: Position, velocity and attitude stream rate of "onboard" (PX4 sends 30-50 Hz there).
    telemetry_hz: float = 20.0
    #: SYS_STATUS, EXTENDED_SYS_STATE, HOME_POSITION, GPS_RAW_INT rate of "onboard".
    status_hz: float = 2.0
    physics_hz: float = 50.0
    #: random loss of datagrams, each way (0..1), from a generator seeded with loss_seed
    loss_fraction: float = 0.0
    loss_seed: int = 0
    #: PX4 SITL's default home (Zurich), AMSL metres: the launch site, where the truth
    #: frame has its zero
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_amsl_m: float = 488.0
    start_north_m: float = 0.0
    start_east_m: float = 0.0
    start_yaw_rad: float = 0.0
    #: PX4 MIS_TAKEOFF_ALT default 2.5 m; a fixed wing that starts airborne loiters here.
    takeoff_alt_m: float = 2.5
    #: PX4 RTL_RETURN_ALT default 60 m; 30 m keeps simulated returns short.
    rtl_alt_m: float = 30.0
    #: PX4 MPC_LAND_SPEED 0.7 m/s; 1.5 m/s keeps tests short.
    land_speed_m_s: float = 1.5
    #: PX4 COM_DISARM_LAND 2 s: disarm this long after touchdown (negative: never).
    disarm_after_land_s: float = 2.0
    #: PX4 COM_OF_LOSS_T 1 s: no setpoint for this long triggers COM_OBL_RC_ACT.
    offboard_loss_s: float = 1.0
    wind_north_m_s: float = 0.0
    wind_east_m_s: float = 0.0
    #: how a fixed wing reads offboard setpoints: "px4" as PX4 v1.15+ does (position +
    #: velocity a path, a position a loiter, velocity-only ignored) with its bank-limited
    #: airframe (fixedwing.py), what the app flies; "velocity" flies the velocity's
    #: direction (PX4 v1.14 and older, without its vz sign error)
    fixedwing_offboard: str = "px4"
    #: PX4 before PR #27582 (merged June 2026) derived the loiter direction of a
    #: position + velocity + acceleration setpoint with the wrong sign, so its curvature
    #: feed-forward turns the wrong way ("inverted"); "correct" is main after the fix
    fixedwing_curvature_ff: str = "inverted"
    #: start on the ground, disarmed; None: a multicopter does, a fixed wing starts in the
    #: air, armed, loitering at takeoff_alt_m (it was launched and handed over)
    ground_start: bool | None = None
    #: a pilot's RC link is up (the manual modes and the Position failsafe need it)
    rc_present: bool = True
    #: from power-on until the estimator has a fix (no position, no home, arming
    #: rejected); PX4 takes a few seconds, a real GPS longer
    boot_s: float = 0.0
    #: every COMMAND_ACK goes out this long after the command (PX4: one commander cycle)
    ack_latency_s: float = 0.0
    #: a camera gimbal behind the gimbal manager (MNT_MODE_IN 4, MNT_MODE_OUT 2 unless
    #: `params` says otherwise); its initial tilt
    gimbal: bool = False
    gimbal_tilt_deg: float = -30.0
    #: where the EKF origin (the first fix after power-on) lies from the configured
    #: reference home_lat/lon/alt (NED m); the vehicle is armed where it stands (the start
    #: position), and home is set there
    origin_offset_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: drift of the local height estimate (m/s, down positive): a barometer's
    z_drift_m_s: float = 0.0
    #: PX4 parameter values other than the defaults (name -> value): params.py
    params: dict = field(default_factory=dict)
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
                     "disarm_after_land_s", "gimbal_tilt_deg", "z_drift_m_s"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"{name} must be finite")
        for name in ("boot_s", "ack_latency_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be finite and >= 0, got {v}")
        if not (math.isfinite(self.loss_fraction) and 0.0 <= self.loss_fraction < 1.0):
            raise ConfigError(f"loss_fraction must be in [0, 1), got {self.loss_fraction}")
        if self.streams not in STREAM_MODES:
            raise ConfigError(f"streams must be one of {STREAM_MODES}, got {self.streams!r}")
        if self.fixedwing_offboard not in _FW_MODELS:
            raise ConfigError(f"fixedwing_offboard must be one of {_FW_MODELS}, "
                              f"got {self.fixedwing_offboard!r}")
        if self.fixedwing_curvature_ff not in _CURVATURE_FF:
            raise ConfigError(f"fixedwing_curvature_ff must be one of {_CURVATURE_FF}")
        if len(self.origin_offset_ned_m) != 3 or not all(
                math.isfinite(v) for v in self.origin_offset_ned_m):
            raise ConfigError("origin_offset_ned_m must be three finite numbers")
        for name, value in self.params.items():
            if name not in PX4_PARAM_BY_NAME:
                raise ConfigError(f"unknown PX4 parameter {name!r}; the vehicle knows "
                                  f"{', '.join(sorted(PX4_PARAM_BY_NAME))}")
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"parameter {name} must be a finite number, got {value!r}")

    @property
    def is_fixedwing(self) -> bool:
        return not self.profile.can_hover

    @property
    def starts_airborne(self) -> bool:
        if self.ground_start is None:
            return self.is_fixedwing
        return not self.ground_start

    @property
    def loiter_radius_m(self) -> float:
        """Fixed-wing hold circle at start: PX4 NAV_LOITER_RAD (80 m), and with the
        "velocity" airframe (turn-rate limited at u_max) at least 1.2 R_min."""
        r = float(self.params.get("NAV_LOITER_RAD", 80.0))
        if self.fixedwing_offboard == "px4":
            return r
        return max(r, 1.2 * self.profile.min_turn_radius_m)

    def param_values(self) -> dict[str, float]:
        """The parameter overrides this configuration implies, then `params`."""
        vals: dict[str, float] = {
            "MIS_TAKEOFF_ALT": self.takeoff_alt_m,
            "RTL_RETURN_ALT": self.rtl_alt_m,
            "COM_OF_LOSS_T": self.offboard_loss_s,
            "MPC_LAND_SPEED": self.land_speed_m_s,
            "COM_DISARM_LAND": self.disarm_after_land_s,
        }
        if self.is_fixedwing:
            # an airframe tuned for its profile flies the planner's cruise speed
            vals["FW_AIRSPD_TRIM"] = self.profile.cruise_speed_m_s
        if self.gimbal:
            vals["MNT_MODE_IN"] = 4
            vals["MNT_MODE_OUT"] = 2
        vals.update({k: float(v) for k, v in self.params.items()})
        return vals


@dataclass(frozen=True, slots=True)
class SetpointRecord:
    """One SET_POSITION_TARGET_LOCAL_NED as received, resolved to the local NED frame."""

    t_s: float
    recv_monotonic_s: float
    pos_ned_m: tuple[float, float, float] | None
    vel_ned_m_s: tuple[float, float, float] | None
    yaw_rad: float | None
    yaw_rate_rad_s: float | None
    acc_ned_m_s2: tuple[float, float, float] | None = None
    type_mask: int = 0
    coordinate_frame: int = M.MAV_FRAME_LOCAL_NED

    @property
    def kind(self) -> str:
        """"position+velocity(+acceleration)", "position", "velocity", "acceleration"."""
        if self.pos_ned_m is not None and self.vel_ned_m_s is not None:
            return "position+velocity" + ("+acceleration" if self.acc_ned_m_s2 else "")
        if self.pos_ned_m is not None:
            return "position"
        if self.vel_ned_m_s is not None:
            return "velocity"
        return "acceleration"


@dataclass(frozen=True, slots=True)
class ModeChange:
    """A flight-mode change with its cause (a command, a failsafe, the pilot)."""

    t_s: float
    monotonic_s: float
    mode: Px4Mode
    reason: str


@dataclass(frozen=True, slots=True)
class StatusTextRecord:
    """One STATUSTEXT the vehicle sent."""

    t_s: float
    severity: int
    text: str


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
    #: the airframe's bank (right wing down positive) and pitch (nose up) (rad)
    roll_rad: float = 0.0
    pitch_rad: float = 0.0


@dataclass(frozen=True, slots=True)
class GimbalTruth:
    """The gimbal's true attitude: pitch against the horizon (negative down), yaw against
    the vehicle's nose (clockwise), roll against the horizon (rad)."""

    t_s: float
    pitch_rad: float
    yaw_rad: float
    roll_rad: float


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
        self._mav = M.MAVLink(_Writer(self), srcSystem=config.system_id,
                              srcComponent=_COMP_AUTOPILOT)
        self._mav.robust_parsing = True
        self._transport: asyncio.DatagramTransport | None = None
        self._protocol: _Protocol
        self._remote = (config.host, config.port)
        self._task: asyncio.Task[None] | None = None
        #: messages due later (an ack's latency): (due time, sequence, message)
        self._outbox: list[tuple[float, int, M.MAVLink_message]] = []
        self._seq = itertools.count()
        self.target_motion: TargetMotion = target or stationary_target()
        self.faults = config.faults
        #: lose_commands(): command id -> how many more to lose; how many were lost
        self._commands_to_lose: dict[int, int] = {}
        self.commands_lost = 0
        #: lose_acks(): command id -> how many more answers to lose; how many were lost
        self._acks_to_lose: dict[int, int] = {}
        self.acks_lost = 0
        self.setpoint_listener: Callable[[SetpointRecord], None] | None = None
        #: Sees every outgoing datagram (tests decode acks and telemetry from it).
        self.tap: Callable[[bytes], None] | None = None
        self.params = ParamStore(config.param_values())
        self._loss = config.loss_fraction
        self._rng = random.Random(config.loss_seed)
        self.rc_present = config.rc_present
        t0 = self._clock.now()
        self._t0 = t0
        self._ready_at_s = t0 + config.boot_s
        self._ready = config.boot_s <= 0
        # the EKF origin: the first fix after power-on, at the configured reference
        # (home_lat/lon/alt) plus the offset; a start position away from it is where the
        # vehicle was carried to after the fix
        self.local_frame = LocalFrame(tuple(config.origin_offset_ned_m), t0, config.z_drift_m_s)
        self._home_true: tuple[float, float, float] | None = None
        self._armed = False
        self._mode = Px4Mode.LOITER
        boot_reason = "boot"
        yaw0 = wrap_pi(config.start_yaw_rad)
        if config.starts_airborne and config.is_fixedwing:
            alt = config.takeoff_alt_m
            v = self._fw_params().airspeed_m_s if config.fixedwing_offboard == "px4" \
                else config.profile.cruise_speed_m_s
            self._body = BodyState(t0, config.start_north_m, config.start_east_m, -alt,
                                   v * math.cos(yaw0) + config.wind_north_m_s,
                                   v * math.sin(yaw0) + config.wind_east_m_s, 0.0, yaw0,
                                   0.0, False)
            self._armed = True
            # armed and launched at the launch site: home is there
            self._home_true = (0.0, 0.0, 0.0)
            boot_reason = "airborne start (launched, then handed over in hold)"
        elif config.starts_airborne:
            self._body = BodyState(t0, config.start_north_m, config.start_east_m,
                                   -config.takeoff_alt_m, yaw_rad=yaw0, on_ground=False)
            self._armed = True
            self._home_true = (0.0, 0.0, 0.0)
            boot_reason = "airborne start"
        else:
            self._body = BodyState(t0, config.start_north_m, config.start_east_m, 0.0,
                                   yaw_rad=yaw0, on_ground=True)
            if self._ready:
                self._home_true = (config.start_north_m, config.start_east_m, 0.0)
        self._hold_ned: tuple[float, float, float] = (self._body.north_m, self._body.east_m,
                                                       self._body.down_m)
        if self._armed and config.is_fixedwing:
            self._hold_ned = self._loiter_centre()
        self.mode_history: list[ModeChange] = [
            ModeChange(t0, time.monotonic(), Px4Mode.LOITER, boot_reason)]
        self._takeoff_target_m = config.takeoff_alt_m
        self._takeoff_pending = False
        self._setpoint: SetpointRecord | None = None
        self._landed_at_s: float | None = None
        self._link_down_until_s = -math.inf
        self._uplink_down_until_s = -math.inf
        self._failsafe: str | None = None
        self._failsafe_return_to: Px4Mode | None = None
        self._terminated = False
        self._geofence_breached = False
        self._orbit: tuple[float, float, float, float] | None = None  # n, e, radius, speed
        self._offboard_rejections = config.faults.offboard_rejections
        # the fixed wing's last lateral and vertical commands (frozen when ignored)
        self._fw_roll_sp = 0.0
        self._fw_vd_sp = 0.0
        self._fw_course_hold: tuple[float, float, float] | None = None  # n, e, course
        self._ignored_logged = False
        self.ignored_setpoints = 0
        self.invalid_setpoints = 0
        # streams and gimbal
        self.gimbal_manager: GimbalManager | None = None
        manager = config.gimbal and self.params.get_int("MNT_MODE_IN") in (0, 4) \
            and self.params.get_int("MNT_MODE_OUT") in (0, 2)
        if manager:
            self.gimbal_manager = GimbalManager(t0, tilt_rad=math.radians(config.gimbal_tilt_deg))
        self.streams = StreamTable(config.streams, config.heartbeat_hz, config.telemetry_hz,
                                   config.status_hz, config.physics_hz,
                                   disabled=() if manager else GIMBAL_STREAMS)
        self._due_s: dict[int, float] = {}
        self._statustext_sent_s: dict[str, float] = {}
        self.statustexts: list[StatusTextRecord] = []
        self.packets_in = 0
        self.packets_out = 0
        self.packets_lost_in = 0
        self.packets_lost_out = 0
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
        """Stop the task, drop delayed acks and close the socket. Idempotent."""
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
        self._outbox.clear()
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

    def drop_uplink(self, duration_s: float) -> None:
        """Drop only what the ground station sends (setpoints, commands) for `duration_s`:
        a radio that still brings the telemetry down."""
        self._uplink_down_until_s = self._clock.now() + max(0.0, duration_s)
        log.info("fault: uplink down for %.1f s", duration_s)

    @property
    def link_up(self) -> bool:
        return self._clock.now() >= self._link_down_until_s

    def set_loss(self, fraction: float) -> None:
        """Lose this fraction of the datagrams each way (0: none), at random."""
        if not (math.isfinite(fraction) and 0.0 <= fraction < 1.0):
            raise ConfigError(f"loss fraction must be in [0, 1), got {fraction}")
        self._loss = fraction
        log.info("fault: packet loss %.0f %%", 100 * fraction)

    def set_deny_offboard(self, deny: bool = True) -> None:
        self.faults = replace(self.faults, deny_offboard=deny)

    def reject_offboard(self, times: int) -> None:
        """Answer the next `times` offboard switches TEMPORARILY_REJECTED."""
        self._offboard_rejections = max(0, int(times))

    def lose_acks(self, command_id: int, times: int) -> None:
        """Lose the next `times` COMMAND_ACKs of `command_id` on the way out: the command
        is carried out, its answer never arrives."""
        self._acks_to_lose[int(command_id)] = max(0, int(times))
        log.info("fault: the next %d answers to command %d lost", times, command_id)

    def lose_commands(self, command_id: int, times: int) -> None:
        """Lose the next `times` COMMAND_LONG/COMMAND_INT with `command_id` on the way
        in (no effect, no answer), as a lossy radio may: MAVSDK re-sends a command 3 times
        before it reports TIMEOUT, so more than 4 outlast one call."""
        self._commands_to_lose[int(command_id)] = max(0, int(times))
        log.info("fault: the next %d commands %d lost", times, command_id)

    def set_ack_delay(self, delay_s: float) -> None:
        self.faults = replace(self.faults, ack_delay_s=delay_s)

    def set_gps_lost(self, lost: bool = True) -> None:
        self.faults = replace(self.faults, gps_lost=lost)
        log.info("fault: gps %s", "lost" if lost else "back")

    def set_rc_present(self, present: bool = True) -> None:
        """The pilot's RC link comes or goes (PX4's manual modes need it)."""
        self.rc_present = present
        log.info("fault: RC %s", "back" if present else "lost")

    def set_param(self, name: str, value: float) -> float:
        """Change a PX4 parameter in flight, as a ground station's PARAM_SET would (this
        one's, or another's on another link): PX4 sends the changed value out on every
        link (mavlink_parameters.cpp `send_untransmitted`: a parameter_update makes each
        link send the values not yet transmitted), so a PARAM_VALUE goes out here."""
        v = self.params.set(name, value)
        log.info("vehicle %d param %s = %g", self.config.system_id, name, v)
        self._send_param(name)
        return v

    def ekf_reset(self, north_m: float, east_m: float, down_m: float = 0.0) -> None:
        """The estimator resets: the local position jumps by (north, east, down) m."""
        self.local_frame.reset(self._clock.now(), north_m, east_m, down_m)
        log.info("fault: EKF reset, local position jumps (%.1f, %.1f, %.1f) m",
                 north_m, east_m, down_m)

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

    @property
    def failsafe(self) -> str | None:
        """The active failsafe's cause, or None."""
        return self._failsafe

    @property
    def home_true_ned_m(self) -> tuple[float, float, float] | None:
        return self._home_true

    def true_state(self) -> VehicleTruth:
        b = self._body
        east, north, up = ned_to_hpcs(b.north_m, b.east_m, b.down_m)
        ve, vn, vu = ned_to_hpcs(b.vel_north_m_s, b.vel_east_m_s, b.vel_down_m_s)
        return VehicleTruth(b.t_s, east, north, up, ve, vn, vu, b.yaw_rad, self._armed,
                            not b.on_ground, self._mode.name, b.to_uav_state(),
                            b.roll_rad, b.pitch_rad)

    def true_gimbal(self) -> GimbalTruth | None:
        """The gimbal's true attitude, or None for a vehicle without a gimbal manager
        (its camera keeps the fixed mount)."""
        g = self.gimbal_manager
        if g is None:
            return None
        a = g.attitude
        return GimbalTruth(a.t_s, a.pitch_rad, a.yaw_rad, a.roll_rad)

    def target_state(self, t_s: float | None = None) -> TargetState:
        """The true target at t_s (default: now, on the vehicle's clock)."""
        return self.target_motion(self._clock.now() if t_s is None else t_s)

    @property
    def last_setpoint(self) -> SetpointRecord | None:
        return self._setpoint

    # ------------------------------------------------------------------ flight logic

    def _position_valid(self) -> bool:
        return self._ready and not self.faults.gps_lost

    def _set_mode(self, mode: Px4Mode, reason: str) -> None:
        if not reason.startswith("failsafe"):
            # a pilot's or a ground station's choice ends any failsafe
            self._failsafe = None
            self._failsafe_return_to = None
        if mode in (Px4Mode.LOITER, Px4Mode.POSCTL, Px4Mode.ALTCTL):
            self._hold_ned = self._stop_point()
        if mode == Px4Mode.LOITER and self.config.is_fixedwing:
            self._hold_ned = self._loiter_centre()
        if mode in (Px4Mode.POSCTL, Px4Mode.ALTCTL, Px4Mode.STABILIZED, Px4Mode.MANUAL,
                    Px4Mode.ACRO):
            b = self._body
            self._fw_course_hold = (b.north_m, b.east_m, b.course_rad)
        if mode is not self._mode:
            log.info("vehicle %d mode %s -> %s (%s)", self.config.system_id,
                     self._mode.name, mode.name, reason)
        if mode == Px4Mode.OFFBOARD:
            self._ignored_logged = False
        self._mode = mode
        self.mode_history.append(ModeChange(self._clock.now(), time.monotonic(), mode, reason))

    def _enter_failsafe(self, cause: str, mode: Px4Mode | None,
                        return_to: Px4Mode | None = None) -> None:
        """A failsafe acts: switch to `mode` (None: terminate), tell the ground station
        (STATUSTEXT "Failsafe activated", framework.cpp) and flag it in HEARTBEAT."""
        self._failsafe = cause
        self._failsafe_return_to = return_to
        self.statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe activated\t")
        if mode is None:
            self._terminate(f"failsafe: {cause}")
            return
        self._set_mode(mode, f"failsafe: {cause}")

    def _terminate(self, reason: str) -> None:
        """Flight termination: motors off, the vehicle falls (reported as MANUAL with
        MAV_STATE_FLIGHT_TERMINATION, HEARTBEAT.hpp)."""
        self._terminated = True
        self._set_mode(Px4Mode.MANUAL, reason)

    def _offboard_loss_action(self) -> tuple[Px4Mode | None, str]:
        """COM_OBL_RC_ACT, with PX4's fallbacks when the manual modes cannot run."""
        act = self.params.get_int("COM_OBL_RC_ACT")
        manual = {0: Px4Mode.POSCTL, 1: Px4Mode.ALTCTL, 2: Px4Mode.STABILIZED}
        if act in manual or act not in (3, 4, 5, 6, 7):
            mode = manual.get(act, Px4Mode.POSCTL)
            if self.rc_present and (mode != Px4Mode.POSCTL or self._position_valid()):
                return mode, f"COM_OBL_RC_ACT {act}"
            if self.rc_present:
                return Px4Mode.ALTCTL, f"COM_OBL_RC_ACT {act}, no position: Altitude"
            # no manual control: the manual modes cannot run; NAV_RCL_ACT acts
            rcl = self.params.get_int("NAV_RCL_ACT")
            rcl_mode = {1: Px4Mode.LOITER, 2: Px4Mode.RTL, 3: Px4Mode.LAND}.get(rcl, Px4Mode.RTL)
            if rcl == 5:
                return None, "no RC: NAV_RCL_ACT 5 terminate"
            return rcl_mode, f"COM_OBL_RC_ACT {act} without RC: NAV_RCL_ACT {rcl}"
        if act == 6:
            return None, "COM_OBL_RC_ACT 6 terminate"
        if act == 7:
            return Px4Mode.MANUAL, "COM_OBL_RC_ACT 7 disarm"
        return {3: Px4Mode.RTL, 4: Px4Mode.LAND, 5: Px4Mode.LOITER}[act], f"COM_OBL_RC_ACT {act}"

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

    def _loiter_radius_m(self) -> float:
        r = self.params["NAV_LOITER_RAD"]
        if self.config.fixedwing_offboard == "px4":
            return max(r, 1.0)
        return max(r, 1.2 * self.config.profile.min_turn_radius_m)

    def _loiter_centre(self) -> tuple[float, float, float]:
        """Fixed wing: the centre of a clockwise circle through the current position."""
        b = self._body
        r = self._loiter_radius_m()
        right = b.yaw_rad + 0.5 * math.pi
        return (b.north_m + r * math.cos(right), b.east_m + r * math.sin(right), b.down_m)

    def _fw_params(self) -> fw.FwParams:
        p = self.params
        return fw.FwParams(airspeed_m_s=max(p["FW_AIRSPD_TRIM"], 1.0),
                           roll_limit_rad=math.radians(clamp(p["FW_R_LIM"], 5.0, 80.0)),
                           climb_max_m_s=max(p["FW_T_CLMB_MAX"], 0.1),
                           sink_max_m_s=max(p["FW_T_SINK_MAX"], 0.1))

    def _home(self) -> tuple[float, float, float]:
        return self._home_true if self._home_true is not None else (0.0, 0.0, 0.0)

    # ---- multicopter and "velocity" fixed wing: velocity guidance

    def _offboard_guidance(self, now: float) -> Guidance:
        sp = self._setpoint
        if sp is None:
            return HOLD_STILL
        b = self._body
        lim = self.config.limits
        vmax = self._mc_speed_max()
        pos = self._true_pos(sp)
        if sp.vel_ned_m_s is not None:
            vn, ve, vd = sp.vel_ned_m_s
            if pos is not None:  # position with velocity feed-forward
                pg = velocity_to_point(b, *pos, vmax, lim)
                vn, ve, vd = vn + pg.vel_north_m_s, ve + pg.vel_east_m_s, vd + pg.vel_down_m_s
            g = Guidance(vn, ve, vd, sp.yaw_rad, sp.yaw_rate_rad_s)
        elif pos is not None:
            pg = velocity_to_point(b, *pos, vmax, lim)
            g = replace(pg, yaw_rad=sp.yaw_rad, yaw_rate_rad_s=sp.yaw_rate_rad_s)
        elif sp.acc_ned_m_s2 is not None:
            # an acceleration alone: the velocity it leads to within the loop's lag
            an, ae, ad = sp.acc_ned_m_s2
            tau = lim.velocity_tau_s
            g = Guidance(b.vel_north_m_s + an * tau, b.vel_east_m_s + ae * tau,
                         b.vel_down_m_s + ad * tau, sp.yaw_rad, sp.yaw_rate_rad_s)
        else:
            g = Guidance(yaw_rad=sp.yaw_rad, yaw_rate_rad_s=sp.yaw_rate_rad_s)
        return g

    def _true_pos(self, sp: SetpointRecord) -> tuple[float, float, float] | None:
        """A setpoint's local position in the truth frame (the vehicle flies its estimate)."""
        if sp.pos_ned_m is None:
            return None
        return self.local_frame.to_true(*sp.pos_ned_m, self._clock.now())

    def _mc_speed_max(self) -> float:
        return min(self.config.profile.max_speed_m_s, max(self.params["MPC_XY_VEL_MAX"], 0.1))

    def _guidance(self, now: float) -> Guidance:
        """The flight-mode logic: what the airframe is asked to do this step."""
        cfg, b, lim = self.config, self._body, self.config.limits
        fwing = cfg.is_fixedwing
        mode = self._mode
        if not self._armed or self._terminated:
            return HOLD_STILL
        if mode == Px4Mode.OFFBOARD:
            return self._offboard_guidance(now)
        if mode == Px4Mode.TAKEOFF:
            vd = -lim.climb_max_m_s if b.altitude_m < self._takeoff_target_m else 0.0
            if fwing:
                return Guidance(yaw_rad=b.yaw_rad, vel_down_m_s=vd)
            return velocity_to_point(b, self._hold_ned[0], self._hold_ned[1],
                                     -self._takeoff_target_m, cfg.profile.cruise_speed_m_s, lim)
        if mode == Px4Mode.ORBIT and self._orbit is not None and not fwing:
            return self._orbit_guidance()
        if mode in (Px4Mode.LOITER, Px4Mode.POSCTL, Px4Mode.ALTCTL, Px4Mode.MANUAL,
                    Px4Mode.MISSION, Px4Mode.READY, Px4Mode.STABILIZED, Px4Mode.ACRO,
                    Px4Mode.ORBIT):
            if b.on_ground:
                return HOLD_STILL
            n, e, d = self._hold_ned
            if fwing:
                vd = _height_rate(b.down_m, d, lim)
                if mode in (Px4Mode.LOITER, Px4Mode.ORBIT):
                    return Guidance(vel_down_m_s=vd, yaw_rate_rad_s=loiter_turn_rate_rad_s(
                        b, n, e, self._loiter_radius_m(), cfg.profile.cruise_speed_m_s, lim))
                # the pilot flies straight and level, sticks centred
                return Guidance(yaw_rad=b.yaw_rad, vel_down_m_s=vd)
            return velocity_to_point(b, n, e, d, cfg.profile.cruise_speed_m_s, lim)
        if mode == Px4Mode.RTL:
            return self._rtl_guidance()
        if mode == Px4Mode.LAND:
            land_speed = self.params["MPC_LAND_SPEED"]
            if fwing:
                n, e, _d = self._hold_ned
                return Guidance(vel_down_m_s=land_speed,
                                yaw_rate_rad_s=loiter_turn_rate_rad_s(
                                    b, n, e, self._loiter_radius_m(),
                                    cfg.profile.cruise_speed_m_s, lim))
            g = velocity_to_point(b, self._hold_ned[0], self._hold_ned[1], b.down_m,
                                  cfg.profile.cruise_speed_m_s, lim)
            return replace(g, vel_down_m_s=land_speed)
        return HOLD_STILL

    def _orbit_guidance(self) -> Guidance:
        """Multicopter orbit: the tangent speed, a radial correction, nose to the centre."""
        assert self._orbit is not None
        cn, ce, radius, speed = self._orbit
        b, lim = self._body, self.config.limits
        dn, de = b.north_m - cn, b.east_m - ce
        r_now = math.hypot(dn, de)
        if r_now < 0.5:   # at the centre: fly out along the nose
            un, ue = math.cos(b.yaw_rad), math.sin(b.yaw_rad)
        else:
            un, ue = dn / r_now, de / r_now
        # clockwise tangent (-ue, un) at `speed`, plus P on the radius error
        k = lim.position_gain_1_s
        vn = -ue * speed - k * (r_now - radius) * un
        ve = un * speed - k * (r_now - radius) * ue
        vd = _height_rate(b.down_m, self._hold_ned[2], lim)
        return Guidance(vn, ve, vd, yaw_rad=math.atan2(-de, -dn))

    def _rtl_guidance(self) -> Guidance:
        cfg, b, lim = self.config, self._body, self.config.limits
        rtl_alt = self.params["RTL_RETURN_ALT"]
        hn, he, _hd = self._home()
        dist = math.hypot(b.north_m - hn, b.east_m - he)
        if cfg.is_fixedwing:
            # fly home at the return altitude and circle there (PX4 fixed-wing RTL)
            vd = _height_rate(b.down_m, -rtl_alt, lim)
            if dist < 1.5 * self._loiter_radius_m():
                return Guidance(vel_down_m_s=vd, yaw_rate_rad_s=loiter_turn_rate_rad_s(
                    b, hn, he, self._loiter_radius_m(), cfg.profile.cruise_speed_m_s, lim))
            return Guidance(yaw_rad=heading_of(he - b.east_m, hn - b.north_m), vel_down_m_s=vd)
        climb_to = -max(rtl_alt, b.altitude_m)
        v = cfg.profile.cruise_speed_m_s
        land_speed = self.params["MPC_LAND_SPEED"]
        if dist > _RTL_ARRIVED_M:
            if b.altitude_m < rtl_alt - 0.5:  # climb first, then fly home
                return velocity_to_point(b, b.north_m, b.east_m, climb_to, v, lim)
            return velocity_to_point(b, hn, he, b.down_m, v, lim)
        g = velocity_to_point(b, hn, he, b.down_m, v, lim)
        return replace(g, vel_down_m_s=land_speed)

    # ---- the PX4 fixed wing: lateral command and vertical speed

    def _fw_px4_control(self, now: float, p: fw.FwParams) -> tuple[float, float]:
        """(bank setpoint, vertical speed) of PX4's fixed-wing controllers this step."""
        b, mode = self._body, self._mode
        wn, we = self.config.wind_north_m_s, self.config.wind_east_m_s
        hold = self._hold_ned

        def fly(cmd: fw.LateralCommand, vd: float) -> tuple[float, float]:
            return fw.roll_setpoint(b, cmd, p, wn, we), vd

        radius = self._loiter_radius_m()
        if mode == Px4Mode.OFFBOARD:
            return self._fw_offboard(now, p)
        if mode == Px4Mode.TAKEOFF:
            # climb along the launch heading to MIS_TAKEOFF_ALT (FW takeoff mode)
            n, e, course = self._fw_course_hold or (b.north_m, b.east_m, b.yaw_rad)
            vd = -p.climb_max_m_s if b.altitude_m < self._takeoff_target_m else 0.0
            return fly(fw.PathCommand(n, e, math.cos(course), math.sin(course)), vd)
        if mode in (Px4Mode.LOITER, Px4Mode.ORBIT):
            return fly(fw.LoiterCommand(hold[0], hold[1], radius),
                       fw.climb_rate_to(b, hold[2], p))
        if mode == Px4Mode.POSCTL:
            # sticks centred: course hold along the line it flew when the mode engaged,
            # altitude hold
            n, e, course = self._fw_course_hold or (b.north_m, b.east_m, b.course_rad)
            return fly(fw.PathCommand(n, e, math.cos(course), math.sin(course)),
                       fw.climb_rate_to(b, hold[2], p))
        if mode in (Px4Mode.ALTCTL, Px4Mode.STABILIZED, Px4Mode.MANUAL, Px4Mode.ACRO,
                    Px4Mode.MISSION, Px4Mode.READY):
            # wings level; altitude held only in ALTCTL
            vd = fw.climb_rate_to(b, hold[2], p) if mode == Px4Mode.ALTCTL else 0.0
            return fly(fw.RollCommand(0.0), vd)
        if mode == Px4Mode.RTL:
            hn, he, _ = self._home()
            vd = fw.climb_rate_to(b, -self.params["RTL_RETURN_ALT"], p)
            dn, de = hn - b.north_m, he - b.east_m
            dist = math.hypot(dn, de)
            if dist < 1.5 * radius:
                return fly(fw.LoiterCommand(hn, he, radius), vd)
            return fly(fw.PathCommand(hn, he, dn / dist, de / dist), vd)
        if mode == Px4Mode.LAND:
            return fly(fw.LoiterCommand(hold[0], hold[1], radius),
                       min(self.params["MPC_LAND_SPEED"], p.sink_max_m_s))
        return self._fw_roll_sp, self._fw_vd_sp

    def _fw_offboard(self, now: float, p: fw.FwParams) -> tuple[float, float]:
        """PX4 fixed-wing offboard (the module docstring): path, loiter or ignored."""
        b = self._body
        sp = self._setpoint
        wn, we = self.config.wind_north_m_s, self.config.wind_east_m_s
        kind = sp.kind if sp is not None else "none"
        pos = self._true_pos(sp) if sp is not None else None
        if sp is not None and pos is not None and all(math.isfinite(v) for v in pos):
            vd = fw.climb_rate_to(b, pos[2], p)
            if sp.vel_ned_m_s is not None:
                vn, ve, _ = sp.vel_ned_m_s
                speed = math.hypot(vn, ve)
                if speed < 1e-3:
                    # degenerate: no direction, keep the last command (navigatePathTangent)
                    return self._fw_roll_sp, vd
                curvature = 0.0
                if sp.acc_ned_m_s2 is not None:
                    an, ae, _ = sp.acc_ned_m_s2
                    tn, te = vn / speed, ve / speed
                    along = an * tn + ae * te
                    a_perp_n, a_perp_e = an - along * tn, ae - along * te
                    # κ = (v̂ × a_n) / |v|²: positive for a clockwise (right) turn
                    cross = tn * a_perp_e - te * a_perp_n
                    curvature = cross / (speed * speed)
                    if self.config.fixedwing_curvature_ff == "inverted":
                        curvature = -curvature
                cmd: fw.LateralCommand = fw.PathCommand(pos[0], pos[1], vn / speed,
                                                        ve / speed, curvature)
            else:
                cmd = fw.LoiterCommand(pos[0], pos[1], self._loiter_radius_m())
            return fw.roll_setpoint(b, cmd, p, wn, we), vd
        # velocity-only or acceleration-only: not supported by PX4's fixed wing; nothing
        # is published, the aircraft keeps its last bank and climb
        if sp is not None:
            self.ignored_setpoints += 1
            if not self._ignored_logged:
                self._ignored_logged = True
                log.warning("vehicle %d fixed wing: %s-only offboard setpoint not supported by "
                            "PX4 (FW_POSCTRL_MODE_OTHER): ignored, keeping bank %.0f° and "
                            "climb %.1f m/s", self.config.system_id, kind,
                            math.degrees(self._fw_roll_sp), -self._fw_vd_sp)
        return self._fw_roll_sp, self._fw_vd_sp

    # ---- failsafes and the step

    def _scheduled_faults(self, now: float) -> None:
        f = self.faults
        if f.link_drop_at_s is not None and now - self._t0 >= f.link_drop_at_s:
            self.faults = f = replace(f, link_drop_at_s=None)
            self.drop_link(f.link_drop_for_s)
        if f.pilot_takeover_at_s is not None and now - self._t0 >= f.pilot_takeover_at_s:
            self.faults = f = replace(f, pilot_takeover_at_s=None)
            self.pilot_takeover()
        if f.ekf_reset_at_s is not None and now - self._t0 >= f.ekf_reset_at_s:
            self.faults = replace(f, ekf_reset_at_s=None)
            self.ekf_reset(*f.ekf_reset_ned_m)

    def _failsafes(self, now: float) -> None:
        b = self._body
        loss_t = self.params["COM_OF_LOSS_T"]
        sp_age = math.inf if self._setpoint is None else now - self._setpoint.t_s
        if self._mode == Px4Mode.OFFBOARD and sp_age > loss_t and self._armed:
            mode, why = self._offboard_loss_action()
            log.warning("vehicle %d offboard setpoints lost for %.1f s: %s", self.config.system_id,
                        sp_age, why)
            self._enter_failsafe("offboard setpoints lost", mode, return_to=Px4Mode.OFFBOARD)
            if why.endswith("disarm"):
                self._armed = False   # motors off in the air: it falls
        elif (self._failsafe == "offboard setpoints lost"
              and self._failsafe_return_to == Px4Mode.OFFBOARD and sp_age <= loss_t
              and self._armed and not self._terminated):
            # the mode fallback clears when the condition clears (failsafe.cpp
            # checkModeFallback, cleared WhenConditionClears): back to offboard
            self._set_mode(Px4Mode.OFFBOARD, "failsafe cleared: offboard setpoints back")
            self._failsafe = None
            self._failsafe_return_to = None
        if self.faults.gps_lost and not b.on_ground and self._mode in _AIRBORNE_MODES \
                and not self._terminated:
            self._enter_failsafe("position lost", Px4Mode.LAND)
        self._geofence(now)

    def _geofence(self, now: float) -> None:
        """GF_MAX_HOR_DIST / GF_MAX_VER_DIST from home, GF_ACTION (geofence.cpp)."""
        b = self._body
        hor, ver = self.params["GF_MAX_HOR_DIST"], self.params["GF_MAX_VER_DIST"]
        if not self._armed or b.on_ground or self._home_true is None or (hor <= 0 and ver <= 0):
            self._geofence_breached = False
            return
        hn, he, hd = self._home_true
        out = (hor > 0 and math.hypot(b.north_m - hn, b.east_m - he) > hor) or \
              (ver > 0 and hd - b.down_m > ver)
        if out and not self._geofence_breached:
            act = self.params.get_int("GF_ACTION")
            modes = {2: Px4Mode.LOITER, 3: Px4Mode.RTL, 5: Px4Mode.LAND}
            if act in modes:
                self._enter_failsafe("geofence", modes[act])
            elif act == 4:
                self._enter_failsafe("geofence", None)
        self._geofence_breached = out

    def _step(self, now: float) -> None:
        cfg = self.config
        self._scheduled_faults(now)
        if not self._ready and now >= self._ready_at_s:
            self._ready = True
            if self._home_true is None and self._body.on_ground:
                b = self._body
                self._home_true = (b.north_m, b.east_m, b.down_m)
            log.info("vehicle %d ready (estimator has a fix)", cfg.system_id)
        dt = now - self._body.t_s
        if dt <= 0:
            return
        dt = min(dt, 0.2)  # a stalled loop does not teleport the vehicle
        self._failsafes(now)
        was_in_air = not self._body.on_ground
        if was_in_air and (self._terminated or not self._armed):
            body = self._step_falling(dt)
        elif cfg.is_fixedwing and cfg.fixedwing_offboard == "px4":
            p = self._fw_params()
            flying = self._armed and (was_in_air or self._mode == Px4Mode.TAKEOFF)
            if flying:
                self._fw_roll_sp, self._fw_vd_sp = self._fw_px4_control(now, p)
            body = fw.step_fixedwing_px4(self._body, self._fw_roll_sp, self._fw_vd_sp, p, dt,
                                         cfg.wind_north_m_s, cfg.wind_east_m_s, flying=flying)
        else:
            g = self._guidance(now)
            if cfg.profile.can_hover:
                body = step_multicopter(self._body, g, cfg.profile, cfg.limits, dt,
                                        speed_max_m_s=self._mc_speed_max())
            else:
                flying = self._armed and (was_in_air or self._mode == Px4Mode.TAKEOFF)
                body = step_fixedwing(self._body, g, cfg.profile, cfg.limits, dt,
                                      cfg.wind_north_m_s, cfg.wind_east_m_s, flying=flying)
        self._body = replace(body, t_s=now)
        if self.gimbal_manager is not None:
            self.gimbal_manager.step(now, self._body.yaw_rad)
        if self._mode == Px4Mode.TAKEOFF and self._armed and self._body.altitude_m >= \
                self._takeoff_target_m - _TAKEOFF_DONE_M:
            self._set_mode(Px4Mode.LOITER, "takeoff complete")
        if self._mode == Px4Mode.RTL and cfg.profile.can_hover and was_in_air \
                and self._body.on_ground:
            self._set_mode(Px4Mode.LAND, "rtl: landed")
        if was_in_air and self._body.on_ground:
            self._landed_at_s = now
            log.info("vehicle %d touched down", cfg.system_id)
        disarm_after = self.params["COM_DISARM_LAND"]
        if (self._armed and self._body.on_ground and self._landed_at_s is not None
                and disarm_after >= 0 and now - self._landed_at_s >= disarm_after):
            self._armed = False
            self._landed_at_s = None
            log.info("vehicle %d auto-disarmed after landing", cfg.system_id)
        if self._terminated and self._body.on_ground and self._armed:
            self._armed = False

    def _step_falling(self, dt: float) -> BodyState:
        """Motors off: the vehicle falls (terminal descent of a small airframe, 10 m/s)."""
        b = self._body
        if b.on_ground:
            return replace(b, vel_north_m_s=0.0, vel_east_m_s=0.0, vel_down_m_s=0.0)
        vd = min(b.vel_down_m_s + fw.G_M_S2 * dt, 10.0)
        d1 = b.down_m + vd * dt
        n1 = b.north_m + b.vel_north_m_s * dt
        e1 = b.east_m + b.vel_east_m_s * dt
        if d1 >= 0.0:
            return BodyState(b.t_s + dt, n1, e1, 0.0, yaw_rad=b.yaw_rad, on_ground=True)
        decay = math.exp(-dt / 2.0)
        return replace(b, north_m=n1, east_m=e1, down_m=d1, vel_north_m_s=b.vel_north_m_s * decay,
                       vel_east_m_s=b.vel_east_m_s * decay, vel_down_m_s=vd, yaw_rate_rad_s=0.0)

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
        self._flush_outbox(now)
        self._send_due(now)

    def _send_bytes(self, buf: bytes) -> None:
        if not self.link_up:
            return
        if self._loss > 0 and self._rng.random() < self._loss:
            self.packets_lost_out += 1
            return
        self.packets_out += 1
        if self.tap is not None:
            self.tap(buf)
        if self._transport is not None:
            self._transport.sendto(buf, self._remote)

    def _send(self, msg: M.MAVLink_message) -> None:
        self._mav.send(msg)

    def _send_later(self, msg: M.MAVLink_message, delay_s: float) -> None:
        if delay_s <= 0:
            self._send(msg)
            return
        heapq.heappush(self._outbox, (self._clock.now() + delay_s, next(self._seq), msg))

    def _flush_outbox(self, now: float) -> None:
        while self._outbox and self._outbox[0][0] <= now:
            _, _, msg = heapq.heappop(self._outbox)
            self._send(msg)

    def statustext(self, severity: int, text: str) -> None:
        """A STATUSTEXT, as PX4's mavlink_log_* sends it (repeats rate-limited)."""
        now = self._clock.now()
        last = self._statustext_sent_s.get(text, -math.inf)
        if now - last < _STATUSTEXT_REPEAT_S:
            return
        self._statustext_sent_s[text] = now
        self.statustexts.append(StatusTextRecord(now, severity, text))
        self._send(self._mav.statustext_encode(severity, text.encode()[:50]))

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self.link_up or self._clock.now() < self._uplink_down_until_s:
            return
        if self._loss > 0 and self._rng.random() < self._loss:
            self.packets_lost_in += 1
            return
        self._remote = addr  # answer whoever talks to us, as PX4 does on its GCS link
        try:
            msgs = self._mav.parse_buffer(data) or []
        except M.MAVError as exc:  # a corrupt datagram: drop it
            log.debug("bad datagram from %s: %s", addr, exc)
            return
        for msg in msgs:
            self.packets_in += 1
            try:
                self._handle(msg)
            except Exception:  # noqa: BLE001 - one bad message must not kill the vehicle
                log.exception("vehicle %d: error handling %s", self.config.system_id,
                              msg.get_type())

    def _for_me(self, msg: M.MAVLink_message) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.config.system_id) and tc in (0, _COMP_AUTOPILOT)

    def _handle(self, msg: M.MAVLink_message) -> None:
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
            for i, name in enumerate(self.params.names()):
                self._send_param(name, i)
        elif mtype == "PARAM_SET":
            self._on_param_set(msg)
        elif mtype == "GIMBAL_MANAGER_SET_ATTITUDE":
            self._on_gimbal_set_attitude(msg)
        elif mtype == "GIMBAL_MANAGER_SET_PITCHYAW":
            self._on_gimbal_set_pitchyaw(msg)

    # ---- setpoints

    def _on_setpoint(self, msg: M.MAVLink_message) -> None:
        now = self._clock.now()
        mask = msg.type_mask
        pos = None if mask & _IGNORE_POS == _IGNORE_POS else (msg.x, msg.y, msg.z)
        vel = None if mask & _IGNORE_VEL == _IGNORE_VEL else (msg.vx, msg.vy, msg.vz)
        acc = None if mask & _IGNORE_ACC == _IGNORE_ACC else (msg.afx, msg.afy, msg.afz)
        yaw = None if mask & _IGNORE_YAW else msg.yaw
        yaw_rate = None if mask & _IGNORE_YAW_RATE else msg.yaw_rate
        raw = [v for t in (pos, vel, acc) if t is not None for v in t]
        raw += [v for v in (yaw, yaw_rate) if v is not None]
        if not all(math.isfinite(v) for v in raw):   # before any math on them
            log.debug("non-finite setpoint dropped")
            return
        if pos is not None and mask & _IGNORE_POS:
            # a position with one axis ignored: PX4 keeps the others as NaN; we keep the
            # horizontal position only when both axes are there, the height from now
            b = self._body
            ln, le, ld = self.local_frame.to_local(b.north_m, b.east_m, b.down_m, now)
            pos = (ln if mask & _IGNORE_X else pos[0], le if mask & _IGNORE_Y else pos[1],
                   ld if mask & _IGNORE_Z else pos[2])
        if pos is None and vel is None and acc is None:
            # mavlink_receiver.cpp: no position, velocity or acceleration
            self.invalid_setpoints += 1
            self.statustext(M.MAV_SEVERITY_CRITICAL, "SET_POSITION_TARGET_LOCAL_NED invalid")
            return
        if acc is not None and mask & _FORCE_SET:
            self.invalid_setpoints += 1
            self.statustext(M.MAV_SEVERITY_CRITICAL,
                            "SET_POSITION_TARGET_LOCAL_NED force not supported")
            return
        if yaw is not None:
            yaw = wrap_pi(yaw)
        if msg.coordinate_frame in _BODY_FRAMES:
            psi = self._body.yaw_rad
            c, s = math.cos(psi), math.sin(psi)
            if vel is not None:
                vel = (c * vel[0] - s * vel[1], s * vel[0] + c * vel[1], vel[2])
            if acc is not None:
                acc = (c * acc[0] - s * acc[1], s * acc[0] + c * acc[1], acc[2])
            if pos is not None:
                b = self._body
                ln, le, ld = self.local_frame.to_local(b.north_m, b.east_m, b.down_m, now)
                pos = (ln + c * pos[0] - s * pos[1], le + s * pos[0] + c * pos[1], ld + pos[2])
            if yaw is not None:
                yaw = wrap_pi(psi + yaw)
        elif msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED and pos is not None:
            b = self._body
            ln, le, ld = self.local_frame.to_local(b.north_m, b.east_m, b.down_m, now)
            pos = (ln + pos[0], le + pos[1], ld + pos[2])
        vals = [v for t in (pos, vel, acc) if t is not None for v in t]
        vals += [v for v in (yaw, yaw_rate) if v is not None]
        if not all(math.isfinite(v) for v in vals):
            log.debug("non-finite setpoint dropped")
            return
        rec = SetpointRecord(now, time.monotonic(), pos, vel, yaw, yaw_rate, acc, mask,
                             msg.coordinate_frame)
        self._setpoint = rec
        self.setpoints_received += 1
        if self.setpoint_listener is not None:
            self.setpoint_listener(rec)

    # ---- commands

    @staticmethod
    def _lose(table: dict[int, int], command: int) -> bool:
        """One of `command`'s losses in `table` (lose_commands, lose_acks) taken, if any
        is left."""
        if table.get(command, 0) <= 0:
            return False
        table[command] -= 1
        return True

    def _ack(self, msg: M.MAVLink_message, command: int, result: int) -> None:
        if self._lose(self._acks_to_lose, command):
            self.acks_lost += 1
            return
        ack = self._mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                           msg.get_srcComponent())
        self._send_later(ack, self.config.ack_latency_s + self.faults.ack_delay_s)

    def _on_command(self, msg: M.MAVLink_message) -> None:
        cmd = msg.command
        if self._lose(self._commands_to_lose, cmd):
            self.commands_lost += 1
            log.info("vehicle %d command %d lost (fault)", self.config.system_id, cmd)
            return
        if msg.get_type() == "COMMAND_INT":
            # COMMAND_INT carries x, y as degrees·1e7 and z as a float
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7,
                 msg.z)
        else:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                 msg.param7)
        result = self._command_result(cmd, p, msg)
        log.debug("vehicle %d command %d %s -> %d", self.config.system_id, cmd, p, result)
        self._ack(msg, cmd, result)

    def _command_result(self, cmd: int, p: tuple[float, ...], msg: M.MAVLink_message) -> int:
        ok, rejected = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED
        in_air = not self._body.on_ground
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if not math.isfinite(p[0]):
                return M.MAV_RESULT_DENIED
            if p[0] >= 0.5:
                if self._armed:
                    return ok
                if not self._prearm_ok():
                    self.statustext(M.MAV_SEVERITY_CRITICAL,
                                    "Arming denied: Resolve system health failures first\t")
                    return rejected
                self._arm()
                return ok
            if in_air and _int_param(p[1]) != _FORCE_DISARM_MAGIC:
                return rejected
            self._armed = False
            self._terminated = False
            self._failsafe = None
            log.info("vehicle %d disarmed", self.config.system_id)
            return ok
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return self._start_takeoff(p[6])
        if cmd == M.MAV_CMD_NAV_LAND:
            if in_air:
                self._set_mode(Px4Mode.LAND, "command")
            return ok
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._request_mode(Px4Mode.RTL)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            main, sub = _int_param(p[1]), _int_param(p[2])
            if main is None or sub is None:
                return M.MAV_RESULT_DENIED
            return self._on_set_mode(main, sub)
        if cmd == M.MAV_CMD_DO_ORBIT:
            return self._on_orbit(p)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _int_param(p[0])
            if msg_id is None:
                return M.MAV_RESULT_DENIED
            return self._request_message(msg_id, p[1])
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_autopilot_version()
            return ok
        if cmd == M.MAV_CMD_GET_HOME_POSITION:
            self._send_home()
            return ok
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id = _int_param(p[0])
            if msg_id is None or not math.isfinite(p[1]):
                return M.MAV_RESULT_DENIED
            res = self.streams.set_interval(msg_id, p[1])
            if res.result == ok:
                self._due_s.pop(msg_id, None)
                log.info("vehicle %d message %d at %.2f Hz", self.config.system_id, msg_id,
                         res.rate_hz)
            return res.result
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _int_param(p[0])
            if msg_id is None:
                return M.MAV_RESULT_DENIED
            self._send(self._mav.message_interval_encode(msg_id, self.streams.interval_us(msg_id)))
            return ok
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            return ok
        if cmd == M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
            g = self.gimbal_manager
            if g is None:
                return M.MAV_RESULT_UNSUPPORTED
            return ok if g.configure(msg.get_srcSystem(), msg.get_srcComponent(), p[0], p[1]) \
                else M.MAV_RESULT_DENIED
        if cmd == M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
            g = self.gimbal_manager
            if g is None:
                return M.MAV_RESULT_UNSUPPORTED
            flags = _int_param(p[4]) or 0
            done = g.set_setpoint(msg.get_srcSystem(), msg.get_srcComponent(),
                                  math.radians(p[0]), math.radians(p[1]), flags)
            return ok if done else M.MAV_RESULT_DENIED
        return M.MAV_RESULT_UNSUPPORTED

    def _prearm_ok(self) -> bool:
        return self._position_valid()

    def _arm(self) -> None:
        self._armed = True
        self._landed_at_s = None
        self._terminated = False
        b = self._body
        # home is set at arming (Commander: home set on arming)
        self._home_true = (b.north_m, b.east_m, b.down_m)
        log.info("vehicle %d armed", self.config.system_id)
        if self._mode == Px4Mode.TAKEOFF and self._takeoff_pending:
            self._begin_takeoff()

    def _start_takeoff(self, alt_amsl_m: float) -> int:
        if self._armed and not self._position_valid() and not self.config.is_fixedwing:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if math.isfinite(alt_amsl_m) and alt_amsl_m > self.config.home_alt_amsl_m:
            self._takeoff_target_m = alt_amsl_m - self.config.home_alt_amsl_m
        else:
            self._takeoff_target_m = self.params["MIS_TAKEOFF_ALT"]
        if not self._armed:
            # a disarmed vehicle takes any mode; the takeoff begins when it is armed
            self._takeoff_pending = True
            self._set_mode(Px4Mode.TAKEOFF, "command")
            return M.MAV_RESULT_ACCEPTED
        self._begin_takeoff()
        return M.MAV_RESULT_ACCEPTED

    def _begin_takeoff(self) -> None:
        b = self._body
        self._takeoff_pending = False
        self._hold_ned = (b.north_m, b.east_m, -self._takeoff_target_m)
        self._fw_course_hold = (b.north_m, b.east_m, b.yaw_rad)
        if self._mode != Px4Mode.TAKEOFF:
            self._set_mode(Px4Mode.TAKEOFF, "command")
            self._fw_course_hold = (b.north_m, b.east_m, b.yaw_rad)
        log.info("vehicle %d taking off to %.1f m", self.config.system_id,
                 self._takeoff_target_m)

    def _can_run(self, mode: Px4Mode) -> bool:
        """Whether PX4 could run the mode now (mode_requirements.cpp)."""
        if mode == Px4Mode.OFFBOARD:
            now = self._clock.now()
            return (self._setpoint is not None
                    and now - self._setpoint.t_s <= self.params["COM_OF_LOSS_T"])
        if mode.is_manual and not self.rc_present:
            return False
        if mode in _NEEDS_POSITION and not self._position_valid():
            return False
        if mode == Px4Mode.RTL and self._home_true is None:
            return False
        return mode != Px4Mode.MISSION   # no mission is ever loaded

    def _request_mode(self, mode: Px4Mode) -> int:
        """A ground station asks for a mode: PX4's UserModeIntention."""
        if self._armed and not self._can_run(mode):
            self.statustext(M.MAV_SEVERITY_CRITICAL,
                            f"Switching to {_mode_text(mode)} is currently not available\t")
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if mode == Px4Mode.TAKEOFF:
            return self._start_takeoff(math.nan)
        self._set_mode(mode, "command")
        return M.MAV_RESULT_ACCEPTED

    def _on_set_mode(self, main: int, sub: int) -> int:
        mode = Px4Mode.from_main_sub(main, sub)
        if mode is None or mode == Px4Mode.READY:
            # PX4 finds no navigation state for it and changes nothing (ACCEPTED)
            return M.MAV_RESULT_ACCEPTED
        if mode == Px4Mode.OFFBOARD:
            if self.faults.deny_offboard:
                return M.MAV_RESULT_DENIED   # a fault: a refusal no retry clears
            if self._offboard_rejections > 0 and self._armed:
                self._offboard_rejections -= 1
                self.statustext(M.MAV_SEVERITY_CRITICAL,
                                "Switching to Offboard is currently not available\t")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            if self.faults.gps_lost and self._armed:
                return M.MAV_RESULT_TEMPORARILY_REJECTED
        if mode == Px4Mode.ORBIT and self._mode != Px4Mode.ORBIT:
            b = self._body
            self._orbit = (b.north_m, b.east_m, 10.0, _ORBIT_SPEED_M_S)
        return self._request_mode(mode)

    def _on_orbit(self, p: tuple[float, ...]) -> int:
        """MAV_CMD_DO_ORBIT: radius (m, negative counter-clockwise: not modelled), speed
        (m/s), centre lat/lon (deg, NaN: here). A fixed wing loiters (Commander: "for fixed
        wings the behaviour of orbit is the same as loiter")."""
        if not self._position_valid() or not self._armed or self._body.on_ground:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        b = self._body
        cn, ce = b.north_m, b.east_m
        if math.isfinite(p[4]) and math.isfinite(p[5]):
            cfg = self.config
            cn, ce, _ = pymap3d.geodetic2ned(p[4], p[5], cfg.home_alt_amsl_m, cfg.home_lat_deg,
                                             cfg.home_lon_deg, cfg.home_alt_amsl_m)
        radius = abs(p[0]) if math.isfinite(p[0]) and abs(p[0]) > 1.0 else \
            max(math.hypot(b.north_m - cn, b.east_m - ce), 5.0)
        speed = abs(p[1]) if math.isfinite(p[1]) and p[1] != 0 else _ORBIT_SPEED_M_S
        if self.config.is_fixedwing:
            self._set_mode(Px4Mode.LOITER, "command")
            self._hold_ned = (float(cn), float(ce), b.down_m)
            return M.MAV_RESULT_ACCEPTED
        self._orbit = (float(cn), float(ce), radius, speed)
        self._hold_ned = (b.north_m, b.east_m, b.down_m)
        self._set_mode(Px4Mode.ORBIT, "command")
        return M.MAV_RESULT_ACCEPTED

    # ---- params

    def _send_param(self, name: str, index: int | None = None) -> None:
        names = self.params.names()
        idx = names.index(name) if index is None else index
        pdef = PX4_PARAM_BY_NAME[name]
        self._send(self._mav.param_value_encode(
            name.encode(), encode_value(pdef, self.params[name]), pdef.mav_type,
            len(names), idx))

    def _on_param_read(self, msg: M.MAVLink_message) -> None:
        names = self.params.names()
        name = _param_name(msg.param_id)
        if 0 <= msg.param_index < len(names):
            name = names[msg.param_index]
        if name in self.params:
            self._send_param(name)
        # PX4 (v1.15) does not answer an unknown name: the sender times out

    def _on_param_set(self, msg: M.MAVLink_message) -> None:
        name = _param_name(msg.param_id)
        pdef = PX4_PARAM_BY_NAME.get(name)
        if pdef is None:
            return  # PX4 ignores unknown parameters; the sender times out
        value = decode_value(pdef, msg.param_value, msg.param_type)
        if value is None:
            return
        self.set_param(name, value)       # answers with the PARAM_VALUE

    # ---- gimbal manager

    def _on_gimbal_set_attitude(self, msg: M.MAVLink_message) -> None:
        g = self.gimbal_manager
        if g is None:
            return
        euler = quaternion_to_euler(list(msg.q))
        if euler is None:
            return
        _roll, pitch, yaw = euler
        g.set_setpoint(msg.get_srcSystem(), msg.get_srcComponent(), pitch, yaw, msg.flags)

    def _on_gimbal_set_pitchyaw(self, msg: M.MAVLink_message) -> None:
        g = self.gimbal_manager
        if g is not None:
            g.set_setpoint(msg.get_srcSystem(), msg.get_srcComponent(), msg.pitch, msg.yaw,
                           msg.flags)

    # ---- telemetry

    def _senders(self) -> dict[int, Callable[[], bool]]:
        return {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._send_heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._send_sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._send_extended_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._send_home,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._send_gps_raw,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._send_origin,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._send_global_position,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._send_local_position,
            M.MAVLINK_MSG_ID_ATTITUDE: self._send_attitude,
            M.MAVLINK_MSG_ID_VFR_HUD: self._send_vfr_hud,
            M.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: self._send_gimbal_attitude,
            M.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: self._send_gimbal_manager_status,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._send_autopilot_version,
            M.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION: self._send_gimbal_manager_info,
            M.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION: self._send_gimbal_device_info,
        }

    def _request_message(self, msg_id: int, param2: float) -> int:
        """MAV_CMD_REQUEST_MESSAGE (mavlink_receiver.cpp `handle_request_message_command`):
        ACCEPTED when the message went out, DENIED when it could not (no home yet, no
        gimbal), UNSUPPORTED for a message the vehicle has no stream for."""
        if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            asked = _int_param(param2)
            if asked is None:
                return M.MAV_RESULT_DENIED
            self._send(self._mav.message_interval_encode(asked, self.streams.interval_us(asked)))
            return M.MAV_RESULT_ACCEPTED
        fn = self._senders().get(msg_id)
        if fn is None:
            return M.MAV_RESULT_UNSUPPORTED
        return M.MAV_RESULT_ACCEPTED if fn() is not False else M.MAV_RESULT_DENIED

    def _send_due(self, now: float) -> None:
        senders = self._senders()
        for msg_id in self.streams.streams():
            period = self.streams.period_s(msg_id)
            if period is None:
                continue
            due = self._due_s.get(msg_id, now)
            if now >= due:
                senders[msg_id]()
                self._due_s[msg_id] = max(due + period, now)

    def _time_boot_ms(self) -> int:
        return int(max(0.0, self._clock.now() - self._t0) * 1000) & 0xFFFFFFFF

    def _send_heartbeat(self) -> bool:
        # base_mode and system_status as PX4's HEARTBEAT stream builds them (HEARTBEAT.hpp)
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        mode = self._mode
        if mode.value[0] == 4:  # AUTO modes
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED \
                | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:
            if mode.is_manual:
                base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if mode != Px4Mode.MANUAL or not self.config.is_fixedwing:
                base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self._armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        mav_type = M.MAV_TYPE_QUADROTOR if self.config.profile.can_hover else M.MAV_TYPE_FIXED_WING
        if self._terminated:
            status = M.MAV_STATE_FLIGHT_TERMINATION
        elif self._armed:
            status = M.MAV_STATE_CRITICAL if self._failsafe else M.MAV_STATE_ACTIVE
        elif self._ready:
            status = M.MAV_STATE_STANDBY
        else:
            status = M.MAV_STATE_UNINIT
        self._send(self._mav.heartbeat_encode(mav_type, M.MAV_AUTOPILOT_PX4, base,
                                              mode.custom_mode, status))
        return True

    def _send_sys_status(self) -> bool:
        health = _SENSORS
        if not self._position_valid():
            health &= ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK)
        # battery: 4S at 15.2 V, 80 % (fields in mV, cA, %)
        self._send(self._mav.sys_status_encode(_SENSORS, _SENSORS, health, 200, 15200, -1,
                                               80, 0, 0, 0, 0, 0, 0))
        return True

    def _send_extended_state(self) -> bool:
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
        return True

    def _geodetic_of(self, n: float, e: float, d: float) -> tuple[float, float, float]:
        cfg = self.config
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, cfg.home_lat_deg, cfg.home_lon_deg,
                                             cfg.home_alt_amsl_m)
        return float(lat), float(lon), float(alt)

    def _geodetic(self) -> tuple[float, float, float]:
        b = self._body
        return self._geodetic_of(b.north_m, b.east_m, b.down_m)

    def _send_home(self) -> bool:
        if self._home_true is None:
            return False
        now = self._clock.now()
        hn, he, hd = self._home_true
        lat, lon, alt = self._geodetic_of(hn, he, hd)
        x, y, z = self.local_frame.to_local(hn, he, hd, now)
        self._send(self._mav.home_position_encode(
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000), x, y, z,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self._time_boot_ms() * 1000)))
        return True

    def _send_origin(self) -> bool:
        if not self._ready:
            return False
        lat, lon, alt = self._geodetic_of(*self.local_frame.origin_ned_m)
        self._send(self._mav.gps_global_origin_encode(round(lat * 1e7), round(lon * 1e7),
                                                      round(alt * 1000),
                                                      int(self._time_boot_ms() * 1000)))
        return True

    def _send_gps_raw(self) -> bool:
        lat, lon, alt = self._geodetic()
        b = self._body
        if not self._position_valid():
            self._send(self._mav.gps_raw_int_encode(self._time_boot_ms() * 1000, 0, 0, 0, 0,
                                                    65535, 65535, 65535, 65535, 0))
            return True
        cog = round(math.degrees(wrap_2pi(b.course_rad)) * 100) % 36000
        self._send(self._mav.gps_raw_int_encode(
            self._time_boot_ms() * 1000, M.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7),
            round(lon * 1e7), round(alt * 1000), 80, 120, round(b.ground_speed_m_s * 100),
            cog, 12))
        return True

    def _send_local_position(self) -> bool:
        if not self._position_valid():
            return False
        b = self._body
        x, y, z = self.local_frame.to_local(b.north_m, b.east_m, b.down_m, self._clock.now())
        self._send(self._mav.local_position_ned_encode(
            self._time_boot_ms(), x, y, z, b.vel_north_m_s, b.vel_east_m_s, b.vel_down_m_s))
        return True

    def _send_global_position(self) -> bool:
        if not self._position_valid():
            return False
        b = self._body
        lat, lon, alt = self._geodetic()
        # relative altitude: above home (GLOBAL_POSITION_INT.relative_alt)
        rel = -(b.down_m - self._home()[2])
        hdg = round(math.degrees(wrap_2pi(b.yaw_rad)) * 100) % 36000
        self._send(self._mav.global_position_int_encode(
            self._time_boot_ms(), round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            round(rel * 1000), round(b.vel_north_m_s * 100),
            round(b.vel_east_m_s * 100), round(b.vel_down_m_s * 100), hdg))
        return True

    def _send_attitude(self) -> bool:
        b = self._body
        self._send(self._mav.attitude_encode(self._time_boot_ms(), b.roll_rad, b.pitch_rad,
                                             b.yaw_rad, 0.0, 0.0, b.yaw_rate_rad_s))
        return True

    def _send_vfr_hud(self) -> bool:
        b = self._body
        cfg = self.config
        air = self._fw_params().airspeed_m_s if cfg.is_fixedwing and \
            cfg.fixedwing_offboard == "px4" else b.ground_speed_m_s
        _lat, _lon, alt = self._geodetic()
        heading = round(math.degrees(wrap_2pi(b.yaw_rad))) % 360
        self._send(self._mav.vfr_hud_encode(air if not b.on_ground else 0.0,
                                            b.ground_speed_m_s, heading,
                                            60 if self._armed and not b.on_ground else 0,
                                            alt, -b.vel_down_m_s))
        return True

    def _send_gimbal_attitude(self) -> bool:
        g = self.gimbal_manager
        if g is None:
            return False
        a = g.attitude
        flags = (M.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | M.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
                 | M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)
        q = euler_to_quaternion(a.roll_rad, a.pitch_rad, a.yaw_rad)
        self._send(self._mav.gimbal_device_attitude_status_encode(
            0, 0, self._time_boot_ms(), flags, q, 0.0, a.pitch_rate_rad_s, a.yaw_rate_rad_s, 0,
            math.nan, math.nan, GIMBAL_DEVICE_ID))
        return True

    def _send_gimbal_manager_status(self) -> bool:
        g = self.gimbal_manager
        if g is None:
            return False
        ps, pc = g.primary
        self._send(self._mav.gimbal_manager_status_encode(
            self._time_boot_ms(), M.GIMBAL_MANAGER_FLAGS_ROLL_LOCK
            | M.GIMBAL_MANAGER_FLAGS_PITCH_LOCK, GIMBAL_DEVICE_ID, ps, pc, 0, 0))
        return True

    def _gimbal_caps(self) -> int:
        return (M.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_LOCK
                | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW
                | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK)

    def _send_gimbal_manager_info(self) -> bool:
        g = self.gimbal_manager
        if g is None:
            return False
        lim = g.limits
        self._send(self._mav.gimbal_manager_information_encode(
            self._time_boot_ms(), self._gimbal_caps(), GIMBAL_DEVICE_ID, 0.0, 0.0,
            lim.pitch_min_rad, lim.pitch_max_rad, lim.yaw_min_rad, lim.yaw_max_rad))
        return True

    def _send_gimbal_device_info(self) -> bool:
        g = self.gimbal_manager
        if g is None:
            return False
        lim = g.limits
        self._send(self._mav.gimbal_device_information_encode(
            self._time_boot_ms(), b"t3p", b"simulated gimbal", b"", 0, 0, 0,
            self._gimbal_caps() & 0xFFFF, 0, 0.0, 0.0, lim.pitch_min_rad, lim.pitch_max_rad,
            lim.yaw_min_rad, lim.yaw_max_rad, GIMBAL_DEVICE_ID))
        return True

    def _send_autopilot_version(self) -> bool:
        caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
        # flight_sw_version 1.15.0 release (major<<24 | minor<<16 | patch<<8 | type 255)
        self._send(self._mav.autopilot_version_encode(
            caps, (1 << 24) | (15 << 16) | 255, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            self.config.system_id))
        return True


def _mode_text(mode: Px4Mode) -> str:
    return {Px4Mode.OFFBOARD: "Offboard", Px4Mode.POSCTL: "Position", Px4Mode.ALTCTL: "Altitude",
            Px4Mode.LOITER: "Hold", Px4Mode.RTL: "Return", Px4Mode.LAND: "Land",
            Px4Mode.TAKEOFF: "Takeoff", Px4Mode.MISSION: "Mission", Px4Mode.ORBIT: "Orbit",
            Px4Mode.STABILIZED: "Stabilized", Px4Mode.MANUAL: "Manual",
            Px4Mode.ACRO: "Acro"}.get(mode, mode.name)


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
