"""One flight: connect, preflight, take off, fly the control core, finish safely.

The runner is orchestration only. What to steer comes from the control core
(planner.control: every setpoint, in every steering state, and the camera's pointing);
what happens next from the pure decisions (mission.decide); frames become measurements
in mission.camera; the figures are kept in mission.stats.

Tasks, all in one `asyncio.TaskGroup` once offboard runs:
- camera: frames are detected and projected in a worker thread; each measurement steps
  the core at once (`_period`), so a frame's setpoint does not wait for a tick;
- control: the periodic step when no measurement came (the target coasts, and the
  link's watchdog is fed): a period after the last step, or 1.5 periods when the camera
  paces the steps at the control rate (so that a frame a little late is not beaten by
  the tick);
- telemetry and link events: the pose history (for the camera) and the recording; the
  vehicle leaving offboard ends commanding;
- gimbal: the core's camera pointing, to a gimbal the vehicle reports;
- status: a snapshot for the status line, twice a second.

Every step (`_period`): the vehicle checks (decide.vehicle_check), the core's step with
the newest telemetry and the period's measurement (the only call into the core: replay
repeats exactly these calls, each one recorded), the flight checks (decide.flight_check),
and the setpoint, handed to the link, which converts it to MAVLink's frame.

Safety: every way out passes `finally:` with offboard stopped and the vehicle holding,
returning or landing; after a pilot takeover (or a failsafe's mode) no command of any
kind; after a link loss, the vehicle's failsafe acts and offboard is never resumed.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from planner.api import Measurement
from planner.control import ControlCore, ControlOutput, Steer
from planner.geometry import range_bearing_xy
from planner.history import PoseHistory
from planner.models import TargetState, UavState
from t3p_mission.clock import Clock
from t3p_mission.config import MissionConfig
from t3p_mission.link.base import DroneLink
from t3p_mission.link.errors import LinkError, OffboardInactiveError
from t3p_mission.link.types import (
    EventKind,
    FlightMode,
    LinkState,
    OffboardState,
    Telemetry,
    first_detail,
)
from t3p_mission.mission.camera import Capture, CameraPipeline, pose_of
from t3p_mission.mission.decide import (
    TAKEN_OVER_MODES,
    Finish,
    FinishAction,
    FollowCheck,
    Rules,
    Watch,
    flight_check,
    hands_off_reason,
    duplicate_system,
    parameter_changed,
    vehicle_check,
)
from t3p_mission.mission.states import FLYING, MissionState, StateMachine, Transition
from t3p_mission.mission.stats import LinkStats, Traces
from vision.camera import CameraMount
from vision.observer import TargetObserver

log = logging.getLogger(__name__)
S = MissionState

#: The paced setpoint jitter (mission.stats.LinkStats) counts from this long after the
#: target was (re)acquired: the frames before were searched whole, not in a window.
PACED_AFTER_S = 1.0


class PreflightRefused(Exception):
    """The vehicle's parameters refuse the flight (mission.preflight); nothing was
    commanded."""

    def __init__(self, report) -> None:
        c = report.refused[0]
        more = f" (and {len(report.refused) - 1} more)" if len(report.refused) > 1 else ""
        super().__init__(f"preflight refused {c.name} = {c.value_text} ({c.meaning}): "
                         f"{c.reason}{more}")
        self.report = report


class DuplicateSystemRefused(Exception):
    """A second vehicle answers with the same system id before take-off; nothing was
    commanded."""


class FlightOver(Exception):
    """Raised inside the flight to end the TaskGroup; carries the finish action."""

    def __init__(self, action: FinishAction, reason: str) -> None:
        super().__init__(reason)
        self.action = action
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Status:
    """The live status line: mission state, range and view azimuth (the direction from
    the target to the UAV, deg from north), circles and transfers, the setpoint rate;
    `target_too_fast`: the planner finds the target faster than the UAV can hold now."""

    t_s: float
    state: str
    range_m: float
    view_deg: float
    circles: int
    transfers: int
    setpoint_rate_hz: float
    planner_mode: str
    flight_mode: str
    detections: int
    target_too_fast: bool = False


class Mission:
    """One flight through `link`; see the module docstring.

    camera: a FrameSource (opened) and observer: its detector and projector, or None to
      fly without a camera (acquire then times out).
    scene: the SimScene when the camera is synthetic (its motion starts with offboard).
    truth: in simulation, `t_s -> (UavState, TargetState)` of the true vehicle and target,
      for the metrics; None in a real flight (metrics then use the estimate).
    recorder: a `t3p_mission.recording.Recorder`, or None.
    """

    def __init__(self, config: MissionConfig, link: DroneLink, clock: Clock,
                 core: ControlCore, *, camera=None, observer: TargetObserver | None = None,
                 recorder=None, scene=None,
                 truth: Callable[[float], tuple[UavState, TargetState]] | None = None,
                 duration_s: float = 120.0, connect_url: str | None = None,
                 system_id: int = 1, on_status: Callable[[Status], None] | None = None,
                 on_phase: Callable[[str], None] | None = None) -> None:
        self.config = config
        self.link = link
        self.clock = clock
        self.core = core
        self.profile = core.profile
        self.rules = Rules.of(config, duration_s)
        self.camera = camera
        self.scene = scene
        self.truth = truth
        self.recorder = recorder
        self.connect_url = connect_url
        self.system_id = system_id
        self.on_status = on_status
        #: told each phase of the start as it begins ("connecting to ...", the preflight
        #: table, "arming", ...): what a user sees before the status line
        self.on_phase = on_phase
        #: the parameters' judgement (mission.preflight.PreflightReport), once read
        self.preflight = None
        self.sm = StateMachine(clock.now())
        self.sm.listeners.append(self._on_transition)
        self.stop_reason: str | None = None
        self.finish_action: FinishAction | None = None
        self.end_reason = ""
        self.final_mode = ""
        self.error: str | None = None
        #: the flight was refused before anything was commanded
        self.refused = False
        self.traces = Traces()
        self.link_stats = LinkStats()
        #: the one pose history: telemetry in, the pose at a frame's time out
        self.history = PoseHistory()
        self.measurements_used = 0
        #: the target was reported too fast for the UAV (once a flight)
        self.too_fast_reported = False
        self.gimbal_commands = 0
        self.pipeline: CameraPipeline | None = None
        if camera is not None and observer is not None:
            cam = config.camera
            self.pipeline = CameraPipeline(
                camera, observer, clock, pose_at=lambda t: pose_of(self.history.at(t)),
                mount=lambda: self.mount, fps=cam.fps, frame_timeout_s=cam.frame_timeout_s,
                triggered=(scene is not None and abs(cam.fps * config.dt_s - 1.0) < 1e-6
                           and getattr(camera, "triggered", False)),
                on_frame=self._on_frame, on_event=self._event)
        self._mount = self._fixed_mount()
        m = config.camera.mount
        #: the camera as mounted when there is no gimbal: body-fixed
        self._fixed = CameraMount(math.radians(m.pan_deg), math.radians(m.tilt_deg),
                                  math.radians(m.roll_deg), tuple(m.offset_frd_m), False)
        self._gimbal_id: int | None = None
        self._watch = Watch(math.nan)
        self._follow = FollowCheck(not self.profile.can_hover, self.profile.u_max_rad_s)
        self._last_sent: ControlOutput | None = None
        self._last_out: ControlOutput | None = None
        self._offboard_started = False
        self._last_step_s = -math.inf
        self._camera_paced = False
        self._stepping = False
        self._stop_event = asyncio.Event()
        self._last_link_event = None
        self._event_log_start = 0

    # ------------------------------------------------------------------ public

    @property
    def state(self) -> MissionState:
        return self.sm.state

    @property
    def duration_s(self) -> float:
        """The flight's length from offboard start (s); setting it (0: at the next
        period) ends the flight with the configured finish, as its duration does."""
        return self.rules.duration_s

    @duration_s.setter
    def duration_s(self, value: float) -> None:
        from dataclasses import replace
        self.rules = replace(self.rules, duration_s=float(value))

    @property
    def mount(self) -> CameraMount:
        """The camera mount the projector uses: the gimbal's measured attitude (gimbal
        protocol v2, GIMBAL_DEVICE_ATTITUDE_STATUS: pitch against the horizon, yaw
        against the nose), or, with no gimbal reported, the fixed mount of the
        configuration (body-fixed: the vehicle's roll and pitch move it). Never the
        pointing that was commanded: a gimbal slews, and a vehicle may have none."""
        tel = self.link.latest()
        if tel is not None and math.isfinite(tel.gimbal_pitch_deg) \
                and math.isfinite(tel.gimbal_yaw_deg):
            m = self.config.camera.mount
            return CameraMount(math.radians(tel.gimbal_yaw_deg), math.radians(tel.gimbal_pitch_deg),
                               math.radians(m.roll_deg), tuple(m.offset_frd_m), True)
        return self._fixed

    @property
    def pointing(self) -> CameraMount:
        """The camera pointing the control core commands (for a gimbal), as a mount."""
        return self._mount

    def request_stop(self, reason: str = "interrupted") -> None:
        """Ask the flight to end (Ctrl-C, SIGTERM): the configured interrupt action."""
        if self.stop_reason is None:
            self.stop_reason = reason
            self._stop_event.set()
            log.warning("stop requested: %s", reason)

    def status(self) -> Status:
        out = self._last_out
        tel = self.link.latest()
        rng = view = math.nan
        if out is not None and out.estimate.valid and tel is not None:
            e, n, _ = tel.position_hpcs
            rng, th = range_bearing_xy(e, n, out.estimate.east_m, out.estimate.north_m)
            view = math.degrees(th + math.pi) % 360.0
        st = out.status if out is not None else None
        return Status(self.clock.now(), self.sm.state.value, rng, view,
                      st.circles_planned if st else 0, st.transfers_flown if st else 0,
                      self.link_stats.rate_hz(40), st.mode if st else "",
                      tel.flight_mode.value if tel else "",
                      self.pipeline.detections if self.pipeline else 0,
                      bool(st.target_too_fast) if st else False)

    # ------------------------------------------------------------------ helpers

    def _fixed_mount(self, pan_rad: float | None = None,
                     tilt_rad: float | None = None) -> CameraMount:
        m = self.config.camera.mount
        return CameraMount(math.radians(m.pan_deg) if pan_rad is None else pan_rad,
                           math.radians(m.tilt_deg) if tilt_rad is None else tilt_rad,
                           math.radians(m.roll_deg), tuple(m.offset_frd_m), m.gimbal)

    def _event(self, kind: str, message: str, level: int = logging.INFO, **fields) -> None:
        log.log(level, "%s: %s", kind, message)
        if self.recorder is not None:
            self.recorder.record_event(self.clock.now(), kind, message, **fields)

    def _on_transition(self, tr: Transition) -> None:
        if self.recorder is not None:
            self.recorder.record_state(tr.t_s, tr.old.value, tr.new.value, tr.reason)

    def _finish(self, t_s: float, fin: Finish) -> None:
        if fin.event is not None:
            self._event(*fin.event)
        self.sm.go(t_s, fin.state, fin.why)
        raise FlightOver(fin.action, fin.reason)

    def _on_frame(self, cap: Capture) -> None:
        if self.recorder is not None:
            self.recorder.record_detection(cap.t_exposure_s, cap.detection)
            if self.recorder.frame_rate_hz > 0:
                self.recorder.record_frame(cap.t_exposure_s, cap.image)

    # ------------------------------------------------------------------ the flight

    async def run(self) -> dict:
        """Fly the mission; returns the summary. Never leaves offboard running."""
        t_conn = self.config.timeouts
        self._event_log_start = len(self.link.event_log)
        try:
            if self.link.link_state != LinkState.CONNECTED:
                if self.connect_url is None:
                    raise LinkError("no connection URL and the link is not connected")
                self._phase(f"connecting to {self.connect_url} (up to {t_conn.connect_s:g} s)")
                await self._unless_stopped(
                    self.link.connect(self.connect_url, self.system_id, t_conn.connect_s))
            self.sm.go(self.clock.now(), S.PREFLIGHT, "connected")
            self._phase(f"waiting for the vehicle to be healthy (up to {t_conn.health_s:g} s)")
            await self._unless_stopped(self.link.wait_healthy(t_conn.health_s))
            await self._unless_stopped(self._preflight())
            if (dup := self._duplicate_seen()) is not None:
                raise DuplicateSystemRefused(f"two vehicles with one system id: {dup}")
            self.sm.go(self.clock.now(), S.TAKEOFF, "healthy")
            await self._unless_stopped(self._takeoff())
            await self._fly()
        except FlightOver as fo:
            self.finish_action, self.end_reason = fo.action, fo.reason
        except (PreflightRefused, DuplicateSystemRefused) as pr:
            # t3p never took the vehicle: nothing to command
            self.finish_action, self.end_reason = FinishAction.HANDS_OFF, str(pr)
            self.error = str(pr)
            self.refused = True
            log.info("%s", pr)          # the command says it, once
        except LinkError as exc:
            self.error = str(exc)
            self.end_reason = f"link error: {exc}"
            # the command says it (once); with -v the log has it too
            log.info("mission: %s", exc)
            if self.finish_action is None:
                self.finish_action = FinishAction.HOLD
        except asyncio.CancelledError:
            self.end_reason = self.end_reason or "cancelled"
            self.finish_action = self.finish_action or FinishAction.HOLD
            raise
        finally:
            await self._safe_exit()
        return self.summary()

    def _phase(self, text: str) -> None:
        log.info("%s", text)
        if self.on_phase is not None:
            try:
                self.on_phase(text)
            except Exception:  # noqa: BLE001 - a display must not end a flight
                log.exception("phase display failed")

    async def _preflight(self) -> None:
        """Read and judge the PX4 parameters that decide what happens when t3p stops
        commanding or the pilot steps in (mission.preflight); a refused value that the
        configuration does not accept by name ends the flight before anything is
        commanded."""
        from t3p_mission.mission.preflight import (INT_PARAMS, PREFLIGHT_PARAMS,
                                                   context_from_config, format_table, judge)
        self._phase("reading the vehicle's parameters")
        got = await self.link.read_params(PREFLIGHT_PARAMS, int_names=INT_PARAMS)
        values = {k: r.value for k, r in got.items()}
        errors = {k: r.error for k, r in got.items() if not r.ok}
        report = judge(values, context_from_config(self.config),
                       accept=set(self.config.safety.preflight_accept), errors=errors)
        self.preflight = report
        self._vehicle_speed_limit(values)
        verdict = ("refused: " + ", ".join(c.name for c in report.refused) if report.refused
                   else f"ok ({len(report.warnings)} warnings)")
        self._event("preflight", verdict)
        self._phase("preflight:\n" + format_table(report))
        if report.refused:
            raise PreflightRefused(report)

    def _vehicle_speed_limit(self, values: dict) -> None:
        """A multicopter flies at most the vehicle's MPC_XY_VEL_MAX (read by preflight):
        the core's top speed and bound narrowed to it, and recorded again (replay builds
        the core of the last control settings)."""
        v = values.get("MPC_XY_VEL_MAX")
        if not self.profile.can_hover or not isinstance(v, (int, float)) \
                or not math.isfinite(v) or v <= 0.0:
            return
        if self.core.limit_speed(float(v)):
            self._event("speed_limit", f"the vehicle's MPC_XY_VEL_MAX {float(v):g} m/s: the "
                        f"UAV flies at most {self.core.profile.max_speed_m_s:g} m/s")
            if self.recorder is not None:
                self.recorder.record_control_settings(self.core.config.to_dict())

    async def _unless_stopped(self, aw):
        """Await `aw`, unless a stop is requested first (then it is cancelled and the
        interrupt action follows): Ctrl-C while connecting or climbing ends at once."""
        task = asyncio.ensure_future(aw)
        stop = asyncio.ensure_future(self._stop_event.wait())
        try:
            await asyncio.wait({task, stop}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stop.cancel()
            if not task.done():
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)
        if task.cancelled():            # the stop came first (the task is done by now)
            raise FlightOver(self.rules.on_interrupt, self.stop_reason or "stopped")
        if self.stop_reason is not None and task.exception() is None:
            raise FlightOver(self.rules.on_interrupt, self.stop_reason)
        return task.result()

    async def _takeoff(self) -> None:
        alt = self.profile.altitude_m
        tel = self.link.latest()
        if tel is not None and tel.in_air and tel.armed:
            self._event("takeoff", "already in the air: no takeoff")
            self._phase(f"the vehicle is in the air ({tel.flight_mode.value}): engaging "
                        "without a takeoff")
            return
        self._phase("arming")
        await self.link.arm()
        self._phase(f"taking off to {alt:g} m above home")
        await self.link.takeoff(alt)
        seen_takeoff = [False]

        def climbed(t: Telemetry) -> bool:
            if t.flight_mode == FlightMode.TAKEOFF:
                seen_takeoff[0] = True
            # the vehicle leaving the takeoff for a mode only a pilot or a failsafe
            # selects ends the wait: the takeoff is no longer ours
            return (t.in_air and t.relative_altitude_m > alt - 1.5
                    and t.flight_mode != FlightMode.TAKEOFF
                    or self.stop_reason is not None
                    or seen_takeoff[0] and t.flight_mode in TAKEN_OVER_MODES)

        # a multicopter climbs to the altitude; a fixed wing climbs out and holds
        await self.link.wait_for(climbed, self.config.timeouts.takeoff_s,
                                 f"takeoff to {alt:g} m")
        tel = self.link.latest()
        if seen_takeoff[0] and tel is not None and tel.flight_mode in TAKEN_OVER_MODES:
            # a pilot's switch (or a failsafe) during the climb: hands off, as in flight
            self.sm.go(self.clock.now(), S.PILOT,
                       f"the vehicle left the takeoff ({tel.flight_mode.value}): "
                       "t3p stops commanding")
            raise FlightOver(FinishAction.HANDS_OFF,
                             hands_off_reason(tel.flight_mode, "the takeoff", tel.failsafe))

    def _duplicate_seen(self) -> str | None:
        """The first DUPLICATE_SYSTEM the link reported, if any (also one from before the
        flight: the link may have been connected before)."""
        return first_detail(self.link.event_log, EventKind.DUPLICATE_SYSTEM)

    async def _fly(self) -> None:
        if (dup := self._duplicate_seen()) is not None:   # it came during the climb
            self._finish(self.clock.now(), duplicate_system(dup))
        now = self.clock.now()
        self._watch = Watch(now)
        tel = self.link.latest()
        uav = tel.uav_state() if tel is not None else None
        if uav is None:
            raise LinkError("no vehicle position to start offboard from")
        self.history.add(uav)
        # the first setpoint is the core's first step (acquire), recorded like every other
        out = self._step(now, uav, Measurement.missing(now, "offboard not started yet"))
        self._last_step_s = now
        await self.link.start_offboard(out.setpoint)
        self._last_sent = out
        self._offboard_started = True
        # the flight's duration counts from here: the link streams the first setpoint
        # for about a second before the switch, as PX4 wants; the control tick continues
        # that stream a period later
        self._watch = Watch(self.clock.now())
        self._last_step_s = self.clock.now()
        self.link_stats.sent(self._last_step_s, None, None)
        self.sm.go(self.clock.now(), S.ACQUIRE, "offboard started, looking for the target")
        if self.scene is not None:
            self.scene.start_motion(self.clock.now())
        pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="t3p-camera")
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._control_task(), name="mission-control")
                tg.create_task(self._telemetry_task(), name="mission-telemetry")
                tg.create_task(self._events_task(), name="mission-events")
                tg.create_task(self._status_task(), name="mission-status")
                if self.pipeline is not None:
                    tg.create_task(self.pipeline.run(pool, self._on_capture,
                                                     self._last_step_s + self.config.dt_s),
                                   name="mission-camera")
                if self.config.camera.mount.gimbal:
                    tg.create_task(self._gimbal_task(), name="mission-gimbal")
        except* FlightOver as eg:
            raise eg.exceptions[0] from None
        finally:
            pool.shutdown(wait=False, cancel_futures=True)
            self._drain_link_events()

    # ------------------------------------------------------------------ periods

    async def _control_task(self) -> None:
        dt = self.config.dt_s
        while True:
            wait = (1.5 if self._camera_paced else 1.0) * dt
            await self.clock.sleep(self._last_step_s + wait - self.clock.now())
            now = self.clock.now()
            if now - self._last_step_s >= wait - 1e-4:
                self._camera_paced = False
                await self._period(now, None)

    async def _on_capture(self, cap: Capture) -> None:
        paced = self.pipeline is not None and self.pipeline.fps * self.config.dt_s >= 1.0 - 1e-6
        self._camera_paced = paced
        await self._period(self.clock.now(), cap)

    async def _period(self, t: float, cap: Capture | None) -> None:
        """One control period (see the module docstring)."""
        if self._stepping:          # never two periods at once
            return
        self._stepping = True
        try:
            self._last_step_s = t
            tel = self.link.latest()
            if tel is None:
                return
            fin = vehicle_check(t, tel, self.link.offboard_state, self._offboard_started,
                                self.rules)
            if fin is not None:
                self._finish(t, fin)
            uav = tel.uav_state()
            if uav is None:
                return
            meas = cap.measurement if cap is not None else Measurement.missing(t, "no new frame")
            out = self._step(t, uav, meas)
            self._check_following(t, uav)
            self._decide(t, tel, out)
            try:
                await self.link.send_setpoint(out.setpoint)
            except OffboardInactiveError:
                return          # the next period's vehicle check says why
            t_sent = self.clock.now()      # the setpoint's time (the gimbal's comes after)
            self._last_sent = out
            await self._point_gimbal(out)
            used = cap if (cap is not None and meas.valid) else None
            self.link_stats.sent(t_sent, used.t_delivered_s if used else None,
                                 used.t_exposure_s if used else None,
                                 paced=cap is not None and self.sm.state is S.TRACK
                                 and self.sm.time_in_state(t) >= PACED_AFTER_S)
        finally:
            self._stepping = False

    def _step(self, t: float, uav: UavState, meas: Measurement) -> ControlOutput:
        t0 = time.perf_counter_ns()
        out = self.core.step(t, uav, meas)
        step_ns = time.perf_counter_ns() - t0
        if self.recorder is not None:
            self.recorder.record_control(t, uav, meas, out)
        self._last_out = out
        if out.status.target_too_fast and not self.too_fast_reported:
            # once a flight (the status line shows it while it lasts, the summary the time)
            self.too_fast_reported = True
            p = self.core.planner.profile
            self._event("target_too_fast",
                        f"the target ({out.estimate.speed_m_s:.1f} m/s) is faster than the UAV "
                        f"can hold ({p.max_speed_m_s:g} m/s): following it on its track with "
                        f"the camera on it; the range leaves the band until it slows down",
                        level=logging.WARNING)
        if out.measurement_used:
            self.measurements_used += 1
        if out.camera is not None:
            self._mount = self._fixed_mount(out.camera.pan_rad, out.camera.tilt_rad)
        self._trace(t, uav, out, step_ns)
        return out

    def _check_following(self, t: float, uav: UavState) -> None:
        """The vehicle must fly what it was sent (decide.FollowCheck): else hold."""
        sent = self._last_sent
        if sent is None or self.sm.state not in FLYING:
            return
        sp = sent.setpoint
        why = self._follow.update(
            t, uav.heading_rad, sent.command.heading_rate_rad_s,
            vel_sp=(sp.vel_east_m_s, sp.vel_north_m_s),
            vel=(uav.speed_m_s * math.sin(uav.heading_rad),
                 uav.speed_m_s * math.cos(uav.heading_rad)),
            heading_cmd_rad=sent.heading_cmd_rad, heading_is_set=sent.steer is Steer.LOITER)
        if why:
            self._finish(t, Finish(FinishAction.HOLD, S.FINISH,
                                   "the vehicle does not follow the setpoints",
                                   f"the vehicle does not follow the setpoints ({why}): hold",
                                   ("follow", why)))

    def _decide(self, t: float, tel: Telemetry, out: ControlOutput) -> None:
        st = self.sm.state
        if st not in FLYING:
            return
        step = flight_check(t, st, self.sm.time_in_state(t), tel, out.steer, out.transition,
                            out.measurement_used, self.stop_reason, self._range_str(out, tel),
                            self.rules, self._watch)
        self._watch = step.watch
        for kind, msg in step.events:
            self._event(kind, msg)
        if step.finish is not None:
            self._finish(t, step.finish)
        if step.state is not None:
            self.sm.go(t, step.state, step.why)

    def _trace(self, t: float, uav: UavState, out: ControlOutput, step_ns: int) -> None:
        if self.truth is not None:
            tu, tt = self.truth(t)
            if self.recorder is not None:
                self.recorder.record_truth(t, tt)
            ue, un, uh = tu.east_m, tu.north_m, tu.heading_rad
            te, tn, tve, tvn = tt.east_m, tt.north_m, tt.vel_east_m_s, tt.vel_north_m_s
        else:
            est = out.estimate
            ue, un, uh = uav.east_m, uav.north_m, uav.heading_rad
            te, tn, tve, tvn = ((est.east_m, est.north_m, est.vel_east_m_s, est.vel_north_m_s)
                                if est.valid else (math.nan,) * 4)
        self.traces.add(t, ue, un, uh, te, tn, tve, tvn, out.command.heading_rate_rad_s,
                        out.status.cross_track_m, float(step_ns))

    @staticmethod
    def _range_str(out: ControlOutput, tel: Telemetry) -> str:
        est = out.estimate
        if not est.valid:
            return "unknown range"
        e, n, _ = tel.position_hpcs
        return f"range {math.hypot(est.east_m - e, est.north_m - n):.1f} m"

    # ------------------------------------------------------------------ other tasks

    async def _telemetry_task(self) -> None:
        async for tel in self.link.telemetry():
            uav = tel.uav_state()
            if uav is not None:
                self.history.add(uav)
            if self.recorder is not None:
                self.recorder.record_telemetry(tel.t_s, tel)
        await asyncio.Event().wait()   # the link closed: wait to be cancelled

    async def _events_task(self) -> None:
        async for ev in self.link.events():
            self._record_link_event(ev)
            if ev.kind == EventKind.PARAM_CHANGED and ev.param is not None:
                self._on_param_changed(*ev.param)
            elif ev.kind == EventKind.DUPLICATE_SYSTEM and self.sm.state in FLYING:
                self._finish(self.clock.now(), duplicate_system(ev.detail))
        await asyncio.Event().wait()

    def _on_param_changed(self, name: str, value: float) -> None:
        """A PX4 parameter changed in flight: judged again (decide.parameter_changed);
        a refused value ends the flight holding."""
        from t3p_mission.mission.preflight import context_from_config
        fin, msg = parameter_changed(name, value, self.preflight,
                                     context_from_config(self.config),
                                     set(self.config.safety.preflight_accept))
        self._event("param", msg)
        if fin is not None and self.sm.state in FLYING:
            self._finish(self.clock.now(), fin)

    def _record_link_event(self, ev) -> None:
        self._event("link." + ev.kind.value, ev.detail)
        self._last_link_event = ev

    def _drain_link_events(self) -> None:
        """Record the link events the events task had no time to: those emitted as the
        flight ends (the watchdog's hold after a loop stall is queued while the loop is
        blocked; the control task may see the hold first and end the TaskGroup before the
        events task runs), and those of the finish, after the tasks. In order, from the
        link's `event_log`, after the last one recorded."""
        evs = self.link.event_log
        if not evs:
            return
        start = self._event_log_start
        for i in range(len(evs) - 1, start - 1, -1):
            if evs[i] is self._last_link_event:
                start = i + 1
                break
        for ev in list(evs[start:]):
            self._record_link_event(ev)

    async def _gimbal_task(self) -> None:
        """Find the gimbal the vehicle reports (gimbal protocol v2); from then on every
        control period streams the core's pointing to it (`_point_gimbal`). None
        reported: the camera is taken as fixed."""
        try:
            ids = await self.link.gimbal_ids(2.0)
        except LinkError as exc:
            log.warning("gimbal list failed: %s", exc)
            return
        if not ids:
            self._event("gimbal", "no gimbal reported: the camera is taken as fixed "
                                  "(camera.mount pan and tilt, body-fixed)")
            return
        gid = ids[0]
        # the first pointing takes control of the gimbal: an acked command, awaited here,
        # so that the control periods' streaming afterwards never waits on an ack (a
        # period that waits starves the setpoint stream, and the watchdog holds)
        out = self._last_out
        cam = out.camera if out is not None else None
        try:
            await self.link.stream_gimbal(
                gid, math.degrees(cam.tilt_rad) if cam else self.config.camera.mount.tilt_deg,
                math.degrees(cam.pan_rad) if cam else 0.0)
        except LinkError as exc:
            self._event("gimbal", f"gimbal {gid} refused control ({exc}): not pointed")
            return
        self._gimbal_id = gid
        self._event("gimbal", f"pointing gimbal {gid} at the target")

    async def _point_gimbal(self, out: ControlOutput) -> None:
        gid = self._gimbal_id
        if gid is None or out.camera is None:
            return
        try:
            await self.link.stream_gimbal(gid, math.degrees(out.camera.tilt_rad),
                                          math.degrees(out.camera.pan_rad))
        except LinkError as exc:
            self._gimbal_id = None
            self._event("gimbal", f"gimbal {gid} failed ({exc}): pointing stops")
            return
        self.gimbal_commands += 1

    async def _status_task(self) -> None:
        while True:
            await self.clock.sleep(0.5)
            if self.on_status is not None:
                try:
                    self.on_status(self.status())
                except Exception:  # noqa: BLE001 - a display must not end a flight
                    log.exception("status display failed")

    # ------------------------------------------------------------------ the way out

    async def _safe_exit(self) -> None:
        """Offboard stopped; then return, land or hold (never after a pilot takeover)."""
        action = self.finish_action or FinishAction.HOLD
        link = self.link
        if self.sm.state not in (S.FINISH, S.PILOT, S.LINK_LOST, S.DONE):
            self.sm.go(self.clock.now(), S.FINISH if self.sm.state in FLYING or
                       self.sm.state == S.TAKEOFF else S.DONE,
                       self.end_reason or self.error or "mission ended")
        try:
            if action == FinishAction.HANDS_OFF:
                self._event("pilot", "the pilot has the vehicle: t3p sends no command")
                await self._no_offboard_behind()
            elif action == FinishAction.LINK_LOST:
                self._event("link", "link lost: the vehicle's failsafe acts; waiting "
                                    f"{self.config.timeouts.link_restore_s:g} s for the link")
                if await self._wait_link_restored():
                    # offboard is never resumed after a loss: finish as configured
                    action = self.rules.finish
                    self._event("link", f"link restored: {action.value}")
                    await self._command(action)
                    await self._confirm(action)
            elif link.link_state == LinkState.CONNECTED and self._armed_on_ground():
                # it never left the ground (a failed arm or takeoff: the arm's ack may
                # come too late although the vehicle armed), or it is down already:
                # nothing to return to or hold, and an armed vehicle must not be left on
                # the ground (found by the fault campaign: acks delayed at the start)
                self._event("finish", "on the ground and armed: disarming")
                await link.disarm()
            elif link.link_state == LinkState.CONNECTED and self._airborne_or_armed():
                if link.offboard_state == OffboardState.ACTIVE:
                    await link.stop_offboard()        # MAVSDK's stop puts PX4 in Hold
                if action != FinishAction.HOLD or not self._offboard_started:
                    await self._command(action)
                await self._confirm(action)
        except (LinkError, asyncio.TimeoutError) as exc:
            log.error("finish (%s) failed: %s; trying hold", action.value, exc)
            try:
                if link.link_state == LinkState.CONNECTED:
                    await asyncio.wait_for(link.hold(), 2.0)
            except (LinkError, asyncio.TimeoutError) as exc2:
                log.error("hold failed too: %s", exc2 or "no answer in 2 s")
        finally:
            self._drain_link_events()
            tel = link.latest()
            seen = tel.flight_mode.value if tel is not None else ""
            # with the link lost, the last telemetry is stale: the mode is not known
            lost = link.link_state != LinkState.CONNECTED
            self.final_mode = "" if lost else seen
            if self.sm.state != S.DONE:
                where = (f"vehicle mode unknown (link lost; last seen {seen or '?'})" if lost
                         else f"vehicle in {self.final_mode or 'unknown mode'}")
                self.sm.go(self.clock.now(), S.DONE, f"{action.value}: {where}")

    async def _command(self, action: FinishAction) -> None:
        if action == FinishAction.RETURN:
            await self.link.return_to_launch()
        elif action == FinishAction.LAND:
            await self.link.land()
        elif action == FinishAction.HOLD:
            await self.link.hold()

    def _offboard_loss_s(self) -> float:
        """PX4's COM_OF_LOSS_T as preflight read it (1 s, PX4's default, if not read)."""
        try:
            v = self.preflight.check("COM_OF_LOSS_T").value if self.preflight else None
        except StopIteration:
            v = None
        return float(v) if v is not None and 0.0 < float(v) < 60.0 else 1.0

    async def _no_offboard_behind(self) -> None:
        """Hands off, and nobody left in offboard. PX4's offboard-loss fallback clears
        as soon as a setpoint arrives again (failsafe.cpp checkModeFallback: the user's
        intended mode stays OFFBOARD), so a setpoint MAVSDK re-sent before the link
        silenced it (a link back after about COM_OF_LOSS_T) pulls the vehicle back into
        OFFBOARD with nothing commanding it (found by the fault campaign, link_loss_1s).
        With the setpoints silenced it falls back again after COM_OF_LOSS_T: wait for
        that; a vehicle still in OFFBOARD then is nobody's, and is held. A pilot's mode
        is never touched: this commands only a vehicle in OFFBOARD."""
        link = self.link
        loss_s = self._offboard_loss_s()
        watch_until = self.clock.now() + loss_s + 0.5
        deadline = None
        while self.clock.now() < (deadline if deadline is not None else watch_until):
            tel = link.latest()
            if link.link_state != LinkState.CONNECTED or tel is None:
                return
            in_offboard = tel.flight_mode == FlightMode.OFFBOARD
            if in_offboard and deadline is None:
                deadline = self.clock.now() + loss_s + 1.0
                self._event("pilot", "the vehicle went back into offboard by itself (its "
                                     "failsafe cleared): waiting for it to fall back")
            elif not in_offboard and deadline is not None:
                return
            await self.clock.sleep(0.05)
        tel = link.latest()
        if deadline is not None and tel is not None and \
                tel.flight_mode == FlightMode.OFFBOARD and link.link_state == LinkState.CONNECTED:
            self._event("pilot", "the vehicle stayed in offboard with nothing commanding it: "
                                 "holding")
            await asyncio.wait_for(link.hold(), 2.0)

    async def _wait_link_restored(self) -> bool:
        deadline = self.clock.now() + self.config.timeouts.link_restore_s
        while self.clock.now() < deadline and self.stop_reason is None:
            if self.link.link_state == LinkState.CONNECTED:
                return True
            await self.clock.sleep(0.1)
        return self.link.link_state == LinkState.CONNECTED

    def _armed_on_ground(self) -> bool:
        tel = self.link.latest()
        return tel is not None and tel.armed and not tel.in_air

    def _airborne_or_armed(self) -> bool:
        tel = self.link.latest()
        return tel is not None and (tel.armed or tel.in_air)

    async def _confirm(self, action: FinishAction) -> None:
        want = {FinishAction.RETURN: FlightMode.RETURN_TO_LAUNCH,
                FinishAction.LAND: FlightMode.LAND,
                FinishAction.HOLD: FlightMode.HOLD}.get(action)
        wait_s = self.config.mission.finish_confirm_s
        if self.stop_reason is not None:
            wait_s = min(wait_s, 1.0)    # an interrupt must end within 2 s
        if want is None or wait_s <= 0:
            return
        try:
            await self.link.wait_for(lambda t: t.flight_mode == want, wait_s, want.value)
        except LinkError:
            tel = self.link.latest()
            log.warning("vehicle did not confirm %s within %g s (in %s)", want.value, wait_s,
                        tel.flight_mode.value if tel else "?")

    # ------------------------------------------------------------------ summary

    def summary(self) -> dict:
        p = self.profile
        st = self._last_out.status if self._last_out else None
        metrics = self.traces.metrics(p, st.circles_planned if st else 0,
                                      st.transfers_flown if st else 0,
                                      st.target_too_fast_s if st else 0.0)
        pl = self.pipeline
        return {
            "state": self.sm.state.value,
            #: the link found the vehicle (a flight that never connected has no figures)
            "connected": any(tr.old == S.CONNECT for tr in self.sm.history
                             if tr.new == S.PREFLIGHT),
            "end_reason": self.end_reason or self.error or "",
            "error": self.error,
            #: the flight was refused before anything was commanded (preflight's
            #: parameters, a second vehicle with the same system id)
            "refused": self.refused,
            "duplicate_system": self._duplicate_seen(),
            "finish_action": self.finish_action.value if self.finish_action else "",
            "final_flight_mode": self.final_mode,
            "profile": p.name, "planner": self.core.planner.name,
            "preflight": None if self.preflight is None else {
                "refused": [c.name for c in self.preflight.refused],
                "warnings": [c.name for c in self.preflight.warnings],
                "checks": [{"name": c.name, "value": c.value, "verdict": c.verdict.value,
                            "reason": c.reason} for c in self.preflight.checks]},
            "d_min_m": p.d_min_m, "d_max_m": p.d_max_m,
            "metrics_from": "truth" if self.truth is not None else "estimate",
            "metrics": metrics,
            "frames": pl.frames if pl else 0, "detections": pl.detections if pl else 0,
            "measurements_used": self.measurements_used,
            **self.link_stats.figures(),
            "transitions": [{"t_s": round(tr_.t_s, 3), "from": tr_.old.value,
                             "to": tr_.new.value, "reason": tr_.reason}
                            for tr_ in self.sm.history],
        }
