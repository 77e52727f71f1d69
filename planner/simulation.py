"""The closed loop of the pure simulation, on a simulated clock.

    target track ─> sensor (eq. 3 + noise, latency, dropouts) ─> estimator ─> planner
        ^                                                                      │
        └──────────── UAV kinematics, eq. (4), exact over each step <── command ┘

Deterministic for a given seed: every random number is drawn up front from the
`numpy.random.Generator` passed in. Time is simulated (k·dt); the only wall-clock
reading is the optional `step_timer` the caller injects to measure the planner's step.

The sensor: at step k the true range and bearing are measured with Gaussian noise
(σ_l = range_std_base_m + range_std_frac · l, σ_θ = bearing_std_rad); each measurement
is lost with probability `dropout_prob`; it reaches the estimator `latency_s` later,
stamped with the time it was taken, together with the UAV state of that time.

Memory: by default every step is kept (`SimResult.traces`, 17 float columns, about
140 bytes a step: 20 MB for 2 h at 20 Hz) and the metrics come from
`planner.metrics.compute_metrics`. With `keep_traces=False` the loop writes into a
buffer of `chunk_steps` steps and folds each full buffer into `StreamingMetrics`, which
computes the same section-4 metrics from running sums, extrema, the two percentile tails
and a step-time histogram: memory then stays flat through the run. What still scales
with the duration is sized at the start: the random draws (17 bytes a step, made up front
so that both modes see the same numbers) and the percentile tails (2 % of the steps each,
filled as the run goes: 0.3 bytes a step).
`on_chunk(cols, k_end)` is called in both modes after every `chunk_steps` steps and at
the end with that chunk's columns (views: read them, do not keep them).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from planner.api import Measurement, Planner, PlannerStatus
from planner.errors import BadInputError
from planner.estimator import EstimatorConfig, TargetEstimator
from planner.geometry import offset, range_bearing
from planner.metrics import METRIC_KEYS, compute_metrics, wrap_deg
from planner.models import UavState, VehicleProfile, step_uav
from planner.scenarios import TargetTrack


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """Range/bearing sensor model. Defaults: a camera projection whose range error grows
    with range (2 % of l plus 0.5 m, the ground-plane projection of a 0.5° pixel/attitude
    error at 30-45° depression), 0.01 rad (0.57°) bearing noise, 0.1 s latency (a frame
    plus detection), 5 % of frames without a detection."""

    range_std_base_m: float = 0.5
    range_std_frac: float = 0.02
    bearing_std_rad: float = 0.01
    latency_s: float = 0.1
    dropout_prob: float = 0.05

    def __post_init__(self) -> None:
        for name in ("range_std_base_m", "range_std_frac", "bearing_std_rad", "latency_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise BadInputError(f"sensor.{name} must be finite and >= 0, got {v}")
        if not 0.0 <= self.dropout_prob < 1.0:
            raise BadInputError(f"sensor.dropout_prob must be in [0, 1), got {self.dropout_prob}")


@dataclass(frozen=True, slots=True)
class SimConfig:
    """One closed-loop run. The UAV starts at the band centre distance D from the target,
    on bearing `start_bearing_rad` from it, heading `start_heading_rad`, at cruise speed.
    dt_s = 0.05 s is the app's 20 Hz control rate."""

    profile: VehicleProfile
    duration_s: float = 600.0
    dt_s: float = 0.05
    sensor: SensorConfig = field(default_factory=SensorConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    start_bearing_rad: float = math.radians(225.0)
    start_heading_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise BadInputError(f"duration must be > 0 s, got {self.duration_s}")
        if not (math.isfinite(self.dt_s) and 0 < self.dt_s <= 1.0):
            raise BadInputError(f"dt must be in (0, 1] s, got {self.dt_s}")


@dataclass(slots=True)
class SimResult:
    """Metrics (DESIGN.md section 4), per-step traces and the planner's last status."""

    metrics: dict
    traces: dict[str, np.ndarray]
    status: PlannerStatus
    statuses: list[PlannerStatus]


#: Percentiles of the monitoring angle among the section-4 metrics (%).
_MON_LOW_PCT = 2.0
_MON_HIGH_PCT = 98.0
#: Step-time histogram: log bins from 10 ns to 100 s, each 0.2 % wide, so the median and
#: p99 of the bounded mode are within 0.1 % of the exact ones (about 11 500 bins, 92 kB).
_STEP_HIST_LO_NS = 10.0
_STEP_HIST_HI_NS = 1e11
_STEP_HIST_RATIO = 1.002


class StreamingMetrics:
    """The section-4 metrics of `compute_metrics`, fed chunk by chunk in time order.

    Exact (up to the order of floating-point sums) for everything but the planner step
    time, whose median and p99 come from a log histogram (0.2 % bins). Acquisition is the
    first in-band sample, as in `compute_metrics`; the monitoring-angle percentiles need
    the smallest and largest 2 % of the angles, so the total number of samples must be
    known up front (`max_samples`): the tails hold 2 % of it each (about 2 900 floats for
    2 h at 20 Hz); all else is a few scalars.
    """

    def __init__(self, d_min_m: float, d_max_m: float, max_samples: int,
                 with_steps: bool = True) -> None:
        if max_samples < 1:
            raise ValueError("max_samples must be >= 1")
        self.d_min_m = d_min_m
        self.d_max_m = d_max_m
        self.max_samples = max_samples
        self.with_steps = with_steps
        # ranks needed by the linear percentile of m <= max_samples samples, plus one
        self._k_low = int(math.floor((max_samples - 1) * _MON_LOW_PCT / 100.0)) + 2
        self._k_high = int(math.ceil((max_samples - 1) * (100.0 - _MON_HIGH_PCT) / 100.0)) + 2
        self._low = np.empty(0)
        self._high = np.empty(0)
        self._log_ratio = math.log(_STEP_HIST_RATIO)
        nbins = int(math.ceil(math.log(_STEP_HIST_HI_NS / _STEP_HIST_LO_NS) / self._log_ratio)) + 1
        self._step_hist = np.zeros(nbins, dtype=np.int64)
        self._n_steps = 0
        self.samples = 0
        self.acquired = False
        self._t_first = math.nan
        self._t_acq = math.nan
        self._t_last = math.nan
        self._m = 0
        self._in_band = 0
        self._rd_min = math.inf
        self._rd_max = -math.inf
        self._u_max = -math.inf
        self._u_sq = 0.0
        self._xt_sq = 0.0
        self._xt_n = 0
        self._path_m = 0.0
        self._prev: tuple[float, float] | None = None

    def add(self, *, t_s: np.ndarray, uav_east_m: np.ndarray, uav_north_m: np.ndarray,
            uav_heading_rad: np.ndarray, target_east_m: np.ndarray,
            target_north_m: np.ndarray, heading_rate_rad_s: np.ndarray,
            cross_track_m: np.ndarray, step_ns: np.ndarray | None = None) -> None:
        """Fold the next chunk of samples (all the same length) in."""
        t = np.asarray(t_s, float)
        n = len(t)
        if n == 0:
            return
        if self.samples + n > self.max_samples:
            raise ValueError(f"more than max_samples = {self.max_samples} samples")
        if self.samples == 0:
            self._t_first = float(t[0])
        self.samples += n
        self._t_last = float(t[-1])
        if self.with_steps and step_ns is not None:
            self._add_steps(np.asarray(step_ns, float))
        ue, un = np.asarray(uav_east_m, float), np.asarray(uav_north_m, float)
        te, tn = np.asarray(target_east_m, float), np.asarray(target_north_m, float)
        dx, dy = te - ue, tn - un
        # (3) l = hypot(dx, dy), θ = atan2(dx, dy)
        rng = np.hypot(dx, dy)
        in_band = (rng >= self.d_min_m) & (rng <= self.d_max_m)
        a = 0
        if not self.acquired:
            idx = np.flatnonzero(in_band)
            if len(idx) == 0:
                return
            a = int(idx[0])
            self.acquired = True
            self._t_acq = float(t[a])
        s = slice(a, n)
        self._m += n - a
        self._in_band += int(np.count_nonzero(in_band[s]))
        self._rd_min = min(self._rd_min, float(np.min(rng[s])))
        self._rd_max = max(self._rd_max, float(np.max(rng[s])))
        bearing = np.arctan2(dx[s], dy[s])
        # monitoring angle: θ - ψ wrapped to (-180, 180]
        mon = wrap_deg(np.degrees(bearing - np.asarray(uav_heading_rad, float)[s]))
        self._low = _smallest(np.concatenate([self._low, mon]), self._k_low)
        self._high = -_smallest(np.concatenate([-self._high, -mon]), self._k_high)
        ud = np.degrees(np.abs(np.asarray(heading_rate_rad_s, float)[s]))
        self._u_max = max(self._u_max, float(np.max(ud)))
        self._u_sq += float(np.sum(ud * ud))
        xs = np.asarray(cross_track_m, float)[s]
        xs = xs[np.isfinite(xs)]
        self._xt_sq += float(np.sum(xs * xs))
        self._xt_n += len(xs)
        pe, pn = ue[s], un[s]
        if self._prev is not None:
            pe = np.concatenate([[self._prev[0]], pe])
            pn = np.concatenate([[self._prev[1]], pn])
        self._path_m += float(np.sum(np.hypot(np.diff(pe), np.diff(pn))))
        self._prev = (float(ue[-1]), float(un[-1]))

    def _add_steps(self, step_ns: np.ndarray) -> None:
        x = np.clip(step_ns, _STEP_HIST_LO_NS, _STEP_HIST_HI_NS)
        idx = np.floor(np.log(x / _STEP_HIST_LO_NS) / self._log_ratio).astype(np.int64)
        np.clip(idx, 0, len(self._step_hist) - 1, out=idx)
        self._step_hist += np.bincount(idx, minlength=len(self._step_hist))
        self._n_steps += len(step_ns)

    def _step_pct_us(self, q: float) -> float:
        # linear between the samples of ranks i and i + 1, i = floor((N - 1) q / 100),
        # each at its bin's geometric centre (numpy's default percentile, to a bin)
        pos = (self._n_steps - 1) * q / 100.0
        i = int(math.floor(pos))
        j = min(i + 1, self._n_steps - 1)
        b = np.searchsorted(np.cumsum(self._step_hist), [i + 1, j + 1])
        lo, hi = (_STEP_HIST_LO_NS * _STEP_HIST_RATIO ** (float(x) + 0.5) for x in b)
        return (lo + (hi - lo) * (pos - i)) / 1e3

    def result(self, circles: int, transfers: int) -> dict[str, float | int | bool]:
        """The metrics dict, keyed and defined as `compute_metrics`'."""
        if self.samples == 0:
            raise ValueError("no samples")
        out: dict[str, float | int | bool] = {"circles": int(circles), "transfers": int(transfers)}
        if self.with_steps and self._n_steps:
            out["planner_step_us_median"] = self._step_pct_us(50.0)
            out["planner_step_us_p99"] = self._step_pct_us(99.0)
        else:
            out["planner_step_us_median"] = math.nan
            out["planner_step_us_p99"] = math.nan
        if not self.acquired:
            out.update({k: math.nan for k in METRIC_KEYS if k not in out})
            out["acquired"] = False
            out["rd_in_band_frac"] = 0.0
            return out
        m = self._m
        out["acquired"] = True
        out["acquisition_s"] = self._t_acq - self._t_first
        out["rd_in_band_frac"] = self._in_band / m
        out["rd_min_m"] = self._rd_min
        out["rd_max_m"] = self._rd_max
        low = np.sort(self._low)
        high = np.sort(self._high)
        out["monitoring_angle_p2_deg"] = _linear_pct(low, m, _MON_LOW_PCT, 0)
        # `high` holds the largest values: rank r of all m is rank r - (m - len) in it
        out["monitoring_angle_p98_deg"] = _linear_pct(high, m, _MON_HIGH_PCT, m - len(high))
        out["heading_rate_max_deg_s"] = self._u_max
        out["heading_rate_rms_deg_s"] = math.sqrt(self._u_sq / m)
        out["cross_track_rms_m"] = (math.sqrt(self._xt_sq / self._xt_n) if self._xt_n
                                    else math.nan)
        out["path_length_m"] = self._path_m
        out["duration_s"] = self._t_last - self._t_acq
        out["mean_speed_m_s"] = (out["path_length_m"] / out["duration_s"]
                                 if out["duration_s"] > 0 else math.nan)
        return {k: out[k] for k in METRIC_KEYS}


def _smallest(x: np.ndarray, k: int) -> np.ndarray:
    """The k smallest values of x (any order); all of x if it has k or fewer."""
    if len(x) <= k:
        return x
    return np.partition(x, k - 1)[:k]


def _linear_pct(tail_sorted: np.ndarray, m: int, q: float, first_rank: int) -> float:
    """numpy's default (linear) percentile q of m samples, from the sorted samples of
    ranks first_rank, first_rank + 1, ... (the tail that holds the two it needs)."""
    pos = (m - 1) * q / 100.0
    i = int(math.floor(pos))
    j = min(i + 1, m - 1)
    a = float(tail_sorted[i - first_rank])
    b = float(tail_sorted[j - first_rank])
    return a + (b - a) * (pos - i)


def check_feasible(profile: VehicleProfile, track: TargetTrack) -> None:
    """Reject runs that cannot be tracked: v ≤ v_t everywhere (eq. 5: tracking needs
    v > v_t), or a band too narrow for the minimum turn radius (eq. 11: R_min ≤ R ≤
    (D_max - D_min)/2)."""
    v = profile.max_speed_m_s
    if track.t_s.size and float(np.min(track.speed_m_s)) >= v:
        raise BadInputError(
            f"the target is never slower than the UAV (v = {v:g} m/s, v_t >= "
            f"{float(np.min(track.speed_m_s)):.3g} m/s): tracking needs v > v_t")
    if profile.min_turn_radius_m > profile.max_circle_radius_m:
        raise BadInputError(
            f"R_min = v/u_max = {profile.min_turn_radius_m:.1f} m exceeds "
            f"(D_max - D_min)/2 = {profile.max_circle_radius_m:.1f} m: no circle fits the band")


def run_simulation(planner: Planner, track: TargetTrack, config: SimConfig,
                   rng: np.random.Generator,
                   step_timer: Callable[[], int] | None = None,
                   keep_statuses: bool = False, *, keep_traces: bool = True,
                   chunk_steps: int = 4096,
                   on_chunk: Callable[[dict[str, np.ndarray], int], None] | None = None,
                   ) -> SimResult:
    """Fly `planner` against `track` for `config.duration_s` simulated seconds.

    keep_traces=False: bounded memory (see the module docstring); `traces` is then empty
    and the metrics come from `StreamingMetrics`. on_chunk(cols, k_end): called after
    steps k_end - len(chunk) .. k_end - 1 (cols: the chunk's columns, plus "mode", a list).
    """
    profile = config.profile
    check_feasible(profile, track)
    if chunk_steps < 1:
        raise BadInputError(f"chunk_steps must be >= 1, got {chunk_steps}")
    dt = config.dt_s
    n = int(round(config.duration_s / dt)) + 1
    sensor = config.sensor
    lag = int(round(sensor.latency_s / dt))
    noise = rng.standard_normal((n, 2))
    lost = rng.random(n) < sensor.dropout_prob
    estimator = TargetEstimator(config.estimator)

    tgt0 = track.state_at(0.0)
    start = offset(tgt0.position, profile.band_centre_m, config.start_bearing_rad)
    uav = UavState(0.0, start.east_m, start.north_m, config.start_heading_rad,
                   profile.cruise_speed_m_s)

    size = n if keep_traces else min(n, chunk_steps)
    cols = {k: np.empty(size) for k in ("t_s", "uav_east_m", "uav_north_m", "uav_heading_rad",
                                     "uav_speed_m_s", "target_east_m", "target_north_m",
                                     "heading_rate_rad_s", "speed_cmd_m_s", "yaw_cmd_rad",
                                     "cross_track_m", "circles", "transfers", "step_ns",
                                     "meas_valid", "est_east_m", "est_north_m")}
    modes: list[str] = []
    statuses: list[PlannerStatus] = []
    stream = (None if keep_traces else
              StreamingMetrics(profile.d_min_m, profile.d_max_m, n, step_timer is not None))
    base = 0            # step of cols' first row (0 when every step is kept)
    chunk0 = 0          # first step of the current chunk
    pending: deque[tuple[Measurement, UavState]] = deque()
    status = planner.status
    for k in range(n):
        t = k * dt
        tgt = track.state_at(t)
        # the sensor looks now; the measurement arrives `lag` steps later
        l_true, th_true = range_bearing(uav.position, tgt.position)
        if lost[k]:
            m = Measurement.missing(t, "no detection")
        else:
            sl = sensor.range_std_base_m + sensor.range_std_frac * l_true
            sb = sensor.bearing_std_rad
            m = Measurement(t, max(0.0, l_true + sl * noise[k, 0]), th_true + sb * noise[k, 1],
                            sl * sl, sb * sb)
        pending.append((m, uav))
        if len(pending) > lag:
            meas, uav_then = pending.popleft()
            estimator.update(meas, uav_then)
        else:
            meas = Measurement.missing(t, "no measurement yet")
        est = estimator.estimate(t)
        if step_timer is not None:
            t0 = step_timer()
            cmd = planner.step(uav, est, meas)
            step = step_timer() - t0
        else:
            cmd = planner.step(uav, est, meas)
            step = math.nan
        status = planner.status
        if keep_statuses:
            statuses.append(status)
        c = cols
        j = k - base        # row of step k
        c["t_s"][j] = t
        c["uav_east_m"][j] = uav.east_m
        c["uav_north_m"][j] = uav.north_m
        c["uav_heading_rad"][j] = uav.heading_rad
        c["uav_speed_m_s"][j] = uav.speed_m_s
        c["target_east_m"][j] = tgt.east_m
        c["target_north_m"][j] = tgt.north_m
        c["heading_rate_rad_s"][j] = cmd.heading_rate_rad_s
        c["speed_cmd_m_s"][j] = cmd.speed_m_s
        c["yaw_cmd_rad"][j] = cmd.yaw_rad
        c["cross_track_m"][j] = status.cross_track_m
        c["circles"][j] = status.circles_planned
        c["transfers"][j] = status.transfers_flown
        c["step_ns"][j] = step
        c["meas_valid"][j] = 1.0 if meas.valid else 0.0
        c["est_east_m"][j] = est.east_m
        c["est_north_m"][j] = est.north_m
        modes.append(status.mode)
        uav = step_uav(uav, profile, cmd.heading_rate_rad_s, cmd.speed_m_s, dt)
        if k + 1 - chunk0 == chunk_steps or k == n - 1:
            lo, hi = chunk0 - base, k + 1 - base
            if on_chunk is not None:
                view = {name: col[lo:hi] for name, col in cols.items()}
                view["mode"] = modes[lo:hi]
                on_chunk(view, k + 1)
            if stream is not None:
                stream.add(t_s=c["t_s"][lo:hi], uav_east_m=c["uav_east_m"][lo:hi],
                           uav_north_m=c["uav_north_m"][lo:hi],
                           uav_heading_rad=c["uav_heading_rad"][lo:hi],
                           target_east_m=c["target_east_m"][lo:hi],
                           target_north_m=c["target_north_m"][lo:hi],
                           heading_rate_rad_s=c["heading_rate_rad_s"][lo:hi],
                           cross_track_m=c["cross_track_m"][lo:hi], step_ns=c["step_ns"][lo:hi])
                base = k + 1
                modes.clear()
            chunk0 = k + 1

    if stream is not None:
        metrics = stream.result(status.circles_planned, status.transfers_flown)
        return SimResult(metrics=metrics, traces={}, status=status, statuses=statuses)
    metrics = compute_metrics(
        t_s=cols["t_s"], uav_east_m=cols["uav_east_m"], uav_north_m=cols["uav_north_m"],
        uav_heading_rad=cols["uav_heading_rad"], target_east_m=cols["target_east_m"],
        target_north_m=cols["target_north_m"], heading_rate_rad_s=cols["heading_rate_rad_s"],
        cross_track_m=cols["cross_track_m"], circles=status.circles_planned,
        transfers=status.transfers_flown, d_min_m=profile.d_min_m, d_max_m=profile.d_max_m,
        step_ns=cols["step_ns"] if step_timer is not None else None)
    traces = dict(cols)
    traces["mode"] = np.array(modes)
    return SimResult(metrics=metrics, traces=traces, status=status, statuses=statuses)
