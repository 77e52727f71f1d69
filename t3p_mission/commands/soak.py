"""`soak`: the endurance runs of issue 7, with memory measured through each.

- a pure simulation of --sim-hours simulated hours (default 2) against a seeded random-
  manoeuvre target, for each --planner (default: side-vf and ctppa; `all` for every
  planner), in the bounded-memory mode (no per-step traces);
- a simulated flight of --flight-minutes (default 10) through the real MAVSDK with the
  built-in vehicle and the synthetic camera (the first --planner, or the configuration's).

Memory: RSS (psutil) and, in the simulation, tracemalloc's traced size; start after a
warm-up (simulation) or in TRACK (flight), end at the end; the target is growth under
10 MB. --sim-hours 0 or --flight-minutes 0 skips that soak. Exit status 0 when every
check passed, 1 otherwise. See `t3p_mission.qa.soak`.
"""

from __future__ import annotations

import argparse
import asyncio
import math
from pathlib import Path

from planner.models import PROFILES
from planner.registry import DEFAULT_PLANNER, planner_names
from t3p_mission.errors import BadInputError
from t3p_mission.jsonout import print_json

NAME = "soak"
HELP = ("endurance: a long pure simulation (default 2 h simulated) and a long simulated "
        "flight through MAVSDK (default 10 min), with memory growth measured")

#: Planners of the simulation soak when none is given: the default and the paper's.
DEFAULT_PLANNERS = (DEFAULT_PLANNER, "ctppa")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sim-hours", type=float, default=2.0, metavar="H",
                   help="simulated hours of the pure-simulation soak (default 2; 0: skip)")
    p.add_argument("--flight-minutes", type=float, default=10.0, metavar="M",
                   help="minutes of the simulated flight through MAVSDK (default 10; 0: skip)")
    p.add_argument("--planner", action="append", metavar="NAME",
                   choices=(*planner_names(), "all"),
                   help="planner (repeatable; `all`: every planner); default: "
                        f"{' and '.join(DEFAULT_PLANNERS)} in the simulation, the "
                        "configuration's (side-vf) in the flight, else the first given")
    p.add_argument("--profile", choices=sorted(PROFILES), default="multicopter",
                   help="airframe (default multicopter)")
    p.add_argument("--seed", type=int, default=0, help="target manoeuvres and noise seed")
    p.add_argument("--traced", action="store_true",
                   help="simulation: keep every step's trace (the normal mode), to show its cost")
    p.add_argument("--no-tracemalloc", action="store_true",
                   help="simulation: RSS and allocated blocks only (tracemalloc slows the "
                        "loop 10-20x)")
    p.add_argument("--record", metavar="PATH",
                   help="flight: keep the recording here (default: a temporary file)")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")


def _planners(args: argparse.Namespace) -> list[str]:
    if not args.planner:
        return list(DEFAULT_PLANNERS)
    if "all" in args.planner:
        return list(planner_names())
    return list(dict.fromkeys(args.planner))


def _check(args: argparse.Namespace) -> None:
    for name in ("sim_hours", "flight_minutes"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v >= 0):
            raise BadInputError(f"--{name.replace('_', '-')} must be >= 0, got {v}")
    if args.sim_hours == 0 and args.flight_minutes == 0:
        raise BadInputError("nothing to do: --sim-hours and --flight-minutes are both 0")
    if args.seed < 0:
        raise BadInputError(f"--seed must be >= 0, got {args.seed}")


def _f(v, spec: str = ".2f") -> str:
    return format(v, spec) if isinstance(v, (int, float)) and math.isfinite(v) else "-"


def _failed(r: dict) -> str:
    return ", ".join(k for k, v in r["checks"].items() if not v) or "all passed"


def _sim_lines(r: dict) -> list[str]:
    mem, m = r["memory"], r["metrics"]
    return [
        f"simulation soak: {r['planner']} ({r['profile']}), {r['simulated_s'] / 3600:.2f} h "
        f"simulated in {r['run_wall_s']:.1f} s ({r['realtime_factor']:.0f}x real time), "
        f"{'bounded memory' if r['bounded_memory'] else 'traced'}: "
        f"{'PASSED' if r['passed'] else 'FAILED'}",
        f"  target           {r['target']['legs']} manoeuvres {r['target']['manoeuvres']}",
        f"  RSS              start {_f(mem['rss_start_mb'])} MB, end {_f(mem['rss_end_mb'])} MB, "
        f"peak {_f(mem['rss_peak_mb'])} MB, growth {_f(mem['rss_growth_mb'], '+.2f')} MB "
        f"(limit {mem['growth_limit_mb']:g})",
        f"  tracemalloc      start {_f(mem['traced_start_mb'])} MB, end "
        f"{_f(mem['traced_end_mb'])} MB, peak {_f(mem['traced_peak_mb'])} MB, growth "
        f"{_f(mem['traced_growth_mb'], '+.3f')} MB",
        f"  in band          {_f(100 * m.get('rd_in_band_frac', math.nan), '.1f')} % "
        f"(range {_f(m.get('rd_min_m', math.nan), '.1f')} .. "
        f"{_f(m.get('rd_max_m', math.nan), '.1f')} m), circles {m.get('circles', '-')}, "
        f"transfers {m.get('transfers', '-')}",
        f"  checks           {_failed(r)}" + (f"; error {r['error']}" if r["error"] else ""),
    ]


def _flight_lines(r: dict) -> list[str]:
    mem, ms = r["memory"], r["mission"]
    return [
        f"flight soak: {r['planner']} ({r['profile']}), {r['tracked_s']:.0f} s tracked, "
        f"{r['wall_s']:.0f} s wall: {'PASSED' if r['passed'] else 'FAILED'}",
        f"  RSS              start (TRACK) {_f(mem['rss_start_mb'])} MB, end "
        f"{_f(mem['rss_end_mb'])} MB, peak {_f(mem['rss_peak_mb'])} MB, growth "
        f"{_f(mem['rss_growth_mb'], '+.2f')} MB (limit {mem['growth_limit_mb']:g}); "
        f"mission lists {mem.get('mission_lists_mb', {})}",
        f"  in band          {_f(100 * r['in_band_frac'], '.1f')} %; setpoints "
        f"{_f(ms.get('setpoint_rate_hz'))} Hz; latency median "
        f"{_f(ms.get('latency_ms_median'), '.1f')} "
        f"ms, p99 {_f(ms.get('latency_ms_p99'), '.1f')} ms",
        f"  end              {ms.get('end_reason', '-')} (vehicle in "
        f"{ms.get('final_flight_mode', '-')}); error {ms.get('error')}; ERROR logs "
        f"{r['error_logs']}",
        f"  checks           {_failed(r)}",
    ]


def run(args: argparse.Namespace) -> int:
    from t3p_mission.qa.soak import FlightSoakSpec, SimSoakSpec, run_flight_soak, run_sim_soak

    _check(args)
    planners = _planners(args)
    sims: list[dict] = []
    flight: dict | None = None
    from t3p_mission.progress import ProgressBar
    if args.sim_hours > 0:
        for name in planners:
            bar = ProgressBar(f"soak {name}", 1000, enabled=not args.quiet)
            r = run_sim_soak(SimSoakSpec(planner=name, profile=args.profile,
                                         sim_hours=args.sim_hours, seed=args.seed,
                                         trace_python=not args.no_tracemalloc,
                                         keep_traces=args.traced),
                             progress=lambda f, b=bar: b.update(round(1000 * f)))
            bar.close()
            sims.append(r)
            if not args.json:
                for line in _sim_lines(r):
                    print(line, flush=True)
    if args.flight_minutes > 0:
        spec = FlightSoakSpec(duration_s=60.0 * args.flight_minutes, seed=args.seed,
                              planner=args.planner[0] if args.planner and "all" not in args.planner
                              else None, profile=args.profile,
                              record_path=Path(args.record) if args.record else None)
        bar = ProgressBar("soak flight", 1000, enabled=not args.quiet)
        flight = asyncio.run(run_flight_soak(spec, progress=lambda f: bar.update(round(1000 * f))))
        bar.close()
        if not args.json:
            for line in _flight_lines(flight):
                print(line, flush=True)
    passed = all(r["passed"] for r in sims) and (flight is None or flight["passed"])
    if args.json:
        print_json({"simulation": sims, "flight": flight, "passed": passed})
    return 0 if passed else 1
