"""`lgvf`: Lyapunov guidance vector field standoff tracking (comparison planner).

Frew, Lawrence & Morris 2008, "Coordinated standoff tracking of moving targets using
Lyapunov guidance vector fields", JGCD 31(2). One standoff circle of radius r_d around
the target; the UAV follows a vector field whose integral curves spiral onto it.

Field, in target-relative HPCS coordinates (x east, y north), r = |(x, y)|:

    f(x, y) = -(v_0 / (r (r² + r_d²))) [ x (r² - r_d²) + c y (2 r r_d),
                                         y (r² - r_d²) - c x (2 r r_d) ]

with c = +1 exactly as in the paper. |f| = v_0 everywhere (the two brackets are a
rotation of (x, y) by an angle that depends on r only). On r = r_d the field is
tangential, f = (v_0 / r_d) c (-y, x); far away it points at the target. In polar form
the outward-radial and circulation components are

    f_r = -v_0 (r² - r_d²) / (r² + r_d²),    f_λ = c v_0 (2 r r_d) / (r² + r_d²).

Orbit direction in our frame: at (x, y) = (r_d, 0) (due east of the target) the paper's
field (c = +1) points north; x east, y north is a right-handed plane seen from above, so
the paper's orbit is COUNTER-CLOCKWISE seen from above (the target stays on the UAV's
left, θ - ψ = -90°): `Circle.direction = -1`. `direction=+1` mirrors the circulation
term (c = -1) for a clockwise orbit.

Lyapunov function V = (r² - r_d²)². Along the field (relative velocity ṗ = s f̂):

    V̇ = 4 (r² - r_d²) (x ẋ + y ẏ) = -4 s r (r² - r_d²)² / (r² + r_d²)  ≤ 0,

so r → r_d from anywhere but the target itself.

Moving target (the paper's feed-forward of the target velocity v_t): the desired
ground velocity is w = s f̂ + v_t, with s > 0 chosen so that |w| = v (a fixed wing flies
at constant speed):

    |s f̂ + v_t|² = v²   =>   s = -(f̂·v_t) + sqrt((f̂·v_t)² + v² - |v_t|²)

which has a positive root for every direction f̂ when v > |v_t|. The relative velocity is
then s f̂, so the Lyapunov argument above holds in the target's frame.

Heading law (Frew's heading-rate controller): ψ_d = heading of w,

    u = ψ̇_d + k wrap(ψ_d - ψ),   clamped to [-u_max, u_max]

ψ̇_d is the exact feed-forward along the actual relative motion ṗ_rel = v_uav - v_t:
the field's angle (math convention, CCW from east) is φ = λ + γ(r) with λ the polar
angle of (x, y) and γ(r) = atan2(c 2 r r_d, r_d² - r²), so

    φ̇ = λ̇ + c (2 r_d / (r² + r_d²)) ṙ,   λ̇ = (x ẏ - y ẋ) / r²,   ṙ = (x ẋ + y ẏ) / r,

and the heading of w follows φ through the speed solve (chain rule, dw/dφ below).
Headings from north clockwise are ψ = π/2 - φ, hence ψ̇ = -(math rate).

Feasibility: on the field the UAV turns at 4 v r_d³ / (r² + r_d²)² (stationary target),
largest at r = 0 (4 v / r_d) and v / r_d on the circle. With r_d = D = (D_min + D_max)/2
this is 0.18 rad/s < u_max = 0.2 for the fixed wing (18 m/s, r_d 400 m) and 0.67 < 1
rad/s for the multicopter (5 m/s, r_d 30 m), so the bound is active only while the
heading error is being removed or when the target moves fast.
"""

from __future__ import annotations

import logging
import math

from planner.api import Circle, Command, Measurement, PlannerStatus, TargetEstimate
from planner.errors import ConfigError
from planner.geometry import Point2, wrap_pi
from planner.models import UavState, VehicleProfile, clamp

log = logging.getLogger(__name__)

#: Below this range (m) from the target the field's direction is undefined (r = 0):
#: hold the heading instead. 1e-6 m is far below any physical position error.
_R_EPS_M = 1e-6

#: Default heading gain in units of u_max per radian: the command saturates at a
#: heading error of 1/2.5 rad = 23°. k = 0.5 1/s for the fixed wing, 2.5 1/s for the
#: multicopter; k times a 0.1 s control period stays well below 1 (no discrete overshoot).
_K_PER_U_MAX_1_RAD = 2.5

#: A multicopter speeds up (up to its max) so that the target never exceeds this
#: fraction of the commanded speed; the fixed wing's speed range is a single value.
_TARGET_SPEED_RATIO_MAX = 0.8


def lgvf_field(x_m: float, y_m: float, r_d_m: float, v0_m_s: float = 1.0,
               direction: int = -1) -> tuple[float, float]:
    """The Lyapunov guidance vector field (east, north components, m/s) at the target-
    relative position (x_m east, y_m north). direction -1 = the paper's field
    (counter-clockwise seen from above), +1 = mirrored (clockwise). (0, 0) at r = 0."""
    r = math.hypot(x_m, y_m)
    if r < _R_EPS_M:
        return 0.0, 0.0
    c = -float(direction)  # paper's c = +1 is counter-clockwise (direction -1)
    a = r * r - r_d_m * r_d_m
    b = c * 2.0 * r * r_d_m
    g = -v0_m_s / (r * (r * r + r_d_m * r_d_m))
    # f = -(v0 / (r (r² + r_d²))) [x (r² - r_d²) + c y 2 r r_d,  y (r² - r_d²) - c x 2 r r_d]
    return g * (x_m * a + y_m * b), g * (y_m * a - x_m * b)


def lyapunov_v(x_m: float, y_m: float, r_d_m: float) -> float:
    """V = (r² - r_d²)² (m⁴)."""
    # V = (r² - r_d²)²
    d = x_m * x_m + y_m * y_m - r_d_m * r_d_m
    return d * d


def _speed_scale(fe: float, fn: float, vte: float, vtn: float, v: float) -> float:
    """s > 0 with |s f̂ + v_t| = v (0 when no positive root: the target outruns us)."""
    p = fe * vte + fn * vtn
    disc = p * p + v * v - (vte * vte + vtn * vtn)
    if disc <= 0.0:
        return 0.0
    # s = -(f̂·v_t) + sqrt((f̂·v_t)² + v² - |v_t|²)
    return max(0.0, -p + math.sqrt(disc))


class LgvfPlanner:
    """Standoff tracking on one circle of radius r_d around the target (Frew et al. 2008).

    Parameters (units in the names; `**params` of the constructor):
    - `standoff_radius_m`: r_d, default the band centre D = (D_min + D_max) / 2;
    - `heading_gain_1_s`: k of the heading law, default 2.5 u_max per rad;
    - `direction`: -1 (paper, counter-clockwise seen from above) or +1 (clockwise);
    - `target_speed_ratio_max`: a vehicle that may change speed flies at least
      |v_t| / ratio (clamped to its speed range); default 0.8.
    """

    name = "lgvf"

    def __init__(self, profile: VehicleProfile, *, standoff_radius_m: float | None = None,
                 heading_gain_1_s: float | None = None, direction: int = -1,
                 target_speed_ratio_max: float = _TARGET_SPEED_RATIO_MAX) -> None:
        self.profile = profile
        r_d = profile.band_centre_m if standoff_radius_m is None else float(standoff_radius_m)
        k = _K_PER_U_MAX_1_RAD * profile.u_max_rad_s if heading_gain_1_s is None \
            else float(heading_gain_1_s)
        if not (math.isfinite(r_d) and r_d > 0):
            raise ConfigError(f"lgvf: standoff_radius_m must be finite and > 0, got {r_d}")
        if not (math.isfinite(k) and k > 0):
            raise ConfigError(f"lgvf: heading_gain_1_s must be finite and > 0, got {k}")
        if direction not in (1, -1):
            raise ConfigError(f"lgvf: direction must be +1 or -1, got {direction}")
        if not (math.isfinite(target_speed_ratio_max) and 0 < target_speed_ratio_max <= 1):
            raise ConfigError("lgvf: target_speed_ratio_max must be in (0, 1]")
        self.standoff_radius_m = r_d
        self.heading_gain_1_s = k
        self.direction = direction
        self.target_speed_ratio_max = float(target_speed_ratio_max)
        self._status = PlannerStatus(mode="acquire", circles_planned=0, transfers_flown=0)
        self._circles = 0
        #: Last computed desired heading and its feed-forward rate (for tests / display).
        self.desired_heading_rad = math.nan
        self.desired_heading_rate_rad_s = math.nan

    @property
    def status(self) -> PlannerStatus:
        return self._status

    def _speed_command(self, target_speed_m_s: float) -> float:
        p = self.profile
        want = max(p.cruise_speed_m_s, target_speed_m_s / self.target_speed_ratio_max)
        return clamp(want, max(p.min_speed_m_s, 1e-3), p.max_speed_m_s)

    def desired(self, x_m: float, y_m: float, vte: float, vtn: float, v: float,
                rel_ve: float, rel_vn: float) -> tuple[float, float]:
        """Desired heading ψ_d (rad, from north clockwise) and its rate ψ̇_d (rad/s)
        at relative position (x, y), target velocity v_t, speed v, along the actual
        relative velocity ṗ_rel. NaN heading when r = 0."""
        r_d = self.standoff_radius_m
        fe, fn = lgvf_field(x_m, y_m, r_d, 1.0, self.direction)
        if fe == 0.0 and fn == 0.0:
            return math.nan, 0.0
        s = _speed_scale(fe, fn, vte, vtn, v)
        # w = s f̂ + v_t
        we, wn = s * fe + vte, s * fn + vtn
        if we == 0.0 and wn == 0.0:
            we, wn = fe, fn
        psi_d = math.atan2(we, wn)
        # φ̇ = λ̇ + c (2 r_d / (r² + r_d²)) ṙ  (math angle of the field, CCW)
        r2 = x_m * x_m + y_m * y_m
        r = math.sqrt(r2)
        c = -float(self.direction)
        lam_dot = (x_m * rel_vn - y_m * rel_ve) / r2
        r_dot = (x_m * rel_ve + y_m * rel_vn) / r
        phi_dot = lam_dot + c * (2.0 * r_d / (r2 + r_d * r_d)) * r_dot
        # d f̂/dφ = f̂ rotated +90° (math): (-f_n, f_e)
        pe, pn = -fn, fe
        p = fe * vte + fn * vtn
        q = pe * vte + pn * vtn
        disc = p * p + v * v - (vte * vte + vtn * vtn)
        ds = 0.0
        if s > 0.0 and disc > 0.0:
            # ds/dφ = -(f̂⊥·v_t) + (f̂·v_t)(f̂⊥·v_t) / sqrt(...)
            ds = -q + p * q / math.sqrt(disc)
        # dw/dφ = (ds/dφ) f̂ + s f̂⊥
        dwe, dwn = ds * fe + s * pe, ds * fn + s * pn
        w2 = we * we + wn * wn
        # math angle rate of w = (w × dw/dφ) / |w|² φ̇ ; heading rate is its negative
        math_rate = (we * dwn - wn * dwe) / w2 * phi_dot
        return psi_d, -math_rate

    def step(self, uav: UavState, estimate: TargetEstimate,
             measurement: Measurement) -> Command:
        isf = math.isfinite
        # one sum is finite exactly when every term is, unless finite terms overflow it:
        # only then are they checked one by one
        uav_ok = isf(uav.t_s + uav.east_m + uav.north_m + uav.heading_rad
                     + uav.speed_m_s) or all(isf(z) for z in (
                         uav.t_s, uav.east_m, uav.north_m, uav.heading_rad, uav.speed_m_s))
        est_ok = estimate.valid and (isf(
            estimate.t_s + estimate.east_m + estimate.north_m + estimate.vel_east_m_s
            + estimate.vel_north_m_s) or all(isf(z) for z in (
                estimate.t_s, estimate.east_m, estimate.north_m,
                estimate.vel_east_m_s, estimate.vel_north_m_s)))
        return self._steer(uav, estimate, measurement, uav_ok and est_ok,
                           estimate.vel_east_m_s, estimate.vel_north_m_s)

    def _steer(self, uav: UavState, estimate: TargetEstimate, measurement: Measurement,
               ok: bool, vte: float, vtn: float) -> Command:
        """The step, once `ok` says the UAV state and the estimate are finite, with the
        target velocity (vte, vtn) used in place of the estimate's (acs-vf passes its
        low-passed one)."""
        p = self.profile
        u_max = p.u_max_rad_s
        t_s = uav.t_s if math.isfinite(uav.t_s) else estimate.t_s
        if ok:
            # absurd (finite) values can still overflow: treat them as no estimate
            dt = uav.t_s - estimate.t_s
            if dt < 0.0:
                dt = 0.0
            tgt_e = estimate.east_m + vte * dt
            tgt_n = estimate.north_m + vtn * dt
            ok = math.isfinite(math.hypot(uav.east_m - tgt_e, uav.north_m - tgt_n))
        if not ok:
            # no target (or no own state): hold the heading
            yaw = measurement.bearing_rad if measurement.valid else math.nan
            self._status = PlannerStatus(mode="acquire", circles_planned=self._circles,
                                         transfers_flown=0, cross_track_m=math.nan,
                                         circle=self._status.circle)
            speed = uav.speed_m_s if math.isfinite(uav.speed_m_s) else p.cruise_speed_m_s
            return Command(t_s if math.isfinite(t_s) else 0.0, 0.0,
                           clamp(speed, p.min_speed_m_s, p.max_speed_m_s), yaw)

        # the estimate was brought to the UAV's time above (constant velocity, never
        # extrapolated backwards)
        v_cmd = self._speed_command(math.hypot(vte, vtn))
        x = uav.east_m - tgt_e
        y = uav.north_m - tgt_n
        r = math.hypot(x, y)
        rel_ve = uav.speed_m_s * math.sin(uav.heading_rad) - vte
        rel_vn = uav.speed_m_s * math.cos(uav.heading_rad) - vtn
        if r < _R_EPS_M:
            psi_d, psi_d_dot = uav.heading_rad, 0.0
        else:
            psi_d, psi_d_dot = self.desired(x, y, vte, vtn, v_cmd, rel_ve, rel_vn)
        if not (math.isfinite(psi_d) and math.isfinite(psi_d_dot)):
            psi_d, psi_d_dot = uav.heading_rad, 0.0
        self.desired_heading_rad = psi_d
        self.desired_heading_rate_rad_s = psi_d_dot
        # u = ψ̇_d + k wrap(ψ_d - ψ),  |u| ≤ u_max
        u = clamp(psi_d_dot + self.heading_gain_1_s * wrap_pi(psi_d - uav.heading_rad),
                  -u_max, u_max)
        self._circles = 1
        circle = Circle(Point2(tgt_e, tgt_n), self.standoff_radius_m, self.direction)
        self._status = PlannerStatus(mode="standoff", circles_planned=1, transfers_flown=0,
                                     cross_track_m=r - self.standoff_radius_m, circle=circle)
        # camera yaw: bearing to the (predicted) target, eq. (3)
        yaw = math.atan2(-x, -y) if r >= _R_EPS_M else uav.heading_rad
        return Command(uav.t_s, u, v_cmd, yaw)
