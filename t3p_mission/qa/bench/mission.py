"""Mission benchmark: a simulated flight on the wall clock (the built-in vehicle through
the real MAVSDK, the synthetic camera through the real ArUco detector), measuring

- frame-to-setpoint latency: from the moment the camera hands a frame to the app to the
  moment the setpoint computed from that frame's measurement goes to the link (median,
  p99 ms) — the app's own latency; and the same from the frame's exposure time, which
  adds the simulated camera's rendering (a real camera's exposure-to-delivery delay);
- setpoint rate (Hz) and jitter (standard deviation of the send interval, ms; and its p99),
  over the flight and from frame to frame while tracking (mission.stats.LinkStats);
- the synthetic camera's render time (median, p99 ms), for reading the above.

`run_mission_bench(duration_s)` returns a JSON-ready dict (the `bench` command's section).
"""

from __future__ import annotations

import asyncio
import math
import statistics
import tempfile
from pathlib import Path

from t3p_mission.config import config_from_dict


def run_mission_bench(duration_s: float = 20.0) -> dict:
    """One simulated flight of `duration_s` seconds of tracking; the figures above."""
    from t3p_mission.mission.flight import FlightSpec, run_flight

    # the configuration's default planner: what `fly` flies
    cfg = config_from_dict({"sim": {"heartbeat_hz": 10.0}})
    holder: list = []
    with tempfile.TemporaryDirectory(prefix="t3p-bench-") as tmp:
        summary = asyncio.run(run_flight(FlightSpec(
            cfg, duration_s=duration_s, record_path=Path(tmp) / "bench.mcap",
            on_ready=lambda m, v: holder.append(m))))
    mission = holder[0]
    render = list(getattr(mission.pipeline.camera, "render_s", []) if mission.pipeline else [])
    render_ms = sorted(1e3 * r for r in render)

    def pct(xs: list[float], q: float) -> float:
        if not xs:
            return math.nan
        return xs[min(len(xs) - 1, int(round(q / 100 * (len(xs) - 1))))]

    return {
        "duration_s": duration_s,
        "planner": summary["planner"], "profile": summary["profile"],
        "control_rate_hz": cfg.planner.control_rate_hz, "camera_fps": cfg.camera.fps,
        "frames": summary["frames"], "measurements_used": summary["measurements_used"],
        "latency_ms_median": summary["latency_ms_median"],
        "latency_ms_p99": summary["latency_ms_p99"],
        "latency_target_ms": 1000.0 / 30.0,
        "latency_from_exposure_ms_median": summary["latency_from_exposure_ms_median"],
        "latency_from_exposure_ms_p99": summary["latency_from_exposure_ms_p99"],
        "setpoint_rate_hz": summary["setpoint_rate_hz"],
        "setpoint_jitter_ms": summary["setpoint_jitter_ms"],
        "setpoint_jitter_paced_ms": summary["setpoint_jitter_paced_ms"],
        "setpoint_interval_p99_ms": summary["setpoint_interval_p99_ms"],
        "render_ms_median": statistics.median(render_ms) if render_ms else math.nan,
        "render_ms_p99": pct(render_ms, 99),
        "rd_in_band_frac": (summary["metrics"] or {}).get("rd_in_band_frac", math.nan),
        "end_reason": summary["end_reason"],
    }


if __name__ == "__main__":  # python -m t3p_mission.qa.bench.mission
    import json
    import sys

    print(json.dumps(run_mission_bench(float(sys.argv[1]) if len(sys.argv) > 1 else 20.0),
                     indent=1))
