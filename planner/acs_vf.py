"""`acs-vf`: an adaptive-standoff Lyapunov vector field (ours; neither the paper's nor Frew's).

Frew's Lyapunov guidance vector field (planner.lgvf: `LgvfPlanner` is reused, not
copied) flown on a standoff circle that adapts inside the band, in the spirit of the
paper's ACS: adapt the circle slowly from what the estimator says, do not chase noise.
The heading law is exactly `lgvf`'s, u = ψ̇_d + k wrap(ψ_d - ψ), clamped to ±u_max.
What differs, each chosen by measurement on the standard suite (`compare`, seeds 0-3,
start heading 0° and 180°; the numbers are in the commit that added this file):

1. Orbit direction from the UAV's pose. At the first valid estimate the direction
   (clockwise or counter-clockwise) is the one whose field heading is closer to the
   UAV's heading; it is then kept for the whole flight (ctppa also takes its direction
   from the heading). `lgvf` always flies the paper's counter-clockwise field; from
   the standard start pose that costs a 135° initial turn instead of 45°. Measured:
   most of the gain on the short recorded tracks (citr-golf-cart rate RMS 24.5 -> 19.0
   deg/s) and on gpx-car (4.20 -> 3.47 deg/s) comes from here.

2. Adaptive standoff radius r_d in [D, D_max - m_0]. A larger circle needs less turning
   (v / r_d on the orbit: 2.58 deg/s at 400 m, 2.13 deg/s at 485 m for 18 m/s), so r_d
   grows towards the outer band while the target is steady and is pulled back towards
   the band centre D when it manoeuvres (a manoeuvre is what pushes the UAV off its
   circle; the feed-forward only knows the target's velocity):

       v_s        = low-pass(v_t, τ_det)                 (velocity for the detector)
       a_f        = low-pass(|Δv_s| / Δt, τ_a)           (target acceleration, m/s²)
       a_pk       = max(a_f, a_pk e^(-Δt/τ_decay))       (peak hold: a manoeuvre keeps the margin)
       margin     = m_0 + k_a a_pk + k_σ σ_pos           (m)
       r_target   = clamp(D_max - margin, D, D_max - m_0)

   r_d starts moving towards r_target only when they differ by more than h (hysteresis),
   then follows it, growing at most ṙ_grow and shrinking at most 4 ṙ_grow (pulled in
   fast, let out slowly), and stops once it has reached it. σ_pos = sqrt(pos_var) of
   the estimate. The Lyapunov argument of the field is made for a constant r_d; ṙ_grow
   = 2.8 % of v (0.5 m/s fixed wing, 0.14 m/s multicopter) keeps that approximately
   true. Measured choices:
   - m_0 = 0.5 of the band half-width (100 m fixed wing, 7.5 m multicopter): with 0.4
     the multicopter's u-turn reached 43 m of its 45 m limit, with 0.5 41 m, with 0.6
     38 m but the fixed wing's rate RMS rose by ~0.1 deg/s everywhere;
   - the detector runs on its own 5 s low-pass of v_t: |Δv|/Δt of the raw estimate is
     noise (a_f ~ 0.17 m/s² on a target at rest, which kept r_d at D), after the 5 s
     low-pass the floor is ~0.08 m/s²;
   - k_a = 0.4 (D / v)² (198 m per m/s² fixed wing, 14 m per m/s² multicopter): the
     range excursion of a field-following UAV under a target acceleration a scales with
     a T², T = D / v the orbit's time scale;
   - shrinking 4 times faster than growing: the fixed wing's u-turn peak range went
     from 567 m (1x) to 561 m, its stop-and-go from 513 m to 480 m.

3. Low-passed velocity feed-forward, time constant τ_v: measured and left OFF (τ_v = 0
   by default). τ_v = 1-2 s lowered the rate RMS by at most 0.04 deg/s (fixed wing) but
   raised the u-turn peak range from 567 m to 590 m (lag in the feed-forward is
   exactly what a manoeuvre turns into range error).

Not taken (measured): heading gain k = 0.3 1/s instead of lgvf's 2.5 u_max: -0.06 deg/s
on the fixed wing, but the multicopter's u-turn left the band (0.970).

Measured against `lgvf` (compare --planners lgvf,acs-vf, seeds 0-2, standard start):
band 1.000 for both on all 16 profile/scenario cells; heading-rate RMS lower on every
cell (fixed wing 2.16-3.47 vs 2.70-4.20 deg/s, multicopter 9.39-18.73 vs 11.05-23.98);
monitoring spread mixed (better on stationary 4.9 vs 15.2°, gpx-car 113 vs 137°,
citr 64 vs 133°; worse on u-turn 56.8 vs 50.0°). From start heading 180° (both fly
counter-clockwise, so only the adaptive radius differs) the RMS is still lower on every
cell, by 1-12 % (gpx-car 3.92 vs 3.96 deg/s: the radius stays near D there).
Weak point: the larger circle spends band margin. Peak range on the fixed wing's
gpx-car is 565 m (lgvf 520 m) and 588 m from start bearing 45°; the multicopter's
u-turn reaches 41 m of 45 m (lgvf 32 m).

4. Fast targets (issue 15): the chase. A multicopter that may fly faster than its cruise
   (max_speed_m_s, PX4's MPC_XY_VEL_MAX) cannot orbit a target that runs near its top
   speed: at 12 m/s about a 10 m/s target, with the turn rate a_max / v = 0.42 rad/s,
   each bend of the target's course made the field ask for a loop of about 15 s, and
   the range went out to 70-110 m (cyclist 0.86, runner-fast 0.65 of the time in band).
   While the target's speed, low-passed over 1 s, is above chase_on_frac of the cruise
   (0.9: 4.5 m/s; the standard suite's targets go at most 0.7 of it, and never chase:
   their traces are bit-identical with and without the chase), the UAV holds the point
   C = T + D (sin σ, cos σ), σ its azimuth from the target when the chase began, fixed
   in the world: C moves exactly with the target, so a bend asks no more speed of the
   UAV than of the target. Ground velocity w = v_t + k (C - P) (k = chase_gain_1_s,
   0.4/s) within the top speed, the heading to it at lgvf's gain within
   ±min(u_max, a_max / v), slower while the heading is far from w's (as side-vf's
   chase). Below chase_off_frac (0.75) the orbit resumes, in the same direction.
   Measured (seeds 0-9): cyclist and runner-fast 1.000 in band, range 23.8-40.4 m.
   A target faster than the UAV's top speed (the 1 s speed above max_speed_m_s, until
   below 0.95 of it; a fixed wing's airspeed, which flies the orbit field as before) is
   reported (status.target_too_fast and target_too_fast_s, the time in all): the UAV
   chases C at its top speed, falling behind, the camera on the target.

Missing or unusable estimate: `lgvf`'s behaviour (hold the heading, 'acquire').
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

from planner.api import Circle, Command, Measurement, PlannerStatus, TargetEstimate
from planner.errors import ConfigError
from planner.follower import hold_point
from planner.geometry import Point2, wrap_pi
from planner.lgvf import LgvfPlanner, _speed_scale, lgvf_field
from planner.models import UavState, VehicleProfile, clamp, judge_too_fast

log = logging.getLogger(__name__)


class AcsVfPlanner:
    """Adaptive-standoff Lyapunov vector field; see the module docstring.

    Parameters (units in the names; defaults measured, see the module docstring):
    `margin_base_frac` (m_0 / band half-width, 0.5), `margin_accel_s2` (k_a, m per m/s²,
    default 0.4 (D/v)²), `margin_sigma` (k_σ, m per m of σ_pos, 2: a 2σ position error),
    `accel_time_constant_s` (τ_a, 5 s), `accel_decay_s` (τ_decay, 30 s: about a
    quarter of a fixed wing's orbit), `radius_rate_m_s` (ṙ_grow, default 2.8 % of v),
    `shrink_factor` (4), `radius_hysteresis_frac` (h / band half-width, 0.05: 10 m fixed
    wing), `velocity_time_constant_s` (τ_v, 0 = off), `detector_time_constant_s`
    (τ_det, 5 s), `direction` (None = choose from the pose, or ±1 as in `lgvf`),
    `adaptive_radius` (False = r_d fixed at D), `heading_gain_1_s` (lgvf's k),
    `chase` (True), `chase_on_frac` (0.9), `chase_off_frac` (0.75), `chase_gain_1_s`
    (0.4): the chase of a fast target (module docstring, 4).
    """

    name = "acs-vf"

    def __init__(self, profile: VehicleProfile, *, margin_base_frac: float = 0.5,
                 margin_accel_s2: float | None = None, margin_sigma: float = 2.0,
                 accel_time_constant_s: float = 5.0, accel_decay_s: float = 30.0,
                 radius_rate_m_s: float | None = None, shrink_factor: float = 4.0,
                 radius_hysteresis_frac: float = 0.05,
                 velocity_time_constant_s: float = 0.0,
                 detector_time_constant_s: float = 5.0,
                 direction: int | None = None, adaptive_radius: bool = True,
                 heading_gain_1_s: float | None = None, chase: bool = True,
                 chase_on_frac: float = 0.9, chase_off_frac: float = 0.75,
                 chase_gain_1_s: float = 0.4) -> None:
        self.profile = profile
        half = 0.5 * (profile.d_max_m - profile.d_min_m)
        for nm, v in (("margin_base_frac", margin_base_frac),
                      ("margin_sigma", margin_sigma),
                      ("accel_time_constant_s", accel_time_constant_s),
                      ("accel_decay_s", accel_decay_s),
                      ("radius_hysteresis_frac", radius_hysteresis_frac),
                      ("velocity_time_constant_s", velocity_time_constant_s),
                      ("detector_time_constant_s", detector_time_constant_s)):
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"acs-vf: {nm} must be finite and >= 0, got {v}")
        if not margin_base_frac <= 1.0:
            raise ConfigError("acs-vf: margin_base_frac must be <= 1")
        self._lgvf = LgvfPlanner(profile, heading_gain_1_s=heading_gain_1_s)
        self.m0_m = margin_base_frac * half
        # default k_a = 0.4 (D / v)²: the excursion of a field-following UAV under a
        # target acceleration a scales with a T², T = D / v the orbit's time scale
        t_orbit_s = profile.band_centre_m / profile.cruise_speed_m_s
        self.k_a = 0.4 * t_orbit_s * t_orbit_s if margin_accel_s2 is None \
            else float(margin_accel_s2)
        self.k_sigma = margin_sigma
        self.tau_a_s = accel_time_constant_s
        self.tau_decay_s = accel_decay_s
        # default growth rate ṙ_max: 2.8 % of cruise speed (0.5 m/s fixed wing)
        self.r_rate_m_s = 0.028 * profile.cruise_speed_m_s if radius_rate_m_s is None \
            else float(radius_rate_m_s)
        if not (math.isfinite(self.r_rate_m_s) and self.r_rate_m_s > 0
                and math.isfinite(shrink_factor) and shrink_factor >= 1.0):
            raise ConfigError("acs-vf: radius_rate_m_s must be > 0 and shrink_factor >= 1")
        self.r_shrink_m_s = self.r_rate_m_s * shrink_factor
        self.h_m = radius_hysteresis_frac * half
        self.tau_v_s = velocity_time_constant_s
        self.tau_det_s = detector_time_constant_s
        if direction not in (None, 1, -1):
            raise ConfigError(
                f"acs-vf: direction must be None (choose), +1 or -1, got {direction}")
        self.fixed_direction = direction
        self.adaptive_radius = adaptive_radius
        if not isinstance(chase, bool):
            raise ConfigError(f"acs-vf: chase must be true or false, got {chase!r}")
        for nm, v in (("chase_on_frac", chase_on_frac), ("chase_off_frac", chase_off_frac),
                      ("chase_gain_1_s", chase_gain_1_s)):
            if not (math.isfinite(v) and 0.01 <= v <= 10.0):
                raise ConfigError(f"acs-vf: {nm} must be within [0.01, 10], got {v}")
        if chase_off_frac >= chase_on_frac:
            raise ConfigError(f"acs-vf: chase_off_frac ({chase_off_frac:g}) must be below "
                              f"chase_on_frac ({chase_on_frac:g})")
        v0 = profile.cruise_speed_m_s
        #: a multicopter that may fly faster than its cruise chases a fast target
        self.can_chase = chase and profile.can_hover and profile.max_speed_m_s > v0
        self.chase_on_m_s = chase_on_frac * v0 if self.can_chase else math.inf
        self.chase_off_m_s = chase_off_frac * v0 if self.can_chase else math.inf
        self.chase_gain_1_s = float(chase_gain_1_s)
        self.reset()

    def reset(self) -> None:
        self.radius_m = self.profile.band_centre_m
        self._lgvf.standoff_radius_m = self.radius_m
        self._dir_chosen = self.fixed_direction is not None
        if self.fixed_direction is not None:
            self._lgvf.direction = self.fixed_direction
        self._t_last = math.nan
        self._vf = (math.nan, math.nan)   # low-passed target velocity
        self._vs = (math.nan, math.nan)    # slower low-pass for the manoeuvre detector
        self._accel = 0.0                 # low-passed |dv/dt|, m/s²
        self._accel_peak = 0.0            # slowly decaying peak of it
        self._moving_radius = False
        self._speed_1s = math.nan         # the target's speed low-passed over 1 s
        self.chasing = False
        self._chase_sigma = math.nan      # the chased point's azimuth from the target
        self.too_fast = False             # the target is faster than the UAV's top speed
        self.too_fast_s = 0.0             # for how long, in all
        self._chase_status: PlannerStatus | None = None

    @property
    def status(self) -> PlannerStatus:
        st = self._chase_status if self.chasing else self._lgvf.status
        if st is not None and self.too_fast_s > 0.0:
            return replace(st, target_too_fast=self.too_fast,
                           target_too_fast_s=self.too_fast_s)
        return st

    @property
    def direction(self) -> int:
        return self._lgvf.direction

    def _est_ok(self, uav: UavState, est: TargetEstimate) -> bool:
        if not est.valid:
            return False
        isf = math.isfinite
        # one sum is finite exactly when every term is, unless finite terms overflow it
        if not isf(uav.t_s + uav.east_m + uav.north_m + uav.heading_rad + uav.speed_m_s
                   + est.t_s + est.east_m + est.north_m + est.vel_east_m_s
                   + est.vel_north_m_s) and not all(isf(z) for z in (
                uav.t_s, uav.east_m, uav.north_m, uav.heading_rad, uav.speed_m_s,
                est.t_s, est.east_m, est.north_m, est.vel_east_m_s, est.vel_north_m_s)):
            return False
        return abs(uav.east_m - est.east_m) < 1e12 and abs(uav.north_m - est.north_m) < 1e12 \
            and abs(est.vel_east_m_s) < 1e6 and abs(est.vel_north_m_s) < 1e6

    def step(self, uav: UavState, estimate: TargetEstimate,
             measurement: Measurement) -> Command:
        if not self._est_ok(uav, estimate):
            return self._lgvf.step(uav, estimate, measurement)
        p = self.profile
        t = uav.t_s
        dt = t - self._t_last if math.isfinite(self._t_last) else 0.0
        if not (dt > 0.0) or dt > 5.0:
            dt = 0.0
        vte, vtn = estimate.vel_east_m_s, estimate.vel_north_m_s
        if not math.isfinite(self._vf[0]) or dt == 0.0 and not math.isfinite(self._t_last):
            self._vf = (vte, vtn)
            self._vs = self._vf
        elif dt > 0.0:
            # first-order low-pass of the target velocity: α = dt / (τ_v + dt)
            a = dt / (self.tau_v_s + dt)
            self._vf = (self._vf[0] + a * (vte - self._vf[0]),
                        self._vf[1] + a * (vtn - self._vf[1]))
            # manoeuvre detector: v_s = low-pass(v_t, τ_det), a_f = low-pass(|Δv_s|/Δt, τ_a)
            c = dt / (self.tau_det_s + dt)
            vs = (self._vs[0] + c * (vte - self._vs[0]), self._vs[1] + c * (vtn - self._vs[1]))
            acc = math.hypot(vs[0] - self._vs[0], vs[1] - self._vs[1]) / dt
            self._vs = vs
            b = dt / (self.tau_a_s + dt)
            self._accel += b * (acc - self._accel)
            # peak hold with exponential decay (τ_decay): a manoeuvre keeps the margin
            self._accel_peak = max(self._accel,
                                   self._accel_peak * math.exp(-dt / self.tau_decay_s))
        self._t_last = t

        if not self._dir_chosen:
            best = None
            x, y = uav.east_m - estimate.east_m, uav.north_m - estimate.north_m
            vte0, vtn0 = self._vf
            v_cmd = self._lgvf._speed_command(math.hypot(vte0, vtn0))
            for d in (-1, 1):
                fe, fn = lgvf_field(x, y, self.radius_m, 1.0, d)
                # ψ_d = heading of w = s f̂ + v_t, |w| = v (lgvf's speed solve)
                sc = _speed_scale(fe, fn, vte0, vtn0, v_cmd)
                we, wn = sc * fe + vte0, sc * fn + vtn0
                psi_d = math.atan2(we, wn) if (we != 0.0 or wn != 0.0) else math.nan
                err = abs(wrap_pi(psi_d - uav.heading_rad)) if math.isfinite(psi_d) else math.pi
                if best is None or err < best[0]:
                    best = (err, d)
            self._lgvf.direction = best[1]
            self._dir_chosen = True
            log.debug("acs-vf: orbit direction %+d", best[1])

        if self.adaptive_radius and dt > 0.0:
            sigma = math.sqrt(max(0.0, estimate.pos_var_m2)) if math.isfinite(
                estimate.pos_var_m2) else 0.0
            # margin = m_0 + k_a a_f + k_σ σ_pos
            margin = self.m0_m + self.k_a * self._accel_peak + self.k_sigma * sigma
            # r_target = clamp(D_max - margin, D, D_max - m_0)
            r_tgt = clamp(p.d_max_m - margin, p.band_centre_m, max(p.band_centre_m,
                                                                    p.d_max_m - self.m0_m))
            diff = r_tgt - self.radius_m
            # hysteresis: start moving only beyond h, then move until reached
            if abs(diff) > self.h_m:
                self._moving_radius = True
            if self._moving_radius:
                # ṙ_d = clamp(r_target - r_d, -4 ṙ_grow, ṙ_grow)
                step = clamp(diff, -self.r_shrink_m_s * dt, self.r_rate_m_s * dt)
                self.radius_m += step
                if step == diff:  # reached (the step was not rate-limited)
                    self._moving_radius = False
            self._lgvf.standoff_radius_m = self.radius_m

        if dt > 0.0:
            v_now = math.hypot(vte, vtn)
            s1 = self._speed_1s
            # |v_t| low-passed over 1 s: a target that speeds up is chased in time
            s1 = v_now if s1 != s1 else s1 + dt / (1.0 + dt) * (v_now - s1)
            self._speed_1s = s1
            self._judge_speed(dt, s1)
            if self.can_chase:
                self._chase_or_not(s1, uav, estimate)
        # a step without time gone by (the same telemetry sample again) keeps the chase
        if self.chasing:
            return self._step_chase(uav, estimate, vte, vtn)
        # Frew's step on the low-passed target velocity (every input checked finite above)
        cmd = self._lgvf._steer(uav, estimate, measurement, True, self._vf[0], self._vf[1])
        u_max = p.u_max_rad_s
        u = cmd.heading_rate_rad_s
        if not math.isfinite(u):
            u = 0.0
        return Command(cmd.t_s, clamp(u, -u_max, u_max), cmd.speed_m_s, cmd.yaw_rad)

    # --- the chase of a fast target ------------------------------------------------------
    def _judge_speed(self, dt: float, v_t: float) -> None:
        """The target too fast (status.target_too_fast, planner.models.judge_too_fast)."""
        was = self.too_fast
        top = self.profile.max_speed_m_s
        self.too_fast, self.too_fast_s = judge_too_fast(was, self.too_fast_s, dt, v_t, top)
        if self.too_fast and not was:
            log.debug("acs-vf: the target (%.1f m/s) is faster than the UAV's %.1f m/s",
                      v_t, top)

    def _chase_or_not(self, s1: float, uav: UavState, est: TargetEstimate) -> None:
        """Start the chase above chase_on_m_s (or a target too fast), end it below
        chase_off_m_s; `s1` the target's speed low-passed over 1 s."""
        if self.chasing and s1 < self.chase_off_m_s and not self.too_fast:
            self.chasing = False
            log.debug("acs-vf: the target slowed to %.1f m/s: back to the orbit", s1)
        elif not self.chasing and (s1 > self.chase_on_m_s or self.too_fast):
            self.chasing = True
            # hold the point at D on the UAV's present side, fixed in the world
            self._chase_sigma = math.atan2(uav.east_m - est.east_m, uav.north_m - est.north_m)
            log.debug("acs-vf: the target moves at %.1f m/s: chase", s1)

    def _step_chase(self, uav: UavState, est: TargetEstimate, vte: float,
                    vtn: float) -> Command:
        """Hold C = T + D (sin σ, cos σ), σ the UAV's azimuth from the target when the
        chase began (fixed in the world, so C moves exactly with the target and a bend
        asks no more speed of the UAV than of the target): ground velocity
        w = v_t + k (C - P) within the top speed (its direction kept), the heading to it
        at lgvf's gain within ±min(u_max, a_max / v), slower while the heading is far
        from w's (to turn tighter)."""
        p = self.profile
        dt = uav.t_s - est.t_s
        if dt < 0.0:
            dt = 0.0
        te, tn = est.east_m + vte * dt, est.north_m + vtn * dt
        d = p.band_centre_m
        sig = self._chase_sigma
        ce, cn = te + d * math.sin(sig), tn + d * math.cos(sig)
        u, v_cmd, ee, en = hold_point(p, uav.east_m, uav.north_m, uav.heading_rad,
                                      uav.speed_m_s, ce, cn, vte, vtn, self.chase_gain_1_s,
                                      self._lgvf.heading_gain_1_s, True, p.cruise_speed_m_s)
        psi = uav.heading_rad
        x, y = uav.east_m - te, uav.north_m - tn
        r = math.hypot(x, y)
        self._chase_status = PlannerStatus(
            mode="standoff", circles_planned=1, transfers_flown=0,
            cross_track_m=math.hypot(ee, en),
            circle=Circle(Point2(te, tn), d, self._lgvf.direction))
        return Command(uav.t_s, u, v_cmd, math.atan2(-x, -y) if r > 1e-6 else psi)
