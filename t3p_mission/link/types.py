"""Value types of the drone link: setpoints, telemetry, health, states and events.

The link speaks NED (north, east, down) and degrees, as MAVSDK does; constructors and
properties convert from and to the planner's HPCS (east, north, heading from north
clockwise, radians) with `planner.geometry` only.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass

from planner.errors import BadInputError
from planner.geometry import (
    heading_of,
    heading_rad_to_yaw_deg,
    hpcs_to_ned,
    ned_to_hpcs,
    yaw_deg_to_heading_rad,
)


#: Below this ground speed (m/s) the course over ground is noise: the nose heading is
#: the planner's ψ instead.
COURSE_MIN_SPEED_M_S = 0.5


def _finite(name: str, *vals: float) -> None:
    if not all(math.isfinite(v) for v in vals):
        raise BadInputError(f"{name}: every value must be finite, got {vals}")


@dataclass(frozen=True, slots=True)
class VelocitySetpoint:
    """Velocity in NED (m/s) with a yaw (deg, 0 = north, clockwise).

    A fixed wing flies the direction of the horizontal velocity at its own airspeed."""

    vel_north_m_s: float
    vel_east_m_s: float
    vel_down_m_s: float
    yaw_deg: float

    def __post_init__(self) -> None:
        _finite("VelocitySetpoint", self.vel_north_m_s, self.vel_east_m_s,
                self.vel_down_m_s, self.yaw_deg)

    @classmethod
    def from_hpcs(cls, vel_east_m_s: float, vel_north_m_s: float, heading_rad: float,
                  vel_up_m_s: float = 0.0) -> VelocitySetpoint:
        """From the planner's HPCS velocity (east, north, up) and heading (rad)."""
        _finite("VelocitySetpoint", vel_east_m_s, vel_north_m_s, heading_rad, vel_up_m_s)
        n, e, d = hpcs_to_ned(vel_east_m_s, vel_north_m_s, vel_up_m_s)
        return cls(n, e, d, heading_rad_to_yaw_deg(heading_rad))

    @classmethod
    def along_heading(cls, heading_rad: float, speed_m_s: float,
                      vel_up_m_s: float = 0.0) -> VelocitySetpoint:
        """Fly `heading_rad` (HPCS, from north clockwise) at `speed_m_s`, nose along it:
        the fixed wing's heading command."""
        _finite("VelocitySetpoint", heading_rad, speed_m_s, vel_up_m_s)
        return cls.from_hpcs(speed_m_s * math.sin(heading_rad),
                             speed_m_s * math.cos(heading_rad), heading_rad, vel_up_m_s)


@dataclass(frozen=True, slots=True)
class BodyRateSetpoint:
    """Velocity in the body frame (m/s forward, right, down) and a yaw rate (deg/s,
    positive clockwise seen from above): the heading-rate command u of eq. (4)."""

    forward_m_s: float
    right_m_s: float
    down_m_s: float
    yaw_rate_deg_s: float

    def __post_init__(self) -> None:
        _finite("BodyRateSetpoint", self.forward_m_s, self.right_m_s, self.down_m_s,
                self.yaw_rate_deg_s)

    @classmethod
    def from_turn_rate(cls, speed_m_s: float, turn_rate_rad_s: float) -> BodyRateSetpoint:
        _finite("BodyRateSetpoint", speed_m_s, turn_rate_rad_s)
        return cls(speed_m_s, 0.0, 0.0, math.degrees(turn_rate_rad_s))


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    """Position in local NED (m, from home) with a yaw (deg)."""

    north_m: float
    east_m: float
    down_m: float
    yaw_deg: float

    def __post_init__(self) -> None:
        _finite("PositionSetpoint", self.north_m, self.east_m, self.down_m, self.yaw_deg)


@dataclass(frozen=True, slots=True)
class PositionVelocitySetpoint:
    """A point on a path in local NED (m) with the path's velocity there (NED m/s), a yaw
    (deg) and, optionally, the path's acceleration (NED m/s², all three or none).

    The setpoint a PX4 fixed wing follows in offboard (v1.15+): it flies through the
    position, tangent to the velocity (only its direction counts: the airspeed is
    FW_AIRSPD_TRIM), with the curvature of the acceleration's normal part, and takes its
    height from `down_m`. Velocity-only setpoints are ignored by a PX4 fixed wing. A
    multicopter flies to the position with the velocity (and acceleration) as
    feed-forward."""

    north_m: float
    east_m: float
    down_m: float
    vel_north_m_s: float
    vel_east_m_s: float
    vel_down_m_s: float
    yaw_deg: float
    acc_north_m_s2: float | None = None
    acc_east_m_s2: float | None = None
    acc_down_m_s2: float | None = None

    def __post_init__(self) -> None:
        _finite("PositionVelocitySetpoint", self.north_m, self.east_m, self.down_m,
                self.vel_north_m_s, self.vel_east_m_s, self.vel_down_m_s, self.yaw_deg)
        acc = (self.acc_north_m_s2, self.acc_east_m_s2, self.acc_down_m_s2)
        if any(a is None for a in acc) and not all(a is None for a in acc):
            raise BadInputError("PositionVelocitySetpoint: give all three accelerations or none")
        if acc[0] is not None:
            _finite("PositionVelocitySetpoint", *acc)  # type: ignore[arg-type]

    @property
    def has_acceleration(self) -> bool:
        return self.acc_north_m_s2 is not None

    @classmethod
    def from_hpcs(cls, east_m: float, north_m: float, up_m: float, vel_east_m_s: float,
                  vel_north_m_s: float, heading_rad: float, vel_up_m_s: float = 0.0,
                  acc_east_m_s2: float | None = None, acc_north_m_s2: float | None = None,
                  acc_up_m_s2: float | None = None) -> PositionVelocitySetpoint:
        """From the planner's HPCS point, velocity (and acceleration) and heading (rad)."""
        _finite("PositionVelocitySetpoint", east_m, north_m, up_m, vel_east_m_s,
                vel_north_m_s, heading_rad, vel_up_m_s)
        n, e, d = hpcs_to_ned(east_m, north_m, up_m)
        vn, ve, vd = hpcs_to_ned(vel_east_m_s, vel_north_m_s, vel_up_m_s)
        acc: tuple[float | None, float | None, float | None] = (None, None, None)
        if acc_east_m_s2 is not None or acc_north_m_s2 is not None or acc_up_m_s2 is not None:
            if acc_east_m_s2 is None or acc_north_m_s2 is None:
                raise BadInputError("PositionVelocitySetpoint: give both horizontal "
                                    "accelerations")
            acc = hpcs_to_ned(acc_east_m_s2, acc_north_m_s2, acc_up_m_s2 or 0.0)
        return cls(n, e, d, vn, ve, vd, heading_rad_to_yaw_deg(heading_rad), *acc)

    @classmethod
    def on_circle(cls, centre_east_m: float, centre_north_m: float, radius_m: float,
                  angle_rad: float, speed_m_s: float, up_m: float,
                  clockwise: bool = True) -> PositionVelocitySetpoint:
        """The point of a circle at `angle_rad` (bearing from the centre, from north,
        clockwise), its tangent velocity at `speed_m_s` and its centripetal acceleration
        v²/R: the setpoint of a circular path."""
        _finite("PositionVelocitySetpoint", centre_east_m, centre_north_m, radius_m,
                angle_rad, speed_m_s, up_m)
        if not radius_m > 0:
            raise BadInputError(f"circle radius must be > 0 m, got {radius_m}")
        s, c = math.sin(angle_rad), math.cos(angle_rad)
        e, n = centre_east_m + radius_m * s, centre_north_m + radius_m * c
        sign = 1.0 if clockwise else -1.0
        # clockwise seen from above: the tangent is the bearing turned +90°
        ve, vn = sign * speed_m_s * c, -sign * speed_m_s * s
        a = speed_m_s * speed_m_s / radius_m
        heading = math.atan2(ve, vn)
        return cls.from_hpcs(e, n, up_m, ve, vn, heading, 0.0, -a * s, -a * c, 0.0)


Setpoint = VelocitySetpoint | BodyRateSetpoint | PositionSetpoint | PositionVelocitySetpoint


def to_link_setpoint(sp, home_down_m: float = 0.0) -> Setpoint:
    """The control core's HPCS setpoint (`planner.control.Setpoint`) as the link sends
    it, in NED and degrees: the one place the core's frame becomes MAVLink's.

    A VELOCITY setpoint becomes velocity + yaw (what a PX4 multicopter flies). A PATH
    setpoint (a fixed wing's) becomes position + velocity (PX4 fixed-wing offboard:
    through the point, tangent to the velocity); its height is above home, and the local
    frame's z is the EKF origin's, so down = home's local down - height (`home_down_m`).
    The path's normal acceleration is not sent: PX4 before PR #27582 (merged June 2026)
    takes the curvature of an acceleration with the wrong sign (measured on the simulated
    PX4 fixed wing: 8 m off a circle with it, 4 m without), and the path is re-sent at
    the control rate, so the turn comes from the velocity's direction."""
    _finite("setpoint", sp.vel_east_m_s, sp.vel_north_m_s, sp.vel_up_m_s, sp.yaw_rad)
    if sp.kind == "path":
        up = sp.up_m - (home_down_m if math.isfinite(home_down_m) else 0.0)
        return PositionVelocitySetpoint.from_hpcs(sp.east_m, sp.north_m, up, sp.vel_east_m_s,
                                                  sp.vel_north_m_s, sp.yaw_rad, sp.vel_up_m_s)
    return VelocitySetpoint.from_hpcs(sp.vel_east_m_s, sp.vel_north_m_s, sp.yaw_rad,
                                      sp.vel_up_m_s)


class FlightMode(enum.Enum):
    """Flight modes as MAVSDK names them (PX4's HOLD is AUTO.LOITER)."""

    UNKNOWN = "UNKNOWN"
    READY = "READY"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"
    MISSION = "MISSION"
    RETURN_TO_LAUNCH = "RETURN_TO_LAUNCH"
    LAND = "LAND"
    OFFBOARD = "OFFBOARD"
    FOLLOW_ME = "FOLLOW_ME"
    MANUAL = "MANUAL"
    ALTCTL = "ALTCTL"
    POSCTL = "POSCTL"
    ACRO = "ACRO"
    STABILIZED = "STABILIZED"
    RATTITUDE = "RATTITUDE"
    #: PX4's orbit: POSCTL main mode, sub mode ORBIT (MAVSDK shows POSCTL)
    ORBIT = "ORBIT"
    #: PX4's land without a position estimate: sent as AUTO.LAND (MAVSDK shows LAND)
    DESCEND = "DESCEND"
    #: flight termination: sent as MANUAL with system_status FLIGHT_TERMINATION
    TERMINATION = "TERMINATION"

    @classmethod
    def from_name(cls, name: object) -> FlightMode:
        """The mode of MAVSDK's name for it; UNKNOWN for any other name or a non-string."""
        if not isinstance(name, str):
            return cls.UNKNOWN
        try:
            return cls[name]
        except KeyError:
            return cls.UNKNOWN


#: PX4 custom main modes and AUTO sub modes (px4_custom_mode.h)
_PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED",
             8: "RATTITUDE"}
_PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "HOLD", 4: "MISSION", 5: "RETURN_TO_LAUNCH",
                 6: "LAND", 8: "FOLLOW_ME", 9: "LAND", 10: "TAKEOFF"}
#: MAV_STATE_FLIGHT_TERMINATION, MAV_STATE_CRITICAL (HEARTBEAT.system_status)
MAV_STATE_CRITICAL = 5
MAV_STATE_FLIGHT_TERMINATION = 8


def px4_flight_mode(custom_mode: int, base_mode: int, system_status: int,
                    position_ok: bool = True) -> FlightMode:
    """The mode a PX4 HEARTBEAT says, read as PX4 means it (HEARTBEAT.hpp,
    px4_custom_mode.h, commander's get_px4_custom_mode): POSCTL with sub mode 1 is ORBIT,
    MANUAL with system_status FLIGHT_TERMINATION is TERMINATION, and AUTO.LAND without a
    position estimate is DESCEND (PX4 sends Descend as AUTO.LAND; it only enters it
    without a position). UNKNOWN when base_mode lacks the custom-mode flag."""
    if not base_mode & 1:   # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return FlightMode.UNKNOWN
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    if system_status == MAV_STATE_FLIGHT_TERMINATION:
        return FlightMode.TERMINATION
    if main == 3 and sub == 1:
        return FlightMode.ORBIT
    if main == 4:
        name = _PX4_AUTO_SUB.get(sub)
        if name is None:
            return FlightMode.UNKNOWN
        if name == "LAND" and not position_ok:
            return FlightMode.DESCEND
        return FlightMode[name]
    name = _PX4_MAIN.get(main)
    return FlightMode[name] if name is not None else FlightMode.UNKNOWN


class LinkState(enum.Enum):
    DISCONNECTED = "disconnected"
    CONNECTED = "connected"
    LOST = "lost"
    CLOSED = "closed"


class OffboardState(enum.Enum):
    INACTIVE = "inactive"             # never started, or stopped by the app
    ACTIVE = "active"                 # the app streams setpoints
    WATCHDOG_HOLD = "watchdog_hold"   # the app went quiet: the link stopped offboard, hold
    LEFT_BY_VEHICLE = "left_by_vehicle"  # pilot took over or a failsafe left offboard
    LINK_LOST = "link_lost"           # the link dropped while in offboard


class EventKind(enum.Enum):
    CONNECTED = "connected"
    LINK_LOST = "link_lost"
    LINK_RESTORED = "link_restored"
    OFFBOARD_STARTED = "offboard_started"
    OFFBOARD_STOPPED = "offboard_stopped"
    WATCHDOG_HOLD = "watchdog_hold"
    OFFBOARD_LEFT = "offboard_left"
    MODE_CHANGED = "mode_changed"
    ERROR = "error"
    #: a STATUSTEXT from the vehicle ("SEVERITY: text")
    STATUS_TEXT = "status_text"
    #: the vehicle says a failsafe acts (HEARTBEAT system_status CRITICAL, with the
    #: STATUSTEXT that came with it if any): a mode change now is the failsafe's, not a pilot's
    FAILSAFE = "failsafe"
    FAILSAFE_CLEARED = "failsafe_cleared"
    #: telemetry arrives slower than asked (the link cannot carry it, or the vehicle
    #: refused the rate)
    TELEMETRY_RATE_LOW = "telemetry_rate_low"
    #: a PX4 parameter changed (a PARAM_VALUE the link did not ask for, with another
    #: value than the last one known: a ground station set it); `param` says which
    PARAM_CHANGED = "param_changed"
    #: a second sender uses the link's system id (on UDP, from another address): two
    #: vehicles with one MAV_SYS_ID, whose telemetry MAVSDK merges into one system and
    #: to which every command goes
    DUPLICATE_SYSTEM = "duplicate_system"


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """Something the mission should know about, stamped with the link's clock."""

    t_s: float
    kind: EventKind
    detail: str = ""
    #: PARAM_CHANGED: (name, new value)
    param: tuple[str, float] | None = None


def first_detail(events: Iterable[LinkEvent], kind: EventKind) -> str | None:
    """The detail of the first event of `kind` in `events` (a link's `event_log`), or
    None when there is none."""
    return next((ev.detail for ev in events if ev.kind == kind), None)


@dataclass(frozen=True, slots=True)
class Health:
    gyro_ok: bool = False
    accel_ok: bool = False
    mag_ok: bool = False
    local_position_ok: bool = False
    global_position_ok: bool = False
    home_position_ok: bool = False
    armable: bool = False

    @property
    def ok_to_fly(self) -> bool:
        return (self.armable and self.local_position_ok and self.global_position_ok
                and self.home_position_ok)

    def failing(self) -> list[str]:
        return [name for name in ("gyro_ok", "accel_ok", "mag_ok", "local_position_ok",
                                  "global_position_ok", "home_position_ok", "armable")
                if not getattr(self, name)]


@dataclass(frozen=True, slots=True)
class Telemetry:
    """The vehicle as the link last heard it. NED metres from home, NED m/s,
    geodetic degrees and metres, heading in degrees; `t_s` is the link's clock.

    `t_s` is when the snapshot was made (a mode or arming change makes one too);
    `position_t_s` is when its local position and velocity arrived (NaN: never): the
    link drops bad position values, so a snapshot can carry an old position and the
    difference is its age."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    vel_north_m_s: float
    vel_east_m_s: float
    vel_down_m_s: float
    latitude_deg: float
    longitude_deg: float
    absolute_altitude_m: float
    relative_altitude_m: float
    heading_deg: float
    flight_mode: FlightMode
    armed: bool
    in_air: bool
    health: Health
    link_state: LinkState
    offboard_state: OffboardState
    position_t_s: float = math.nan
    #: the vehicle's attitude (ATTITUDE, deg: roll right wing down, pitch nose up, yaw
    #: from north) and when it arrived (link clock)
    roll_deg: float = math.nan
    pitch_deg: float = math.nan
    yaw_deg: float = math.nan
    attitude_t_s: float = math.nan
    #: the gimbal's measured attitude (GIMBAL_DEVICE_ATTITUDE_STATUS, deg): roll and pitch
    #: against the horizon, yaw against the vehicle's nose (clockwise); NaN: no gimbal
    gimbal_roll_deg: float = math.nan
    gimbal_pitch_deg: float = math.nan
    gimbal_yaw_deg: float = math.nan
    gimbal_t_s: float = math.nan
    #: home (HOME_POSITION, set at arming): geodetic, and in the local frame (NED m from
    #: the EKF origin, which is not home)
    home_latitude_deg: float = math.nan
    home_longitude_deg: float = math.nan
    home_absolute_altitude_m: float = math.nan
    home_north_m: float = math.nan
    home_east_m: float = math.nan
    home_down_m: float = math.nan
    #: the vehicle reports a failsafe in action (HEARTBEAT system_status CRITICAL)
    failsafe: bool = False

    # --- the planner's frame (HPCS), converted with planner.geometry only

    @property
    def position_hpcs(self) -> tuple[float, float, float]:
        """(east, north, up) metres from home."""
        return ned_to_hpcs(self.north_m, self.east_m, self.down_m)

    @property
    def velocity_hpcs(self) -> tuple[float, float, float]:
        return ned_to_hpcs(self.vel_north_m_s, self.vel_east_m_s, self.vel_down_m_s)

    @property
    def heading_rad(self) -> float:
        return yaw_deg_to_heading_rad(self.heading_deg) if math.isfinite(self.heading_deg) \
            else math.nan

    def uav_state(self):
        """The control core's view of this snapshot (`planner.models.UavState`), or None
        without a finite position and velocity: the one telemetry-to-state adapter.

        Position: the local frame (east, north), which is what setpoints are flown in.
        Heading ψ: the course over ground when the vehicle moves faster than
        COURSE_MIN_SPEED_M_S (eq. 4's ψ is the direction of motion), else the nose's.
        Height: above home (`height_above_home_m`), not the local z. Yaw, roll, pitch:
        the measured attitude (ATTITUDE; the heading when there is none)."""
        from planner.models import UavState
        e, n, _u = self.position_hpcs
        ve, vn, _vu = self.velocity_hpcs
        if not (math.isfinite(e) and math.isfinite(n) and math.isfinite(ve)
                and math.isfinite(vn)):
            return None
        speed = math.hypot(ve, vn)
        nose = (yaw_deg_to_heading_rad(self.yaw_deg) if math.isfinite(self.yaw_deg)
                else self.heading_rad)
        heading = heading_of(ve, vn) if speed >= COURSE_MIN_SPEED_M_S else nose
        if not math.isfinite(heading):
            heading = 0.0
        t = self.position_t_s if math.isfinite(self.position_t_s) else self.t_s
        return UavState(t, e, n, heading, speed, self.height_above_home_m, nose,
                        math.radians(self.roll_deg), math.radians(self.pitch_deg))

    @property
    def height_above_home_m(self) -> float:
        """Height above home (m): GLOBAL_POSITION_INT's relative altitude, else the local
        position against home's, else the local up (NaN when none is known). Home is set
        at arming; the local frame's origin is the EKF's first fix, and its z drifts."""
        if math.isfinite(self.relative_altitude_m):
            return self.relative_altitude_m
        if math.isfinite(self.home_down_m) and math.isfinite(self.down_m):
            return self.home_down_m - self.down_m
        return -self.down_m

    @property
    def distance_from_home_m(self) -> float:
        """Horizontal distance from home (m): the local position against home's, or from
        the local origin while home is not known."""
        n, e, _d = self.position_from_home_ned
        if math.isfinite(n) and math.isfinite(e):
            return math.hypot(n, e)
        return math.hypot(self.north_m, self.east_m)

    def position_age_s(self, now_s: float) -> float:
        """How old the local position is at `now_s` (inf when there never was one)."""
        return now_s - self.position_t_s if math.isfinite(self.position_t_s) else math.inf

    @property
    def ground_speed_m_s(self) -> float:
        return math.hypot(self.vel_north_m_s, self.vel_east_m_s)

    @property
    def position_from_home_ned(self) -> tuple[float, float, float]:
        """Local position minus home's local position (NED m): the vehicle from home,
        whatever the EKF origin; NaN until home is known."""
        return (self.north_m - self.home_north_m, self.east_m - self.home_east_m,
                self.down_m - self.home_down_m)


@dataclass(frozen=True, slots=True)
class TelemetryRates:
    """The telemetry rates (Hz) the link asks the vehicle for at connect, and the least
    it accepts. The mission lands when the local position is older than
    `timeouts.position_stale_s` (2 s): with 10 % of the packets lost, a 1 Hz position
    (PX4's radio default) is older than 2 s every couple of minutes; at 5 Hz that takes
    ten losses in a row (1e-10)."""

    position_velocity_ned_hz: float = 20.0    # LOCAL_POSITION_NED: the control loop's pose
    position_hz: float = 20.0                 # GLOBAL_POSITION_INT: heading, altitude
    attitude_hz: float = 20.0                 # ATTITUDE: roll and pitch for the projection
    gimbal_attitude_hz: float = 10.0          # GIMBAL_DEVICE_ATTITUDE_STATUS
    home_hz: float = 0.5                      # HOME_POSITION: PX4's default
    #: below this measured LOCAL_POSITION_NED rate the link cannot fly the mission
    min_position_velocity_ned_hz: float = 5.0
    #: a stream below this fraction of its asked rate is reported (TELEMETRY_RATE_LOW)
    warn_fraction: float = 0.6
    #: how long the rates are measured before they are judged (s)
    window_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("position_velocity_ned_hz", "position_hz", "attitude_hz",
                     "gimbal_attitude_hz", "home_hz", "min_position_velocity_ned_hz",
                     "warn_fraction", "window_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise BadInputError(f"TelemetryRates.{name} must be finite and > 0, got {v}")


@dataclass(frozen=True, slots=True)
class ParamReading:
    """One parameter read from the vehicle: its value, or why there is none."""

    name: str
    value: float | None
    is_int: bool = False
    error: str = ""

    @property
    def ok(self) -> bool:
        return self.value is not None


# --- checks of the telemetry values that come in from the vehicle ---------------------------
#
# The link drops a telemetry value that fails these (with a logged reason) and keeps the
# last good one, so the mission sees stale telemetry instead of a NaN or an absurd number.

#: Farthest plausible local position from home (m), per axis: 1000 km, beyond any
#: follow-me flight, and small enough that squared distances stay finite.
MAX_LOCAL_POSITION_M = 1e6
#: Fastest plausible velocity component (m/s): 300 m/s, about the speed of sound, beyond
#: any multicopter or small fixed wing.
MAX_VELOCITY_M_S = 300.0
#: Plausible altitude range (m, above the ellipsoid or home): from below the Dead Sea
#: shore (-430 m) with margin, to 50 km, above any airframe t3p flies.
MIN_ALTITUDE_M = -1000.0
MAX_ALTITUDE_M = 50000.0


def _num(obj: object, name: str) -> float:
    """Attribute `name` of a MAVSDK struct as a float (NaN if missing or not a number)."""
    v = getattr(obj, name, None)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return math.nan
    try:
        return float(v)
    except OverflowError:
        return math.nan


def check_position_velocity_ned(pvn: object) -> tuple[tuple[float, ...], str]:
    """MAVSDK's PositionVelocityNed -> ((north, east, down, v_north, v_east, v_down), "")
    or ((), the reason it is unusable)."""
    p = getattr(pvn, "position", None)
    v = getattr(pvn, "velocity", None)
    vals = (_num(p, "north_m"), _num(p, "east_m"), _num(p, "down_m"),
            _num(v, "north_m_s"), _num(v, "east_m_s"), _num(v, "down_m_s"))
    if not all(math.isfinite(x) for x in vals):
        return (), f"non-finite or missing local position/velocity {vals}"
    if max(abs(x) for x in vals[:3]) > MAX_LOCAL_POSITION_M:
        return (), (f"local position {vals[:3]} farther than {MAX_LOCAL_POSITION_M:g} m "
                    f"from home")
    if max(abs(x) for x in vals[3:]) > MAX_VELOCITY_M_S:
        return (), f"velocity {vals[3:]} faster than {MAX_VELOCITY_M_S:g} m/s"
    return vals, ""


def check_position(pos: object) -> tuple[tuple[float, ...], str]:
    """MAVSDK's Position -> ((lat, lon, absolute alt, relative alt), "") or ((), reason)."""
    vals = (_num(pos, "latitude_deg"), _num(pos, "longitude_deg"),
            _num(pos, "absolute_altitude_m"), _num(pos, "relative_altitude_m"))
    if not all(math.isfinite(x) for x in vals):
        return (), f"non-finite or missing geodetic position {vals}"
    lat, lon, alt, rel = vals
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return (), f"latitude/longitude ({lat:g}, {lon:g}) outside [-90, 90] x [-180, 180]"
    if not (MIN_ALTITUDE_M <= alt <= MAX_ALTITUDE_M and MIN_ALTITUDE_M <= rel <= MAX_ALTITUDE_M):
        return (), (f"altitude ({alt:g} m, {rel:g} m relative) outside "
                    f"[{MIN_ALTITUDE_M:g}, {MAX_ALTITUDE_M:g}] m")
    return vals, ""


def check_heading(heading: object) -> tuple[float | None, str]:
    """MAVSDK's Heading -> (heading in [0, 360) deg, "") or (None, reason). A finite
    heading outside [0, 360) is wrapped (it is the same direction); one beyond ±3600 deg
    (ten turns) is not a heading but a broken value."""
    h = _num(heading, "heading_deg")
    if not math.isfinite(h):
        return None, f"non-finite or missing heading {h}"
    if abs(h) > 3600.0:
        return None, f"heading {h:g} deg is not an angle (beyond ±3600 deg)"
    wrapped = h % 360.0
    return (0.0 if wrapped >= 360.0 else wrapped), ""


#: MAV_PARAM_TYPE values that carry an integer (UINT8 .. INT32); PX4 has INT32 only.
_PARAM_INT_TYPES = frozenset({1, 2, 3, 4, 5, 6})


def decode_param_value(raw: float, param_type: int) -> float | None:
    """PARAM_VALUE's value as the parameter's own: PX4 sends an integer's four bytes in
    the float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), a float as itself;
    None for a value that is not finite or a type it cannot be."""
    import struct
    if param_type in _PARAM_INT_TYPES:
        if math.isnan(raw):
            return None        # the int's bytes were a NaN: its payload is not known
        try:
            (i,) = struct.unpack("<i", struct.pack("<f", raw))
        except (OverflowError, struct.error):
            return None
        return float(i)
    if param_type in (9, 10):     # REAL32, REAL64
        return float(raw) if math.isfinite(raw) else None
    return None
