"""The simulated scene of a flight: where the target truly is, and what the synthetic
camera renders.

The target stands at `start` (HPCS m from home) until `start_motion(t_s)` (the mission
calls it when it starts looking for the target); from then on it follows the track
(a named scenario or a recorded CSV/GPX track), turned by `heading_rad` and moved to
start at `start`. Time is the mission clock's.

The vehicle in the rendered image is the true one when the simulated vehicle runs in this
process (`truth=SimVehicle.true_state`), else the vehicle's own telemetry: so
`--camera synthetic` flies against any MAVLink vehicle.
"""

from __future__ import annotations

import math
import threading
from array import array
from collections.abc import Callable

from planner.geometry import wrap_pi
from planner.models import TargetState
from planner.scenarios import TargetTrack
from vision.camera import CameraMount
from vision.pose import VehiclePose
from vision.synthetic import SceneSnapshot

#: (t_s, pose) of the vehicle right now, or None when unknown.
PoseSource = Callable[[], "tuple[float, VehiclePose] | None"]


class SimScene:
    def __init__(self, track: TargetTrack, *, start_east_m: float = 0.0,
                 start_north_m: float = 30.0, heading_rad: float = 0.0,
                 on_motion: Callable[[float], None] | None = None) -> None:
        self.track = track
        #: called with the time the target starts to move (once)
        self.on_motion = on_motion
        self.start_east_m = start_east_m
        self.start_north_m = start_north_m
        self.heading_rad = heading_rad
        self._t0: float | None = None
        self._lock = threading.Lock()
        self.hidden = False          # tests hide the target from the camera
        first = track.state_at(float(track.t_s[0]))
        self._origin = (first.east_m, first.north_m)

    def start_motion(self, t_s: float) -> None:
        with self._lock:
            if self._t0 is not None:
                return
            self._t0 = t_s
        if self.on_motion is not None:
            self.on_motion(t_s)

    @property
    def moving(self) -> bool:
        return self._t0 is not None

    def target_at(self, t_s: float) -> TargetState:
        """The true target at t_s (HPCS, eq. 5 state)."""
        t0 = self._t0
        a = self.heading_rad
        ca, sa = math.cos(a), math.sin(a)
        if t0 is None:
            st = self.track.state_at(float(self.track.t_s[0]))
            speed = 0.0
        else:
            st = self.track.state_at(float(self.track.t_s[0]) + (t_s - t0))
            speed = st.speed_m_s
        de, dn = st.east_m - self._origin[0], st.north_m - self._origin[1]
        # rotate the track by `heading_rad` (clockwise seen from above, like a heading)
        e = self.start_east_m + de * ca + dn * sa
        n = self.start_north_m - de * sa + dn * ca
        return TargetState(t_s, e, n, wrap_pi(st.heading_rad + a), speed, 0.0)

    def snapshot(self, pose_source: PoseSource, mount: CameraMount) -> SceneSnapshot | None:
        got = pose_source()
        if got is None:
            return None
        t_s, pose = got
        tgt = self.target_at(t_s)
        if self.hidden:      # the target out of sight: far below the ground's horizon
            return SceneSnapshot(t_s, pose, mount, pose.east_m + 1e6, pose.north_m + 1e6,
                                 tgt.heading_rad)
        return SceneSnapshot(t_s, pose, mount, tgt.east_m, tgt.north_m, tgt.heading_rad)


#: The synthetic camera's latency is at most this many frame periods.
LATENCY_MAX_PERIODS = 0.6


class SceneCamera:
    """A frame source rendering `scene` as seen from `pose_source()` with `mount()`.

    Like a real camera it streams: a sensor thread renders a frame every 1/fps seconds
    (absolute schedule on `clock`), or at each `trigger()` (`triggered=True`, like a
    machine-vision camera's trigger input), into a one-frame buffer; `read()` hands over the newest
    frame not handed over before, waiting up to `wait_s` for one, else a TIMEOUT NoFrame.
    Without `clock` (tests), `read()` renders on the spot. `latency_s` is the camera's
    exposure-to-delivery time (a real camera's readout and transfer, nearly constant): a
    frame rendered sooner is handed over at its exposure time plus `latency_s`, so that
    frames come at the camera's rate whatever the renderer's own time on this machine;
    a frame rendered later is handed over when done (0: always when done). The snapshot
    of the frame last
    handed over is `last_snapshot` (its mount is the one the projector must use); a frame's
    `t_s` is its exposure time (the scene's time), so its age at hand-over is the
    camera's latency.
    """

    def __init__(self, renderer, scene: SimScene, pose_source: PoseSource,
                 mount: Callable[[], CameraMount], source_id: str = "synthetic", *,
                 clock=None, fps: float = 20.0, wait_s: float | None = None,
                 triggered: bool = False, latency_s: float = 0.0) -> None:
        self.renderer = renderer
        #: at most 0.6 of a frame period: a triggered camera exposes the next frame only
        #: after this one was handed over and processed
        self.latency_s = min(max(0.0, float(latency_s)), LATENCY_MAX_PERIODS / fps)
        self.scene = scene
        self._pose_source = pose_source
        self._mount = mount
        self.source_id = source_id
        self.last_snapshot: SceneSnapshot | None = None
        self._seq = 0
        self._open = False
        self._clock = clock
        self.fps = fps
        self.wait_s = 1.5 / fps if wait_s is None else wait_s
        self._cond = threading.Condition()
        self._latest = None          # (Frame, SceneSnapshot)
        self._handed_seq = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.render_s: array = array("d")   # packed doubles: 8 B a frame
        #: triggered: expose when `trigger()` is called (a camera's trigger input) instead
        #: of on the fps schedule
        self.triggered = triggered
        self._trigger = threading.Event()
        self._t_trigger = math.nan     # the exposure time a trigger asked for

    def open(self) -> None:
        self._open = True
        if self._clock is not None and self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._sensor, name="t3p-synthetic-sensor",
                                            daemon=True)
            self._thread.start()

    def _render(self):
        from vision.types import Frame

        snap = self.scene.snapshot(self._pose_source, self._mount())
        if snap is None:
            return None
        img = self.renderer.render(snap)
        seq, self._seq = self._seq, self._seq + 1
        return Frame(snap.t_s, img, self.source_id, seq), snap

    def _sensor(self) -> None:
        import time as _time

        clock = self._clock
        period = 1.0 / self.fps
        t_next = clock.now()
        while not self._stop.is_set():
            if self.triggered:
                self._trigger.wait()
                self._trigger.clear()
                if self._stop.is_set():
                    return
            else:
                t_next += period
                delay = t_next - clock.now()
                if delay > 0:
                    if self._stop.wait(delay):
                        return
                elif delay < -period:      # fell behind: do not try to catch up
                    t_next = clock.now()
            t0 = _time.perf_counter()
            t_exposed = clock.now()
            if self.triggered and self._t_trigger <= t_exposed:
                t_exposed = self._t_trigger     # the schedule, not this thread's wake-up
            try:
                got = self._render()
            except Exception:  # noqa: BLE001 - a broken frame is a missed frame
                got = None
            if len(self.render_s) < 100_000:
                self.render_s.append(_time.perf_counter() - t0)
            if got is not None:
                # hand over at exposure + latency, on this camera's clock
                wait = t_exposed + self.latency_s - clock.now()
                if wait > 0.0 and self._stop.wait(wait):
                    return
                with self._cond:
                    self._latest = got
                    self._cond.notify_all()

    def trigger(self, t_s: float | None = None) -> None:
        """Expose a frame now (triggered mode); `t_s`: the time on the camera's clock the
        trigger was scheduled for (the hand-over is timed from it; default now)."""
        self._t_trigger = math.nan if t_s is None else t_s
        self._trigger.set()

    def read(self):
        from vision.types import NoFrame, NoFrameKind

        if not self._open:
            return NoFrame(math.nan, NoFrameKind.CLOSED, "", self.source_id)
        if self._thread is None:
            got = self._render()
            if got is None:
                return NoFrame(math.nan, NoFrameKind.LOST, "vehicle pose unknown", self.source_id)
            self.last_snapshot = got[1]
            return got[0]
        with self._cond:
            ok = self._cond.wait_for(
                lambda: self._latest is not None and self._latest[0].seq > self._handed_seq
                or not self._open, self.wait_s)
            if not ok or not self._open:
                return NoFrame(math.nan, NoFrameKind.TIMEOUT, "no new frame", self.source_id)
            frame, snap = self._latest
            self._handed_seq = frame.seq
        self.last_snapshot = snap
        return frame

    def close(self) -> None:
        self._open = False
        self._stop.set()
        self._trigger.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
