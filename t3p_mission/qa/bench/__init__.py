"""Benchmarks behind `python -m t3p_mission bench`: one run measures every figure the
README quotes, and says which machine it ran on.

Each section is a function returning a JSON-ready dict; `SECTIONS` lists them in order.
Figures are wall-clock measurements on whatever else the machine is doing: run on a
quiet machine and read medians, not single runs. The machine info includes the load
average at the start and at the end of the run, so a loaded run can be told apart.

`run_all(quick=True)` runs the same sections with fewer repeats and shorter runs
(`QUICK`): every figure is still measured, less precisely; it is what the test of the
command's output uses. `summary(result)` picks the figures issue 7 asks for out of the
sections, one flat dict (the README's performance table).
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import time
from collections.abc import Callable

import numpy as np

from planner.models import FIXEDWING, get_profile
from planner.registry import planner_names
from planner.scenarios import make_scenario
from planner.simulation import SimConfig, run_simulation


def _load_avg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # not on this platform
        return None


def machine_info() -> dict:
    info = {"python": platform.python_version(), "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "load_avg_start": _load_avg()}
    try:
        import psutil
        info["memory_gb"] = round(psutil.virtual_memory().total / 1e9, 2)
        info["cpu_count_physical"] = psutil.cpu_count(logical=False)
    except (ImportError, RuntimeError, OSError):
        pass
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return info


def bench_planners(duration_s: float = 300.0, seed: int = 0) -> dict:
    """Planner step wall time (median, p99 µs) of every planner on the fixed-wing
    `random` scenario (noisy sensor with dropouts, re-planning), through the control
    core, and the real-time factor of the whole closed loop on one core (with the step
    timer's own cost)."""
    from t3p_mission.simrun import Case, simulate_case
    out = {}
    for name in planner_names():
        r, _track, wall = simulate_case(Case(name, FIXEDWING.name, scenario="random",
                                             seed=seed, duration_s=duration_s))
        out[name] = {"step_us_median": r.metrics["planner_step_us_median"],
                     "step_us_p99": r.metrics["planner_step_us_p99"],
                     "sim_realtime_factor": duration_s / wall, "steps": len(r.traces["t_s"])}
    return out


def bench_simulation(repeats: int = 3, duration_s: float = 600.0,
                     planner: str | None = None) -> dict:
    """Pure-simulation speed through the control core that flies: simulated seconds per
    wall second for one 600 s run of each profile on the `random` scenario (the median
    of `repeats`), one process, no step timer; `planner` defaults to `fly`'s."""
    from t3p_mission.config import PlannerSection
    name = planner or PlannerSection().name
    out: dict = {"planner": name}
    for prof_name in ("fixedwing", "multicopter"):
        prof = get_profile(prof_name)
        track = make_scenario("random", prof, seed=1, duration_s=duration_s)
        factors = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            run_simulation(name, track, SimConfig(prof, duration_s=duration_s),
                           np.random.default_rng(1))
            factors.append(duration_s / (time.perf_counter() - t0))
        out[prof_name] = {"realtime_factor_median": statistics.median(factors),
                          "realtime_factor_min": min(factors)}
    return out


def bench_vision(n_frames: int = 60, min_time_s: float = 0.5) -> dict:
    """Detection + projection frames per second of each detector at 640x480 and
    1280x720, one OpenCV thread (t3p_mission.qa.bench.vision)."""
    from t3p_mission.qa.bench.vision import run_vision_bench
    return run_vision_bench(n_frames=n_frames, min_time_s=min_time_s)


def bench_link(duration_s: float = 3.0) -> dict:
    """Setpoint latency (app call to vehicle receipt), rate and jitter at 20 and 50 Hz,
    and the link's CPU, through real MAVSDK to the simulated vehicle (t3p_mission.qa.bench.link)."""
    from t3p_mission.qa.bench.link import run_link_bench
    return run_link_bench(duration_s)


def bench_recording(periods: int = 3000) -> dict:
    """CPU cost of recording one control period (all channels) and its share of one core
    at 50 Hz, file size per period, reader speed (t3p_mission.qa.bench.recording)."""
    from t3p_mission.qa.bench.recording import run_recording_bench
    return run_recording_bench(periods)


def bench_mission(duration_s: float = 20.0) -> dict:
    """Frame-to-setpoint latency (median, p99 ms) and setpoint rate and jitter in a 20 s
    simulated flight through MAVSDK with the synthetic camera (t3p_mission.qa.bench.mission)."""
    from t3p_mission.qa.bench.mission import run_mission_bench
    return run_mission_bench(duration_s)


SECTIONS: dict[str, Callable[[], dict]] = {
    "planners": bench_planners,
    "simulation": bench_simulation,
    "vision": bench_vision,
    "link": bench_link,
    "recording": bench_recording,
    "mission": bench_mission,
}


#: `--quick`: the same sections and figures with fewer repeats and shorter runs, about
#: 25 s in all on one free core instead of about 1.5 minutes. Figures are noisier (the
#: planner step time over 30 s of flight has a less stable p99; the mission's latency
#: over 4 s of tracking has fewer than 150 samples).
QUICK: dict[str, dict] = {
    "planners": {"duration_s": 30.0},
    "simulation": {"repeats": 1, "duration_s": 60.0},
    "vision": {"n_frames": 10, "min_time_s": 0.1},
    "link": {"duration_s": 1.0},
    "recording": {"periods": 300},
    "mission": {"duration_s": 4.0},
}


def run_all(only: list[str] | None = None, progress: Callable[[str], None] | None = None,
            quick: bool = False) -> dict:
    result: dict = {"machine": machine_info(), "quick": quick}
    t_all = time.perf_counter()
    for name, fn in SECTIONS.items():
        if only and name not in only:
            continue
        if progress:
            progress(name)
        t0 = time.perf_counter()
        result[name] = fn(**(QUICK[name] if quick else {}))
        result[name]["bench_wall_s"] = time.perf_counter() - t0
    result["machine"]["load_avg_end"] = _load_avg()
    result["bench_wall_s"] = time.perf_counter() - t_all
    result["summary"] = summary(result)
    return result


def _get(d: dict, *path: str) -> float | None:
    for key in path:
        if not isinstance(d, dict) or key not in d:
            return None
        d = d[key]
    return d if isinstance(d, (int, float)) else None


#: The figures issue 7 asks for, as (summary key, path in the result). The planner step
#: times are added per planner by `summary`.
SUMMARY_FIGURES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("sim_realtime_factor_fixedwing", ("simulation", "fixedwing", "realtime_factor_median")),
    ("sim_realtime_factor_multicopter", ("simulation", "multicopter", "realtime_factor_median")),
    ("aruco_detect_project_fps_640x480", ("vision", "sizes", "640x480", "aruco", "fps")),
    ("aruco_detect_project_fps_1280x720", ("vision", "sizes", "1280x720", "aruco", "fps")),
    ("blob_detect_project_fps_640x480", ("vision", "sizes", "640x480", "blob", "fps")),
    ("dcf_detect_project_fps_640x480", ("vision", "sizes", "640x480", "dcf", "fps")),
    ("dcf_detect_project_fps_1280x720", ("vision", "sizes", "1280x720", "dcf", "fps")),
    ("mil_detect_project_fps_640x480", ("vision", "sizes", "640x480", "mil", "fps")),
    ("dcf_detect_project_fps_640x480", ("vision", "sizes", "640x480", "dcf", "fps")),
    ("projection_us", ("vision", "sizes", "640x480", "projection_us")),
    ("frame_to_setpoint_latency_ms_median", ("mission", "latency_ms_median")),
    ("frame_to_setpoint_latency_ms_p99", ("mission", "latency_ms_p99")),
    ("mission_setpoint_rate_hz", ("mission", "setpoint_rate_hz")),
    ("mission_setpoint_jitter_ms", ("mission", "setpoint_jitter_ms")),
    ("mission_setpoint_jitter_paced_ms", ("mission", "setpoint_jitter_paced_ms")),
    ("link_setpoint_latency_ms_median", ("link", "link_setpoint_latency_ms_median")),
    ("link_50hz_rate_hz", ("link", "link_50hz_rate_hz")),
    ("link_50hz_jitter_ms_std", ("link", "link_50hz_jitter_ms_std")),
    ("recording_core_fraction_at_50hz", ("recording", "core_fraction_at_50hz")),
)


def summary(result: dict) -> dict:
    """The headline figures of the sections that ran, one flat dict, units in the keys
    (a figure of a section that did not run is left out)."""
    out: dict = {}
    for name, r in (result.get("planners") or {}).items():
        if isinstance(r, dict):
            out[f"planner_{name}_step_us_median"] = r.get("step_us_median")
            out[f"planner_{name}_step_us_p99"] = r.get("step_us_p99")
    for key, path in SUMMARY_FIGURES:
        v = _get(result, *path)
        if v is not None:
            out[key] = v
    return out


#: The README's performance table: (figure, how to show it from the summary, goal).
TABLE: tuple[tuple[str, Callable[[dict], str | None], str], ...] = (
    ("pure simulation, 600 s fixed wing, one core (median of runs)",
     lambda s: _x(s, "sim_realtime_factor_fixedwing"), ">= 1000x"),
    ("pure simulation, 600 s multicopter",
     lambda s: _x(s, "sim_realtime_factor_multicopter"), ""),
    ("fly: frame hand-over to its setpoint, median / p99",
     lambda s: _pair(s, "frame_to_setpoint_latency_ms_median",
                     "frame_to_setpoint_latency_ms_p99", "ms"), "p99 < 10 ms"),
    ("fly: setpoint rate, jitter (std of the interval) over the flight",
     lambda s: _rate(s, "mission_setpoint_rate_hz", "mission_setpoint_jitter_ms"), ""),
    ("fly: jitter from frame to frame while tracking",
     lambda s: _one(s, "mission_setpoint_jitter_paced_ms", "ms"), "< 2 ms"),
    ("detection + projection 640x480, ArUco / dcf tracker",
     lambda s: _pair(s, "aruco_detect_project_fps_640x480", "dcf_detect_project_fps_640x480",
                     "fps"), ">= 30 fps"),
    ("projection of one detection", lambda s: _one(s, "projection_us", "µs"), ""),
    ("link: setpoint latency, app call to vehicle (median)",
     lambda s: _one(s, "link_setpoint_latency_ms_median", "ms"), ""),
    ("link: 50 Hz setpoints, rate and jitter",
     lambda s: _rate(s, "link_50hz_rate_hz", "link_50hz_jitter_ms_std"), ""),
    ("recording a control period, share of a core at 50 Hz",
     lambda s: None if s.get("recording_core_fraction_at_50hz") is None
     else f"{100 * s['recording_core_fraction_at_50hz']:.1f} %", "< 5 %"),
)


def _num(v: object) -> float | None:
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def _x(s: dict, key: str) -> str | None:
    v = _num(s.get(key))
    return None if v is None else f"{v:.0f}x real time"


def _one(s: dict, key: str, unit: str) -> str | None:
    v = _num(s.get(key))
    return None if v is None else f"{v:.3g} {unit}"


def _pair(s: dict, a: str, b: str, unit: str) -> str | None:
    va, vb = _num(s.get(a)), _num(s.get(b))
    if va is None and vb is None:
        return None
    f = (lambda v: "-" if v is None else f"{v:.3g}")
    return f"{f(va)} / {f(vb)} {unit}"


def _rate(s: dict, rate: str, jitter: str) -> str | None:
    r, j = _num(s.get(rate)), _num(s.get(jitter))
    if r is None:
        return None
    return f"{r:.2f} Hz, {'-' if j is None else f'{j:.2f} ms'}"


def format_text(result: dict) -> str:
    """The result for people: the machine and its load, then the README's table of the
    figures of the sections that ran (every raw figure is in --json)."""
    lines: list[str] = []
    m = result.get("machine", {})
    lines.append(f"machine: {m.get('cpu_model', m.get('processor'))}, {m.get('cpu_count')} "
                 f"logical cores, {m.get('memory_gb', '?')} GB, Python {m.get('python')}")
    lines.append(f"load average (1, 5, 15 min): start {m.get('load_avg_start')}, "
                 f"end {m.get('load_avg_end')}" + ("; --quick run" if result.get("quick") else ""))
    s = result.get("summary", {})
    rows = [(label, fn(s), goal) for label, fn, goal in TABLE]
    rows = [r for r in rows if r[1] is not None]
    planners = sorted(k[len("planner_"):-len("_step_us_median")] for k in s
                      if k.startswith("planner_") and k.endswith("_step_us_median"))
    rows = [(f"planner step {name}, median / p99 (fixed wing random)",
             _pair(s, f"planner_{name}_step_us_median", f"planner_{name}_step_us_p99", "µs"),
             "< 20 µs median" if i == 0 else "") for i, name in enumerate(planners)] + rows
    if not rows:
        lines.append("(no figures: no section ran)")
        return "\n".join(lines)
    w1 = max(len(r[0]) for r in rows)
    w2 = max(len(r[1]) for r in rows)
    lines.append(f"{'figure':<{w1}}  {'measured':<{w2}}  goal")
    for label, val, goal in rows:
        lines.append(f"{label:<{w1}}  {val:<{w2}}  {goal}".rstrip())
    lines.append(f"(all figures: --json; {result.get('bench_wall_s', 0):.0f} s)")
    return "\n".join(lines)
