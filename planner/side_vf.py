"""`side-vf`: see the target from one side (ours; the default of `fly` and `simulate`).

The paper's circles sit beside the target (eq. 11, corrected in DESIGN.md section 3), so
the target is seen from one side; but they are re-planned as the target moves. Here the
tracking path moves with the target instead. A virtual centre C sits at the band's
centre D = (D_min + D_max) / 2 from the (predicted) target T, on the viewing side σ
(planner.side):

    C = T + D (sin σ, cos σ),     v_C = v_T + D σ̇ (cos σ, -sin σ),

and the UAV flies a closed path about C in a frame that moves with C and is turned
along v_C (lateral x to the right of v_C, along y). Range and view then stay within

    D - h(σ + π) ≤ l ≤ D + h(σ),       |view - σ| ≲ atan(h(σ ± 90°) / D),

h(φ) the path's reach from C along φ (its support function).

The path (planner.relative_paths) is the one a UAV flying at speed v with a turn rate
of at most u_d traces in the centre's frame at ρ = |v_C| / v: a loop (a straight leg
along v_C, then a full turn: ±L wide, longer along v_C as ρ grows) or a weave (a figure
of eight across v_C: the heading swings about the course). L = v / u_d is its scale,
L ≥ L_min = k(ρ, ε) v / (η u_max) (η = 0.8 keeps a fifth of the turn rate for the
tracking; k > 1 when the frame is tilted by ε from v_C). For each family and tilt the
largest L that fits the band and the sector is

    L_fit = min( (D_max - D - m) / h(β - ε), (D - D_min - m) / h(β - ε + π),
                 (D tan w - m_v) / max h(β - ε ± 90°) ),   β = σ - ψ_C,

(m = 0.2 of the band's half-width, m_v = 5° at D, w the sector's half-width); the family
and tilt with the largest L_fit / L_min are flown (another family only when it does 10 %
better and the current one was flown for a loop's time), at L = clamp(0.85 L_fit,
L_min, 3 v / u_max). Measured (relative_paths' table): the loop fits a side across the
target's course, the weave a side behind or ahead of it; at 45° the loop is better below
ρ ≈ 0.1, the weave above; a tilt of 25-45° helps most there.

Path following: the singularity-free parametric guiding vector field (Yao, Hu, Bu &
Wang 2021, "Singularity-free guiding vector field for robot navigation", IEEE T-RO
37(4)) in the moving frame, the path's phase θ its extra coordinate (w = L θ; the path
is (L X(θ), L Y(θ)), X' = dX/dθ):

    φ_1 = x - L X(θ),  φ_2 = y - L Y(θ),
    χ = ( X' - k φ_1,  Y' - k φ_2,  1 + k (φ_1 X' + φ_2 Y') ),   k = 1 / (0.7 v / u_max),

the UAV's velocity relative to the frame along (χ_x, χ_y), θ̇ = s χ_w / (L |χ_xy|) (s the
relative speed flown). Ground velocity w = s d̂ + v_f, |w| = v (planner.lgvf's speed
solve), v_f the frame's velocity at the UAV (v_C, the offset's slide, the frame's turn,
the scale's change); ψ_d its heading; u = ψ̇_d + k_ψ wrap(ψ_d - ψ) within ±u_max,
k_ψ = 2.5 u_max, with ψ̇_d the field's derivative along the motion (chain rule through
the speed solve).

Transitions without a jump: a new path (the start, another family, a frame that has to
turn more than 60°, as in a U-turn) is entered at the point whose heading fits the UAV's
(cost |δ| + R_min (1 - cos Δψ) + 3 × the band overrun of the path moved by δ + 3 × that
of the UAV's turn onto the point's heading, predicted as the guard's), shifted by the
offset δ that puts the UAV exactly on it; δ then slides back to 0 (δ̇ = -δ / (2 L / v),
at most 0.15 v). The frame turns to ψ_C + ε at most at 0.25 u_max (and, for a
multicopter, slowly enough that the path's far points move at most 0.3 v: measured).

A last-resort guard on the band, while the UAV is off its path (cross-track over L/4 or
heading error over 30°) or within the margin m of an edge: predicted over 2 / u_max with
the target at constant velocity, if turning to ψ_d and holding it would leave [D_min,
D_max] and a full turn either way would not (or less), the full turn is flown (the one
that moves the view towards σ). A fixed wing's turns are predicted relative to the air,
drifting with the wind (its estimate: the ground velocity less the airspeed along the
nose, low-passed over 5 s; 0 in the pure simulation, where the nose is the course).
Measured through MAVSDK on the PX4-like fixed wing in an 8 m/s wind, 120 s, quiet
machine: `straight` 0.936 in band before, 1.000 after (but the view swept 186°, where it
kept 67°); `turn` and `u-turn` 1.000 both (largest range 599 m before, 542 m after on the
u-turn).

A speed barrier on the band, for a vehicle that can slow down (a multicopter; `barrier`):
the range's rate flying along ψ at speed v', the target at its velocity, is kept within
-α h_in ≤ ṙ ≤ α h_out (α = barrier_gain_1_s, 1/s; h the room to D_min and D_max less
m_b + 2 σ_T, m_b = 0.15 of the band's half-width, σ_T the estimate's position standard
deviation, the margin at most 3 m_b): v' = min(v, (α h_out + v_T·ê) / cos γ) flying out
(γ the heading's angle from the line of sight ê, target to UAV), likewise flying in;
never below 0.3 v (the heading is the course: a UAV that stops cannot turn), and not at
all within 6° of flying along the edge, or flying in when even 0.3 v would not keep the
range (a target closing fast: a slow UAV turns away slowly). It is the multicopter's
answer to the estimate's error: its paths come within 0.4-1.6 m of the band's edges
about the estimated target.

Measured with the near-edge guard and the entry's turn cost above (side auto, the seven
standard scenarios, both profiles, 10 seeds each; runs below 0.999 in band or with a
view spread over 100°, before → after): seeds 0-9, fixed wing 7 → 4 of 70, multicopter
5 → 0; seeds 10-19 (not used to choose anything), 14 → 11 and 3 → 4; seeds 0-2 none
before or after. The barrier's α and m_b are the best of α 0.3-2 and m_b 0.05-0.2 on
seeds 0-9 (the others left 1-3 multicopter runs short); the results move from seed to
seed with any of them, so read the counts, not single runs.

The side (planner.side): `auto` fixes σ at the view azimuth where the UAV first reaches
the band; a world side is σ itself; a course side is the target's course (a 3 s
low-pass of the estimate's velocity, held below 0.1 v) plus its angle; `around` flies
Frew's standoff field about the target (planner.lgvf, direction from the pose), the full
orbit. σ starts on the UAV's side; when it must change, the centre moves round the
target by the shorter way (the sign of wrap(σ_want - σ)) at the rate that keeps
|v_C| ≤ 0.4 v, reached in 5 s; the path keeps the range D ± h while it moves.

Fast targets (issue 15): a path flown at cruise cannot follow a centre moving near the
UAV's speed. A multicopter that may fly faster than its cruise (max_speed_m_s, PX4's
MPC_XY_VEL_MAX) therefore holds C itself while |v_C| is fast: above chase_on_frac v
(0.8, 4 m/s) it flies the ground velocity w = v_C' + k (C - P) (k = chase_gain_1_s,
0.4/s), within its top speed (the direction kept), its heading to w at k_ψ within
±min(u_max, a_max / v), slowing down while the heading is far off (to turn tighter); once
|v_C| is below chase_off_frac v (0.65), and the chase is chase_min_s (3 s) old, a path at
cruise is chosen and entered afresh (status mode "standoff" while chasing; not counted as
a circle: the centre and the side are the same). A target speeding up from rest is where
this goes wrong: the estimate's speed lags the target's by 1-2 s at 1 m/s², a path's loop
meanwhile carries the UAV round against the target's course, and the chase then starts
with a half turn to fly (π s at 1 rad/s, the target running on). Three measures, each
measured on cyclist and runner-fast (seeds 0-39):
- the chase begins on |v_C| as it will be chase_lead_s (4 s) ahead: |v_C| + (a - 0.3)
  chase_lead_s, a the rate of |v_C| (its lead over its 1 s low-pass, low-passed over
  0.5 s; 0.3 m/s² is the estimate's noise about a walker), not in the estimate's first
  2 s (its transient: 3.9 m/s at 0.6 s for a target at rest). |v_C| itself is the higher
  of its 3 s and 1 s low-passes;
- while chasing, v_C' = v_C + chase_lag_s (1 s) times its rate (the estimate's lag);
- about a target at rest (|v_C| low-passed over 3 s below 0.15 v) the path is flown at
  rest_speed_frac (0.5) of the cruise, rising linearly to the cruise at 0.15 v: when the
  target starts, half as much range has been swept before the estimate shows it. Without
  it a runner leaving a light left the band in 18 of the 80 runs (out to 51 m).
Runs below 0.99 in band: 46 of 80 before (worst 0.926, out to 71 m), 0 after (worst
0.9963; seeds 40-59, held out, 0 of 40, all 1.000); view spread at most 38° (seeds 0-9).
The walkers of the standard suite (0.5 m/s²) now start a chase in 31 of 240 runs, and
straight-fast (0.7 v) in 23 of 40 (seeds 0-19, auto and `sw±25` sides); runs below 0.999
in band or over 100° of view there: 15 of 280 before, 9 after.
A target faster than the UAV's top speed (its low-passed speed above max_speed_m_s, until
below 0.95 of it; a fixed wing's constant airspeed) is reported (status.target_too_fast,
target_too_fast_s the time in all): any vehicle then chases C at its top speed, the
camera on the target, falling behind on its track (a fixed wing at its airspeed); the
range leaves the band until the target slows down.

Circles counted (status.circles_planned; a moving path counts once): 1 for the first;
+1 for every move of the centre that began with the side more than `hysteresis_deg` (20°)
away (a U-turn for a course side, a new side set in flight: the paper's hysteresis:
smaller differences are followed without a new circle); +1 for every new frame (a
course change faster than the frame can turn). A change of family or scale is not
counted: the centre and the side are the same. transfers_flown counts the moves.
"""

from __future__ import annotations

import logging
import math
from math import atan2, cos, isfinite, sin, sqrt

import numpy as np

from planner import side as sides
from planner.api import Circle, Command, Measurement, PlannerStatus, TargetEstimate
from planner.errors import BadInputError, ConfigError
from planner.geometry import Point2, wrap_pi
from planner.lgvf import LgvfPlanner, _speed_scale, lgvf_field
from planner.follower import hold_point
from planner.models import UavState, VehicleProfile, clamp, judge_too_fast
from planner.relative_paths import FAMILIES, LOOP, TABLE_SAMPLES, sampled_path, shape_table

log = logging.getLogger(__name__)

#: The estimate's first seconds (s) do not start a chase: its velocity is still the
#: filter's transient (measured: 3.9 m/s at 0.6 s for a target at rest).
SETTLE_S = 2.0
#: A rate of the centre's speed below this (m/s²) is not taken as speeding up: the
#: estimate's noise about a steady target.
ACCEL_FLOOR_M_S2 = 0.3
#: A target slower than this fraction of the cruise (its speed low-passed over 3 s) is at
#: rest for `rest_speed_frac`; the speed ramps back to the cruise up to it.
REST_SPEED_FRAC = 0.15
#: The rate of the centre's speed is low-passed this long (s) against the estimate's noise.
ACCEL_TAU_S = 0.5

#: The fixed wing's wind estimate is low-passed this long (s): over a turn the ground
#: speed swings by twice the wind, and the estimate must not follow that.
WIND_TAU_S = 5.0

PI = math.pi
TWO_PI = 2.0 * math.pi
_PHASE_TO_SAMPLE = TABLE_SAMPLES / TWO_PI
_HALF_PI = 0.5 * math.pi


class SideVfPlanner:
    """A path about a virtual centre beside the target; see the module docstring.

    Parameters (units in the names; `**params` of the constructor), defaults measured on
    the standard suite (`compare`, seeds 0-2):
    - `side`: the viewing side (text of planner.side, or a Side), default "auto";
    - `margin_frac` (m / band half-width, 0.2), `view_margin_deg` (m_v, 5°), `fill_frac`
      (0.85), `turn_frac` (η, 0.8), `scale_cap_m` (3 v / u_max);
    - `heading_gain_1_s` (k_ψ, 2.5 u_max), `field_length_m` (1/k, 0.7 v / u_max);
    - `course_time_constant_s` (3: the low-pass of the target's velocity, for its
      course, ρ and ψ_C), `hysteresis_deg` (20), `slew_speed_frac` (0.4),
      `slew_time_s` (5);
    - `frame_rate_frac` (0.25 u_max), `frame_speed_frac` (0.3 multicopter, none fixed
      wing), `frame_jump_deg` (60), `tilt_max_deg` (60), `families` ("loop,weave"),
      `switch_cost_frac` (1.0 L), `dwell_periods` (1);
    - `guard` (True), `guard_horizon_s` (2 / u_max), `guard_lag_s` (0.75 fixed wing,
      0.3 multicopter);
    - `direction` (None: chosen from the pose; +1 a loop as generated (clockwise), -1);
    - `chase` (True), `chase_on_frac` (0.8), `chase_off_frac` (0.65), `chase_gain_1_s`
      (0.4), `chase_lead_s` (4; 0: no lead), `chase_lag_s` (1), `chase_min_s` (3),
      `rest_speed_frac` (0.5; 1: none): the chase of a fast target (module docstring);
    - `barrier` (a vehicle that can hover), `barrier_gain_1_s` (α, 1), `barrier_margin_frac`
      (m_b / band half-width, 0.15): the speed barrier on the band (module docstring).
    """

    name = "side-vf"
    #: slots: the hot path reads its state by attribute; slots make that cheaper
    __slots__ = ("_around", "_choice_at", "_circle", "_circle_at", "_circles", "_d_max",
                 "_d_min", "_dir_around", "_family_since", "_guard_turn", "_is_around",
                 "_path", "_path_raw", "_pending", "_pending_since", "_scale_target",
                 "_status", "_step_n", "_t_last", "_table", "_tilt_idx", "_tilts",
                 "_transfers", "_u_max", "_v0", "_vtf", "_want_fixed", "auto_rad",
                 "barrier", "barrier_gain_1_s", "barrier_margin_m", "barrier_steps",
                 "centre", "choice_interval_s", "course_c_rad", "course_rad", "d_m",
                 "dwell_s", "eta", "families", "family", "fill", "fixed_direction",
                 "frame_jump_rad", "frame_rad", "frame_rate_max_rad_s",
                 "frame_rate_rad_s", "frame_speed_frac", "guard", "guard_horizon_s",
                 "guard_lag_s", "guard_steps", "hysteresis_rad", "k_field", "k_psi",
                 "margin_m", "mirror", "moving", "offset", "profile", "r_turn_m",
                 "recapture_rad", "rho", "scale_cap_m", "scale_m", "side", "sigma_rad",
                 "sigma_rate_rad_s", "slew_frac", "slew_time_s", "switch_cost_frac",
                 "tau_course_s", "theta", "tilt_max_rad", "tilt_rad",
                 "v_course_min_m_s", "view_margin_rad", "can_speed_up", "chase_on_m_s",
                 "chase_off_m_s", "chase_gain_1_s", "v_top_m_s", "chasing", "too_fast",
                 "too_fast_s", "_too_fast_t", "_vc_fast", "wind", "chase_lead_s",
                 "chase_lag_s", "chase_min_s", "rest_speed_frac", "_vt1", "_t_first",
                 "_chase_since", "_acc_f")

    def __init__(self, profile: VehicleProfile, *, side: str | sides.Side = "auto",
                 margin_frac: float = 0.2, view_margin_deg: float = 5.0,
                 fill_frac: float = 0.85, turn_frac: float = 0.8,
                 scale_cap_m: float | None = None, heading_gain_1_s: float | None = None,
                 field_length_m: float | None = None,
                 course_time_constant_s: float = 3.0,
                 hysteresis_deg: float = 20.0, slew_speed_frac: float = 0.4,
                 slew_time_s: float = 5.0, frame_rate_frac: float = 0.25,
                 frame_speed_frac: float | None = None, frame_jump_deg: float = 60.0,
                 tilt_max_deg: float = 60.0, families: str = "loop,weave",
                 switch_cost_frac: float = 1.0, dwell_periods: float = 1.0,
                 guard: bool = True, guard_horizon_s: float | None = None,
                 guard_lag_s: float | None = None, recapture_deg: float = 90.0,
                 direction: int | None = None, chase: bool = True,
                 chase_on_frac: float = 0.8, chase_off_frac: float = 0.65,
                 chase_gain_1_s: float = 0.4, chase_lead_s: float = 4.0,
                 chase_lag_s: float = 1.0, chase_min_s: float = 3.0,
                 rest_speed_frac: float = 0.5, barrier: bool | None = None,
                 barrier_gain_1_s: float = 1.0, barrier_margin_frac: float = 0.15) -> None:
        self.profile = p = profile
        for nm, v, lo, hi in (("margin_frac", margin_frac, 0.0, 0.9),
                              ("view_margin_deg", view_margin_deg, 0.0, 45.0),
                              ("fill_frac", fill_frac, 0.1, 1.0),
                              ("turn_frac", turn_frac, 0.1, 1.0),
                              ("course_time_constant_s", course_time_constant_s, 0.0, 600.0),
                              ("hysteresis_deg", hysteresis_deg, 1.0, 180.0),
                              ("slew_speed_frac", slew_speed_frac, 0.05, 0.95),
                              ("slew_time_s", slew_time_s, 0.0, 600.0),
                              ("frame_rate_frac", frame_rate_frac, 0.0, 10.0),
                              ("frame_jump_deg", frame_jump_deg, 1.0, 180.0),
                              ("tilt_max_deg", tilt_max_deg, 0.0, 60.0),
                              ("switch_cost_frac", switch_cost_frac, 0.0, 100.0),
                              ("dwell_periods", dwell_periods, 0.0, 100.0),
                              ("chase_on_frac", chase_on_frac, 0.1, 10.0),
                              ("chase_off_frac", chase_off_frac, 0.05, 10.0),
                              ("chase_gain_1_s", chase_gain_1_s, 0.01, 10.0),
                              ("chase_lead_s", chase_lead_s, 0.0, 60.0),
                              ("chase_lag_s", chase_lag_s, 0.0, 10.0),
                              ("chase_min_s", chase_min_s, 0.0, 600.0),
                              ("rest_speed_frac", rest_speed_frac, 0.1, 1.0),
                              ("barrier_gain_1_s", barrier_gain_1_s, 0.01, 10.0),
                              ("barrier_margin_frac", barrier_margin_frac, 0.0, 0.9)):
            if not (isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"side-vf: {nm} must be in [{lo:g}, {hi:g}], got {v!r}")
        if direction not in (None, 1, -1):
            raise ConfigError(f"side-vf: direction must be None, +1 or -1, got {direction!r}")
        if not isinstance(guard, bool):
            raise ConfigError(f"side-vf: guard must be true or false, got {guard!r}")
        if barrier is not None and not isinstance(barrier, bool):
            raise ConfigError(f"side-vf: barrier must be true or false, got {barrier!r}")
        if not isinstance(chase, bool):
            raise ConfigError(f"side-vf: chase must be true or false, got {chase!r}")
        if chase_off_frac >= chase_on_frac:
            raise ConfigError(f"side-vf: chase_off_frac ({chase_off_frac:g}) must be below "
                              f"chase_on_frac ({chase_on_frac:g})")
        try:
            self.side = side if isinstance(side, sides.Side) else sides.parse_side(side)
        except BadInputError as exc:
            raise ConfigError(f"side-vf: {exc}") from None
        fams = tuple(f.strip() for f in str(families).split(",") if f.strip())
        if not fams or any(f not in FAMILIES for f in fams):
            raise ConfigError(f"side-vf: families must be a comma-separated choice of "
                              f"{', '.join(FAMILIES)}, got {families!r}")
        v0, u0 = p.cruise_speed_m_s, p.u_max_rad_s
        opt = {"scale_cap_m": 3.0 * v0 / u0 if scale_cap_m is None else scale_cap_m,
               "heading_gain_1_s": 2.5 * u0 if heading_gain_1_s is None else heading_gain_1_s,
               "field_length_m": 0.7 * v0 / u0 if field_length_m is None else field_length_m,
               "guard_horizon_s": 2.0 / u0 if guard_horizon_s is None else guard_horizon_s,
               "guard_lag_s": (0.3 if p.can_hover else 0.75) if guard_lag_s is None
               else guard_lag_s,
               # measured: a multicopter's path (L ≈ 10 m) turns best with its far
               # points at 0.3 v; a fixed wing's with the rate limit alone
               "frame_speed_frac": (0.3 if p.can_hover else math.inf)
               if frame_speed_frac is None else frame_speed_frac}
        for nm, v in opt.items():
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                    and (math.isfinite(v) or nm == "frame_speed_frac")):
                raise ConfigError(f"side-vf: {nm} must be finite and > 0, got {v!r}")
        half = 0.5 * (p.d_max_m - p.d_min_m)
        self.d_m = p.band_centre_m
        self._d_min, self._d_max = p.d_min_m, p.d_max_m
        self._v0, self._u_max = p.cruise_speed_m_s, p.u_max_rad_s
        self._is_around = self.side.kind == sides.AROUND
        self.margin_m = margin_frac * half
        # the speed barrier on the band: a vehicle that can slow down (module docstring)
        self.barrier = p.can_hover if barrier is None else barrier
        self.barrier_gain_1_s = barrier_gain_1_s
        self.barrier_margin_m = barrier_margin_frac * half
        self.view_margin_rad = math.radians(view_margin_deg)
        self.fill = fill_frac
        self.eta = turn_frac
        self.scale_cap_m = float(opt["scale_cap_m"])
        self.k_psi = float(opt["heading_gain_1_s"])
        self.k_field = 1.0 / float(opt["field_length_m"])
        self.tau_course_s = course_time_constant_s

        self.hysteresis_rad = math.radians(hysteresis_deg)
        self.slew_frac = slew_speed_frac
        self.slew_time_s = slew_time_s
        self.frame_rate_max_rad_s = frame_rate_frac * u0
        self.frame_speed_frac = float(opt["frame_speed_frac"])
        self.frame_jump_rad = math.radians(frame_jump_deg)
        self.tilt_max_rad = math.radians(tilt_max_deg)
        self.families = fams
        self.switch_cost_frac = switch_cost_frac
        # a family is flown for one nominal loop at least, 2π L_min / v
        self.dwell_s = dwell_periods * TWO_PI / (turn_frac * u0)
        self.choice_interval_s = 0.0
        self.recapture_rad = math.radians(recapture_deg)
        self.guard = guard
        self.guard_horizon_s = float(opt["guard_horizon_s"])
        self.guard_lag_s = float(opt["guard_lag_s"])
        self.fixed_direction = direction
        self.v_course_min_m_s = 0.2 * v0
        # the chase (module docstring): a multicopter that can fly faster than its cruise
        # holds the centre itself when it is fast; any vehicle chases a target faster than
        # its top speed
        self.can_speed_up = (p.can_hover and p.accel_max_m_s2 > 0.0
                             and p.max_speed_m_s > v0 and chase)
        self.chase_on_m_s = chase_on_frac * v0 if self.can_speed_up else math.inf
        self.chase_off_m_s = chase_off_frac * v0 if self.can_speed_up else math.inf
        self.chase_gain_1_s = chase_gain_1_s
        self.chase_lead_s = float(chase_lead_s)
        self.chase_lag_s = float(chase_lag_s)
        self.chase_min_s = float(chase_min_s)
        self.rest_speed_frac = float(rest_speed_frac)
        self.v_top_m_s = p.max_speed_m_s
        self.r_turn_m = p.min_turn_radius_m
        # the largest turn rate of the path: η min(u_max, a_max / v) (a multicopter
        # turns by accelerating sideways)
        self._table = shape_table()
        tb = self._table
        self._tilts = np.array([e for e in tb.tilts_rad if abs(e) <= self.tilt_max_rad + 1e-9])
        self._tilt_idx = [j for j, e in enumerate(tb.tilts_rad)
                          if abs(e) <= self.tilt_max_rad + 1e-9]
        self._around = LgvfPlanner(profile)
        self.reset()

    # --- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the flight: the next step starts afresh."""
        nan = math.nan
        self._t_last = nan
        self._vtf = (nan, nan)          # low-passed target velocity
        self.course_rad = nan           # the target's course (held when slow)
        self.sigma_rad = nan            # σ, the centre's azimuth about the target
        self.sigma_rate_rad_s = 0.0
        self.auto_rad = nan
        self._want_fixed = nan          # σ_want while it cannot change (world, auto fixed)
        self.moving = False             # a counted move of the centre is under way
        self.course_c_rad = nan         # ψ_C, the direction of v_C (held when slow)
        self.frame_rad = nan            # the path frame's along axis, ψ_C + ε
        self.frame_rate_rad_s = 0.0
        self.tilt_rad = 0.0             # ε, the tilt the frame turns to
        self.family = ""
        self.rho = nan
        self.scale_m = nan
        self._scale_target = nan
        self.mirror = 0                 # +1 as generated (a clockwise loop), -1 mirrored
        self.theta = nan                # the path's phase
        self._path = None               # the six sampled lists (relative_paths), mirrored
        self._path_raw = None           # the same as generated
        self._choice_at = (nan, nan, nan, -math.inf)   # ρ, β, v, t of the last choice
        self._pending = None            # (family, ρ, scale, ε, current score)
        self._pending_since = nan
        self._family_since = -math.inf
        self.offset = (0.0, 0.0)        # δ: the path's offset from C (m)
        self.centre = (nan, nan)
        self._circles = 0
        self._transfers = 0
        self._step_n = 0
        self._guard_turn = 0.0
        self.guard_steps = 0
        self.barrier_steps = 0          # steps the band barrier slowed the UAV
        self._dir_around = self.fixed_direction
        self._circle = None
        self._circle_at = (nan, nan, nan, nan)
        self.chasing = False            # holding the centre directly (no path)
        self.too_fast = False           # the target is faster than the UAV's top speed
        self.too_fast_s = 0.0           # for how long, in all
        self._too_fast_t = nan          # the time of the last judgement
        self._vc_fast = nan             # |v_C| low-passed over 1 s
        self._vt1 = (nan, nan)          # the target's velocity low-passed over 1 s
        self._t_first = nan             # the time of the first valid estimate
        self._chase_since = nan         # when the chase began
        self._acc_f = 0.0
        #: a fixed wing's wind estimate (east, north, m/s): the ground velocity less the
        #: airspeed along the nose, low-passed over WIND_TAU_S (0 without a yaw)
        self.wind = (0.0, 0.0)
        self._status = PlannerStatus("acquire", 0, 0)

    @property
    def status(self) -> PlannerStatus:
        return self._status

    def set_side(self, side: str | sides.Side) -> None:
        """A new viewing side, in flight: the centre moves round to it the shorter way,
        as a counted move when it is more than `hysteresis_deg` away."""
        new = side if isinstance(side, sides.Side) else sides.parse_side(side)
        if new.kind == sides.AUTO and self.side.kind != sides.AUTO:
            self.auto_rad = self.sigma_rad      # auto from now: keep this side
        self.side = new
        self._is_around = new.kind == sides.AROUND
        self._want_fixed = math.nan

    # --- one step ----------------------------------------------------------------------
    def step(self, uav: UavState, estimate: TargetEstimate,
             measurement: Measurement) -> Command:
        ue, un, psi, vu, t = uav.east_m, uav.north_m, uav.heading_rad, uav.speed_m_s, uav.t_s
        te, tn = estimate.east_m, estimate.north_m
        vte, vtn = estimate.vel_east_m_s, estimate.vel_north_m_s
        # any NaN or infinity makes the sum non-finite (absurd finite values too)
        if not (estimate.valid and isfinite(ue + un + psi + vu + t + te + tn + vte + vtn
                                            + estimate.t_s)
                and abs(ue - te) < 1e9 and abs(un - tn) < 1e9
                and abs(vte) < 1e4 and abs(vtn) < 1e4):
            return self._hold(uav, measurement)
        if self._is_around:
            tl = self._too_fast_t
            self._judge_speed(t - tl if tl == tl else 0.0, sqrt(vte * vte + vtn * vtn))
            self._too_fast_t = t
            return self._step_around(uav, estimate, measurement)
        tl = self._t_last
        dt = t - tl if tl == tl else 0.0
        if not 0.0 < dt <= 5.0:
            dt = 0.0
        self._t_last = t
        self._step_n += 1
        yaw = uav.yaw_rad
        if not self.profile.can_hover and yaw == yaw and dt > 0.0:
            va = self._v0
            k = dt / (WIND_TAU_S + dt)
            we0, wn0 = self.wind
            self.wind = (we0 + k * (vu * sin(psi) - va * sin(yaw) - we0),
                         wn0 + k * (vu * cos(psi) - va * cos(yaw) - wn0))
        # the estimate brought to the UAV's time (constant velocity, never backwards)
        lag = t - estimate.t_s
        if lag > 0.0:
            te += vte * lag
            tn += vtn * lag
        x0, y0 = ue - te, un - tn
        r_t = sqrt(x0 * x0 + y0 * y0)

        # the target's velocity low-passed (τ 3 s): its course for a course side, and (with
        # the centre's own motion) ρ and ψ_C of the path
        fe, fn = self._vtf
        if fe != fe:
            fe, fn = vte, vtn
        elif dt > 0.0:
            a = dt / (self.tau_course_s + dt)
            fe += a * (vte - fe)
            fn += a * (vtn - fn)
        self._vtf = (fe, fn)

        # --- σ: where the side wants the centre, moved round the target
        sig = self.sigma_rad
        if sig != sig:
            # the first centre is on the UAV's side; it then moves round to the one asked
            sig = atan2(x0, y0)
            self._circles = 1
        if self.auto_rad != self.auto_rad and self.side.kind == sides.AUTO \
                and self._d_min <= r_t <= self._d_max:
            self.auto_rad = atan2(x0, y0)
        if self._step_n % 4 == 0:
            az = atan2(x0, y0)
            if abs((az - sig + PI) % TWO_PI - PI) > self.recapture_rad:
                # the UAV has been carried round to another side (a transient the guard
                # kept in the band): the centre comes to it, then moves back round
                sig = az
                self.theta = math.nan
                self.sigma_rate_rad_s = 0.0
                log.debug("side-vf: the UAV is %.0f° off its side: the centre follows",
                          math.degrees(az - self.sigma_rad))
        want = self._want_fixed
        if want != want:
            want = self._want(sig)
        err = (want - sig + PI) % TWO_PI - PI
        if not self.moving and abs(err) > self.hysteresis_rad:
            self.moving = True
            self._circles += 1
            self._transfers += 1
            log.debug("side-vf: centre moves %.0f° round the target", math.degrees(err))
        sd = self.sigma_rate_rad_s
        if dt > 0.0 and (err != 0.0 or sd != 0.0):
            sd = self._slew(err, sig, vte, vtn, sd, dt)
            sig = (sig + sd * dt + PI) % TWO_PI - PI
            if self.moving and abs((want - sig + PI) % TWO_PI - PI) < 0.1 * self.hysteresis_rad:
                self.moving = False
            self.sigma_rate_rad_s = sd
        self.sigma_rad = sig
        d = self.d_m
        ss, cs = sin(sig), cos(sig)
        ce, cn = te + d * ss, tn + d * cs
        self.centre = (ce, cn)
        # v_C = v_T + D σ̇ (cos σ, -sin σ)
        vce = vte + d * sd * cs
        vcn = vtn - d * sd * ss
        # --- fast: the chase (module docstring) while v_C (low-passed) is fast for a path
        # at cruise, or the target faster than the UAV's top speed
        self._judge_speed(dt, sqrt(fe * fe + fn * fn))
        fce, fcn = fe + d * sd * cs, fn - d * sd * ss
        spc = sp3 = sqrt(fce * fce + fcn * fcn)
        # and |v_C| low-passed over 1 s only: a target that speeds up is chased in time
        vcf = self._vc_fast
        vc_now = sqrt(vce * vce + vcn * vcn)
        vcf = vc_now if vcf != vcf else vcf + dt / (1.0 + dt) * (vc_now - vcf)
        self._vc_fast = vcf
        if vcf > spc:
            spc = vcf
        # the target's velocity low-passed over 1 s: its lag behind the estimate is the
        # estimate's rate times 1 s (for the chase's lead)
        g1e, g1n = self._vt1
        if g1e != g1e:
            g1e, g1n = vte, vtn
            self._t_first = t
        elif dt > 0.0:
            a1 = dt / (1.0 + dt)
            g1e += a1 * (vte - g1e)
            g1n += a1 * (vtn - g1n)
        self._vt1 = (g1e, g1n)
        lead = spc
        if self.can_speed_up and self.chase_lead_s > 0.0 and t - self._t_first >= SETTLE_S:
            # speeding up: the chase begins on |v_C| chase_lead_s ahead; its rate a is
            # (|v_C| - its 1 s low-pass) / 1 s, low-passed over ACCEL_TAU_S, less the floor
            acc = self._acc_f
            if dt > 0.0:
                acc += dt / (ACCEL_TAU_S + dt) * ((vc_now - vcf) / 1.0 - acc)
                self._acc_f = acc
            acc -= ACCEL_FLOOR_M_S2
            if acc > 0.0:
                ahead = vc_now + acc * self.chase_lead_s
                if ahead > lead:
                    lead = ahead
        if self.chasing:
            if spc < self.chase_off_m_s and lead < self.chase_off_m_s and not self.too_fast \
                    and t - self._chase_since >= self.chase_min_s:
                self._leave_chase()
        elif lead > self.chase_on_m_s or self.too_fast:
            self.chasing = True
            self._chase_since = t
            log.debug("side-vf: the centre moves at %.1f m/s: chase", spc)
        if self.chasing:
            if self.can_speed_up:
                # the estimate lags the target by about a second when it speeds up or
                # turns: v_C led by chase_lag_s times its rate (its change over the last
                # second, the lag of the 1 s low-pass)
                vce += self.chase_lag_s * (vte - g1e)
                vcn += self.chase_lag_s * (vtn - g1n)
            return self._step_chase(ue, un, psi, vu, t, ce, cn, vce, vcn, x0, y0, r_t)
        v_cmd = self._v0
        if self.can_speed_up and sp3 < REST_SPEED_FRAC * v_cmd \
                and t - self._t_first >= SETTLE_S:
            # about a target at rest, slower (module docstring): when it starts, less
            # range has been swept before the estimate shows it moving
            rf = self.rest_speed_frac
            v_cmd *= rf + (1.0 - rf) * sp3 / (REST_SPEED_FRAC * v_cmd)
        vc2 = vce * vce + vcn * vcn
        if vc2 > 0.64 * v_cmd * v_cmd:
            # a multicopter speeds up so that the centre never exceeds 0.8 of its speed
            p = self.profile
            v_cmd = clamp(sqrt(vc2) / 0.8, max(p.min_speed_m_s, 1e-3), p.max_speed_m_s)

        # --- the frame: ψ_C and ρ from the low-passed v_T plus the centre's own motion,
        # the frame turned towards ψ_C + ε
        fe += d * sd * cs
        fn -= d * sd * ss
        sp = sqrt(fe * fe + fn * fn)
        psi_c = self.course_c_rad
        if sp > 0.1 * v_cmd or psi_c != psi_c:
            # v_C's direction (a slow v_C's direction is the estimator's noise: held)
            psi_c = self.course_c_rad = atan2(fe, fn) if sp > 0.0 else 0.0
        rho = sp / v_cmd if sp < 0.9 * v_cmd else 0.9
        beta = (sig - psi_c + PI) % TWO_PI - PI
        c_rho, c_beta, c_v, c_t = self._choice_at
        if self._path is None or (t - c_t >= self.choice_interval_s and (
                abs(rho - c_rho) > 0.01 or abs((beta - c_beta + PI) % TWO_PI - PI) > 0.035
                or abs(v_cmd - c_v) > 0.02 * v_cmd)):
            self._choice_at = (rho, beta, v_cmd, t)
            self._choose_shape(rho, beta, v_cmd, t)
        fr = self.frame_rad
        fdot = 0.0
        if fr != fr:
            fr = self.frame_rad = (psi_c + self.tilt_rad + PI) % TWO_PI - PI
        else:
            turn = (psi_c + self.tilt_rad - fr + PI) % TWO_PI - PI
            if turn > self.frame_jump_rad or turn < -self.frame_jump_rad:
                # v_C turned further than the frame can follow (a U-turn): a new path in
                # the new frame, entered where the UAV's heading fits it (`_start_path`)
                fr = self.frame_rad = (fr + turn + PI) % TWO_PI - PI
                self.theta = math.nan
                self._circles += 1
                log.debug("side-vf: new frame, %.0f° from the last", math.degrees(turn))
            elif dt > 0.0 and turn != 0.0:
                # at most frame_rate_max, and (multicopter) slow enough that the path's far
                # points move at most frame_speed_frac · v: Ω ≤ f v / (2 L)
                lim = self.frame_speed_frac * v_cmd / (2.0 * self.scale_m)
                if lim > self.frame_rate_max_rad_s:
                    lim = self.frame_rate_max_rad_s
                lim *= dt
                turn = lim if turn > lim else (-lim if turn < -lim else turn)
                fr = self.frame_rad = (fr + turn + PI) % TWO_PI - PI
                fdot = turn / dt
        self.frame_rate_rad_s = fdot

        # --- the path's scale and offset
        l_dot = 0.0
        sc = self.scale_m
        if dt > 0.0 and abs(sc - self._scale_target) > 1e-3:
            # L follows its target within 5 s (the fit breathes with ρ's noise)
            step_l = dt / (5.0 + dt) * (self._scale_target - sc)
            sc += step_l
            self.scale_m = sc
            l_dot = step_l / dt
        # δ slides back: δ̇ = -δ / (2 L / v), |δ̇| ≤ 0.15 v
        oe, on = self.offset
        dde = ddn = 0.0
        if dt > 0.0 and (oe != 0.0 or on != 0.0):
            k_off = v_cmd / (2.0 * sc)
            dde, ddn = -oe * k_off, -on * k_off
            dmag = sqrt(dde * dde + ddn * ddn)
            cap = 0.15 * v_cmd
            if dmag > cap:
                dde, ddn = dde * cap / dmag, ddn * cap / dmag
            oe += dde * dt
            on += ddn * dt
            if oe * oe + on * on < 0.01:
                oe = on = 0.0
            self.offset = (oe, on)
        if self.theta != self.theta:
            self._start_path(ue - ce, un - cn, psi, vce, vcn, v_cmd)
            oe, on = self.offset
            sc = self.scale_m
        elif self._pending is not None and self._step_n % 5 == 0:
            self._switch_pending(ue - ce, un - cn, psi, vce, vcn, v_cmd, t)
            oe, on = self.offset
            sc = self.scale_m
        sf, cf = sin(fr), cos(fr)
        # the UAV relative to the path's centre C + δ, in the world and in the frame
        # (lateral (cos f, -sin f), along (sin f, cos f))
        rx, ry = ue - ce - oe, un - cn - on
        x = rx * cf - ry * sf
        y = rx * sf + ry * cf
        # the frame's velocity at the UAV: v_C + δ̇ + ψ̇_f (r_n, -r_e) + (L̇ / L) r
        lr = l_dot / sc
        vfe = vce + dde + fdot * ry + lr * rx
        vfn = vcn + ddn - fdot * rx + lr * ry

        # --- the guiding vector field at (x, y, θ): the path's point and derivatives,
        # linear between its samples (the mirror is in the samples)
        th = self.theta
        j = th * _PHASE_TO_SAMPLE
        i = int(j)
        f = j - i
        i %= TABLE_SAMPLES
        i1 = i + 1 if i + 1 < TABLE_SAMPLES else 0
        px, py, pdx, pdy, pddx, pddy = self._path
        a0 = px[i]
        X = a0 + f * (px[i1] - a0)
        a0 = py[i]
        Y = a0 + f * (py[i1] - a0)
        a0 = pdx[i]
        Xd = a0 + f * (pdx[i1] - a0)
        a0 = pdy[i]
        Yd = a0 + f * (pdy[i1] - a0)
        k = self.k_field
        # φ = (x, y) - L (X, Y);  χ = (X' - k φ_1, Y' - k φ_2, 1 + k (φ_1 X' + φ_2 Y'))
        phi1 = x - sc * X
        phi2 = y - sc * Y
        chx = Xd - k * phi1
        chy = Yd - k * phi2
        chw = 1.0 + k * (phi1 * Xd + phi2 * Yd)
        nxy = sqrt(chx * chx + chy * chy)
        if nxy < 1e-9:
            psi_d, psi_dd, thdot = psi, 0.0, 0.0
        else:
            # d̂ in the world: χ_x lateral + χ_y along
            de = (chx * cf + chy * sf) / nxy
            dn = (chy * cf - chx * sf) / nxy
            # w = s d̂ + v_f, |w| = v:  s = -(d̂·v_f) + sqrt((d̂·v_f)² + v² - |v_f|²)
            pp = de * vfe + dn * vfn
            v2 = v_cmd * v_cmd
            disc = pp * pp + v2 - (vfe * vfe + vfn * vfn)
            root = sqrt(disc) if disc > 0.0 else 0.0
            s = root - pp
            if s < 0.0:
                s = 0.0
            we, wn = s * de + vfe, s * dn + vfn
            psi_d = atan2(we, wn) if (we != 0.0 or wn != 0.0) else psi
            # θ̇ = s χ_w / (L |χ_xy|): the field's point moves along χ at the speed flown
            thdot = s * chw / (nxy * sc)
            # the turn of d̂ along the motion (math angle, the frame's turn adds -ψ̇_f):
            # χ̇ = (X''/L ẇ + k X' ẇ - k ẋ, ...), ẇ = L θ̇, ṙ the UAV's velocity relative
            # to the frame; the cross products are the same in the world and the frame
            wdot = sc * thdot
            Xdd, Ydd = pddx[i], pddy[i]
            rve = vu * sin(psi) - vfe
            rvn = vu * cos(psi) - vfn
            phi_dot = (wdot * (chx * (Ydd / sc + k * Yd) - chy * (Xdd / sc + k * Xd))
                       - k * nxy * (de * rvn - dn * rve)) / (nxy * nxy) - fdot
            psi_dd = 0.0
            if s > 0.0 and root > 0.0:
                # the chain rule of planner.lgvf through the speed solve, q = d̂⊥·v_f:
                # ds/dφ = -q + (d̂·v_f) q / sqrt(...), and with |w| = v
                # ψ̇ = -(w × dw/dφ) / v² φ̇ = -(s² + s (d̂·v_f) - q ds/dφ) / v² φ̇
                q = de * vfn - dn * vfe
                ds = q * (pp / root - 1.0)
                psi_dd = -(s * s + s * pp - q * ds) / v2 * phi_dot
        th_max = 4.0 * v_cmd / sc + 1.0
        if thdot > th_max:
            thdot = th_max
        if dt > 0.0:
            th += thdot * dt
            if th >= TWO_PI or th < 0.0:
                th %= TWO_PI
            self.theta = th
        u_max = self._u_max
        # u = ψ̇_d + k_ψ wrap(ψ_d - ψ), |u| ≤ u_max
        e_psi = (psi_d - psi + PI) % TWO_PI - PI
        u = psi_dd + self.k_psi * e_psi
        if u != u:
            u = 0.0
        u = u_max if u > u_max else (-u_max if u < -u_max else u)
        tn_ = sqrt(Xd * Xd + Yd * Yd)
        cross = (phi1 * Yd - phi2 * Xd) / tn_ if tn_ > 0.0 else 0.0
        if self.guard and (self._guard_turn or self._step_n % 4 == 0 and (
                abs(cross) > 0.25 * sc or abs(e_psi) > 0.52
                or r_t < self._d_min + self.margin_m or r_t > self._d_max - self.margin_m)):
            # off its path (a transient), or near an edge: the guard checks the band
            u = self._band_guard(u, psi_d, psi, x0, y0, vte, vtn, vu, uav.yaw_rad)
        if self.barrier:
            v_cmd = self._barrier_speed(v_cmd, psi, x0, y0, r_t, vte, vtn,
                                        estimate.pos_var_m2)
        # the status: the path's centre, radius L (at least R_min) in 5 m steps, rebuilt
        # when the centre moved 2 % of it (for the loiter and the report)
        ce += oe
        cn += on
        circ = self._circle
        last = self._circle_at
        if circ is None or abs(ce - last[0]) + abs(cn - last[1]) > 0.02 * last[2] \
                or abs(sc - last[3]) > 2.5:
            r = 5.0 * round(sc / 5.0)
            if r < self.r_turn_m:
                r = self.r_turn_m
            m = self.mirror
            circ = self._circle = Circle(Point2(ce, cn), r,
                                         m if self.family == LOOP and m else 1)
            self._circle_at = (ce, cn, r, sc)
        self._status = PlannerStatus("transfer" if self.moving else "circle", self._circles,
                                     self._transfers, cross, circ, None, None, (),
                                     self.too_fast, self.too_fast_s)
        # the camera on the target: eq. (3)'s bearing θ = atan2(dx, dy)
        return Command(t, u, v_cmd, atan2(-x0, -y0) if r_t > 1e-6 else psi)

    def _barrier_speed(self, v: float, psi: float, x0: float, y0: float, r: float,
                       vte: float, vtn: float, pos_var: float) -> float:
        """The speed barrier on the band (module docstring): at most the speed v' at which
        the range, flying along ψ with the target at its velocity, changes no faster than
        ṙ ≤ α h_out and ṙ ≥ -α h_in, h the room to the band's edges less the margin
        (m_b + 2 σ_T, at most three times m_b)."""
        if r < 1e-6:
            return v
        ex, ey = x0 / r, y0 / r
        c = sin(psi) * ex + cos(psi) * ey           # cos of the heading to the line of sight
        q = vte * ex + vtn * ey                     # the target's radial speed
        m = self.barrier_margin_m
        m = min(m + 2.0 * sqrt(pos_var), 3.0 * m) if pos_var > 0.0 else m
        a = self.barrier_gain_1_s
        # (flying nearly along the edge, slowing down hardly moves the range)
        if c > 0.1:
            lim = (a * (self._d_max - m - r) + q) / c
        elif c < -0.1:
            lim = (a * (r - self._d_min - m) - q) / -c
        else:
            return v
        if lim >= v:
            return v
        lo = 0.3 * v
        if lim < lo:
            if c < 0.0:
                # a target closing on the UAV faster than that: a slow UAV would turn
                # away from it slowly; the path and the guard turn it at speed
                return v
            # never below 0.3 v: the heading is the course, and a UAV that stops cannot
            # turn at all
            lim = lo
        self.barrier_steps += 1
        return lim

    # --- fast targets ---------------------------------------------------------------------
    def _judge_speed(self, dt: float, v_t: float) -> None:
        """The target too fast (status.target_too_fast, planner.models.judge_too_fast)."""
        was = self.too_fast
        self.too_fast, self.too_fast_s = judge_too_fast(was, self.too_fast_s, dt, v_t,
                                                        self.v_top_m_s)
        if self.too_fast and not was:
            log.debug("side-vf: the target (%.1f m/s) is faster than the UAV's %.1f m/s",
                      v_t, self.v_top_m_s)

    def _leave_chase(self) -> None:
        """Back to a path at cruise: a new one, chosen and entered afresh (the centre and
        the side are the same: not counted as a circle)."""
        self.chasing = False
        self.theta = self.frame_rad = self.scale_m = math.nan
        self._path = self._path_raw = None
        self._pending = None
        self._pending_since = math.nan
        self._choice_at = (math.nan, math.nan, math.nan, -math.inf)
        self.offset = (0.0, 0.0)
        log.debug("side-vf: the centre slowed down: back to a path")

    def _step_chase(self, ue: float, un: float, psi: float, vu: float, t: float,
                    ce: float, cn: float, vce: float, vcn: float, x0: float, y0: float,
                    r_t: float) -> Command:
        """Hold the centre C itself (module docstring): the ground velocity
        w = v_C + k (C - P) within the top speed (its direction kept), the heading to it
        at k_ψ within ±min(u_max, a_max / v); a multicopter slows down while its heading
        is far from w's (to turn tighter). A fixed wing keeps its airspeed."""
        u, v_cmd, ee, en = hold_point(self.profile, ue, un, psi, vu, ce, cn, vce, vcn,
                                      self.chase_gain_1_s, self.k_psi, self.can_speed_up,
                                      self._v0)
        circ = self._circle
        last = self._circle_at
        if circ is None or abs(ce - last[0]) + abs(cn - last[1]) > 1.0:
            circ = self._circle = Circle(Point2(ce, cn), max(self.r_turn_m, 5.0), 1)
            self._circle_at = (ce, cn, circ.radius_m, math.nan)
        self._status = PlannerStatus("standoff", self._circles, self._transfers,
                                     sqrt(ee * ee + en * en), circ, None, None, (),
                                     self.too_fast, self.too_fast_s)
        return Command(t, u, v_cmd, atan2(-x0, -y0) if r_t > 1e-6 else psi)

    # --- the side ----------------------------------------------------------------------
    def _want(self, sig: float) -> float:
        """σ the side asks for now (rad); the current σ when it asks for none yet (auto
        before the band, a course side while the course is unknown). A world side, or
        auto once fixed, is kept in `_want_fixed` for the next steps."""
        side = self.side
        if side.kind == sides.WORLD:
            self._want_fixed = (math.radians(side.azimuth_deg) + PI) % TWO_PI - PI
            return self._want_fixed
        if side.kind == sides.COURSE:
            fe, fn = self._vtf
            vmin = self.v_course_min_m_s
            if fe * fe + fn * fn > vmin * vmin:
                # the target's course (held while it is slower than 0.1 v)
                self.course_rad = atan2(fe, fn)
            if self.course_rad == self.course_rad:
                return wrap_pi(self.course_rad + math.radians(side.azimuth_deg))
        elif self.auto_rad == self.auto_rad:
            self._want_fixed = self.auto_rad
            return self.auto_rad
        return sig

    def _slew(self, err: float, sig: float, vte: float, vtn: float, sd: float,
              dt: float) -> float:
        """σ̇ for this step: towards wrap(σ_want - σ), at the rate that keeps
        |v_T + D σ̇ ê_⊥| ≤ slew_frac · v (|v_T| + 0.1 v for a target faster than that),
        reached within slew_time_s, slowing down in time."""
        d = self.d_m
        sgn = 1.0 if err > 0.0 else -1.0
        # ê_⊥ = (cos σ, -sin σ): the direction of increasing σ
        tt = sgn * (vte * math.cos(sig) - vtn * math.sin(sig))
        v = self.profile.cruise_speed_m_s
        vt2 = vte * vte + vtn * vtn
        # |v_C| ≤ slew_frac · v, or 0.1 v above a target that is already faster
        vmax = max(self.slew_frac * v, sqrt(vt2) + 0.1 * v)
        disc = tt * tt + vmax * vmax - vt2
        # y: the largest tangential centre speed with |v_T + y ê_⊥| ≤ vmax
        y = -tt + math.sqrt(disc) if disc > 0.0 else 0.0
        w_max = max(y, 0.0) / d
        acc = w_max / self.slew_time_s if self.slew_time_s > 0.0 else math.inf
        # stop in time: σ̇² ≤ 2 σ̈ |err|
        w_stop = math.sqrt(2.0 * acc * abs(err)) if acc < math.inf else w_max
        target = sgn * min(w_max, w_stop, abs(err) / dt)
        step = acc * dt
        if target > sd + step:
            return sd + step
        if target < sd - step:
            return sd - step
        return target

    # --- the path ----------------------------------------------------------------------
    def _fits(self, family: str, rho: float, beta: float) -> np.ndarray:
        """L_fit (module docstring) of `family` at ρ for every tilt ε allowed, β the
        line of sight's angle from v_C, both of the path as generated (a mirrored path's
        are negated by `_choose_shape`)."""
        h = self._table.support_at(family, rho)
        p = self.profile
        d = self.d_m
        b = beta - self._tilts
        out = self._table.reach_of(h, b)
        inn = self._table.reach_of(h, b + math.pi)
        lat = np.maximum(self._table.reach_of(h, b + _HALF_PI),
                         self._table.reach_of(h, b - _HALF_PI))
        w = math.radians(min(self.side.half_width_deg, 80.0))
        lat_room = max(d * math.tan(w) - d * self.view_margin_rad, 1.0)
        return np.minimum(np.minimum((p.d_max_m - d - self.margin_m) / out,
                                     (d - p.d_min_m - self.margin_m) / inn), lat_room / lat)

    def _choose_shape(self, rho: float, beta: float, v_cmd: float, t: float) -> None:
        """Family, tilt and scale (module docstring): the largest L_fit / L_min over the
        families and tilts. The same family: the path morphs in place (the frame turns
        to the tilt, L follows). Another family: pending until the UAV is near a point of
        it with a heading near its own (`_switch_pending`)."""
        p = self.profile
        u_turn = p.u_max_rad_s
        if p.can_hover and p.accel_max_m_s2 > 0.0:
            # a multicopter turns by accelerating sideways: u ≤ a_max / v
            u_turn = min(u_turn, p.accel_max_m_s2 / v_cmd)
        l_unit = v_cmd / (self.eta * u_turn)
        tb = self._table
        # the table holds the paths as generated; a mirrored one (x negated) is the one
        # generated in the world mirrored about v_C, where β and the tilt change sign
        mb = -1.0 if self.mirror == -1 else 1.0
        beta_r = mb * beta
        best = {}
        for fam in self.families:
            l_min = tb.factors_at(fam, rho)[self._tilt_idx] * l_unit
            fit = self._fits(fam, rho, beta_r)
            score = fit / l_min
            # ties (a path that fits every way, as at ρ = 0) keep the frame's tilt
            j = int(np.argmax(score - 0.002 * np.abs(self._tilts - mb * self.tilt_rad)))
            best[fam] = (float(score[j]), mb * float(self._tilts[j]), float(fit[j]),
                         float(l_min[j]))
        cur = self.family
        fam = cur
        # another family when it fits 10 % better and the current one was flown for a
        # loop's time (unless the current one no longer fits)
        if cur not in best or (t - self._family_since >= self.dwell_s or best[cur][0] < 1.0) \
                and any(best[f][0] > 1.1 * best[cur][0] for f in best if f != cur):
            fam = max(best, key=lambda f: best[f][0])
        score, eps, fit, l_min = best[fam]
        if fam != cur and cur in best and self._path is not None:
            self._pending = (fam, rho, self._scale(fit, l_min), eps, best[cur][0])
            score, eps, fit, l_min = best[cur]
            fam = cur
        else:
            self._pending = None
            if fam != cur:
                self._family_since = t
        self.family, self.rho, self.tilt_rad = fam, rho, eps
        # while the frame turns to its tilt, the path must fit where the frame is now
        if self.frame_rad == self.frame_rad:
            now = self._fits(fam, rho, beta_r)
            eps_now = mb * wrap_pi(self.frame_rad - self.course_c_rad)
            fit = min(fit, float(np.interp(eps_now, self._tilts, now)))
        self._scale_target = self._scale(fit, l_min)
        if self.scale_m != self.scale_m:
            self.scale_m = self._scale_target
        self._set_path(sampled_path(tb, fam, rho))

    def _set_path(self, raw: tuple[list[float], ...]) -> None:
        """The path's samples as generated (`_path_raw`), and with the mirror applied
        (x, x', x'' negated for -1) for the field (`_path`)."""
        self._path_raw = raw
        if self.mirror == -1:
            px, py, pdx, pdy, pddx, pddy = raw
            self._path = ([-a for a in px], py, [-a for a in pdx], pdy, [-a for a in pddx],
                          pddy)
        else:
            self._path = raw

    def _scale(self, fit: float, l_min: float) -> float:
        # L = clamp(f L_fit, L_min, L_cap)
        return min(max(self.fill * fit, l_min), max(self.scale_cap_m, l_min))

    def _best_phase(self, path, support, scale: float, mirrors, rx: float, ry: float,
                    psi: float, vce: float, vcn: float, v_cmd: float
                    ) -> tuple[float, int, int]:
        """(cost, mirror, sample) of the path point that best fits the UAV at (rx, ry)
        from C, heading ψ: cost = |δ| + R_min (1 - cos Δψ) + 3 (band overrun of the path
        moved by δ, from its support function towards and away from the target); δ longer
        than 1.5 L is refused. The offset slides back; a heading difference costs the
        excursion of the turn onto the path."""
        px, py, pdx, pdy = path[:4]
        fr = self.frame_rad
        sf, cf = math.sin(fr), math.cos(fr)
        p = self.profile
        d = self.d_m
        c_e, c_n = d * math.sin(self.sigma_rad), d * math.cos(self.sigma_rad)
        hi, lo = p.d_max_m, p.d_min_m
        r_turn = self.r_turn_m
        u_max = p.u_max_rad_s
        ux, uy = rx + c_e, ry + c_n         # the UAV from the target
        turns: dict[int, float] = {}
        lim2 = 2.25 * scale * scale
        nd = len(support)
        kd = nd / TWO_PI
        best = (math.inf, mirrors[0], 0)
        for m in mirrors:
            for i in range(0, TABLE_SAMPLES, 2):
                ex, ey = scale * m * px[i], scale * py[i]
                dx = rx - (ex * cf + ey * sf)
                dy = ry - (ey * cf - ex * sf)
                if dx * dx + dy * dy > lim2:
                    continue
                tx, ty = m * pdx[i], pdy[i]
                de, dn = tx * cf + ty * sf, ty * cf - tx * sf
                nn = math.sqrt(de * de + dn * dn)
                if nn == 0.0:
                    continue
                s = _speed_scale(de / nn, dn / nn, vce, vcn, v_cmd)
                hd = math.atan2(s * de / nn + vce, s * dn / nn + vcn)
                cost = math.sqrt(dx * dx + dy * dy) + r_turn * (1.0 - math.cos(hd - psi))
                # the path moved by δ = (dx, dy) must still fit the band: its centre's
                # range ± its reach away from and towards the target (mirror: x flipped)
                qe, qn = c_e + dx, c_n + dy
                cr = math.sqrt(qe * qe + qn * qn)
                ang = math.atan2(qe, qn) - fr
                if m < 0:
                    ang = -ang
                j_out = int((ang % TWO_PI) * kd) % nd
                j_in = int(((ang + math.pi) % TWO_PI) * kd) % nd
                far = cr + scale * support[j_out]
                near = cr - scale * support[j_in]
                cost += 3.0 * (max(0.0, far - hi) + max(0.0, lo - near))
                # and the UAV's turn onto the path's heading must keep it in the band
                e = (hd - psi + math.pi) % TWO_PI - math.pi
                if e > 0.1 or e < -0.1:
                    # (the turn's angle in steps of 0.2 rad: each predicted once)
                    key = int(e * 5.0 + (0.5 if e > 0.0 else -0.5))
                    over = turns.get(key)
                    if over is None:
                        over = turns[key] = self._overrun(
                            ux, uy, psi, v_cmd, vce, vcn, u_max if e > 0.0 else -u_max,
                            abs(key) * 0.2 / u_max, lo, hi)
                    if over > 0.0:
                        cost += 3.0 * over
                if cost < best[0]:
                    best = (cost, m, i)
        if best[0] == math.inf:
            # nothing within 1.5 L: the nearest point
            for m in mirrors:
                for i in range(0, TABLE_SAMPLES, 2):
                    ex, ey = scale * m * px[i], scale * py[i]
                    dist = math.hypot(rx - (ex * cf + ey * sf), ry - (ey * cf - ex * sf))
                    if dist < best[0]:
                        best = (dist, m, i)
        return best

    def _put_on_path(self, i: int, rx: float, ry: float) -> None:
        """Phase at sample i, and the offset δ that puts the UAV (at rx, ry from C) on
        that point of the path."""
        self.theta = TWO_PI * i / TABLE_SAMPLES
        ex = self.scale_m * self.mirror * self._path_raw[0][i]
        ey = self.scale_m * self._path_raw[1][i]
        fr = self.frame_rad
        sf, cf = math.sin(fr), math.cos(fr)
        self.offset = (rx - (ex * cf + ey * sf), ry - (ey * cf - ex * sf))

    def _start_path(self, rx: float, ry: float, psi: float, vce: float, vcn: float,
                    v_cmd: float) -> None:
        """A new path entered at its best point (`_best_phase`), the UAV put on it by δ;
        the mirror (a clockwise or counter-clockwise loop) is chosen the first time and
        kept."""
        mirrors = (self.mirror,) if self.mirror else ((1, -1) if self.fixed_direction is None
                                                      else (self.fixed_direction,))
        support = self._table.support_at(self.family, self.rho).tolist()
        first = not self.mirror
        _, self.mirror, i = self._best_phase(self._path_raw, support, self.scale_m, mirrors,
                                             rx, ry, psi, vce, vcn, v_cmd)
        if first and self.mirror == -1:
            # the shape was chosen for the path as generated: chosen again for its mirror
            rho, beta, v_c, t_c = self._choice_at
            self.scale_m = math.nan
            self._choose_shape(rho, beta, v_c, t_c)
            support = self._table.support_at(self.family, self.rho).tolist()
            _, _, i = self._best_phase(self._path_raw, support, self.scale_m, (-1,),
                                       rx, ry, psi, vce, vcn, v_cmd)
        self._set_path(self._path_raw)
        self._put_on_path(i, rx, ry)

    def _switch_pending(self, rx: float, ry: float, psi: float, vce: float, vcn: float,
                        v_cmd: float, t: float) -> None:
        """Switch to the pending family at a good moment: a point of it within
        switch_cost_frac L (`_best_phase`'s cost); within L when the current path no
        longer fits or has waited a period; at once when it fits badly (score < 0.8)."""
        fam, rho, scale, eps, cur_score = self._pending
        path = sampled_path(self._table, fam, rho)
        oe, on = self.offset
        support = self._table.support_at(fam, rho).tolist()
        cost, m, i = self._best_phase(path, support, scale, (self.mirror or 1,), rx - oe,
                                      ry - on, psi, vce, vcn, v_cmd)
        if self._pending_since != self._pending_since:
            self._pending_since = t
        thr = self.switch_cost_frac
        if cur_score < 1.0 or t - self._pending_since > TWO_PI * scale / v_cmd:
            thr = max(thr, 1.0)
        if cur_score < 0.8:
            thr = math.inf
        if cost < thr * scale:
            self.family, self.rho, self.scale_m = fam, rho, scale
            self._set_path(path)
            self._scale_target = scale
            self.tilt_rad = eps
            self._put_on_path(i, rx - oe, ry - on)
            self.offset = (self.offset[0] + oe, self.offset[1] + on)
            self._pending = None
            self._pending_since = math.nan
            self._family_since = t
            log.debug("side-vf: path %s (ρ %.2f, L %.0f m), switch cost %.0f m",
                      fam, rho, scale, cost)

    # --- the band's guard ----------------------------------------------------------------
    def _band_guard(self, u: float, psi_d: float, psi: float, x0: float, y0: float,
                    vte: float, vtn: float, v: float, yaw: float = math.nan) -> float:
        """The last resort of the band (module docstring): u kept while turning to ψ_d
        and holding it stays in [D_min, D_max] over the horizon; otherwise the full turn
        that stays in (or overruns least), the one moving the view towards σ first.
        A fixed wing in wind turns its airspeed vector (along the nose, `yaw`) and drifts
        with the wind: predicted so, the downwind half of a turn is as fast as it is."""
        p = self.profile
        u_max = p.u_max_rad_s
        lo, hi = p.d_min_m, p.d_max_m
        e = wrap_pi(psi_d - psi)
        we, wn = self.wind
        if we != 0.0 or wn != 0.0:
            # relative to the air: the nose's heading at the airspeed, the target's
            # velocity less the wind
            h, va = (yaw if yaw == yaw else psi), self._v0
            vre, vrn = vte - we, vtn - wn
        else:
            h, va, vre, vrn = psi, v, vte, vtn
        intent = self._overrun(x0, y0, h, va, vre, vrn, u_max if e > 0.0 else -u_max,
                               abs(e) / u_max, lo, hi)
        if intent <= 0.0:
            self._guard_turn = 0.0
            return u
        best = None
        for w in (u_max, -u_max):
            over = self._overrun(x0, y0, h, va, vre, vrn, w, math.inf, lo, hi)
            # its first move: heading ψ + 0.3 w from here, and the view it gives
            dev = abs(wrap_pi(self.sigma_rad - math.atan2(
                x0 + v * math.sin(psi + 0.3 * w), y0 + v * math.cos(psi + 0.3 * w))))
            key = (max(over, 0.0), dev)
            if best is None or key < best[0]:
                best = (key, w)
        if best[0][0] >= intent:
            return u
        self.guard_steps += 1
        self._guard_turn = best[1]
        return best[1]

    def _overrun(self, x0: float, y0: float, psi: float, v: float, vte: float, vtn: float,
                 w: float, turn_s: float, lo: float, hi: float) -> float:
        """Largest range overrun (m; ≤ 0 inside the band) of the UAV at (x0, y0) from the
        target, heading ψ at speed v: straight for the lag, turning at w for turn_s, then
        straight, sampled 16 times over the horizon; the target at (vte, vtn). (In a
        frame moving with the wind, where a fixed wing turns at its airspeed, the
        target's velocity is its own less the wind.)"""
        lag = self.guard_lag_s
        dt = self.guard_horizon_s / 16.0
        s0, c0 = math.sin(psi), math.cos(psi)
        kr = v / w
        worst = -math.inf
        for j in range(1, 17):
            t = j * dt
            if t <= lag:
                ex, ey = v * t * s0, v * t * c0
            else:
                tt = min(t - lag, turn_s)
                ps = psi + w * tt
                # a constant turn: x += (v/w)(cos ψ0 - cos ψ), y += (v/w)(sin ψ - sin ψ0)
                ex = v * lag * s0 + kr * (c0 - math.cos(ps))
                ey = v * lag * c0 + kr * (math.sin(ps) - s0)
                rest = t - lag - tt
                if rest > 0.0:
                    ex += v * rest * math.sin(ps)
                    ey += v * rest * math.cos(ps)
            dx, dy = x0 + ex - vte * t, y0 + ey - vtn * t
            r = math.sqrt(dx * dx + dy * dy)
            over = r - hi if r > hi else lo - r
            if over > worst:
                worst = over
        return worst

    # --- status, hold, around ----------------------------------------------------------------
    def _hold(self, uav: UavState, measurement: Measurement) -> Command:
        """No usable estimate (or own state): hold the heading, camera on the bearing."""
        p = self.profile
        yaw = measurement.bearing_rad if measurement.valid else math.nan
        self._status = PlannerStatus("acquire", self._circles, self._transfers,
                                     math.nan, self._circle, None, None, (), self.too_fast,
                                     self.too_fast_s)
        speed = uav.speed_m_s if math.isfinite(uav.speed_m_s) else p.cruise_speed_m_s
        t = uav.t_s if math.isfinite(uav.t_s) else 0.0
        return Command(t, 0.0, clamp(speed, p.min_speed_m_s, p.max_speed_m_s), yaw)

    def _step_around(self, uav: UavState, estimate: TargetEstimate,
                     measurement: Measurement) -> Command:
        """`around`: Frew's standoff field about the target, direction from the pose."""
        lg = self._around
        if self._dir_around is None:
            x, y = uav.east_m - estimate.east_m, uav.north_m - estimate.north_m
            vte, vtn = estimate.vel_east_m_s, estimate.vel_north_m_s
            v = lg._speed_command(estimate.speed_m_s)
            best = None
            for d in (-1, 1):
                fe, fn = lgvf_field(x, y, lg.standoff_radius_m, 1.0, d)
                sc = _speed_scale(fe, fn, vte, vtn, v)
                we, wn = sc * fe + vte, sc * fn + vtn
                err = abs(wrap_pi(math.atan2(we, wn) - uav.heading_rad)) \
                    if (we != 0.0 or wn != 0.0) else math.pi
                if best is None or err < best[0]:
                    best = (err, d)
            self._dir_around = best[1]
        lg.direction = self._dir_around
        cmd = lg.step(uav, estimate, measurement)
        st = lg.status
        self._circles = max(self._circles, 1)
        self._status = PlannerStatus(st.mode, self._circles, self._transfers,
                                     st.cross_track_m, st.circle, None, None, (),
                                     self.too_fast, self.too_fast_s)
        return cmd
