"""The mission's camera: frames in, measurements out, off the event loop.

A worker thread reads a frame, finds the vehicle's pose at the frame's time in the pose
history, detects and projects (vision.observer); the measurement then carries that
pose's position. Each result (`Capture`) is handed to `on_capture` on the event loop at
once: the control core steps on it without waiting for the next control tick.

Two ways to run:
- a camera that streams (a real one, a file): read as fast as it delivers;
- the synthetic camera at the control rate, triggered: exposed on an absolute schedule,
  one frame a control period, so that frames (and the setpoints made from them) come at
  the configured rate without drift.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import math
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

from planner.api import Measurement
from t3p_mission.clock import Clock
from vision.camera import CameraMount
from vision.observer import TargetObserver
from vision.pose import VehiclePose
from vision.types import Detection, Frame

log = logging.getLogger(__name__)


@dataclass(slots=True)
class Capture:
    """What the camera thread made of one frame (times on the mission clock)."""

    t_exposure_s: float
    t_grab_s: float
    t_delivered_s: float
    t_processed_s: float
    detection: Detection
    measurement: Measurement
    image: object = None


#: A triggered frame is exposed this fraction of a period (plus the camera's latency)
#: before the control period it should make: the frame's processing (about 2 ms of the
#: 50 ms period) must be done before the control tick would step without it.
TRIGGER_LEAD_FRAC = 0.1


def p95(xs) -> float:
    """The 95th percentile by nearest rank (no interpolation) of a non-empty series."""
    s = sorted(xs)
    return s[min(len(s) - 1, int(0.95 * len(s)))]


class CameraPipeline:
    """One camera, its observer, and the task that feeds captures to the mission.

    pose_at(t_s): the vehicle's pose at a frame's time (None: not known);
    mount(): the camera mount of this moment as measured (a gimbal's attitude, or the
      fixed mount), never the commanded pointing;
    triggered: the synthetic camera at the control rate (see the module docstring).
    """

    def __init__(self, camera, observer: TargetObserver, clock: Clock, *,
                 pose_at: Callable[[float], VehiclePose | None],
                 mount: Callable[[], CameraMount], fps: float, frame_timeout_s: float,
                 triggered: bool, on_frame: Callable[[Capture], None] | None = None,
                 on_event: Callable[[str, str], None] | None = None) -> None:
        self.camera = camera
        self.observer = observer
        self.clock = clock
        self.pose_at = pose_at
        self.mount = mount
        self.fps = fps
        self.frame_timeout_s = frame_timeout_s
        self.triggered = triggered
        self.on_frame = on_frame
        self.on_event = on_event
        self.frames = 0
        self.detections = 0
        self._pipeline_s: deque[float] = deque(maxlen=100)

    def capture_blocking(self) -> Capture | None:
        """Worker thread: read one frame, detect, project. None for no frame."""
        t_grab = self.clock.now()
        res = self.camera.read()
        t_deliv = self.clock.now()
        if not isinstance(res, Frame):
            return None
        mount = self.mount()
        pose = self.pose_at(res.t_s)
        if pose is None:
            det = self.observer.detector.detect(res)
            meas = Measurement.missing(res.t_s, "no vehicle pose for the frame")
        else:
            obs = self.observer.observe(res, pose, mount)
            det, meas = obs.detection, obs.measurement
        return Capture(res.t_s, t_grab, t_deliv, self.clock.now(), det, meas, res.image)

    def render_p95_s(self) -> float:
        """The synthetic camera's p95 time from exposure to hand-over (s)."""
        xs = getattr(self.camera, "render_s", None)
        if not xs or len(xs) < 5:
            return 0.05
        return p95(xs[-100:])

    def processing_p95_s(self) -> float:
        """The p95 time from a frame's hand-over to its measurement (s)."""
        if len(self._pipeline_s) < 5:
            return 0.01
        return p95(self._pipeline_s)

    async def run(self, pool: concurrent.futures.ThreadPoolExecutor,
                  on_capture: Callable[[Capture], Awaitable[None]],
                  first_step_s: float | None = None) -> None:
        """Capture until cancelled; every capture goes to `on_capture` at once.

        first_step_s (triggered only): the time of the control period the first frame
        should make; it is exposed the camera's latency and TRIGGER_LEAD_FRAC of a period
        before it, so that the setpoints made from frames continue the control tick's
        without a short interval at the hand-over from the one to the other."""
        loop = asyncio.get_running_loop()
        frame_dt = 1.0 / self.fps
        pending: asyncio.Future | None = None
        me = asyncio.current_task()
        t_next = self.clock.now()
        if self.triggered and first_step_s is not None:
            t_next = (first_step_s - frame_dt - getattr(self.camera, "latency_s", 0.0)
                      - TRIGGER_LEAD_FRAC * frame_dt)
        while True:
            if me is not None and me.cancelling():     # never outlive the TaskGroup
                raise asyncio.CancelledError
            if self.triggered:
                # expose on the absolute schedule; skip, do not catch up, when late
                t_next += frame_dt
                now = self.clock.now()
                if now - t_next > frame_dt:
                    t_next = now
                await self.clock.sleep(t_next - now)
                self.camera.trigger(t_next)
            if pending is None or pending.done():
                pending = loop.run_in_executor(pool, self.capture_blocking)
                # a capture this task no longer waits for (it timed out, or the task was
                # cancelled while the frame was still in the worker) may still fail:
                # its exception is retrieved here, never left to the garbage collector
                # ("Future exception was never retrieved", found by the fault campaign:
                # a detector raising as a link loss ended the flight)
                pending.add_done_callback(_retrieve)
            try:
                # asyncio.timeout, not wait_for: in 3.11 wait_for can swallow a
                # cancellation that arrives as the frame completes, and this task would
                # then outlive its TaskGroup
                async with asyncio.timeout(self.frame_timeout_s):
                    cap = await asyncio.shield(pending)
            except TimeoutError:
                if self.on_event is not None:
                    self.on_event("camera", f"no frame within {self.frame_timeout_s:g} s")
                continue
            except Exception as exc:  # noqa: BLE001 - a camera fault is data: no target
                log.warning("camera pipeline failed: %s", exc)
                pending = None
                await self.clock.sleep(frame_dt)
                continue
            pending = None
            if cap is None:
                if not self.triggered:
                    await self.clock.sleep(0.5 * frame_dt)
                continue
            self.frames += 1
            self._pipeline_s.append(cap.t_processed_s - cap.t_delivered_s)
            if cap.detection.found:
                self.detections += 1
            if self.on_frame is not None:
                self.on_frame(cap)
            await on_capture(cap)


def _retrieve(fut: asyncio.Future) -> None:
    if not fut.cancelled():
        fut.exception()


def pose_of(uav) -> VehiclePose | None:
    """The camera's pose source from a `planner.models.UavState` of the pose history:
    position, height, and the attitude (roll and pitch 0 where not measured)."""
    if uav is None:
        return None
    yaw = uav.yaw_rad if math.isfinite(uav.yaw_rad) else uav.heading_rad
    roll = uav.roll_rad if math.isfinite(uav.roll_rad) else 0.0
    pitch = uav.pitch_rad if math.isfinite(uav.pitch_rad) else 0.0
    vals = (uav.east_m, uav.north_m, uav.up_m, yaw)
    if not all(math.isfinite(v) for v in vals):
        return None
    return VehiclePose(uav.east_m, uav.north_m, uav.up_m, roll, pitch, yaw)
