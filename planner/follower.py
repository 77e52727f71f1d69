"""Path follower: turns "where the path is" into a bounded heading rate u for eq. (4).

The paper leaves the follower implicit. Ours is a guidance vector field with an exact
feed-forward of the field's own rotation, the same law for a circle and a polyline:

    ψ_d = ψ_path + atan(e_in / L)          desired heading
    u   = dψ_d/dt + k · wrap(ψ_d - ψ)      clamped to [-u_max, u_max]

e_in is the distance from the path towards the side it bends to be flown (for a
circle: towards the centre), L (m) the lookahead that sets how steeply the field points
back at the path, k (1/s) the heading gain. dψ_d/dt is the rate at which the field's
heading changes along the UAV's own motion; on the path, on course, it is exactly the
path's curvature times v (v/R on a circle), so a UAV on the path stays on it with zero
heading error. Off the path, while u is not clamped, the heading error decays as e^{-kt}
and the distance then as e^{-vt/L} (small-error linearisation: ė = -v·e/L), so k > v/L
keeps the two time scales apart.

Circle (c, R, dir), UAV at distance r from the centre and circle angle φ:
    ψ_path = φ + dir·π/2,  e = r - R (cross-track, positive outside),
    ψ_d = ψ_path + dir·atan(e / L)                 (outside: turn towards the centre)
    dψ_path/dt = v sin(ψ - φ) / r,   de/dt = v cos(ψ - φ)
    dψ_d/dt = v sin(ψ - φ)/r + dir · (de/dt) / (L (1 + (e/L)²))
Polyline (segment heading ψ_s, e positive to the right of travel, path rate u_p):
    ψ_d = ψ_s - atan(e / L),  de/dt = v sin(ψ - ψ_s),
    dψ_d/dt = u_p - (de/dt) / (L (1 + (e/L)²))

Output: always finite and within [-u_max, u_max] for finite input; a non-finite input
gives u = 0 (hold) and a NaN cross-track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from planner.api import Circle
from planner.errors import ConfigError
from planner.geometry import wrap_pi
from planner.models import VehicleProfile, clamp

HALF_PI = 0.5 * math.pi

#: Below this distance (m) from a circle's centre its angle is undefined; the field
#: rate term v/r is floored here so it stays finite (it is clamped to u_max anyway).
_R_FLOOR_M = 1e-3


@dataclass(frozen=True, slots=True)
class FollowerGains:
    """lookahead_m: L of the field (m); heading_gain_1_s: k (1/s)."""

    lookahead_m: float
    heading_gain_1_s: float

    def __post_init__(self) -> None:
        for name in ("lookahead_m", "heading_gain_1_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"follower.{name} must be a finite number > 0, got {v!r}")

    @staticmethod
    def for_turn_radius(min_turn_radius_m: float, u_max_rad_s: float,
                        lookahead_per_r_min: float = 1.0,
                        gain_per_u_max: float = 5.0) -> FollowerGains:
        """Gains scaled to the vehicle: L = c_L·R_min, k = c_k·u_max, so a fixed wing
        (R_min 90 m, u_max 0.2 rad/s) and a multicopter (5 m, 1 rad/s) get the same
        behaviour in their own time scale 1/u_max. Defaults chosen by measurement
        (tests/planner/test_follower.py, the ctppa closed loop): c_L = 1, c_k = 5 give
        k = 1.0 1/s and L = 90 m for the fixed wing, v/L = 0.2 1/s < k."""
        return FollowerGains(lookahead_per_r_min * min_turn_radius_m,
                             gain_per_u_max * u_max_rad_s)


def _clamp(u: float, u_max: float) -> float:
    return u_max if u > u_max else -u_max if u < -u_max else u


def follow_circle(circle: Circle, east_m: float, north_m: float, heading_rad: float,
                  speed_m_s: float, u_max_rad_s: float,
                  gains: FollowerGains) -> tuple[float, float]:
    """Heading rate u (rad/s, within ±u_max) to fly `circle`, and the signed cross-track
    distance e = r - R (m, positive outside)."""
    if not (math.isfinite(east_m) and math.isfinite(north_m) and math.isfinite(heading_rad)
            and math.isfinite(speed_m_s)):
        return 0.0, math.nan
    dx = east_m - circle.centre.east_m
    dy = north_m - circle.centre.north_m
    r = math.hypot(dx, dy)
    phi = math.atan2(dx, dy)
    e = r - circle.radius_m
    dirn = circle.direction
    lk = gains.lookahead_m
    q = e / lk
    # ψ_d = ψ_path + dir·atan(e/L),  ψ_path = φ + dir·π/2
    psi_d = phi + dirn * (HALF_PI + math.atan(q))
    rel = heading_rad - phi
    # dψ_d/dt = v sin(ψ - φ)/r + dir·v cos(ψ - φ) / (L (1 + (e/L)²))
    rate_d = (speed_m_s * math.sin(rel) / (r if r > _R_FLOOR_M else _R_FLOOR_M)
              + dirn * speed_m_s * math.cos(rel) / (lk * (1.0 + q * q)))
    # u = dψ_d/dt + k·wrap(ψ_d - ψ), |u| ≤ u_max (eq. 4)
    u = rate_d + gains.heading_gain_1_s * wrap_pi(psi_d - heading_rad)
    return _clamp(u, u_max_rad_s), e


class PolylineFollower:
    """Follows a polyline (a transfer path) waypoint by waypoint, keeping its progress
    so that a path that doubles back is never short-cut.

    `rates_rad_s[i]` is the heading rate of the path on segment i (feed-forward); the
    segment headings come from the geometry itself.
    """

    #: Segments searched ahead of the current one each step: at 20 Hz and 18 m/s the
    #: UAV covers 0.9 m a step, far less than one waypoint spacing (~4.5 m); 4 segments
    #: also catch up after a missed step or two.
    SEARCH_AHEAD = 4

    __slots__ = ("_x", "_y", "_h", "_len", "_rate", "_rem", "_n", "_i", "_along", "gains",
                 "done")

    def __init__(self, east_m: tuple[float, ...], north_m: tuple[float, ...],
                 gains: FollowerGains, speed_m_s: float) -> None:
        n = len(east_m)
        if n < 2 or len(north_m) != n:
            raise ValueError("a polyline needs at least two points")
        self._x = east_m
        self._y = north_m
        hs = []
        ls = []
        for i in range(n - 1):
            dx = east_m[i + 1] - east_m[i]
            dy = north_m[i + 1] - north_m[i]
            hs.append(math.atan2(dx, dy))
            ls.append(math.hypot(dx, dy))
        self._h = hs
        self._len = ls
        # the path's own heading rate on segment i: half the turn to each neighbour,
        # over the time to fly the segment
        rates = []
        for i in range(n - 1):
            prev = wrap_pi(hs[i] - hs[i - 1]) if i > 0 else 0.0
            nxt = wrap_pi(hs[i + 1] - hs[i]) if i + 1 < n - 1 else 0.0
            seg_t = max(ls[i], 1e-9) / speed_m_s
            rates.append(0.5 * (prev + nxt) / seg_t)
        self._rate = rates
        # path length still to fly from the start of each segment (m)
        rem = [0.0] * n
        for i in range(n - 2, -1, -1):
            rem[i] = rem[i + 1] + ls[i]
        self._rem = rem
        self._n = n - 1
        self._i = 0
        self._along = 0.0
        self.gains = gains
        self.done = False

    @property
    def segment(self) -> int:
        return self._i

    @property
    def remaining_m(self) -> float:
        """Path length still to fly (m), from the UAV's last projection onto the path."""
        i = self._i
        return max(0.0, self._rem[i] - min(max(self._along, 0.0), self._len[i]))

    def step(self, east_m: float, north_m: float, heading_rad: float, speed_m_s: float,
             u_max_rad_s: float) -> tuple[float, float]:
        """(u within ±u_max, signed cross-track: positive right of travel). Sets `done`
        once the UAV has passed the last waypoint."""
        if not (math.isfinite(east_m) and math.isfinite(north_m) and math.isfinite(heading_rad)
                and math.isfinite(speed_m_s)):
            return 0.0, math.nan
        xs, ys, hs, ls = self._x, self._y, self._h, self._len
        # advance while the UAV's projection lies beyond the end of the current segment
        i = self._i
        last = self._n - 1
        stop = min(last, i + self.SEARCH_AHEAD)
        while True:
            h = hs[i]
            sx, sy = math.sin(h), math.cos(h)
            along = (east_m - xs[i]) * sx + (north_m - ys[i]) * sy
            if along > ls[i] and i < stop:
                i += 1
                continue
            break
        self._i = i
        self._along = along
        if i == last and along > ls[i]:
            self.done = True
        # cross-track, positive to the right of travel: right of h is (cos h, -sin h)
        e = (east_m - xs[i]) * sy - (north_m - ys[i]) * sx
        lk = self.gains.lookahead_m
        q = e / lk
        psi_d = h - math.atan(q)
        e_dot = speed_m_s * math.sin(heading_rad - h)
        # dψ_d/dt = u_path - (de/dt) / (L (1 + (e/L)²))
        rate_d = self._rate[i] - e_dot / (lk * (1.0 + q * q))
        u = rate_d + self.gains.heading_gain_1_s * wrap_pi(psi_d - heading_rad)
        return _clamp(u, u_max_rad_s), e


def hold_point(profile: VehicleProfile, east_m: float, north_m: float, heading_rad: float,
               speed_m_s: float, point_east_m: float, point_north_m: float,
               point_vel_east_m_s: float, point_vel_north_m_s: float, gain_1_s: float,
               heading_gain_1_s: float, speed_up: bool,
               fixed_speed_m_s: float) -> tuple[float, float, float, float]:
    """The chase of a moving point C (side-vf's centre, acs-vf's point beside a fast
    target): the ground velocity w = v_C + k (C - P); the heading to it at
    `heading_gain_1_s` within ±min(u_max, a_max / v) (a multicopter turns by accelerating
    sideways); with `speed_up`, the speed |w| within the top speed, slower while the
    heading is far from w's (cos of the error, at least a quarter: to turn tighter), else
    `fixed_speed_m_s` (a fixed wing's airspeed). Returns (u, speed command, C - P east,
    north)."""
    p = profile
    ee, en = point_east_m - east_m, point_north_m - north_m
    we, wn = point_vel_east_m_s + gain_1_s * ee, point_vel_north_m_s + gain_1_s * en
    w = math.sqrt(we * we + wn * wn)
    psi_d = math.atan2(we, wn) if w > 1e-9 else heading_rad
    e_psi = (psi_d - heading_rad + math.pi) % (2.0 * math.pi) - math.pi
    if speed_up:
        v_cmd = min(w, p.max_speed_m_s) * max(math.cos(e_psi), 0.25)
        v_cmd = clamp(v_cmd, max(p.min_speed_m_s, 1e-3), p.max_speed_m_s)
    else:
        v_cmd = clamp(fixed_speed_m_s, p.min_speed_m_s, p.max_speed_m_s)
    u_lim = p.u_max_rad_s
    if p.can_hover and p.accel_max_m_s2 > 0.0:
        v_now = max(speed_m_s, 1e-3) if math.isfinite(speed_m_s) else v_cmd
        u_lim = min(u_lim, p.accel_max_m_s2 / v_now)
    u = heading_gain_1_s * e_psi
    u = u_lim if u > u_lim else (-u_lim if u < -u_lim else u)
    return u, v_cmd, ee, en
