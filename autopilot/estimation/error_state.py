"""The error-state filter's state: the nominal state, its error covariance, the IMU
prediction, and the measurement updates every fusion shares.

Nominal state (and error state): attitude quaternion body -> NED (a body-frame rotation
vector, 3), NED velocity (3) and position (3), gyro bias (3), accelerometer bias (3) and
barometer offset (1): 16 error states, indexed by ``TH, VEL, POS, BG, BA, BB``.

Prediction on every IMU sample: the quaternion is rotated by the bias-corrected angular
rate, velocity integrates the rotated bias-corrected specific force plus gravity,
position the mean velocity; the covariance with the first-order transition matrix and
PX4's noise conventions (``EKF2_GYR_NOISE`` etc. as per-step std times dt).

Updates: a scalar measurement with a sparse row (:meth:`ErrorState.fuse`, no matrix
inverse) or a 3-vector measurement acting on one block (:meth:`ErrorState.fuse_block`),
accumulated into the error state until :meth:`ErrorState.inject` adds it to the nominal
state.  The position and velocity corrections are also summed (``corrections``), so a
buffered past estimate can be brought up to date (:mod:`.gps_fusion`).

Owns: the nominal state, the covariance and the accumulated correction.
Must not: know which sensor a measurement comes from, its gates or its timing (the
fusion modules decide what to fuse), or read files, clocks or sockets.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.estimation.params import EkfParams
from autopilot.estimation.rotations import (
    inverse3,
    quat_multiply_rotvec,
    quat_to_rotation,
)
from octo_common.attitude import quaternion_to_euler
from octo_common.sensor_samples import ImuSample

N_STATES = 16
TH, VEL, POS, BG, BA, BB = 0, 3, 6, 9, 12, 15


class ErrorState:
    """The filter's state.  ``gravity`` is the vehicle's g (m/s^2)."""

    def __init__(self, params: EkfParams, gravity: float):
        self.params = params
        self.g = float(gravity)
        self.q = [1.0, 0.0, 0.0, 0.0]
        self.v = [0.0, 0.0, 0.0]
        self.pos = [0.0, 0.0, 0.0]
        self.bg = [0.0, 0.0, 0.0]
        self.ba = [0.0, 0.0, 0.0]
        self.baro_offset = 0.0
        self.P = np.zeros((N_STATES, N_STATES))
        self._phi = np.eye(N_STATES)
        idx = [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
        idx += [(VEL + i, TH + j) for i in range(3) for j in range(3)]
        idx += [(VEL + i, BA + j) for i in range(3) for j in range(3)]
        self._phi_idx = np.array([i * N_STATES + j for i, j in idx])
        self._q_matrix = np.zeros((N_STATES, N_STATES))
        self._phi_dt = None
        self._q_diag = np.zeros(N_STATES)
        self.rates = (0.0, 0.0, 0.0)
        self._last_gyro: tuple | None = None     # the previous IMU sample's raw rates
        self._rate_filter_hz = params.rate_filter_hz
        self.corr_p = [0.0, 0.0, 0.0]       # every position correction so far, summed
        self.corr_v = [0.0, 0.0, 0.0]
        self.resets = 0                      # position/velocity resets so far
        self._dx = np.zeros(N_STATES)
        self._updates = 0

    # ============================================================ start

    def initialise(self, q: tuple, variances: np.ndarray, down: float | None) -> None:
        """The aligned attitude ``q`` with the error variances ``variances``; ``down``
        the position's down component when a height is known."""
        self.q = list(q)
        self.P = np.diag(variances)
        if down is not None:
            self.pos[2] = down

    def hold_rates(self, wx: float, wy: float, wz: float) -> None:
        """The body rates handed on before the filter is aligned (the raw gyro)."""
        self.rates = (wx, wy, wz)

    # ============================================================ prediction

    def predict(self, s: ImuSample, dt: float) -> None:
        if dt <= 0.0:
            return
        bg, ba = self.bg, self.ba
        wx, wy, wz = s.xgyro - bg[0], s.ygyro - bg[1], s.zgyro - bg[2]
        ax, ay, az = s.xacc - ba[0], s.yacc - ba[1], s.zacc - ba[2]
        self._update_rates(wx, wy, wz, dt)
        # the attitude turns by the rate's mean over the step (trapezoidal, as PX4's IMU
        # integrator): the last sample alone turns it early by half a step of any change
        # in the rate (1.5 deg of heading after a spin-up to 23 rad/s)
        last = self._last_gyro
        self._last_gyro = (s.xgyro, s.ygyro, s.zgyro)
        if last is not None:
            wx = 0.5 * (last[0] + s.xgyro) - bg[0]
            wy = 0.5 * (last[1] + s.ygyro) - bg[1]
            wz = 0.5 * (last[2] + s.zgyro) - bg[2]
        R = quat_to_rotation(*self.q)
        # velocity and position (trapezoidal position)
        an = R[0][0] * ax + R[0][1] * ay + R[0][2] * az
        ae = R[1][0] * ax + R[1][1] * ay + R[1][2] * az
        ad = R[2][0] * ax + R[2][1] * ay + R[2][2] * az + self.g
        v, p = self.v, self.pos
        v0 = (v[0], v[1], v[2])
        v[0] += an * dt
        v[1] += ae * dt
        v[2] += ad * dt
        p[0] += 0.5 * (v0[0] + v[0]) * dt
        p[1] += 0.5 * (v0[1] + v[1]) * dt
        p[2] += 0.5 * (v0[2] + v[2]) * dt
        self.q = quat_multiply_rotvec(self.q, wx * dt, wy * dt, wz * dt)
        # covariance: P <- Phi P Phi^T + Q.  The entries of Phi that change every step
        # (-[w x] dt, -R [a x] dt, -R dt) go in with one indexed assignment.
        if dt != self._phi_dt:
            self._set_constant_blocks(dt)
        wxd, wyd, wzd = wx * dt, wy * dt, wz * dt
        r0, r1, r2 = R
        m = -dt
        # -R [a x] dt: column j of R [a x] is R (e_j x a)... written out per element
        self._phi.flat[self._phi_idx] = (
            wzd, -wyd, -wzd, wxd, wyd, -wxd,
            m * (r0[1] * az - r0[2] * ay), m * (r0[2] * ax - r0[0] * az),
            m * (r0[0] * ay - r0[1] * ax),
            m * (r1[1] * az - r1[2] * ay), m * (r1[2] * ax - r1[0] * az),
            m * (r1[0] * ay - r1[1] * ax),
            m * (r2[1] * az - r2[2] * ay), m * (r2[2] * ax - r2[0] * az),
            m * (r2[0] * ay - r2[1] * ax),
            m * r0[0], m * r0[1], m * r0[2], m * r1[0], m * r1[1], m * r1[2],
            m * r2[0], m * r2[1], m * r2[2])
        Phi = self._phi
        P = Phi @ self.P @ Phi.T
        P += self._q_matrix
        self.P = P

    def _set_constant_blocks(self, dt: float) -> None:
        Phi = self._phi
        for i in range(3):
            Phi[TH + i, BG + i] = -dt
            Phi[POS + i, VEL + i] = dt
        p = self.params
        q = self._q_diag
        q[TH:TH + 3] = (p.gyro_noise_rad_s * dt) ** 2
        q[VEL:VEL + 3] = (p.accel_noise_m_s2 * dt) ** 2
        q[POS:POS + 3] = 0.0
        q[BG:BG + 3] = (p.gyro_bias_noise_rad_s2 * dt) ** 2
        q[BA:BA + 3] = (p.accel_bias_noise_m_s3 * dt) ** 2
        q[BB] = p.baro_bias_noise_m_s ** 2 * dt
        self._q_matrix = np.diag(q)
        self._phi_dt = dt

    def _update_rates(self, wx: float, wy: float, wz: float, dt: float) -> None:
        fc = self._rate_filter_hz
        if fc <= 0.0:
            self.rates = (wx, wy, wz)
            return
        k = 1.0 - math.exp(-2.0 * math.pi * fc * dt)
        r = self.rates
        self.rates = (r[0] + k * (wx - r[0]), r[1] + k * (wy - r[1]), r[2] + k * (wz - r[2]))

    # ============================================================== updates

    def fuse(self, h: dict, innovation: float, variance: float) -> None:
        """One scalar measurement with sparse row ``h`` ({state index: coefficient}),
        accumulated into the error state (innovation taken relative to it)."""
        P = self.P
        items = tuple(h.items())
        j0, c0 = items[0]
        ph = P[:, j0] * c0
        for j, c in items[1:]:
            ph += P[:, j] * c
        s = variance
        y = innovation
        dx = self._dx
        for j, c in items:
            s += c * ph.item(j)
            y -= c * dx.item(j)
        k = ph * (1.0 / s)
        dx += k * y
        P -= np.outer(k, ph)

    def fuse_block(self, lo: int, H: np.ndarray, innovation: np.ndarray,
                   variance: np.ndarray) -> None:
        """A vector measurement whose rows ``H`` act on the states ``lo .. lo + H.shape[1]``
        (one update: ``K = P H^T (H P H^T + R)^-1``), accumulated into the error state."""
        hi = lo + H.shape[1]
        P = self.P
        pht = P[:, lo:hi] @ H.T
        S = H @ pht[lo:hi]
        S.flat[::S.shape[0] + 1] += variance
        K = pht @ inverse3(S) if S.shape[0] == 3 else pht @ np.linalg.inv(S)
        y = innovation - H @ self._dx[lo:hi]
        self._dx += K @ y
        P -= K @ pht.T

    def test_ratio(self, h: dict, innovation: float, variance: float, gate: float) -> float:
        """``innovation^2 / (gate^2 (h P h^T + variance))`` for the sparse row ``h``."""
        P = self.P
        s = variance
        for i, ci in h.items():
            for j, cj in h.items():
                s += ci * cj * P.item(i, j)
        return innovation * innovation / (gate * gate * s)

    def fuse_gated(self, h: dict, innovation: float, variance: float, gate: float) -> float:
        """A scalar measurement behind its gate: its test ratio (:meth:`test_ratio`), and
        when that is at most 1 the measurement fused and injected."""
        ratio = self.test_ratio(h, innovation, variance, gate)
        if ratio <= 1.0:
            self.fuse(h, innovation, variance)
            self.inject()
        return ratio

    def inject(self) -> None:
        """Add the accumulated error-state correction to the nominal state."""
        dx = self._dx.tolist()
        self.q = quat_multiply_rotvec(self.q, dx[0], dx[1], dx[2])
        v, pos, bg, ba, cv, cp = self.v, self.pos, self.bg, self.ba, self.corr_v, self.corr_p
        for i in range(3):
            v[i] += dx[VEL + i]
            pos[i] += dx[POS + i]
            bg[i] += dx[BG + i]
            ba[i] += dx[BA + i]
            cv[i] += dx[VEL + i]
            cp[i] += dx[POS + i]
        self.baro_offset += dx[BB]
        self._dx.fill(0.0)
        self._updates += 1
        if self._updates % 16 == 0:          # keep P symmetric with positive variances
            P = self.P
            P += P.T
            P *= 0.5
            d = P.reshape(-1)[::N_STATES + 1]
            np.maximum(d, 1e-12, out=d)

    def reset_position_velocity(self, ned: tuple, vel: tuple, position_std: float,
                                velocity_std: float) -> None:
        """Position and velocity set to ``ned`` and ``vel`` (the jump counted in the
        corrections), their covariance rows and columns to the given stds alone."""
        self.resets += 1
        for i in range(3):
            self.corr_p[i] += ned[i] - self.pos[i]
            self.corr_v[i] += vel[i] - self.v[i]
            self.pos[i] = ned[i]
            self.v[i] = vel[i]
        P = self.P
        for block, std in ((POS, position_std), (VEL, velocity_std)):
            P[block:block + 3, :] = 0.0
            P[:, block:block + 3] = 0.0
            for i in range(3):
                P[block + i, block + i] = std * std

    def corrections(self) -> tuple[tuple, int]:
        """Every position and velocity correction so far, summed (N, E, D position, then
        velocity; resets included), and the number of resets among them."""
        cp, cv = self.corr_p, self.corr_v
        return (cp[0], cp[1], cp[2], cv[0], cv[1], cv[2]), self.resets

    # =============================================================== output

    def output(self) -> tuple:
        """``(x, y, z, phi, theta, psi, vx, vy, vz, p, q, r)``."""
        phi, theta, psi = quaternion_to_euler(*self.q)
        return (self.pos[0], self.pos[1], self.pos[2], phi, theta, psi,
                self.v[0], self.v[1], self.v[2], *self.rates)

    def variance(self, i: int) -> float:
        return self.P.item(i, i)

    def std(self, i: int) -> float:
        return math.sqrt(max(0.0, float(self.P[i, i])))
