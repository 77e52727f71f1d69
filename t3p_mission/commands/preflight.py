"""`preflight --connect URL`: read the autopilot's safety parameters and judge them.

Connects to the vehicle (MAVSDK, as `fly` does), reads the PX4 parameters that decide what
it does when t3p's link, the pilot's RC or t3p's envelope fail (t3p_mission.mission.
preflight), prints one line a parameter - its value, what it means, ok / warning /
refused and why - and exits 0, or 2 with one line naming a refused parameter. A refused
value is flown anyway only when accepted by name (`--accept NAME`; the configuration key
proposed for it is `safety.preflight_accept`).
"""

from __future__ import annotations

import argparse
import asyncio
import sys

from planner.models import PROFILES
from t3p_mission.config import load_config, with_overrides
from t3p_mission.jsonout import print_json
from t3p_mission.mission.preflight import (
    INT_PARAMS,
    PREFLIGHT_PARAMS,
    PreflightReport,
    context_from_config,
    format_table,
    judge,
)

NAME = "preflight"
HELP = ("read the autopilot's failsafe, RC, geofence, gimbal and speed parameters and "
        "judge them for a t3p flight (exit 2 if one is refused)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", required=True, metavar="URL",
                   help="MAVSDK URL of the vehicle, as for fly --connect (udpin://127.0.0.1:P "
                        "for one on this machine)")
    p.add_argument("--config", metavar="FILE.toml", help="configuration (see config/sample.toml)")
    p.add_argument("--profile", choices=sorted(PROFILES),
                   help="airframe (default: the configuration's, multicopter)")
    p.add_argument("--system-id", type=int, default=1, help="MAVLink system id (default 1)")
    p.add_argument("--timeout", type=float, default=15.0, metavar="S",
                   help="wait this long for the vehicle (default 15)")
    p.add_argument("--accept", action="append", default=[], metavar="NAME",
                   help="fly a refused parameter anyway (repeatable)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")


async def _read(url: str, system_id: int, timeout_s: float) -> tuple[dict, dict, str | None]:
    """The parameters' values, the errors reading them, and a second vehicle with the
    same system id if the link saw one."""
    from t3p_mission.link.mavsdk_link import MavsdkLink

    async with MavsdkLink(rates=None) as link:
        await link.connect(url, system_id, timeout_s)
        got = await link.read_params(PREFLIGHT_PARAMS, int_names=INT_PARAMS)
        duplicate = link.duplicate_system
    values = {k: r.value for k, r in got.items()}
    errors = {k: r.error for k, r in got.items() if not r.ok}
    return values, errors, duplicate


def _json(report: PreflightReport) -> dict:
    return {"ok_to_fly": report.ok_to_fly,
            "refused": [c.name for c in report.refused],
            "checks": [{"name": c.name, "value": c.value, "meaning": c.meaning,
                        "verdict": c.verdict.value, "reason": c.reason} for c in report.checks]}


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if args.profile:
        cfg = with_overrides(cfg, vehicle={"profile": args.profile})
    ctx = context_from_config(cfg)
    accept = {a.strip().upper() for a in args.accept}
    values, errors, duplicate = asyncio.run(_read(args.connect, args.system_id, args.timeout))
    report = judge(values, ctx, accept=accept, errors=errors)
    if args.json:
        print_json({**_json(report), "duplicate_system": duplicate})
    else:
        print(f"preflight of {args.connect} for the {ctx.profile.name} profile")
        print(format_table(report))
    if duplicate is not None:
        # the parameters read may be either vehicle's: fly refuses this link
        print(f"preflight: refused: two vehicles with one system id: {duplicate}",
              file=sys.stderr)
        return 2
    if report.refused:
        c = report.refused[0]
        more = f" (and {len(report.refused) - 1} more)" if len(report.refused) > 1 else ""
        print(f"preflight: refused: {c.name} = {c.value_text} ({c.meaning}): {c.reason}{more}",
              file=sys.stderr)
        return 2
    return 0
