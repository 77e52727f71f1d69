"""A flight's statistics: the per-period samples behind the metrics (planner.metrics),
the setpoint intervals and the frame-to-setpoint latencies, and the summary `fly` prints.

Samples are packed C doubles (`array('d')`, 8 B a sample; a list of floats costs about
40 B): 11 columns at 20 Hz are 6 MB an hour. At most MAX_SAMPLES of each are kept (a 2 h
flight at 20 Hz); the counts go on.
"""

from __future__ import annotations

import math
import statistics
from array import array
from dataclasses import dataclass, field

from planner.metrics import compute_metrics
from planner.models import VehicleProfile

#: Keep at most this many samples of each series (a 2 h flight at 20 Hz).
MAX_SAMPLES = 150_000


def _floats() -> array:
    return array("d")


@dataclass(slots=True)
class Traces:
    """Per-control-period samples for the metrics (while the core steers)."""

    t_s: array = field(default_factory=_floats)
    uav_e: array = field(default_factory=_floats)
    uav_n: array = field(default_factory=_floats)
    uav_h: array = field(default_factory=_floats)
    tgt_e: array = field(default_factory=_floats)
    tgt_n: array = field(default_factory=_floats)
    tgt_ve: array = field(default_factory=_floats)
    tgt_vn: array = field(default_factory=_floats)
    u: array = field(default_factory=_floats)
    xt: array = field(default_factory=_floats)
    step_ns: array = field(default_factory=_floats)

    def add(self, t_s: float, uav_e: float, uav_n: float, uav_h: float, tgt_e: float,
            tgt_n: float, tgt_ve: float, tgt_vn: float, u: float, xt: float,
            step_ns: float) -> None:
        if len(self.t_s) >= MAX_SAMPLES:
            return
        for col, v in ((self.t_s, t_s), (self.uav_e, uav_e), (self.uav_n, uav_n),
                       (self.uav_h, uav_h), (self.tgt_e, tgt_e), (self.tgt_n, tgt_n),
                       (self.tgt_ve, tgt_ve), (self.tgt_vn, tgt_vn), (self.u, u),
                       (self.xt, xt), (self.step_ns, step_ns)):
            col.append(v)

    def metrics(self, profile: VehicleProfile, circles: int, transfers: int,
                target_too_fast_s: float = 0.0) -> dict:
        """The metrics over the samples where the target is known ({} without any)."""
        ok = [i for i, (a, b) in enumerate(zip(self.tgt_e, self.tgt_n))
              if math.isfinite(a) and math.isfinite(b)]
        if not ok:
            return {}

        def sel(col: array) -> list[float]:
            return [col[i] for i in ok]
        return compute_metrics(
            t_s=sel(self.t_s), uav_east_m=sel(self.uav_e), uav_north_m=sel(self.uav_n),
            uav_heading_rad=sel(self.uav_h), target_east_m=sel(self.tgt_e),
            target_north_m=sel(self.tgt_n), heading_rate_rad_s=sel(self.u),
            cross_track_m=sel(self.xt), circles=circles, transfers=transfers,
            d_min_m=profile.d_min_m, d_max_m=profile.d_max_m, step_ns=sel(self.step_ns),
            target_vel_east_m_s=sel(self.tgt_ve), target_vel_north_m_s=sel(self.tgt_vn),
            target_too_fast_s=target_too_fast_s)


@dataclass(slots=True)
class LinkStats:
    """Setpoints sent, their intervals, and the latency of those made from a frame.

    Two jitters (standard deviations of the send interval): over the whole flight, and
    `paced`: between setpoints made from consecutive camera frames while tracking (from
    a second after the target was acquired), the stream's steady timing. The whole
    flight's also holds the start (the control tick's setpoints before the first frame,
    then a first frame searched whole, about 20 ms where a tracked one takes 2) and every
    missed frame (the tick's setpoint half a period late); the interval p99 is over the
    whole flight too."""

    setpoints_sent: int = 0
    intervals_s: array = field(default_factory=_floats)
    paced_intervals_s: array = field(default_factory=_floats)
    latency_delivered_ms: array = field(default_factory=_floats)
    latency_exposure_ms: array = field(default_factory=_floats)
    last_send_s: float = math.nan
    last_paced: bool = False

    def sent(self, now_s: float, t_delivered_s: float | None, t_exposure_s: float | None,
             paced: bool = False) -> None:
        """One setpoint sent at `now_s`; `paced`: made from a camera frame while tracking."""
        self.setpoints_sent += 1
        if math.isfinite(self.last_send_s) and len(self.intervals_s) < MAX_SAMPLES:
            self.intervals_s.append(now_s - self.last_send_s)
            if paced and self.last_paced:
                self.paced_intervals_s.append(now_s - self.last_send_s)
        self.last_send_s = now_s
        self.last_paced = paced
        if t_delivered_s is not None and len(self.latency_delivered_ms) < MAX_SAMPLES:
            self.latency_delivered_ms.append(1e3 * (now_s - t_delivered_s))
            self.latency_exposure_ms.append(1e3 * (now_s - (t_exposure_s or t_delivered_s)))

    def rate_hz(self, last: int | None = None) -> float:
        iv = self.intervals_s if last is None else self.intervals_s[-last:]
        return 1.0 / statistics.fmean(iv) if iv else 0.0

    def figures(self) -> dict:
        iv = self.intervals_s
        lat_d, lat_x = self.latency_delivered_ms, self.latency_exposure_ms
        return {
            "setpoints_sent": self.setpoints_sent,
            "setpoint_rate_hz": self.rate_hz(),
            "setpoint_jitter_ms": (1e3 * statistics.pstdev(iv)) if len(iv) > 1 else math.nan,
            "setpoint_jitter_paced_ms": (1e3 * statistics.pstdev(self.paced_intervals_s)
                                         if len(self.paced_intervals_s) > 1 else math.nan),
            "setpoint_interval_p99_ms": pct(iv, 99, 1e3),
            "latency_ms_median": pct(lat_d, 50),
            "latency_ms_p99": pct(lat_d, 99),
            "latency_from_exposure_ms_median": pct(lat_x, 50),
            "latency_from_exposure_ms_p99": pct(lat_x, 99),
        }


def pct(xs, q: float, scale: float = 1.0) -> float:
    """numpy's linear percentile q of a series (NaN when empty), times `scale`."""
    if not xs:
        return math.nan
    s = sorted(xs)
    k = (len(s) - 1) * q / 100.0
    i = int(math.floor(k))
    j = min(i + 1, len(s) - 1)
    return scale * (s[i] + (s[j] - s[i]) * (k - i))
