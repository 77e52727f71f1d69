"""The mission's decisions, as pure functions: what the flight does next, given what the
link, the vehicle and the control core say this period. No I/O, no clock: the runner
(`mission.runner`) calls these and carries out what they return.

Per control period, in this order:
1. `vehicle_check`, before the core steps: the vehicle left offboard (a pilot's mode:
   hands off; a failsafe's or a ground station's mode: hands off too, named as such;
   the link lost: the vehicle's failsafe acts; the link's setpoint watchdog: hold), or
   its position is older than `position_stale_s` while the rest flows (land: never steer
   from an old pose).
2. `flight_check`, after it: a stop request (the configured interrupt action), the
   safety envelope left for longer than its grace time (return), the flight's duration
   (the configured finish), then the steering state the core reports (ACQUIRE, TRACK,
   COAST, LOITER: the mission's state follows it) and the mission's own timeouts: no
   target seen within `acquire_s`, or lost for `lost_timeout_s` (return).

A decision that ends the flight is a `Finish`: the action, the state the mission goes
to, the end reason for the summary and the transition's reason for the log.

Between periods, as the link reports it: a PX4 parameter changed in flight
(`parameter_changed`: judged again as preflight judged it; a value preflight refuses
ends the flight holding).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from planner.control import Steer
from t3p_mission.config import Envelope
from t3p_mission.link.types import FlightMode, OffboardState, Telemetry
from t3p_mission.mission.states import MissionState

S = MissionState


class FinishAction(enum.Enum):
    """What the way out of a flight commands."""

    RETURN = "return"
    LAND = "land"
    HOLD = "hold"
    #: the pilot, a failsafe or a ground station has the vehicle: no command at all
    HANDS_OFF = "none"
    #: the link is gone: the vehicle's failsafe acts; wait for the link, then finish
    LINK_LOST = "link_lost"


#: Modes only a pilot selects (a failsafe picks HOLD, LAND or RETURN_TO_LAUNCH).
PILOT_MODES = frozenset({FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL,
                         FlightMode.ACRO, FlightMode.STABILIZED, FlightMode.RATTITUDE})

#: Modes only a failsafe enters (PX4: Descend is a land without a position estimate,
#: Termination cuts the motors).
FAILSAFE_MODES = frozenset({FlightMode.DESCEND, FlightMode.TERMINATION})
#: Modes that end a takeoff for the app: a pilot's or a failsafe's (land, descend,
#: return, terminate). Hold is not among them: PX4 holds when the takeoff is done.
#: (Descend is how the link reads PX4's AUTO.LAND without a position estimate: a GPS
#: lost in the climb; without it the takeoff wait ran out its 90 s.)
TAKEN_OVER_MODES = PILOT_MODES | FAILSAFE_MODES | {FlightMode.LAND,
                                                   FlightMode.RETURN_TO_LAUNCH}

#: The mission state of each steering state of the core.
STATE_OF_STEER = {Steer.ACQUIRE: S.ACQUIRE, Steer.TRACK: S.TRACK, Steer.COAST: S.COAST,
                  Steer.LOITER: S.LOITER}


@dataclass(frozen=True, slots=True)
class Finish:
    """The flight ends: `action`, into mission `state`, with the summary's `reason` and
    the state machine's `why`; `event` (kind, message) is recorded first when set."""

    action: FinishAction
    state: MissionState
    reason: str
    why: str
    event: tuple[str, str] | None = None


@dataclass(frozen=True, slots=True)
class Rules:
    """The configuration the decisions read (times in s)."""

    duration_s: float
    finish: FinishAction
    on_interrupt: FinishAction
    acquire_s: float
    lost_timeout_s: float
    position_stale_s: float
    envelope: Envelope

    @classmethod
    def of(cls, config, duration_s: float) -> Rules:
        """From a `MissionConfig`."""
        t = config.timeouts
        return cls(duration_s, FinishAction(config.mission.finish),
                   FinishAction(config.mission.on_interrupt), t.acquire_s, t.lost_timeout_s,
                   t.position_stale_s, config.envelope())


@dataclass(frozen=True, slots=True)
class Watch:
    """What the decisions remember between periods: when the flight (offboard) began,
    since when the envelope has been left (NaN: inside), when a measurement was last
    used (-inf: never)."""

    flight_t0_s: float
    envelope_out_since_s: float = math.nan
    last_used_t_s: float = -math.inf




def hands_off_reason(mode: FlightMode, left: str, failsafe: bool = False) -> str:
    """The end reason when the vehicle leaves the app's control (`left`: "offboard",
    "the takeoff"): a pilot's mode, a failsafe's (the vehicle says a failsafe acts:
    PX4's offboard-loss failsafe picks Position mode by default, which would otherwise
    read as a pilot), or another one (a ground station's), said as it is."""
    if failsafe or mode in FAILSAFE_MODES:
        return f"a failsafe took the vehicle out of {left} ({mode.value})"
    if mode in PILOT_MODES:
        return "pilot took over"
    return f"the vehicle left {left} for {mode.value}: a failsafe or a ground station"


def vehicle_check(t_s: float, tel: Telemetry, offboard: OffboardState,
                  offboard_started: bool, rules: Rules) -> Finish | None:
    """Step 1 of the module docstring: None while the app still flies the vehicle."""
    if not offboard_started:
        return None
    if offboard != OffboardState.ACTIVE:
        mode = tel.flight_mode
        if offboard == OffboardState.LEFT_BY_VEHICLE:
            return Finish(FinishAction.HANDS_OFF, S.PILOT,
                          hands_off_reason(mode, "offboard", tel.failsafe),
                          f"the vehicle left offboard ({mode.value}"
                          f"{', failsafe' if tel.failsafe else ''}): t3p stops commanding")
        if offboard == OffboardState.LINK_LOST:
            return Finish(FinishAction.LINK_LOST, S.LINK_LOST, "link lost",
                          "link lost in flight: the vehicle's failsafe acts")
        if offboard == OffboardState.WATCHDOG_HOLD:
            return Finish(FinishAction.HOLD, S.FINISH, "setpoint watchdog",
                          "setpoint watchdog: the link held the vehicle")
        return Finish(FinishAction.HOLD, S.FINISH, f"offboard ended ({offboard.value})",
                      f"offboard ended ({offboard.value})")
    # a position that stopped coming while the rest flows (the link drops bad values and
    # keeps the last good one): never steer from an old pose. A link loss stops the
    # positions too: it is LINK_LOST above by then (position_stale_s > link_loss_s)
    age = tel.position_age_s(t_s)
    if age > rules.position_stale_s:
        what = "never" if math.isinf(age) else f"for {age:.1f} s"
        return Finish(FinishAction.LAND, S.FINISH, "position lost",
                      f"no vehicle position {what}: land",
                      ("position", f"no vehicle position {what}"))
    return None


def envelope_breach(env: Envelope, tel: Telemetry) -> str:
    """Why the vehicle is outside the safety envelope ("" when inside, or when its
    position is not known: that is `vehicle_check`'s stale-position rule). Distance and
    height are from home (set at arming), not from the local frame's origin."""
    d, u = tel.distance_from_home_m, tel.height_above_home_m
    if not (math.isfinite(d) and math.isfinite(u)):
        return ""
    if d > env.geofence_radius_m:
        return f"{d:.0f} m from home > geofence {env.geofence_radius_m:g} m"
    if u > env.max_altitude_m:
        return f"altitude {u:.1f} m > {env.max_altitude_m:g} m"
    if u < env.min_altitude_m:
        return f"altitude {u:.1f} m < {env.min_altitude_m:g} m"
    v = tel.ground_speed_m_s
    if math.isfinite(v) and v > env.max_speed_m_s:
        return f"ground speed {v:.1f} m/s > {env.max_speed_m_s:g} m/s"
    return ""


@dataclass(frozen=True, slots=True)
class Step:
    """What `flight_check` decided: the flight ends (`finish`), or the mission moves to
    `state` (None: stays) for `why`; `events` to record; the new `watch`."""

    watch: Watch
    finish: Finish | None = None
    state: MissionState | None = None
    why: str = ""
    events: tuple[tuple[str, str], ...] = ()


def flight_check(t_s: float, state: MissionState, time_in_state_s: float, tel: Telemetry,
                 steer: Steer, transition: str, used: bool, stop_reason: str | None,
                 range_text: str, rules: Rules, watch: Watch) -> Step:
    """Step 2 of the module docstring."""
    events: list[tuple[str, str]] = []
    if used:
        watch = replace(watch, last_used_t_s=t_s)
    if stop_reason is not None:
        act = rules.on_interrupt
        return Step(watch, Finish(act, S.FINISH, stop_reason, f"{stop_reason}: {act.value}"))
    breach = envelope_breach(rules.envelope, tel)
    if breach:
        if math.isnan(watch.envelope_out_since_s):
            watch = replace(watch, envelope_out_since_s=t_s)
            events.append(("envelope", breach))
        if t_s - watch.envelope_out_since_s >= rules.envelope.grace_s:
            return Step(watch, Finish(FinishAction.RETURN, S.FINISH, f"envelope: {breach}",
                                      f"left the safety envelope ({breach}): return to launch"),
                        events=tuple(events))
    elif not math.isnan(watch.envelope_out_since_s):
        watch = replace(watch, envelope_out_since_s=math.nan)
    if t_s - watch.flight_t0_s >= rules.duration_s:
        act = rules.finish
        return Step(watch, Finish(act, S.FINISH, "duration reached",
                                  f"flight duration {rules.duration_s:g} s reached: {act.value}"),
                    events=tuple(events))
    want = STATE_OF_STEER[steer]
    if want is not state:
        why = transition or f"the control core steers by {steer.value}"
        if want is S.TRACK:
            why = f"{why} at {range_text}"
        return Step(watch, state=want, why=why, events=tuple(events))
    if state is S.ACQUIRE and time_in_state_s > rules.acquire_s:
        return Step(watch, Finish(FinishAction.RETURN, S.FINISH, "target never seen",
                                  f"no target seen in {rules.acquire_s:g} s: return to launch"),
                    events=tuple(events))
    if state in (S.COAST, S.LOITER):
        lost_for = t_s - watch.last_used_t_s
        if lost_for > rules.lost_timeout_s:
            return Step(watch, Finish(FinishAction.RETURN, S.FINISH, "target lost",
                                      f"target lost for {lost_for:.1f} s: return to launch"),
                        events=tuple(events))
    return Step(watch, events=tuple(events))


class FollowCheck:
    """Does the vehicle fly what it is sent? A vehicle that accepts the switch to
    offboard but ignores its setpoints (a PX4 fixed wing sent velocity-only setpoints
    since v1.15) looks, to the app, like a vehicle that flies: this check catches it.

    Over the last `window_s` seconds of commanding (after `grace_s` from the start):
    - a fixed wing: the heading change it was commanded (Σ u·Δt, the planner's heading
      rate: a course rate, since the planners plan over ground) against the change of
      its course over ground (Σ wrap(ψ_k - ψ_{k-1})): a mean disagreement above
      `turn_tolerance` (0.3) of u_max means it turns on its own, or not at all (a
      following aircraft lags its commanded turn by its roll response, about 0.5 s: a
      few per cent of a 10 s window). Where the commanded heading ψ_c is set directly
      rather than integrated from u (`heading_is_set`: the core's loiter, the tangent
      of its circle where the aircraft is), the commanded change is that of ψ_c. A step
      of ψ_c that u does not explain (more than `step_rad` in one period: entering the
      loiter, or ψ_c pulled back onto its leash) is a new reference that the aircraft
      needs seconds to turn to: the window starts again, after the grace time plus the
      turn to it at u_max (found by the fault campaign: a camera dropout's loiter
      stepped ψ_c by 57°, and a loiter entered 105° off the course on a lossy radio,
      and the check held aircraft that were turning to them);
    - a multicopter: the mean of |v_setpoint - v| above max(`vel_tolerance_m_s`, half the
      mean commanded speed): it does not fly the velocity.
    `update` returns why it does not follow ("" while it does, or while the window is
    not full). Pure: time and values come in with the calls."""

    def __init__(self, fixed_wing: bool, u_max_rad_s: float, *, window_s: float | None = None,
                 grace_s: float = 2.0, turn_tolerance: float = 0.3,
                 vel_tolerance_m_s: float = 2.0, step_rad: float = 0.1) -> None:
        from collections import deque
        self.fixed_wing = fixed_wing
        self.u_max_rad_s = u_max_rad_s
        #: a fixed wing needs time to show a turn (u_max·10 s ≈ 115°); a multicopter's
        #: velocity loop settles in about a second
        self.window_s = window_s if window_s is not None else (10.0 if fixed_wing else 5.0)
        self.grace_s = grace_s
        self.turn_tolerance = turn_tolerance
        self.vel_tolerance_m_s = vel_tolerance_m_s
        #: ten times the most a period of 50 ms can turn at a fixed wing's u_max (0.2 rad/s)
        self.step_rad = step_rad
        self._t0 = math.nan
        self._grace_s = grace_s
        self._prev_hc = math.nan
        self._prev: tuple[float, float] | None = None     # (t, course)
        self._rows: deque[tuple[float, float, float, float]] = deque()
        self._sum = [0.0, 0.0, 0.0, 0.0]

    def update(self, t_s: float, course_rad: float, speed_cmd_or_u: float, *,
               vel_sp: tuple[float, float] = (0.0, 0.0),
               vel: tuple[float, float] = (0.0, 0.0), heading_cmd_rad: float = math.nan,
               heading_is_set: bool = False) -> str:
        """One period: the vehicle's course (rad) and velocity (east, north m/s) now, the
        heading rate commanded over the period that ends now (`speed_cmd_or_u`, rad/s;
        the fixed wing) with the commanded heading ψ_c it came with (`heading_cmd_rad`,
        NaN: not known; `heading_is_set`: set directly, not integrated from the rate),
        and the velocity setpoint (the multicopter)."""
        from planner.geometry import wrap_pi
        if math.isnan(self._t0):
            self._t0 = t_s
        prev, self._prev = self._prev, (t_s, course_rad)
        prev_hc, self._prev_hc = self._prev_hc, heading_cmd_rad
        if prev is None or not (math.isfinite(course_rad) and math.isfinite(prev[1])):
            return ""
        dt = t_s - prev[0]
        if not dt > 0:
            return ""
        turn_cmd = speed_cmd_or_u * dt
        if self.fixed_wing and math.isfinite(heading_cmd_rad) and math.isfinite(prev_hc):
            d_hc = wrap_pi(heading_cmd_rad - prev_hc)
            if abs(d_hc - turn_cmd) > self.step_rad and (
                    not heading_is_set or abs(d_hc) > self.step_rad):
                # a new reference (the class docstring): the grace covers the turn to it
                self._restart(t_s, abs(wrap_pi(heading_cmd_rad - course_rad)))
                return ""
            if heading_is_set:
                turn_cmd = d_hc
        if t_s - self._t0 < self._grace_s:
            return ""
        if self.fixed_wing:
            row = (t_s, turn_cmd, wrap_pi(course_rad - prev[1]), dt)
        else:
            err = math.hypot(vel_sp[0] - vel[0], vel_sp[1] - vel[1])
            row = (t_s, err * dt, math.hypot(*vel_sp) * dt, dt)
        self._rows.append(row)
        for i in range(3):
            self._sum[i] += row[i + 1]
        while self._rows and self._rows[0][0] < t_s - self.window_s:
            old = self._rows.popleft()
            for i in range(3):
                self._sum[i] -= old[i + 1]
        span = self._sum[2]
        if t_s - self._t0 - self._grace_s < self.window_s or span <= 0:
            return ""
        if self.fixed_wing:
            cmd, got = self._sum[0], self._sum[1]
            rate = abs(cmd - got) / span
            if rate > self.turn_tolerance * self.u_max_rad_s:
                return (f"over {self.window_s:g} s it was commanded to turn "
                        f"{math.degrees(cmd):+.0f}° and turned {math.degrees(got):+.0f}°")
            return ""
        mean_err, mean_cmd = self._sum[0] / span, self._sum[1] / span
        if mean_err > max(self.vel_tolerance_m_s, 0.5 * mean_cmd):
            return (f"over {self.window_s:g} s its velocity was {mean_err:.1f} m/s off the "
                    f"setpoint on average (commanded {mean_cmd:.1f} m/s)")
        return ""

    def _restart(self, t_s: float, to_turn_rad: float = 0.0) -> None:
        """The window starts again at `t_s`, after a grace that covers the turn of
        `to_turn_rad` to the new reference at u_max (the fault campaign: a loiter entered
        108° off the aircraft's course took 9 s to turn to, and a 2 s grace held it)."""
        self._t0 = t_s
        self._grace_s = self.grace_s + to_turn_rad / self.u_max_rad_s
        self._rows.clear()
        self._sum = [0.0, 0.0, 0.0, 0.0]


def duplicate_system(detail: str) -> Finish:
    """A second vehicle answers with the link's system id once t3p commands the vehicle
    (the link's DUPLICATE_SYSTEM): the telemetry is two aircraft's, merged, so nothing
    steered from it is valid; the flight ends holding (the hold goes to both)."""
    return Finish(FinishAction.HOLD, S.FINISH, f"two vehicles with one system id: {detail}",
                  "a second vehicle with the same system id: hold",
                  ("duplicate_system", detail))


def parameter_changed(name: str, value: float, before, ctx, accept=()) -> tuple[Finish | None, str]:
    """A PX4 parameter changed in flight (a ground station set it; PX4 sends the new
    value out): judged again with the values preflight read (`before`, its
    `PreflightReport`; None: none read) and the new one, in `ctx` (a preflight context),
    with the names the operator accepts (`accept`). The flight was started on the
    judgement that no value is refused: a parameter whose change makes any verdict
    refused (its own, or one that depends on it, as the bank limit on the trim airspeed)
    ends it holding. Otherwise the flight goes on. Returns (the finish or None, what to
    record: the change, the verdict, and "flying on" or "hold")."""
    from t3p_mission.mission.preflight import PREFLIGHT_PARAMS, judge

    v = f"{value:g}"
    if name not in PREFLIGHT_PARAMS:
        return None, f"{name} changed in flight to {v}: not one preflight judges; flying on"
    values = {c.name: c.value for c in before.checks} if before is not None else {}
    was_refused = {c.name for c in before.refused} if before is not None else set()
    values[name] = value
    report = judge(values, ctx, accept=accept)
    now_refused = [c for c in report.refused if c.name not in was_refused]
    own = report.check(name)
    if now_refused:
        c = next((c for c in now_refused if c.name == name), now_refused[0])
        what = f"{c.name} {c.value_text} ({c.meaning}) refused: {c.reason}"
        msg = f"{name} changed in flight to {v}: {what}; hold"
        return Finish(FinishAction.HOLD, S.FINISH,
                      f"parameter changed in flight: {name} = {v}: {what}",
                      f"{msg} (the flight was started on values preflight accepted)",
                      None), msg
    return None, (f"{name} changed in flight to {v}: {own.verdict.value} ({own.meaning}: "
                  f"{own.reason}); flying on")
