"""Soaks (issue 7): a long pure simulation and a long simulated flight through MAVSDK,
with the process's memory measured through the run.

Pure simulation (`run_sim_soak`): one planner flies `sim_hours` of simulated time against
a seeded random-manoeuvre target (`planner.scenarios.make_manoeuvres`: cruise, turns,
stops, U-turns, sprints), in the bounded-memory mode of `run_simulation`
(`keep_traces=False`: the section-4 metrics from running accumulators, no per-step
traces). After every chunk of steps the commanded outputs and the UAV state are checked
finite, the heading rate within u_max, and the memory sampled: the process's resident
set (psutil RSS, which also holds numpy's and the allocator's pages) and, with
`trace_python`, tracemalloc's traced size (Python allocations only; tracemalloc slows
the planners' loop 10-20x, measured), and always the allocator's block count
(`sys.getallocatedblocks()`, free). Growth = end - start, where start is the first
sample after `warmup_s` simulated seconds (caches filled, the planner in its steady
state) and end the sample after the last step, still inside the run (the same working
set: chunk buffers, random draws; the reading after the run returned is reported too);
`gc.collect()` runs before each sample so that garbage waiting for
the cycle collector does not count as growth.

Simulated flight (`run_flight_soak`): `run_flight` with the built-in vehicle, real
MAVSDK (its native part runs in this process, so the RSS includes it) and the synthetic
camera, against a random-manoeuvre target. RSS is sampled every `sample_every_s`
seconds from an asyncio task (no `gc.collect()` there: a collection on the loop delays
the 20 Hz control tick; only the start and end readings collect first, and time it);
start is read at the transition into TRACK (after
takeoff and acquisition), end at the transition out of tracking (FINISH), both from the
state machine's listeners, so that the summary's work after the flight is not counted. ERROR records
logged anywhere during the flight are counted. The geofence is widened to the target
track's extent so the envelope does not end the flight early (this soak is about
endurance, not the envelope).

Memory in MB = 10^6 bytes; the target is growth under `GROWTH_LIMIT_MB`.
"""

from __future__ import annotations

import asyncio
import collections
import gc
import logging
import math
import resource
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil

from planner.errors import BadInputError
from planner.models import VehicleProfile, get_profile
from planner.registry import DEFAULT_PLANNER
from planner.scenarios import make_manoeuvres, manoeuvre_legs
from planner.simulation import SimConfig, run_simulation

log = logging.getLogger(__name__)

#: Issue 7's target: memory growth over a soak under this (MB = 10^6 bytes).
GROWTH_LIMIT_MB = 10.0
_MB = 1e6
#: Pure-simulation chunk (steps): 4096 steps of 0.05 s = 204.8 s simulated, so a 2 h
#: soak is sampled 35 times; the chunk buffers are 17 x 4096 floats (560 kB).
SIM_CHUNK_STEPS = 4096
#: Pure simulation: a short run's chunks are made smaller so that it is sampled this
#: many times at least.
_MIN_SAMPLES = 20
#: Pure simulation: memory is measured from this much simulated time on (s).
SIM_WARMUP_S = 600.0
#: Flight: the target track is this much longer than the flight (s): takeoff and
#: acquisition come first, and the track holds its last state past its end.
_TRACK_MARGIN_S = 300.0
#: Flight: keep at most this many ERROR messages in the result.
_MAX_ERRORS_KEPT = 20


@dataclass(frozen=True, slots=True)
class MemorySample:
    """One memory reading: `label` (start, end, ...), wall time since the probe was made,
    simulated or mission time, RSS and tracemalloc's traced size (bytes; -1 when not
    tracing), and the number of memory blocks Python's allocator holds
    (`sys.getallocatedblocks()`: a leak indicator that costs nothing while running)."""

    label: str
    wall_s: float
    t_s: float
    rss_b: int
    traced_b: int
    blocks: int


class MemoryProbe:
    """Reads this process's RSS (and tracemalloc's traced size when `trace_python`);
    `close()` stops tracemalloc if this probe started it."""

    def __init__(self, trace_python: bool = False, collect: bool = True) -> None:
        self.proc = psutil.Process()
        self.collect = collect
        self.trace_python = trace_python
        self._started_tracing = False
        if trace_python and not tracemalloc.is_tracing():
            tracemalloc.start()
            self._started_tracing = True
        self._t0 = time.perf_counter()
        self.samples: list[MemorySample] = []

    def sample(self, label: str, t_s: float = math.nan) -> MemorySample:
        if self.collect:
            gc.collect()
        traced = tracemalloc.get_traced_memory()[0] if tracemalloc.is_tracing() else -1
        s = MemorySample(label, time.perf_counter() - self._t0, t_s,
                         int(self.proc.memory_info().rss), int(traced),
                         sys.getallocatedblocks())
        self.samples.append(s)
        return s

    def traced_peak_b(self) -> int:
        return tracemalloc.get_traced_memory()[1] if tracemalloc.is_tracing() else -1

    def reset_traced_peak(self) -> None:
        if tracemalloc.is_tracing():
            tracemalloc.reset_peak()

    def close(self) -> None:
        if self._started_tracing:
            tracemalloc.stop()
            self._started_tracing = False


def memory_summary(samples: list[MemorySample], start: MemorySample | None,
                   end: MemorySample | None, traced_peak_b: int = -1) -> dict:
    """Start, end, peak (of the samples from start to end) and growth, in MB."""
    out: dict = {"samples": len(samples), "growth_limit_mb": GROWTH_LIMIT_MB,
                 "process_max_rss_mb": _max_rss_b() / _MB}
    if start is None or end is None:
        out.update(rss_start_mb=math.nan, rss_end_mb=math.nan, rss_peak_mb=math.nan,
                   rss_growth_mb=math.nan, traced_start_mb=math.nan, traced_end_mb=math.nan,
                   traced_growth_mb=math.nan, traced_peak_mb=math.nan, blocks_start=-1,
                   blocks_growth=0)
        return out
    window = [s for s in samples if start.wall_s <= s.wall_s <= end.wall_s]
    out["rss_start_mb"] = start.rss_b / _MB
    out["rss_end_mb"] = end.rss_b / _MB
    out["rss_peak_mb"] = max(s.rss_b for s in window) / _MB
    out["rss_growth_mb"] = (end.rss_b - start.rss_b) / _MB
    out["blocks_start"] = start.blocks
    out["blocks_growth"] = end.blocks - start.blocks
    if start.traced_b >= 0 and end.traced_b >= 0:
        out["traced_start_mb"] = start.traced_b / _MB
        out["traced_end_mb"] = end.traced_b / _MB
        out["traced_growth_mb"] = (end.traced_b - start.traced_b) / _MB
        out["traced_peak_mb"] = traced_peak_b / _MB if traced_peak_b >= 0 else math.nan
    else:
        out.update(traced_start_mb=math.nan, traced_end_mb=math.nan,
                   traced_growth_mb=math.nan, traced_peak_mb=math.nan)
    out["start_at_s"] = start.t_s
    out["end_at_s"] = end.t_s
    return out


def _max_rss_b() -> int:
    """The process's peak RSS so far (Linux reports kB)."""
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(kb) * (1 if sys.platform == "darwin" else 1024)


def _series(samples: list[MemorySample]) -> list[dict]:
    return [{"label": s.label, "wall_s": round(s.wall_s, 3), "t_s": round(s.t_s, 3),
             "rss_mb": round(s.rss_b / _MB, 3), "blocks": s.blocks,
             "traced_mb": round(s.traced_b / _MB, 3) if s.traced_b >= 0 else None}
            for s in samples]


# ---------------------------------------------------------------------- pure simulation


@dataclass(frozen=True, slots=True)
class SimSoakSpec:
    planner: str = DEFAULT_PLANNER
    profile: str = "multicopter"
    sim_hours: float = 2.0
    seed: int = 0
    warmup_s: float = SIM_WARMUP_S
    trace_python: bool = True
    #: True: the traced mode (every step kept), to show what it costs
    keep_traces: bool = False
    chunk_steps: int = SIM_CHUNK_STEPS


class _ChunkCheck:
    """run_simulation's on_chunk: outputs finite, |u| <= u_max, modes, memory samples."""

    _FINITE = ("uav_east_m", "uav_north_m", "uav_heading_rad", "uav_speed_m_s",
               "heading_rate_rad_s", "speed_cmd_m_s")

    def __init__(self, profile: VehicleProfile, probe: MemoryProbe, dt_s: float,
                 warmup_s: float, progress: Callable[[float], None] | None = None) -> None:
        self.progress = progress
        self.profile = profile
        self.probe = probe
        self.dt_s = dt_s
        self.warmup_s = warmup_s
        self.steps = 0
        self.non_finite: dict[str, int] = {k: 0 for k in (*self._FINITE, "yaw_cmd_rad")}
        self.yaw_nan = 0
        self.first_non_finite_t_s = math.nan
        self.u_over = 0
        self.speed_cmd_min = math.inf
        self.speed_cmd_max = -math.inf
        self.modes: collections.Counter[str] = collections.Counter()
        self.start: MemorySample | None = None
        self.last: MemorySample | None = None

    def __call__(self, cols: dict, k_end: int) -> None:
        n = len(cols["t_s"])
        self.steps += n
        for name in self._FINITE:
            bad = ~np.isfinite(cols[name])
            nb = int(np.count_nonzero(bad))
            if nb:
                self.non_finite[name] += nb
                t_bad = float(cols["t_s"][np.flatnonzero(bad)[0]])
                if not math.isfinite(self.first_non_finite_t_s):
                    self.first_non_finite_t_s = t_bad
        # the yaw command may be NaN ("along the heading", planner.api.Command), never ±inf
        yaw = cols["yaw_cmd_rad"]
        self.yaw_nan += int(np.count_nonzero(np.isnan(yaw)))
        n_inf = int(np.count_nonzero(np.isinf(yaw)))
        if n_inf:
            self.non_finite["yaw_cmd_rad"] += n_inf
            if not math.isfinite(self.first_non_finite_t_s):
                self.first_non_finite_t_s = float(cols["t_s"][np.flatnonzero(np.isinf(yaw))[0]])
        u = np.abs(cols["heading_rate_rad_s"])
        self.u_over += int(np.count_nonzero(u > self.profile.u_max_rad_s * (1 + 1e-9)))
        sp = cols["speed_cmd_m_s"]
        sp = sp[np.isfinite(sp)]
        if len(sp):
            self.speed_cmd_min = min(self.speed_cmd_min, float(np.min(sp)))
            self.speed_cmd_max = max(self.speed_cmd_max, float(np.max(sp)))
        self.modes.update(cols["mode"])
        t_end = k_end * self.dt_s
        if self.progress is not None:
            self.progress(t_end)
        if self.start is None and t_end >= self.warmup_s:
            self.start = self.last = self.probe.sample("start", t_end)
            self.probe.reset_traced_peak()
        else:
            self.last = self.probe.sample("run", t_end)


def run_sim_soak(spec: SimSoakSpec, progress: Callable[[float], None] | None = None) -> dict:
    """One planner, `spec.sim_hours` of simulated flight; a JSON-ready dict (see the
    module docstring); `passed` says whether it met every check. `progress(fraction)` is
    told how far it got after every chunk."""
    profile = get_profile(spec.profile)
    duration_s = 3600.0 * spec.sim_hours
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise BadInputError(f"--sim-hours must be > 0, got {spec.sim_hours}")
    config = SimConfig(profile=profile, duration_s=duration_s)
    probe = MemoryProbe(trace_python=spec.trace_python)
    error = None
    result = None
    wall_t0 = time.perf_counter()
    try:
        probe.sample("before", 0.0)
        legs = manoeuvre_legs(profile, np.random.default_rng(spec.seed), duration_s)
        track = make_manoeuvres(profile, seed=spec.seed, duration_s=duration_s)
        from planner.control import CoreConfig
        planner = CoreConfig(profile, spec.planner)
        check = _ChunkCheck(profile, probe, config.dt_s, min(spec.warmup_s, 0.5 * duration_s),
                            progress=(None if progress is None else
                                      (lambda t_end: progress(t_end / duration_s))))
        # a short run is still sampled at least _MIN_SAMPLES times
        steps = int(round(duration_s / config.dt_s)) + 1
        chunk = max(1, min(spec.chunk_steps, steps // _MIN_SAMPLES))
        run_t0 = time.perf_counter()
        try:
            result = run_simulation(planner, track, config, np.random.default_rng(spec.seed),
                                    step_timer=time.perf_counter_ns,
                                    keep_traces=spec.keep_traces,
                                    chunk_steps=chunk, on_chunk=check)
        except Exception as exc:  # noqa: BLE001 - a soak reports what escaped
            log.error("soak %s: %s", spec.planner, exc, exc_info=True)
            error = f"{type(exc).__name__}: {exc}"
            result = None
        run_wall_s = time.perf_counter() - run_t0
        # end: the last reading inside the run (after its last step, with the same working
        # set as at start: chunk buffers, random draws); after: once it has returned
        end = check.last
        traced_peak = probe.traced_peak_b()
        after = probe.sample("after", check.steps * config.dt_s)
        mem = memory_summary(probe.samples, check.start, end, traced_peak)
        mem["rss_after_return_mb"] = after.rss_b / _MB
        mem["traced_after_return_mb"] = after.traced_b / _MB if after.traced_b >= 0 else math.nan
    finally:
        probe.close()
    metrics = result.metrics if result is not None else {}
    bad_metrics = sorted(k for k, v in metrics.items()
                         if isinstance(v, float) and not math.isfinite(v)
                         and k != "cross_track_rms_m")
    non_finite_total = sum(check.non_finite.values())
    kinds = collections.Counter(kind for kind, _ in legs)
    simulated_s = check.steps * config.dt_s
    checks = {
        "no_exception": error is None,
        "outputs_finite": non_finite_total == 0,
        "metrics_finite": not bad_metrics and bool(metrics),
        "heading_rate_within_u_max": check.u_over == 0,
        "ran_full_duration": result is not None and check.steps == steps,
        "rss_growth_under_limit": bool(mem["rss_growth_mb"] < GROWTH_LIMIT_MB),
    }
    if spec.trace_python:
        checks["traced_growth_under_limit"] = bool(mem["traced_growth_mb"] < GROWTH_LIMIT_MB)
    return {
        "kind": "simulation", "planner": spec.planner, "profile": spec.profile,
        "seed": spec.seed, "bounded_memory": not spec.keep_traces,
        "simulated_s": simulated_s, "steps": check.steps,
        "wall_s": time.perf_counter() - wall_t0, "run_wall_s": run_wall_s,
        "realtime_factor": simulated_s / run_wall_s if run_wall_s > 0 else math.inf,
        "tracemalloc": spec.trace_python,
        "target": {"manoeuvres": dict(kinds), "legs": len(legs),
                   "max_speed_m_s": track.max_speed_m_s},
        "memory": mem, "memory_series": _series(probe.samples),
        "metrics": metrics, "non_finite_metrics": bad_metrics,
        "non_finite_outputs": check.non_finite,
        "first_non_finite_t_s": check.first_non_finite_t_s,
        "heading_rate_over_u_max": check.u_over,
        "yaw_cmd_nan_steps": check.yaw_nan,
        "speed_cmd_range_m_s": [check.speed_cmd_min, check.speed_cmd_max],
        "planner_modes_s": {m: c * config.dt_s for m, c in sorted(check.modes.items())},
        "error": error, "checks": checks, "passed": all(checks.values()),
    }


# ---------------------------------------------------------------------- simulated flight


@dataclass
class FlightSoakSpec:
    duration_s: float = 600.0
    seed: int = 0
    planner: str | None = None           # None: the configuration's (side-vf)
    profile: str | None = None           # None: the configuration's (multicopter)
    sample_every_s: float = 10.0
    record_path: Path | None = None      # None: a temporary file, deleted afterwards
    config_overrides: dict = field(default_factory=dict)
    #: a diagnosis, not a measurement: tracemalloc on, and the allocation sites that grew
    #: most from start to end (slows the mission's Python code several-fold)
    trace_python: bool = False
    top_allocations: int = 12


class _ErrorLog(logging.Handler):
    """Counts ERROR (and worse) records while installed on the root logger."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.count = 0
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        if len(self.messages) < _MAX_ERRORS_KEPT:
            try:
                self.messages.append(f"{record.name}: {record.getMessage()}")
            except Exception:  # noqa: BLE001 - a bad format string is still an error
                self.messages.append(f"{record.name}: {record.msg!r}")


def mission_list_bytes(mission) -> dict[str, int]:
    """What the mission's per-period series hold at the end (bytes): `Traces` (one entry
    per control period, kept for the section-4 metrics) and the latency and setpoint
    interval samples, all packed arrays (`sys.getsizeof` counts their buffers)."""
    tr = mission.traces
    out = {"traces": sum(sys.getsizeof(getattr(tr, f)) for f in tr.__slots__),
           "latency_and_intervals": sum(sys.getsizeof(x) for x in (
               mission.link_stats.latency_delivered_ms, mission.link_stats.latency_exposure_ms,
               mission.link_stats.intervals_s))}
    out["periods"] = len(tr.t_s)
    return out


def flight_config(spec: FlightSoakSpec, track_extent_m: float | None = None):
    """The mission configuration of the flight soak: defaults, the spec's planner,
    profile and seed, and a geofence that holds the target track."""
    from t3p_mission.config import MissionConfig, with_overrides

    over: dict[str, dict] = {k: dict(v) for k, v in spec.config_overrides.items()}
    if spec.planner:
        over.setdefault("planner", {})["name"] = spec.planner
    if spec.profile:
        over.setdefault("vehicle", {})["profile"] = spec.profile
    over.setdefault("sim", {})["seed"] = spec.seed
    cfg = with_overrides(MissionConfig(), **over)
    if track_extent_m is not None:
        p = cfg.profile()
        # the target starts D from home; the vehicle stays within D_max of the target
        fence = track_extent_m + p.band_centre_m + 2.0 * p.d_max_m
        current = cfg.envelope().geofence_radius_m
        if fence > current:
            cfg = with_overrides(cfg, safety={"geofence_radius_m": min(1e5, math.ceil(fence))})
    return cfg


async def run_flight_soak(spec: FlightSoakSpec,
                          progress: Callable[[float], None] | None = None) -> dict:
    """A `spec.duration_s` simulated flight through MAVSDK; a JSON-ready dict.
    `progress(fraction)` is told how much of the tracked time has passed, every sample."""
    from t3p_mission.mission.flight import FlightSpec, run_flight
    from t3p_mission.mission.states import MissionState

    cfg0 = flight_config(spec)
    profile = cfg0.profile()
    track_s = spec.duration_s + _TRACK_MARGIN_S
    track = make_manoeuvres(profile, seed=spec.seed, duration_s=track_s)
    extent = float(np.max(np.hypot(track.east_m - track.east_m[0],
                                   track.north_m - track.north_m[0])))
    cfg = flight_config(spec, extent)
    legs = manoeuvre_legs(profile, np.random.default_rng(spec.seed), track_s)
    tmp = None
    rec = spec.record_path
    if rec is None:
        tmp = tempfile.TemporaryDirectory(prefix="t3p-soak-")
        rec = Path(tmp.name) / "soak.mcap"
    probe = MemoryProbe(trace_python=spec.trace_python, collect=False)
    errors = _ErrorLog()
    root = logging.getLogger()
    root.addHandler(errors)
    holder: list = []
    marks: dict[str, MemorySample] = {}
    snaps: dict[str, tracemalloc.Snapshot] = {}
    list_marks: dict[str, dict[str, int]] = {}
    gc_ms: dict[str, float] = {}
    states: list[tuple[float, str]] = []
    tracking = (MissionState.TRACK, MissionState.COAST, MissionState.LOITER)

    def mark(label: str, t_s: float) -> None:
        # on the mission's loop, inside a state change: a full collection (so that
        # garbage waiting for the cycle collector is not counted; timed, it stalls the
        # loop once) and one /proc read (about 50 µs)
        t0 = time.perf_counter()
        gc.collect()
        gc_ms[label] = 1e3 * (time.perf_counter() - t0)
        marks[label] = probe.sample(label, t_s)
        if holder:
            list_marks[label] = mission_list_bytes(holder[0])
        if spec.trace_python:
            snaps[label] = tracemalloc.take_snapshot()

    def on_transition(tr) -> None:
        states.append((time.perf_counter() - probe._t0, tr.new.value))
        if tr.new == MissionState.TRACK and "start" not in marks:
            mark("start", tr.t_s)
        elif "start" in marks and "end" not in marks and tr.new not in tracking:
            mark("end", tr.t_s)

    def on_ready(mission, vehicle) -> None:
        holder.append(mission)
        mission.sm.listeners.append(on_transition)

    async def sampler() -> None:
        while True:
            await asyncio.sleep(spec.sample_every_s)
            m = holder[0] if holder else None
            probe.sample("run", m.clock.now() if m is not None else math.nan)
            if progress is not None and "start" in marks and m is not None:
                progress((m.clock.now() - marks["start"].t_s) / spec.duration_s)

    wall_t0 = time.perf_counter()
    probe.sample("before")
    summary: dict = {}
    error = None
    side = asyncio.create_task(sampler(), name="soak-sampler")
    try:
        summary = await run_flight(FlightSpec(cfg, duration_s=spec.duration_s,
                                              record_path=rec, target_track=track,
                                              command="soak", on_ready=on_ready))
    except Exception as exc:  # noqa: BLE001 - a soak reports what escaped
        log.error("flight soak: %s", exc, exc_info=True)
        error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=5)}"
    finally:
        side.cancel()
        await asyncio.gather(side, return_exceptions=True)
        root.removeHandler(errors)
        after = probe.sample("after")
        probe.close()
    wall_s = time.perf_counter() - wall_t0
    rec_bytes = rec.stat().st_size if rec.exists() else 0
    lists = mission_list_bytes(holder[0]) if holder else {}
    if tmp is not None:
        tmp.cleanup()
    end = marks.get("end")
    if end is None and "start" in marks:
        # the flight ended without passing FINISH (an exception): the last sample
        end = after
    mem = memory_summary(probe.samples, marks.get("start"), end)
    mem["rss_after_close_mb"] = after.rss_b / _MB
    mem["mission_lists_mb"] = {k: (v / _MB if k != "periods" else v) for k, v in lists.items()}
    if "start" in list_marks and "end" in list_marks:
        a, b = list_marks["start"], list_marks["end"]
        grew = sum(b[k] - a[k] for k in ("traces", "latency_and_intervals"))
        mem["mission_lists_growth_mb"] = grew / _MB
        mem["rss_growth_besides_mission_lists_mb"] = mem["rss_growth_mb"] - grew / _MB
    m = summary.get("metrics") or {}
    mission_error = summary.get("error") if summary else None
    tracked_s = (end.t_s - marks["start"].t_s) if end is not None and "start" in marks else 0.0
    growth_sites = []
    if "start" in snaps and "end" in snaps:
        for st in snaps["end"].compare_to(snaps["start"], "lineno")[:spec.top_allocations]:
            fr = st.traceback[0]
            growth_sites.append({"site": f"{fr.filename}:{fr.lineno}",
                                 "size_diff_mb": st.size_diff / _MB, "count_diff": st.count_diff})
        snaps.clear()
    checks = {
        "no_exception": error is None,
        "mission_error_none": bool(summary) and mission_error is None,
        "no_error_logs": errors.count == 0,
        "reached_track": "start" in marks,
        "tracked_whole_duration": tracked_s >= 0.95 * spec.duration_s,
        "rss_growth_under_limit": bool(mem["rss_growth_mb"] < GROWTH_LIMIT_MB),
    }
    return {
        "kind": "flight", "planner": summary.get("planner", cfg.planner.name),
        "profile": cfg.vehicle.profile, "seed": spec.seed, "duration_s": spec.duration_s,
        "wall_s": wall_s, "tracked_s": tracked_s,
        "geofence_radius_m": cfg.envelope().geofence_radius_m,
        "target": {"manoeuvres": dict(collections.Counter(k for k, _ in legs)),
                   "extent_m": extent, "max_speed_m_s": track.max_speed_m_s},
        "memory": mem, "memory_series": _series(probe.samples),
        "states": [{"wall_s": round(w, 1), "state": s} for w, s in states],
        "in_band_frac": m.get("rd_in_band_frac", math.nan),
        "metrics": m,
        "mission": {k: summary.get(k) for k in (
            "state", "end_reason", "error", "finish_action", "final_flight_mode", "frames",
            "detections", "measurements_used", "setpoints_sent", "setpoint_rate_hz",
            "setpoint_jitter_ms", "setpoint_jitter_paced_ms", "setpoint_interval_p99_ms",
            "latency_ms_median",
            "latency_ms_p99", "latency_from_exposure_ms_median",
            "latency_from_exposure_ms_p99")} if summary else {},
        "transitions": summary.get("transitions", []),
        "recording_mb": rec_bytes / _MB,
        "error_logs": errors.count, "error_messages": errors.messages,
        "tracemalloc": spec.trace_python, "growth_sites": growth_sites,
        "gc_at_marks_ms": gc_ms,
        "error": error, "checks": checks, "passed": all(checks.values()),
    }

