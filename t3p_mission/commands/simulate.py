"""`simulate`: one pure simulation, prints the metrics of DESIGN.md section 4."""

from __future__ import annotations

import argparse
import math

from planner.models import PROFILES
from planner.registry import DEFAULT_PLANNER, planner_names
from planner.scenarios import ALL_SCENARIOS
from t3p_mission.jsonout import print_json
from t3p_mission.outputs import prepare, wrote
from t3p_mission.simrun import Case, check_sim_duration, run_case

NAME = "simulate"
HELP = ("one pure simulation (simulated clock, as fast as the CPU goes) of a planner "
        "against a named scenario or a recorded target track; prints the metrics")


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scenario", choices=ALL_SCENARIOS, metavar="NAME",
                     help=f"named target motion: {', '.join(ALL_SCENARIOS)}")
    src.add_argument("--target-track", metavar="FILE",
                     help="recorded target track: CSV with header t_s,east_m,north_m, or GPX")
    p.add_argument("--planner", choices=planner_names(),
                   help=f"planner (default, as fly: {DEFAULT_PLANNER}, which keeps the viewing "
                        f"side --side; ctppa is the paper's)")
    p.add_argument("--side", default="auto", metavar="SIDE",
                   help="viewing side, for a planner that keeps one (side-vf): auto (default: "
                        "the side where the UAV first reaches the band), a compass point or "
                        "azimuth with an optional half-width (sw, 225±30), left, right, behind, "
                        "ahead, course:DEG (from the target's course), around (orbit it)")
    p.add_argument("--profile", default="multicopter", choices=sorted(PROFILES),
                   help="vehicle profile (default: multicopter, as fly; fixedwing is the "
                        "paper's regime, a 200-600 m band)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="simulated seconds (default: 600 fixed wing, 300 multicopter; "
                        "a recorded track runs to its end)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--report", metavar="FILE.html",
                   help="also write a self-contained HTML flight report of the run")
    p.add_argument("--record", metavar="FILE.mcap",
                   help="also write the run as a recording, in a flight's format: "
                        "`replay FILE.mcap` reproduces every setpoint")


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def run(args: argparse.Namespace) -> int:
    from planner.registry import side_params
    if args.planner is None:
        args.planner = DEFAULT_PLANNER
    side_params(args.planner, args.side)        # BadInputError (exit 2) with the reason
    check_sim_duration(args.duration)
    case = Case(planner=args.planner, profile=args.profile, scenario=args.scenario,
                track_path=args.target_track, seed=args.seed, duration_s=args.duration,
                side=args.side)
    quiet = getattr(args, "quiet", False)
    if args.record:
        prepare(args.record, "simulate --record", quiet=quiet)
    if args.report:
        prepare(args.report, "simulate --report", quiet=quiet)
    out = run_case(case, record=args.record)
    if args.record:
        out["recording"] = str(args.record)
        wrote(args.record, "the run, replayable", quiet=quiet)
    if args.report:
        from t3p_mission.report import report_for_case
        report_for_case(case, args.report)
        wrote(args.report, "HTML report", quiet=quiet)
    if args.json:
        print_json(out)
    else:
        width = max(len(k) for k in out)
        for k, v in out.items():
            print(f"{k:<{width}}  {_fmt(v)}")
    return 0
