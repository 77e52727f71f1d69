"""A constant-velocity Kalman filter on a plane, in plain float math.

State s = [x, y, vx, vy] (units of the caller: metres on the HPCS plane for the target
estimator, pixels for image-plane prediction). Motion model (white acceleration):

    s_k = F s_{k-1} + w,   F = [[1,0,dt,0],[0,1,0,dt],[0,0,1,0],[0,0,0,1]],
    Q = σ_a² [[dt⁴/4, 0, dt³/2, 0], [0, dt⁴/4, 0, dt³/2], [dt³/2, 0, dt², 0], [0, dt³/2, 0, dt²]]

Measurement z = H s + v, H = [[1,0,0,0],[0,1,0,0]], v ~ N(0, R) with a full 2x2 R.

    predict:  s = F s,  P = F P Fᵀ + Q
    update:   y = z - H s,  S = H P Hᵀ + R,  K = P Hᵀ S⁻¹,  s = s + K y,  P = (I - K H) P

An innovation whose squared Mahalanobis distance yᵀ S⁻¹ y exceeds the gate is rejected
(outlier); after `max_rejections` rejections in a row the filter re-initialises on the
measurement, so a real manoeuvre cannot lock it out for ever. Non-finite input is
ignored and never enters the state. 4x4 math is written out by hand: numpy's per-call
overhead is larger than the arithmetic at this size.
"""

from __future__ import annotations

import math

#: χ² with 2 degrees of freedom at 99.9 %: a gate that rejects one good measurement in 1000.
CHI2_2DOF_999 = 13.816


class ConstantVelocityKF2D:
    """Constant-velocity Kalman filter for a point on a plane.

    accel_std: σ_a, standard deviation of the white acceleration (units/s²).
    initial_vel_var: variance of each velocity component at initialisation (units²/s²).
    gate: squared Mahalanobis distance above which an innovation is rejected
    (math.inf disables gating).
    max_rejections: consecutive rejections after which the filter re-initialises.
    """

    def __init__(self, accel_std: float, *, initial_vel_var: float = 100.0,
                 gate: float = CHI2_2DOF_999, max_rejections: int = 5) -> None:
        if not (math.isfinite(accel_std) and accel_std >= 0):
            raise ValueError("accel_std must be finite and >= 0")
        self.accel_var = accel_std * accel_std
        self.initial_vel_var = initial_vel_var
        self.gate = gate
        self.max_rejections = max_rejections
        self._s = [0.0, 0.0, 0.0, 0.0]
        self._p = [[0.0] * 4 for _ in range(4)]
        self._initialised = False
        self._rejections = 0

    # --- state ---------------------------------------------------------------------
    @property
    def initialised(self) -> bool:
        return self._initialised

    @property
    def position(self) -> tuple[float, float]:
        return self._s[0], self._s[1]

    @property
    def velocity(self) -> tuple[float, float]:
        return self._s[2], self._s[3]

    @property
    def covariance(self) -> list[list[float]]:
        return [row[:] for row in self._p]

    @property
    def position_var(self) -> float:
        """Mean of the two position variances (units²)."""
        return 0.5 * (self._p[0][0] + self._p[1][1])

    def reset(self) -> None:
        self._initialised = False
        self._rejections = 0

    def initialise(self, x: float, y: float, var: float,
                   vx: float = 0.0, vy: float = 0.0) -> None:
        """Start the filter at (x, y) with position variance `var` and velocity (vx, vy)
        whose variance is `initial_vel_var`."""
        if not all(math.isfinite(v) for v in (x, y, var, vx, vy)) or var < 0:
            return
        self._s = [x, y, vx, vy]
        pv = self.initial_vel_var
        self._p = [[var, 0.0, 0.0, 0.0], [0.0, var, 0.0, 0.0],
                   [0.0, 0.0, pv, 0.0], [0.0, 0.0, 0.0, pv]]
        self._initialised = True
        self._rejections = 0

    # --- predict -------------------------------------------------------------------
    def predict(self, dt_s: float) -> None:
        """Propagate state and covariance by dt_s (ignored unless finite and > 0)."""
        if not self._initialised or not math.isfinite(dt_s) or dt_s <= 0:
            return
        s, p = self._s, self._p
        # s = F s
        s[0] += dt_s * s[2]
        s[1] += dt_s * s[3]
        # P = F P Fᵀ: rows then columns (F = I + dt E, E moves v into position)
        # rows: P[0] += dt P[2], P[1] += dt P[3]
        r0 = [p[0][j] + dt_s * p[2][j] for j in range(4)]
        r1 = [p[1][j] + dt_s * p[3][j] for j in range(4)]
        p[0], p[1] = r0, r1
        for row in p:  # columns: P[:,0] += dt P[:,2], P[:,1] += dt P[:,3]
            row[0] += dt_s * row[2]
            row[1] += dt_s * row[3]
        # + Q (white acceleration)
        q = self.accel_var
        dt2 = dt_s * dt_s
        q_pp = q * dt2 * dt2 / 4.0
        q_pv = q * dt2 * dt_s / 2.0
        q_vv = q * dt2
        p[0][0] += q_pp
        p[1][1] += q_pp
        p[0][2] += q_pv
        p[2][0] += q_pv
        p[1][3] += q_pv
        p[3][1] += q_pv
        p[2][2] += q_vv
        p[3][3] += q_vv

    def predicted_position(self, dt_s: float) -> tuple[float, float]:
        """Position dt_s ahead under constant velocity, without changing the filter."""
        return self._s[0] + dt_s * self._s[2], self._s[1] + dt_s * self._s[3]

    # --- update --------------------------------------------------------------------
    def update(self, x: float, y: float, var_x: float, var_y: float) -> bool:
        """Measurement with independent x and y noise. Returns True if it was used."""
        return self.update_cov(x, y, var_x, 0.0, var_y)

    def update_cov(self, x: float, y: float, r_xx: float, r_xy: float, r_yy: float) -> bool:
        """Measurement (x, y) with full covariance R = [[r_xx, r_xy], [r_xy, r_yy]].

        An uninitialised filter initialises on it. Returns True if the measurement was
        used (initialised or fused), False if it was rejected or not finite.
        """
        if not all(math.isfinite(v) for v in (x, y, r_xx, r_xy, r_yy)) or r_xx < 0 or r_yy < 0:
            return False
        if not self._initialised:
            self.initialise(x, y, max(r_xx, r_yy))
            return True
        s, p = self._s, self._p
        # y = z - H s
        y0 = x - s[0]
        y1 = y - s[1]
        # S = H P Hᵀ + R
        s00 = p[0][0] + r_xx
        s01 = p[0][1] + r_xy
        s10 = p[1][0] + r_xy
        s11 = p[1][1] + r_yy
        det = s00 * s11 - s01 * s10
        if not (det > 0 and math.isfinite(det)):
            return False
        i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
        # d² = yᵀ S⁻¹ y
        d2 = y0 * (i00 * y0 + i01 * y1) + y1 * (i10 * y0 + i11 * y1)
        # `not d2 <= gate`, not `d2 > gate`: a NaN distance (an overflow) is a rejection
        if not d2 <= self.gate:
            self._rejections += 1
            if self._rejections >= self.max_rejections:
                self.initialise(x, y, max(r_xx, r_yy))
                return True
            return False
        self._rejections = 0
        # K = P Hᵀ S⁻¹  (4x2)
        k = [[p[i][0] * i00 + p[i][1] * i10, p[i][0] * i01 + p[i][1] * i11] for i in range(4)]
        # s = s + K y
        for i in range(4):
            s[i] += k[i][0] * y0 + k[i][1] * y1
        # P = (I - K H) P = P - K (H P), H P = first two rows of P
        h0 = p[0][:]
        h1 = p[1][:]
        for i in range(4):
            ki0, ki1 = k[i]
            row = p[i]
            for j in range(4):
                row[j] -= ki0 * h0[j] + ki1 * h1[j]
        # keep P symmetric against rounding
        for i in range(4):
            for j in range(i + 1, 4):
                m = 0.5 * (p[i][j] + p[j][i])
                p[i][j] = p[j][i] = m
        return True
