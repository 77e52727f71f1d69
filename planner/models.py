"""Kinematic models of the UAV and the target on the horizontal plane, eq. (4)-(5).

UAV, eq. (4):      ẋ = v sin ψ,   ẏ = v cos ψ,   ψ̇ = u,   u_min ≤ u ≤ u_max
Target, eq. (5):   ẋ_t = v_t sin ψ_t,   ẏ_t = v_t cos ψ_t,   ψ̇_t = ω_t

Headings from north, clockwise (HPCS). The paper holds speed and altitude constant; the
multicopter profile may also change speed, limited by an acceleration bound. The minimum
turn radius is v / u_max. Tracking a moving target needs v > v_t.

Integration is exact for a constant u over the step (the path is a circular arc), so
the model has no step-size error for the piecewise-constant commands the planners emit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from planner.errors import BadInputError
from planner.geometry import Point2, wrap_pi
from planner.values import value_type

#: Below this half-turn over a step (rad) sinc is taken from its series.
_SMALL_HALF_TURN_RAD = 1e-4


@dataclass(frozen=True, slots=True)
class VehicleProfile:
    """What a vehicle can do, and the distance band the mission keeps.

    Units are in the names. `u_max_rad_s` bounds the heading rate both ways
    (u_min = -u_max). `accel_max_m_s2` bounds speed changes (a fixed wing holds its
    cruise speed: min = max = cruise).
    """

    name: str
    cruise_speed_m_s: float
    min_speed_m_s: float
    max_speed_m_s: float
    u_max_rad_s: float
    accel_max_m_s2: float
    d_min_m: float
    d_max_m: float
    altitude_m: float
    can_hover: bool

    def __post_init__(self) -> None:
        vals = (self.cruise_speed_m_s, self.min_speed_m_s, self.max_speed_m_s,
                self.u_max_rad_s, self.accel_max_m_s2, self.d_min_m, self.d_max_m,
                self.altitude_m)
        if not all(math.isfinite(v) for v in vals):
            raise BadInputError(f"profile {self.name}: every parameter must be finite")
        if self.u_max_rad_s <= 0:
            raise BadInputError(f"profile {self.name}: u_max_rad_s must be > 0")
        if not 0 <= self.min_speed_m_s <= self.cruise_speed_m_s <= self.max_speed_m_s:
            raise BadInputError(
                f"profile {self.name}: need 0 <= min_speed <= cruise_speed <= max_speed")
        if self.cruise_speed_m_s <= 0:
            raise BadInputError(f"profile {self.name}: cruise_speed_m_s must be > 0")
        if self.can_hover and self.u_max_rad_s * self.cruise_speed_m_s > self.accel_max_m_s2 + 1e-9:
            raise BadInputError(
                f"profile {self.name}: a multicopter turns by accelerating sideways: "
                f"u_max * cruise_speed = {self.u_max_rad_s * self.cruise_speed_m_s:g} m/s² "
                f"exceeds accel_max = {self.accel_max_m_s2:g} m/s²")
        if not 0 <= self.d_min_m < self.d_max_m:
            raise BadInputError(
                f"profile {self.name}: need 0 <= D_min < D_max "
                f"(got D_min={self.d_min_m}, D_max={self.d_max_m})")

    @property
    def min_turn_radius_m(self) -> float:
        """R_min = v / u_max at cruise speed (eq. 4)."""
        return self.cruise_speed_m_s / self.u_max_rad_s

    @property
    def max_circle_radius_m(self) -> float:
        """Eq. (11) bound: R ≤ (D_max - D_min) / 2."""
        return 0.5 * (self.d_max_m - self.d_min_m)

    @property
    def band_centre_m(self) -> float:
        """D = (D_max + D_min) / 2, the centre of the distance band."""
        return 0.5 * (self.d_max_m + self.d_min_m)

    def with_band(self, d_min_m: float, d_max_m: float) -> VehicleProfile:
        return replace(self, d_min_m=d_min_m, d_max_m=d_max_m)


#: The paper's regime: constant airspeed about 18 m/s, band 200-600 m. A heading-rate
#: limit of 0.2 rad/s (11.5 deg/s, about a 20 deg bank at 18 m/s) gives R_min = 90 m,
#: inside the eq. (11) bound (600 - 200) / 2 = 200 m.
FIXEDWING = VehicleProfile(
    name="fixedwing", cruise_speed_m_s=18.0, min_speed_m_s=18.0, max_speed_m_s=18.0,
    u_max_rad_s=0.2, accel_max_m_s2=0.0, d_min_m=200.0, d_max_m=600.0,
    altitude_m=120.0, can_hover=False)

#: A filming multicopter: cruises at 5 m/s (the mission's), may slow down to a hover and
#: speed up to 12 m/s, PX4's default MPC_XY_VEL_MAX (a flight narrows it to the value the
#: vehicle reports), turns its velocity at up to 1 rad/s (at speed v at most
#: accel_max / v: 0.42 rad/s at 12 m/s). Band 15-45 m (R ≤ 15 m, R_min = 5 m).
#: It turns by accelerating sideways, so u_max · v_cruise must not exceed its horizontal
#: acceleration: 5 m/s², PX4's default MPC_ACC_HOR_MAX (with 2 m/s² the simulated
#: vehicle could turn at only 0.4 rad/s at cruise and flew wider than planned).
MULTICOPTER = VehicleProfile(
    name="multicopter", cruise_speed_m_s=5.0, min_speed_m_s=0.0, max_speed_m_s=12.0,
    u_max_rad_s=1.0, accel_max_m_s2=5.0, d_min_m=15.0, d_max_m=45.0,
    altitude_m=20.0, can_hover=True)

PROFILES: dict[str, VehicleProfile] = {p.name: p for p in (FIXEDWING, MULTICOPTER)}


def get_profile(name: str) -> VehicleProfile:
    try:
        return PROFILES[name]
    except KeyError:
        raise BadInputError(
            f"unknown profile {name!r}; choose one of: {', '.join(sorted(PROFILES))}") from None


@value_type
class UavState:
    """The UAV at time t_s. For the planner (eq. 4): position (HPCS m), heading ψ (rad
    from north, clockwise: the course over ground when moving) and ground speed v (m/s).
    For the setpoints and the camera, where known (NaN otherwise): height above home
    `up_m`, the nose's yaw `yaw_rad` (from north, clockwise), and the attitude's roll and
    pitch (rad; FRD body axes: roll positive right wing down, pitch positive nose up)."""

    t_s: float
    east_m: float
    north_m: float
    heading_rad: float
    speed_m_s: float
    up_m: float = math.nan
    yaw_rad: float = math.nan
    roll_rad: float = math.nan
    pitch_rad: float = math.nan

    @property
    def position(self) -> Point2:
        return Point2(self.east_m, self.north_m)


@value_type
class TargetState:
    """True target state, eq. (5): position, heading ψ_t, speed v_t, turn rate ω_t."""

    t_s: float
    east_m: float
    north_m: float
    heading_rad: float
    speed_m_s: float
    turn_rate_rad_s: float = 0.0

    @property
    def position(self) -> Point2:
        return Point2(self.east_m, self.north_m)

    @property
    def vel_east_m_s(self) -> float:
        return self.speed_m_s * math.sin(self.heading_rad)

    @property
    def vel_north_m_s(self) -> float:
        return self.speed_m_s * math.cos(self.heading_rad)


def integrate_arc(east_m: float, north_m: float, heading_rad: float, speed_m_s: float,
                  turn_rate_rad_s: float, dt_s: float) -> tuple[float, float, float]:
    """Exact solution of ẋ = v sin ψ, ẏ = v cos ψ, ψ̇ = u over dt for constant v, u.

    Returns (east, north, heading) at the end of the step. The chord form is used: the
    arc's chord has length v·dt·sinc(u·dt/2) along the mean heading ψ + u·dt/2, which
    stays accurate as u → 0 (the (v/u)(cos ψ0 - cos ψ1) form loses digits there).
    """
    u = turn_rate_rad_s
    half = 0.5 * u * dt_s
    if abs(half) < _SMALL_HALF_TURN_RAD:
        # sinc(h) = 1 - h²/6 + ..., the rest below 1e-17 for |h| < 1e-4
        chord = speed_m_s * dt_s * (1.0 - half * half / 6.0)
    else:
        chord = speed_m_s * dt_s * math.sin(half) / half
    mid = heading_rad + half
    # (4) integrated: P1 = P0 + chord·(sin(ψ0 + u dt/2), cos(ψ0 + u dt/2))
    east1 = east_m + chord * math.sin(mid)
    north1 = north_m + chord * math.cos(mid)
    if u == 0.0:
        return east1, north1, heading_rad
    return east1, north1, wrap_pi(heading_rad + u * dt_s)


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


#: A target judged too fast stays so until its speed is below this fraction of the top.
TOO_FAST_CLEAR_FRAC = 0.95


def judge_too_fast(active: bool, seconds: float, dt_s: float, v_t_m_s: float,
                   top_m_s: float) -> tuple[bool, float]:
    """A planner's judgement of a target too fast for the UAV (PlannerStatus.
    target_too_fast): (now too fast, the time it has been so in all) after a step of
    dt_s with the target at v_t_m_s. Too fast above the UAV's top speed, until below
    TOO_FAST_CLEAR_FRAC of it; the step's time counts when it was too fast before."""
    if active and dt_s > 0.0:
        seconds += dt_s
    if not active and v_t_m_s > top_m_s:
        active = True
    elif active and v_t_m_s < TOO_FAST_CLEAR_FRAC * top_m_s:
        active = False
    return active, seconds


def step_uav(state: UavState, profile: VehicleProfile, heading_rate_rad_s: float,
             speed_cmd_m_s: float, dt_s: float) -> UavState:
    """Advance the UAV by eq. (4) for dt_s under a heading-rate command u and a speed
    command. u is clamped to [u_min, u_max] = [-u_max, u_max]; the speed to the
    profile's range, changing at most accel_max * dt in one step. Non-finite commands
    are treated as "hold": u = 0 and the current speed."""
    u = heading_rate_rad_s if math.isfinite(heading_rate_rad_s) else 0.0
    # (4)  u_min <= u <= u_max
    u = clamp(u, -profile.u_max_rad_s, profile.u_max_rad_s)
    v_cmd = speed_cmd_m_s if math.isfinite(speed_cmd_m_s) else state.speed_m_s
    v_cmd = clamp(v_cmd, profile.min_speed_m_s, profile.max_speed_m_s)
    dv_max = profile.accel_max_m_s2 * dt_s
    v1 = clamp(v_cmd, state.speed_m_s - dv_max, state.speed_m_s + dv_max)
    if profile.accel_max_m_s2 == 0.0:
        v1 = clamp(state.speed_m_s, profile.min_speed_m_s, profile.max_speed_m_s)
    v_mean = 0.5 * (state.speed_m_s + v1)
    e, n, psi = integrate_arc(state.east_m, state.north_m, state.heading_rad, v_mean, u, dt_s)
    return UavState(state.t_s + dt_s, e, n, psi, v1)


def step_target(state: TargetState, dt_s: float) -> TargetState:
    """Advance the target by eq. (5) for dt_s at its current speed and turn rate."""
    # (5)  ẋ_t = v_t sin ψ_t,  ẏ_t = v_t cos ψ_t,  ψ̇_t = ω_t
    e, n, psi = integrate_arc(state.east_m, state.north_m, state.heading_rad,
                              state.speed_m_s, state.turn_rate_rad_s, dt_s)
    return TargetState(state.t_s + dt_s, e, n, psi, state.speed_m_s, state.turn_rate_rad_s)
