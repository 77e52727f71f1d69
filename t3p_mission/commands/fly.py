"""`fly`: the mission app.

With no arguments: the built-in simulated PX4-like vehicle on a free loopback UDP port,
flown through the real MAVSDK, the synthetic camera rendering a moving target through the
real ArUco detector, for --duration seconds (default 120). A live status line goes to
stderr; at the end a summary of the section-4 metrics and the recording's path (or, with
--json, the summary as one JSON object on stdout).

Real flights: --connect URL (e.g. udpin://0.0.0.0:14540), --camera SPEC, --config FILE.
--camera synthetic with --scenario / --target-track against a vehicle this app did not
start renders the target from the vehicle's own telemetry.

Ctrl-C or SIGTERM: offboard stops, the vehicle holds (or returns: mission.on_interrupt),
the recording is closed, exit status 0; a second Ctrl-C exits at once (status 130).
"""

from __future__ import annotations

import argparse
import asyncio
import math
import shlex
import sys

from planner.models import PROFILES
from planner.registry import planner_names
from planner.scenarios import ALL_SCENARIOS
from t3p_mission.config import load_config, with_overrides
from t3p_mission.errors import BadInputError
from t3p_mission.jsonout import print_json
from t3p_mission.mission.runner import Status

NAME = "fly"
HELP = ("fly the mission: with no arguments the built-in simulated vehicle and synthetic "
        "camera; --connect URL and --camera SPEC for a real one")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", metavar="URL",
                   help="MAVSDK URL of a vehicle (e.g. udpin://0.0.0.0:14540); default: start "
                        "the built-in simulated vehicle on a free loopback port")
    p.add_argument("--system-id", type=int, default=1, metavar="N",
                   help="MAVLink system id of the vehicle to fly (PX4's MAV_SYS_ID, default "
                        "1); a second vehicle with the same id on the link refuses the "
                        "flight, or holds it")
    p.add_argument("--camera", metavar="SPEC",
                   help="synthetic (default), realsense, opencv:N, file:PATH, rtsp://..., images:DIR")
    p.add_argument("--config", metavar="FILE.toml", help="configuration (see config/sample.toml)")
    p.add_argument("--duration", type=float, default=120.0, metavar="S",
                   help="tracking time in seconds after takeoff (default 120)")
    p.add_argument("--record", metavar="PATH",
                   help="recording file (default: recordings-out/fly-<UTC time>.mcap)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", choices=ALL_SCENARIOS, metavar="NAME",
                     help=f"simulated target motion: {', '.join(ALL_SCENARIOS)}")
    src.add_argument("--target-track", metavar="FILE",
                     help="simulated target track: CSV t_s,east_m,north_m or GPX")
    p.add_argument("--planner", choices=planner_names(),
                   help="planner (default: from the configuration, side-vf, which keeps "
                        "the viewing side --side; acs-vf orbits the target)")
    p.add_argument("--side", metavar="SIDE",
                   help="viewing side (default: from the configuration, auto: the side where "
                        "the UAV first reaches the band): a compass point or azimuth with an "
                        "optional half-width (sw, 225±30), left, right, behind, ahead, "
                        "course:DEG (from the target's course), around (orbit the target)")
    p.add_argument("--profile", choices=sorted(PROFILES), help="airframe (default: config, multicopter)")
    p.add_argument("--seed", type=int, help="scenario seed")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-status", action="store_true", help="no live status line")


def _fmt(v: float, spec: str = ".1f") -> str:
    return "-" if not (isinstance(v, (int, float)) and math.isfinite(v)) else format(v, spec)


class _StatusLine:
    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._last_plain = -math.inf
        self.shown = False

    def __call__(self, s: Status) -> None:
        if not self.enabled:
            return
        line = (f"[{s.t_s:6.1f} s] {s.state:<9} range {_fmt(s.range_m):>5} m  view "
                f"{_fmt(s.view_deg, '.0f'):>3}°  circle {s.circles}  transfers {s.transfers}  "
                f"setpoints {s.setpoint_rate_hz:4.1f} Hz  {s.flight_mode}"
                + ("  TARGET TOO FAST" if s.target_too_fast else ""))
        if self.tty:
            sys.stderr.write("\r" + line + "\x1b[K")
            sys.stderr.flush()
            self.shown = True
        elif s.t_s - self._last_plain >= 5.0:      # a log file: one line every 5 s
            self._last_plain = s.t_s
            print(line, file=sys.stderr, flush=True)

    def phase(self, text: str) -> None:
        """A phase of the start (before the status line): one line each on stderr; a
        multi-line block (the preflight table) as it is."""
        if not self.enabled:
            return
        if self.shown:
            sys.stderr.write("\n")
            self.shown = False
        print(f"fly: {text}", file=sys.stderr, flush=True)

    def end(self) -> None:
        if self.shown:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _config(args: argparse.Namespace):
    cfg = load_config(args.config)
    over: dict[str, dict] = {}
    if args.profile:
        pinned = cfg.profile_values_set()
        if args.profile != cfg.vehicle.profile and pinned:
            # the file's values are the other airframe's: flying them is a trap
            raise BadInputError(
                f"--profile {args.profile}: {args.config} sets {', '.join(pinned)} for the "
                f"{cfg.vehicle.profile}; remove them (the {args.profile} then flies its own) "
                f"or set vehicle.profile = \"{args.profile}\" there with its values")
        over.setdefault("vehicle", {})["profile"] = args.profile
    if args.planner:
        over.setdefault("planner", {})["name"] = args.planner
    if args.side:
        over.setdefault("planner", {})["side"] = args.side
    if args.camera:
        over.setdefault("camera", {})["spec"] = args.camera
    if args.scenario:
        over.setdefault("sim", {}).update(scenario=args.scenario, target_track="")
    if args.target_track:
        over.setdefault("sim", {})["target_track"] = args.target_track
    if args.seed is not None:
        over.setdefault("sim", {})["seed"] = args.seed
    return with_overrides(cfg, **over) if over else cfg


def summary_lines(s: dict) -> list[str]:
    m = s.get("metrics") or {}
    out = [f"flight: {s['state']} — {s['end_reason']} (finish: {s['finish_action'] or '-'}, "
           f"vehicle in {s['final_flight_mode'] or '?'})",
           f"profile {s['profile']}, planner {s['planner']}, band {s['d_min_m']:g}-{s['d_max_m']:g} m, "
           f"target {s.get('scenario', '?')}, camera {s.get('camera', '?')}; metrics from "
           f"{s['metrics_from']}"]
    if m:
        out += [
            f"  in band          {100 * m['rd_in_band_frac']:.1f} % of the time after acquisition "
            f"(range {_fmt(m['rd_min_m'])} .. {_fmt(m['rd_max_m'])} m)",
            f"  view azimuth     {_fmt(m['view_spread_deg'], '.0f')}° wide (p2 "
            f"{_fmt(m['view_p2_deg'], '.0f')}° .. p98 {_fmt(m['view_p98_deg'], '.0f')}°, "
            f"target to UAV, from north)",
            f"  circles {m['circles']}, transfers {m['transfers']}",
            f"  heading rate     max {_fmt(m['heading_rate_max_deg_s'])} °/s, rms "
            f"{_fmt(m['heading_rate_rms_deg_s'])} °/s",
            f"  cross-track rms  {_fmt(m['cross_track_rms_m'], '.2f')} m",
            f"  path             {_fmt(m['path_length_m'])} m in {_fmt(m['duration_s'])} s "
            f"({_fmt(m['mean_speed_m_s'], '.2f')} m/s)",
            f"  planner step     median {_fmt(m['planner_step_us_median'], '.0f')} µs, p99 "
            f"{_fmt(m['planner_step_us_p99'], '.0f')} µs",
        ]
    else:
        out.append("  no metrics: the target was never tracked")
    if m.get("target_too_fast_s", 0.0) > 0.0:
        out.append(f"  target too fast  {m['target_too_fast_s']:.1f} s faster than the UAV "
                   f"can hold: followed on its track, the band not held then")
    out += [
        f"  camera           {s['frames']} frames, {s['detections']} detections, "
        f"{s['measurements_used']} measurements used",
        f"  setpoints        {s['setpoints_sent']} at {s['setpoint_rate_hz']:.2f} Hz, jitter "
        f"{_fmt(s['setpoint_jitter_ms'], '.2f')} ms, "
        f"{_fmt(s.get('setpoint_jitter_paced_ms', math.nan), '.2f')} ms from frame to frame "
        f"while tracking (interval p99 {_fmt(s['setpoint_interval_p99_ms'])} ms)",
        f"  frame->setpoint  median {_fmt(s['latency_ms_median'])} ms, p99 "
        f"{_fmt(s['latency_ms_p99'])} ms (from exposure: median "
        f"{_fmt(s['latency_from_exposure_ms_median'])}, p99 {_fmt(s['latency_from_exposure_ms_p99'])} ms)",
        f"recording: {s['recording']}",
    ]
    return out


def run(args: argparse.Namespace) -> int:
    from t3p_mission.mission.flight import FlightSpec, check_duration, run_flight

    duration = check_duration(args.duration)
    cfg = _config(args)
    if args.connect is None and cfg.camera.spec != "synthetic":
        raise BadInputError("the built-in simulated vehicle needs --camera synthetic "
                            "(give --connect URL to fly a real vehicle with a real camera)")
    if args.connect is not None:
        from t3p_mission.link.mavsdk_link import check_url
        check_url(args.connect)
    if not 1 <= args.system_id <= 254:
        raise BadInputError(f"--system-id must be 1..254, got {args.system_id}")
    from t3p_mission.outputs import prepare
    if args.record:
        prepare(args.record, "fly --record", quiet=args.quiet)
    else:
        prepare(cfg.recording.folder, "recording.folder", quiet=args.quiet, is_dir=True)
    status = _StatusLine(not args.no_status and not args.quiet)
    spec = FlightSpec(cfg, duration_s=duration, connect_url=args.connect,
                      system_id=args.system_id,
                      record_path=args.record, command="fly " + shlex.join(sys.argv[2:]),
                      handle_signals=True, on_status=status, on_phase=status.phase)
    try:
        summary = asyncio.run(run_flight(spec))
    finally:
        status.end()
    if summary.get("connected") is False:
        # no vehicle: no flight, no figures, no recording
        if args.json:
            print_json(summary)
        if summary.get("interrupted"):
            # the user stopped it before any vehicle answered: nothing was commanded
            print(f"stopped before a vehicle was found ({summary['interrupted']})",
                  file=sys.stderr)
            return 0
        print(f"error: no vehicle: {summary.get('error') or summary['end_reason']}",
              file=sys.stderr)
        return 1
    pre = summary.get("preflight") or {}
    if summary.get("refused") and summary.get("duplicate_system"):
        # nothing was commanded: two vehicles answer as the one asked for
        if args.json:
            print_json(summary)
        print(f"error: {summary['end_reason']}", file=sys.stderr)
        return 2
    if pre.get("refused"):
        # nothing was commanded: bad input for this flight (the vehicle's parameters)
        if args.json:
            print_json(summary)
        print(f"error: {summary['end_reason']} (accept it with safety.preflight_accept = "
              f"[\"{pre['refused'][0]}\"] in the configuration)", file=sys.stderr)
        return 2
    if args.json:
        print_json(summary)
    else:
        for line in summary_lines(summary):
            print(line)
    return 1 if summary.get("error") else 0
