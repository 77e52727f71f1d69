"""Closed paths in a moving centre's frame that a bounded-turn vehicle can fly.

A UAV flying at speed v with |ψ̇| ≤ u_d beside a centre moving at v_C (eqs. 4 and 5)
traces, in the centre's frame, the path of its relative velocity

    ṙ = v (sin ψ, cos ψ) - v_C .

Such a path closes when the UAV's mean ground velocity is v_C. Two families of heading
programs close it; with ρ = |v_C| / v, lengths in units of the turn radius L = v / u_d,
times in units of 1 / u_d, δ = ψ - ψ_C, and the frame lateral (x, right of v_C) and along
(y, along v_C):

- loop: the heading turns through 2π at u_d, but for a dip of the turn rate centred on
  δ = 0 (a straight leg along v_C for larger ρ). Its lateral extent stays about ±L, its
  extent along v_C grows with ρ (±1.0 L at ρ = 0, ±1.6 L at 0.3, ±2.5 L at 0.7): suited to a side
  across the target's course.
- weave: the heading swings between -α and α at u_d (mean cos δ = ρ; without the ramps
  below, sin α / α = ρ). The path is a figure of eight lying across v_C, lobes ±2.1 L
  wide and ±1.1 L long at ρ = 0, ±1.8 L by ±0.6 L at 0.3, ±0.9 L by ±0.16 L at 0.7: suited
  to a side behind or ahead of the target. At each turn reversal the UAV passes the
  figure's crossing.

The turn rate ramps between its values over RAMP (a vehicle rolls into a turn; without
it the stored series would round the steps off with a Gibbs overshoot of the turn
rate). The program's parameter (the loop's dip or leg, the weave's plateau) is solved
for by bisection so that the path closes at ρ.

Each path is sampled uniformly in time over one period and stored as a truncated Fourier
series r(θ) = Σ_k a_k cos kθ + b_k sin kθ (θ ∈ [0, 2π) the phase, uniform in time along
the nominal path), tabulated with r' and r'' for the path follower (planner.side_vf),
and rescaled so that its own largest turn rate, flown with the speed solve
|s t̂ + v_C| = v, is exactly u_d. Its support function h(φ), the farthest it reaches
from the centre along the direction φ (from the along axis, clockwise), gives the range
and view it spans. `ShapeTable` holds both families on a grid of ρ, built as they are
first asked for (about 5 ms each), with their turn factor at every tilt of the frame
from v_C.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LOOP = "loop"
WEAVE = "weave"
FAMILIES = (LOOP, WEAVE)

#: Harmonics kept: 16 keep the stored path within 2-11 % of the heading program's turn
#: rate (it is rescaled to u_d afterwards).
HARMONICS = 16
#: Samples of one period for the transform and the extents.
_SAMPLES = 512
#: Phases at which a path is tabulated for the follower (linear in between).
TABLE_SAMPLES = 256
#: ρ grid of the table: 0 to 0.9 in steps of 0.025.
RHO_STEP = 0.025
RHO_MAX = 0.9
#: Directions of the support function (every 5°).
_DIRS = 72
#: Tilts ε of a path's frame from v_C (deg): -60° to 60° in steps of 5°.
TILTS_DEG = tuple(range(-60, 61, 5))
#: Turn-rate ramp (in 1 / u_d): from 0 to u_d in this time, as a vehicle rolls into a turn
#: (a fixed wing in about 1.5 s: 0.24 / u_d at u_d = 0.16 rad/s).
RAMP = 0.25
#: Fine steps per 1 / u_d of the numerical heading programs.
_FINE = 200


def _weave_rates(p: float) -> tuple[np.ndarray, float]:
    """Turn rate over one weave period: +1 for p, ramp to -1, -1 for p, ramp to +1."""
    r2 = 2.0 * RAMP
    period = 2.0 * p + 2.0 * r2
    n = max(64, int(period * _FINE))
    t = (np.arange(n) + 0.5) * period / n
    u = np.ones(n)
    m = (t >= p) & (t < p + r2)
    u[m] = 1.0 - 2.0 * (t[m] - p) / r2
    u[(t >= p + r2) & (t < 2 * p + r2)] = -1.0
    m = t >= 2 * p + r2
    u[m] = -1.0 + 2.0 * (t[m] - 2 * p - r2) / r2
    return u, period


def _loop_rates(q: float) -> tuple[np.ndarray, float]:
    """Turn rate over one loop: a dip of depth min(q, 1) (to 0 for q ≥ 1), held for a
    straight leg of max(q - 1, 0), centred on t = 0, and 1 elsewhere; the heading turns
    2π per period."""
    depth = min(q, 1.0)
    leg = max(q - 1.0, 0.0)
    ramp = RAMP * depth
    # ∫u = turn + ramp (1 - depth/2) + leg (1 - depth) = 2π over the period
    turn = 2.0 * math.pi - ramp * (1.0 - 0.5 * depth) - leg * (1.0 - depth)
    period = turn + ramp + leg
    n = max(64, int(period * _FINE))
    t = (np.arange(n) + 0.5) * period / n
    # time from the dip's centre, in [0, period/2]
    tc = np.abs(np.where(t > 0.5 * period, t - period, t))
    u = np.ones(n)
    if ramp > 0.0:
        u = 1.0 - depth * (1.0 - np.clip((tc - 0.5 * leg) / (0.5 * ramp), 0.0, 1.0))
    return u, period


def _program(family: str, param: float) -> tuple[np.ndarray, float]:
    """δ (rad) over one period on the fine grid, and the period."""
    u, period = (_weave_rates if family == WEAVE else _loop_rates)(param)
    dt = period / len(u)
    delta = np.cumsum(u) * dt - 0.5 * u * dt
    if family == WEAVE:
        # the swing centred on the course: δ between -α and α
        delta -= 0.5 * (delta.max() + delta.min())
    else:
        # the dip's centre (t = 0, mid-leg) is where the UAV heads along v_C: δ = 0
        delta -= 0.5 * (delta[0] + delta[-1] - 2.0 * math.pi)
    return delta, period


def _mean_along(family: str, param: float) -> float:
    # the mean of cos δ: the UAV's mean velocity along v_C, in v
    return float(np.mean(np.cos(_program(family, param)[0])))


def _solve_param(family: str, rho: float) -> float:
    """The parameter whose path closes at ρ (mean cos δ = ρ): bracketed, then the
    Illinois variant of regula falsi (about 10 evaluations)."""
    if family == WEAVE:
        # mean cos δ falls as the plateau p grows (p = 0: the narrowest swing)
        lo, hi = 0.0, 2.0 * math.pi
    else:
        # mean cos δ rises with the dip and the leg
        lo, hi = 0.0, 1.0
        while _mean_along(family, hi) < rho and hi < 1e4:
            hi *= 2.0
    f_lo, f_hi = _mean_along(family, lo) - rho, _mean_along(family, hi) - rho
    if f_lo * f_hi > 0.0:
        return lo if abs(f_lo) < abs(f_hi) else hi
    side = 0
    for _ in range(60):
        mid = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        f_mid = _mean_along(family, mid) - rho
        if abs(f_mid) < 1e-10 or hi - lo < 1e-12:
            return mid
        if f_mid * f_hi > 0.0:
            hi, f_hi = mid, f_mid
            if side == -1:
                f_lo *= 0.5
            side = -1
        else:
            lo, f_lo = mid, f_mid
            if side == 1:
                f_hi *= 0.5
            side = 1
    return mid


def heading_program(family: str, rho: float, n: int = _SAMPLES) -> tuple[np.ndarray, float]:
    """δ = ψ - ψ_C (rad) at n instants uniform over one period of the path that closes
    at ρ, and the period (in 1 / u_d)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}")
    delta, period = _program(family, _solve_param(family, rho))
    idx = np.clip(((np.arange(n) + 0.5) * len(delta) / n).astype(int), 0, len(delta) - 1)
    return delta[idx], period


def max_turn_rate(x: np.ndarray, y: np.ndarray, rho: float) -> float:
    """Largest |ψ̇| (in u_d) of a closed relative path (samples uniform in time, unit
    speed v = 1) flown with the speed solve |s t̂ + v_C| = 1, v_C = (0, ρ)."""
    dx, dy = np.roll(x, -1) - x, np.roll(y, -1) - y
    ds = np.hypot(dx, dy)
    tx, ty = dx / ds, dy / ds
    p = ty * rho
    # s = -(t̂·v_C) + sqrt((t̂·v_C)² + v² - |v_C|²)
    s = -p + np.sqrt(p * p + 1.0 - rho * rho)
    psi = np.arctan2(s * tx, s * ty + rho)
    dt = ds / s
    dpsi = np.mod(np.roll(psi, -1) - psi + math.pi, 2.0 * math.pi) - math.pi
    return float(np.max(np.abs(dpsi / (0.5 * (dt + np.roll(dt, -1))))))


@dataclass(frozen=True, slots=True)
class Shape:
    """One stored path at unit L: `samples` holds x, y, x', y', x'', y'' at
    TABLE_SAMPLES phases (derivatives per radian of phase), `support` h(φ) at _DIRS
    directions, `phase_rate` θ̇ in rad per 1 / u_d (2π over the period)."""

    family: str
    rho: float
    samples: np.ndarray
    support: np.ndarray
    phase_rate: float


_BASES: tuple[np.ndarray, np.ndarray] | None = None


def _bases() -> tuple[np.ndarray, np.ndarray]:
    """e^{i k θ} at the _SAMPLES phases (j + 0.5) 2π / n and the TABLE_SAMPLES phases
    j 2π / n, k = 0..HARMONICS."""
    global _BASES
    if _BASES is None:
        k = np.arange(HARMONICS + 1)
        th_u = 2.0 * math.pi * (np.arange(_SAMPLES) + 0.5) / _SAMPLES
        th_t = 2.0 * math.pi * np.arange(TABLE_SAMPLES) / TABLE_SAMPLES
        _BASES = (np.exp(1j * np.outer(k, th_u)), np.exp(1j * np.outer(k, th_t)))
    return _BASES


def make_shape(family: str, rho: float) -> Shape:
    """The path of `family` that closes at ρ (module docstring)."""
    delta, period = _program(family, _solve_param(family, rho))
    dt = period / len(delta)
    # ṙ = (sin δ, cos δ - ρ) at unit speed and turn rate
    xf = np.cumsum(np.sin(delta)) * dt
    yf = np.cumsum(np.cos(delta) - rho) * dt
    idx = np.clip(((np.arange(_SAMPLES) + 0.5) * len(delta) / _SAMPLES).astype(int), 0,
                  len(delta) - 1)
    x, y = xf[idx], yf[idx]
    # centred on its bounding box; its Fourier series, harmonics 0..HARMONICS
    x = x - 0.5 * (x.max() + x.min())
    y = y - 0.5 * (y.max() + y.min())
    cx = np.fft.rfft(x)[:HARMONICS + 1] / _SAMPLES
    cy = np.fft.rfft(y)[:HARMONICS + 1] / _SAMPLES
    k = np.arange(HARMONICS + 1)
    w = np.where(k == 0, 1.0, 2.0)
    # samples at θ_j = 2π (j + 0.5) / n: shift each harmonic by half a sample
    shift = np.exp(-1j * math.pi * k / _SAMPLES)
    cx, cy = cx * w * shift, cy * w * shift

    def series(c: np.ndarray, basis: np.ndarray, order: int) -> np.ndarray:
        # d^order/dθ^order of Re Σ c_k e^{i k θ}, basis e^{i k θ_j}
        return np.real((c * (1j * k) ** order) @ basis)

    e_u, e_t = _bases()
    xs, ys = series(cx, e_u, 0), series(cy, e_u, 0)
    # the truncated series turns a little faster in places: scaled up to u_d
    scale = max(1.0, max_turn_rate(xs, ys, rho))
    xs, ys = xs * scale, ys * scale
    phi = 2.0 * math.pi * np.arange(_DIRS) / _DIRS
    # h(φ) = max_j (x_j sin φ + y_j cos φ)
    support = np.max(np.outer(np.sin(phi), xs) + np.outer(np.cos(phi), ys), axis=1)
    samples = scale * np.stack([series(cx, e_t, 0), series(cy, e_t, 0), series(cx, e_t, 1),
                                series(cy, e_t, 1), series(cx, e_t, 2), series(cy, e_t, 2)])
    # the phase advances 2π per period; a path scaled by `scale` takes that much longer
    return Shape(family, rho, samples, support, 2.0 * math.pi / (period * scale))


def tilted_turn_factors(shape: Shape, tilts_rad) -> np.ndarray:
    """Largest turn rate (in u_d) of `shape` flown with its frame turned by ε from v_C
    (the frame's along axis at ψ_C + ε), for each ε: 1 at ε = 0, more as the path meets
    v_C from a side it was not made for."""
    x, y = shape.samples[0], shape.samples[1]
    e = np.asarray(tilts_rad, float)[:, None]
    c, s = np.cos(e), np.sin(e)
    # the path in v_C's frame: x_v = x cos ε + y sin ε, y_v = -x sin ε + y cos ε
    xv, yv = x * c + y * s, -x * s + y * c
    rho = shape.rho
    dx, dy = np.roll(xv, -1, axis=1) - xv, np.roll(yv, -1, axis=1) - yv
    ds = np.hypot(dx, dy)
    p = dy / ds * rho
    # s = -(t̂·v_C) + sqrt((t̂·v_C)² + v² - |v_C|²), as in max_turn_rate
    sp = -p + np.sqrt(p * p + 1.0 - rho * rho)
    psi = np.arctan2(sp * dx / ds, sp * dy / ds + rho)
    dt = ds / sp
    dpsi = np.mod(np.roll(psi, -1, axis=1) - psi + math.pi, 2.0 * math.pi) - math.pi
    return np.max(np.abs(dpsi / (0.5 * (dt + np.roll(dt, -1, axis=1)))), axis=1)


class ShapeTable:
    """Both families on the ρ grid; each entry (path, support, turn factors at every
    tilt) is built the first time it is needed and kept."""

    def __init__(self) -> None:
        self.rhos = [i * RHO_STEP for i in range(int(round(RHO_MAX / RHO_STEP)) + 1)]
        self.tilts_rad = tuple(math.radians(t) for t in TILTS_DEG)
        self._entries: dict[tuple[str, int], tuple[Shape, np.ndarray, list]] = {}

    def _entry(self, family: str, i: int) -> tuple[Shape, np.ndarray, list]:
        e = self._entries.get((family, i))
        if e is None:
            if family not in FAMILIES:
                raise ValueError(f"unknown family {family!r}")
            sh = make_shape(family, self.rhos[i])
            factors = tilted_turn_factors(sh, self.tilts_rad)
            e = self._entries[(family, i)] = (sh, factors, sh.samples.tolist())
        return e

    def fill(self) -> ShapeTable:
        """Build every entry now (74, about 0.2 s here): a planner then never builds one
        inside a control step (about 3 ms each), and the table's memory is all taken up
        front."""
        for family in FAMILIES:
            for i in range(len(self.rhos)):
                self._entry(family, i)
        return self

    def shape(self, family: str, i: int) -> Shape:
        return self._entry(family, i)[0]

    def _index(self, rho: float) -> tuple[int, float]:
        r = min(max(rho, 0.0), RHO_MAX) / RHO_STEP
        i = min(int(r), len(self.rhos) - 2)
        return i, r - i

    def factors_at(self, family: str, rho: float) -> np.ndarray:
        """The turn factor at ρ (linear between grid points) for every tilt."""
        i, f = self._index(rho)
        a, b = self._entry(family, i)[1], self._entry(family, i + 1)[1]
        return a + f * (b - a)

    def support_at(self, family: str, rho: float) -> np.ndarray:
        """h at ρ (linear between grid points), _DIRS directions."""
        i, f = self._index(rho)
        a, b = self._entry(family, i)[0].support, self._entry(family, i + 1)[0].support
        return a + f * (b - a)

    @staticmethod
    def reach_of(h: np.ndarray, phi_rad: np.ndarray) -> np.ndarray:
        """h (from `support_at`) at the directions φ (rad, from the along axis,
        clockwise), linear between its directions: how far the path reaches (unit L)."""
        j = np.mod(phi_rad, 2.0 * math.pi) * (_DIRS / (2.0 * math.pi))
        j0 = np.floor(j).astype(int) % _DIRS
        f = j - np.floor(j)
        return (1.0 - f) * h[j0] + f * h[(j0 + 1) % _DIRS]

    def reach(self, family: str, rho: float, phi_rad: float) -> float:
        """How far (unit L) the path of `family` at ρ reaches from its centre along φ."""
        return float(self.reach_of(self.support_at(family, rho), np.array([phi_rad]))[0])

    def path_at(self, family: str, rho: float) -> tuple[list[float], ...]:
        """The path of `family` at ρ (linear in ρ between grid points) as six lists over
        TABLE_SAMPLES phases: x, y, x', y', x'', y'' (unit L, per radian of phase)."""
        i, f = self._index(rho)
        a = self._entry(family, i)[0].samples
        if f == 0.0:
            return tuple(self._entry(family, i)[2])
        b = self._entry(family, i + 1)[0].samples
        return tuple((a + f * (b - a)).tolist())


def sampled_path(table: ShapeTable, family: str, rho: float) -> tuple[list[float], ...]:
    """`table.path_at(family, rho)`."""
    return table.path_at(family, rho)


_TABLE: ShapeTable | None = None


def shape_table() -> ShapeTable:
    """The table shared by the planners of a process, filled when first asked for."""
    global _TABLE
    if _TABLE is None:
        _TABLE = ShapeTable().fill()
    return _TABLE
