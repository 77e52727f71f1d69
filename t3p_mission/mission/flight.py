"""A whole flight wired up: vehicle (built-in or real), link, camera, detector,
control core, recording, signals; used by `fly`, the tests and the mission bench.

`run_flight(FlightSpec(...))` returns the mission's summary (with the recording path).
With no `connect_url` it starts the simulated PX4-like vehicle in this process on a free
loopback UDP port and flies it through the real MAVSDK; with `camera_spec="synthetic"`
the camera renders the simulated target (`SimScene`) from the true vehicle pose (the
built-in vehicle) or from the vehicle's own telemetry (any other vehicle).
"""

from __future__ import annotations

import asyncio
import datetime as _dt
import logging
import math
import os
import signal
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from planner.errors import BadInputError
from planner.scenarios import TargetTrack, make_scenario
from t3p_mission.clock import WallClock
from t3p_mission.config import MissionConfig
from planner.control import ControlCore
from t3p_mission.mission.camera import pose_of
from t3p_mission.mission.runner import Mission, Status
from t3p_mission.mission.scene import SceneCamera, SimScene
from vision.camera import CameraMount, Intrinsics
from vision.pose import VehiclePose

log = logging.getLogger(__name__)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def default_record_path(folder: str | Path) -> Path:
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    base = Path(folder) / f"fly-{stamp}.mcap"
    p, k = base, 1
    while p.exists():
        p = base.with_name(f"fly-{stamp}-{k}.mcap")
        k += 1
    return p


@dataclass
class FlightSpec:
    config: MissionConfig
    duration_s: float = 120.0
    connect_url: str | None = None          # None: the built-in simulated vehicle
    #: the vehicle's MAVLink system id (the built-in vehicle is started with it)
    system_id: int = 1
    record_path: Path | None = None         # None: a timestamped file in the config's folder
    target_track: TargetTrack | None = None  # else the config's scenario
    command: str = "fly"
    handle_signals: bool = False
    on_status: Callable[[Status], None] | None = None
    #: told each phase of the start (connecting, health, preflight table, arming, ...)
    on_phase: Callable[[str], None] | None = None
    #: called with (mission, vehicle or None) once everything is built (tests inject
    #: faults through it); with `vehicle_thread`, the second argument is the
    #: `VehicleThread` (its `.vehicle` is the SimVehicle, `.call(fn, *args)` runs a
    #: fault injection on the vehicle's own loop)
    on_ready: Callable[[Mission, Any], None] | None = None
    vehicle_overrides: dict = field(default_factory=dict)
    #: run the built-in vehicle in a thread with its own event loop (as a real vehicle
    #: is a machine of its own: it keeps flying while the app's loop is blocked)
    vehicle_thread: bool = False


def intrinsics_of(cfg: MissionConfig) -> Intrinsics:
    c = cfg.camera
    if c.fx_px > 0:
        fy = c.fy_px if c.fy_px > 0 else c.fx_px
        cx = c.cx_px if c.cx_px > 0 else 0.5 * (c.width_px - 1)
        cy = c.cy_px if c.cy_px > 0 else 0.5 * (c.height_px - 1)
        return Intrinsics(c.width_px, c.height_px, c.fx_px, fy, cx, cy, tuple(c.dist))
    base = Intrinsics.from_hfov(c.width_px, c.height_px, c.hfov_deg, tuple(c.dist))
    return base


def scene_track(cfg: MissionConfig, override: TargetTrack | None) -> TargetTrack:
    if override is not None:
        return override
    if cfg.sim.target_track:
        from t3p_mission import tracks
        return tracks.load_track(Path(cfg.sim.target_track))
    # long enough for any flight: the track holds its last state at the end
    return make_scenario(cfg.sim.scenario, cfg.profile(), seed=cfg.sim.seed, duration_s=3600.0)


def make_observer(cfg: MissionConfig, intr: Intrinsics):
    from vision.detectors import ArucoDetector, make_detector
    from vision.observer import TargetObserver
    from vision.projection import Projector

    d = cfg.detector
    acquire = None
    if d.name == "dcf" and d.acquire != "none":
        acquire = (ArucoDetector(d.dictionary, d.marker_id) if d.acquire == "aruco"
                   else make_detector(d.acquire))
    det = (ArucoDetector(d.dictionary, d.marker_id) if d.name == "aruco"
           else make_detector(d.name, acquire=acquire))
    return TargetObserver(det, Projector(intr))


async def run_flight(spec: FlightSpec) -> dict:
    from t3p_mission import __version__
    from t3p_mission.link.mavsdk_link import MavsdkLink
    from t3p_mission.recording import Recorder
    from t3p_mission.recording.foxglove import sector_of_side

    cfg = spec.config
    profile = cfg.profile()
    clock = WallClock()
    vehicle = None
    vthread = None
    vthread_started = False
    url = spec.connect_url
    if url is None:
        from t3p_mission.simvehicle import SimVehicle, VehicleConfig
        port = free_udp_port()
        vcfg = VehicleConfig(port=port, profile=profile, heartbeat_hz=cfg.sim.heartbeat_hz,
                             takeoff_alt_m=profile.altitude_m,
                             gimbal=bool(cfg.camera.mount.gimbal),
                             gimbal_tilt_deg=cfg.camera.mount.tilt_deg,
                             fixedwing_offboard="px4", system_id=spec.system_id)
        if spec.vehicle_overrides:
            vcfg = replace(vcfg, **spec.vehicle_overrides)
        if spec.vehicle_thread:
            from t3p_mission.simvehicle.runner import VehicleThread
            vthread = VehicleThread(vcfg)
            # one time base with the mission: the camera's frame times are the vehicle's
            vthread.vehicle = SimVehicle(vcfg, clock=clock)
            vehicle = vthread.vehicle
        else:
            vehicle = SimVehicle(vcfg, clock=clock)
        url = f"udpin://127.0.0.1:{port}"
    link = MavsdkLink(clock=clock, watchdog_s=cfg.timeouts.watchdog_s,
                      link_loss_s=cfg.timeouts.link_loss_s)
    core_config = cfg.core_config()
    core = ControlCore(core_config)
    rec_path = Path(spec.record_path) if spec.record_path else default_record_path(cfg.recording.folder)
    recorder = Recorder(rec_path, metadata={"app": "t3p", "version": __version__,
                                            "command": spec.command},
                        frame_rate_hz=cfg.recording.frame_rate_hz,
                        frame_max_width_px=cfg.recording.frame_max_width_px,
                        jpeg_quality=cfg.recording.frame_jpeg_quality,
                        sector=sector_of_side(cfg.planner.name, cfg.planner.side),
                        # log_time in Unix time: the wall clock at the mission clock's 0
                        clock_epoch_unix_s=time.time() - clock.now())
    camera = scene = truth = None
    holder: list[Mission] = []
    intr = intrinsics_of(cfg)
    try:
        recorder.record_config(cfg.to_dict())
        recorder.record_control_settings(core_config.to_dict())
        if cfg.camera.spec == "synthetic":
            from vision.synthetic import Occlusion, SyntheticRenderer
            track = scene_track(cfg, spec.target_track)
            scene = SimScene(track, start_east_m=cfg.sim.target_east_m,
                             start_north_m=(cfg.sim.target_north_m
                                            if cfg.sim.target_north_m is not None
                                            else profile.band_centre_m),
                             heading_rad=math.radians(cfg.sim.target_heading_deg),
                             on_motion=lambda t0: setattr(renderer, "occlusion_origin_s", t0))
            marker = cfg.sim.marker_size_m if profile.can_hover else max(
                cfg.sim.marker_size_m, profile.d_max_m / 10.0)
            renderer = SyntheticRenderer(intr, np.random.default_rng(cfg.sim.seed),
                                         marker_id=cfg.detector.marker_id,
                                         dictionary=cfg.detector.dictionary,
                                         marker_size_m=marker, noise_std=cfg.sim.noise_std,
                                         occlusions=(Occlusion(cfg.sim.occlusion_start_s,
                                                               cfg.sim.occlusion_s),)
                                         if cfg.sim.occlusion_s > 0 else ())
            # sim.occlusion_start_s counts from the start of the target's motion
            renderer.occlusion_origin_s = math.inf
            if vehicle is not None:
                v = vehicle

                def pose_source():
                    vt = v.true_state()
                    return vt.t_s, VehiclePose(vt.east_m, vt.north_m, vt.up_m, vt.roll_rad,
                                               vt.pitch_rad, vt.yaw_rad)

                def render_mount():
                    # the camera is where the gimbal truly points (or fixed, without one)
                    g = v.true_gimbal()
                    if g is None:
                        return holder[0].mount
                    m = cfg.camera.mount
                    return CameraMount(g.yaw_rad, g.pitch_rad, math.radians(m.roll_deg),
                                       tuple(m.offset_frd_m), True)

                def truth(t_s: float):
                    vt = v.true_state()
                    return vt.uav, scene.target_at(vt.t_s)

                vehicle.target_motion = scene.target_at
            else:
                def pose_source():
                    tel = link.latest()
                    uav = tel.uav_state() if tel is not None else None
                    pose = pose_of(uav)
                    return None if pose is None else (uav.t_s, pose)

                def render_mount():
                    return holder[0].mount
            camera = SceneCamera(renderer, scene, pose_source, render_mount,
                                 clock=clock, fps=cfg.camera.fps,
                                 triggered=abs(cfg.camera.fps * cfg.dt_s - 1.0) < 1e-6,
                                 latency_s=cfg.camera.synthetic_latency_s)
            camera.open()
        else:
            from vision.sources import open_source
            camera = open_source(cfg.camera.spec, clock=clock)
        mission = Mission(cfg, link, clock, core, camera=camera,
                          observer=make_observer(cfg, intr), recorder=recorder, scene=scene,
                          truth=truth, duration_s=spec.duration_s, connect_url=url,
                          system_id=spec.system_id,
                          on_status=spec.on_status, on_phase=spec.on_phase)
        holder.append(mission)
        if vthread is not None:
            await asyncio.to_thread(vthread.start)
            vthread_started = True
        elif vehicle is not None:
            await vehicle.__aenter__()
        if spec.on_ready is not None:
            spec.on_ready(mission, vthread if vthread is not None else vehicle)
        loop = asyncio.get_running_loop()
        installed = []
        interrupted: list[str] = []
        if spec.handle_signals:
            count = [0]

            def on_signal(signame: str) -> None:
                count[0] += 1
                if count[0] == 1:
                    interrupted.append(signame)
                    mission.request_stop(f"interrupted ({signame})")
                else:
                    # at once: the vehicle holds by its offboard-loss failsafe (MAVSDK dies
                    # with the process, so setpoints stop) if the first stop did not land yet
                    log.error("second %s: exiting now", signame)
                    recorder.close()
                    os._exit(130)

            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, on_signal, sig.name)
                installed.append(sig)
        try:
            summary = await mission.run()
        finally:
            for sig in installed:
                loop.remove_signal_handler(sig)
    finally:
        try:
            await link.close()
        finally:
            recorder.close()
            if camera is not None:
                try:
                    camera.close()
                except Exception:  # noqa: BLE001
                    log.warning("camera close failed", exc_info=True)
            if vthread_started:
                await asyncio.to_thread(vthread.stop)
            elif vehicle is not None:
                await vehicle.close()
    if summary.get("connected") is False:
        # no vehicle was ever found: the file holds only the configuration; leave none
        # behind (replay and report would refuse it)
        try:
            rec_path.unlink()
        except OSError as exc:
            log.warning("could not remove the empty recording %s: %s", rec_path, exc)
        summary["recording"] = None
    else:
        summary["recording"] = str(rec_path)
    summary["connect_url"] = url
    #: the signal the user stopped the flight with (SIGINT, SIGTERM), or None
    summary["interrupted"] = interrupted[0] if interrupted else None
    summary["camera"] = cfg.camera.spec
    summary["scenario"] = (spec.target_track.name if spec.target_track is not None
                           else (cfg.sim.target_track or cfg.sim.scenario))
    return summary


def check_duration(duration_s: float) -> float:
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise BadInputError(f"--duration must be > 0 s, got {duration_s}")
    return duration_s
