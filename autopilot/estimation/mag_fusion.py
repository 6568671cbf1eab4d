"""Magnetometer fusion: the samples averaged, the mean fused every
``mag_fusion_period_s``.

``3axis`` (the default) fuses the three field components against the site's known
Earth field rotated into the body (``m_b = R^T m_ned``, ``d m_b / d theta = [m_b x]``
for the body-frame attitude error): the field's direction tells the tilt as well as the
heading, which separates a tilt from a horizontal accelerometer bias about the axes the
field is not along.  ``heading`` fuses the tilt-compensated heading alone (EKF2's yaw
fusion).  Each has an innovation gate (``mag_gate`` / ``heading_gate``).  The heading of
one sample also gives the filter its initial yaw (:meth:`MagFusion.heading`).

Owns: the known field, the running mean of the samples, the magnetometer's latest
innovation and test ratio.
Must not: decide when a fusion may run (the filter's one-fusion-per-period schedule,
:mod:`.ekf`), or touch the state but through :class:`.error_state.ErrorState`'s updates.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.estimation.error_state import TH, ErrorState
from autopilot.estimation.params import EkfParams
from autopilot.estimation.rotations import quat_to_rotation, tilt_compensated_heading, wrap
from octo_common.attitude import quaternion_to_euler


class MagFusion:
    def __init__(self, params: EkfParams):
        self.params = params
        p = params
        dec, inc = math.radians(p.mag_declination_deg), math.radians(p.mag_inclination_deg)
        self._field_ned = (p.mag_strength_gauss * math.cos(inc) * math.cos(dec),
                           p.mag_strength_gauss * math.cos(inc) * math.sin(dec),
                           p.mag_strength_gauss * math.sin(inc))
        self._sum = [0.0, 0.0, 0.0]
        self._n = 0
        self._fused_us: int | None = None
        self._period_us = round(p.mag_fusion_period_s * 1e6)
        self.innovation: tuple | float = 0.0
        self.test_ratio = 0.0
        self.rejected = 0
        self.fused = 0

    def heading(self, mag: tuple, phi: float, theta: float) -> float:
        """The tilt-compensated heading of one sample (rad, true north)."""
        return wrap(tilt_compensated_heading(*mag, phi, theta)
                    + math.radians(self.params.mag_declination_deg))

    def add(self, mag: tuple) -> None:
        """One sample into the running mean."""
        m = self._sum
        m[0] += mag[0]
        m[1] += mag[1]
        m[2] += mag[2]
        self._n += 1

    def due(self, t_usec: int) -> bool:
        """A mean is waiting and the fusion period has passed since the last one."""
        return bool(self._n) and (self._fused_us is None
                                  or t_usec - self._fused_us >= self._period_us - 1)

    def fuse_mean(self, state: ErrorState, t_usec: int) -> bool:
        """Fuse the mean of the samples since the last fusion and start a new one; True
        when it passed its gate."""
        n = self._n
        mean = (self._sum[0] / n, self._sum[1] / n, self._sum[2] / n)
        self._sum = [0.0, 0.0, 0.0]
        self._n = 0
        self._fused_us = t_usec
        if self.params.mag_fusion == "3axis":
            return self._fuse_3axis(state, mean)
        return self._fuse_heading(state, mean)

    def _fuse_heading(self, state: ErrorState, mag: tuple) -> bool:
        phi, theta, psi = quaternion_to_euler(*state.q)
        innovation = wrap(self.heading(mag, phi, theta) - psi)
        ct = math.cos(theta)
        if abs(ct) < 0.1:
            return False                     # heading undefined near vertical
        h = {TH + 1: math.sin(phi) / ct, TH + 2: math.cos(phi) / ct}
        ratio = state.fuse_gated(h, innovation, self.params.heading_noise_rad ** 2,
                                 self.params.heading_gate)
        self.innovation = innovation
        self.test_ratio = ratio
        if ratio > 1.0:
            self.rejected += 1
            return False
        self.fused += 1
        return True

    def _fuse_3axis(self, state: ErrorState, mag: tuple) -> bool:
        R = quat_to_rotation(*state.q)
        f = self._field_ned
        pred = [R[0][i] * f[0] + R[1][i] * f[1] + R[2][i] * f[2] for i in range(3)]
        mx, my, mz = pred
        rows = ({TH + 1: -mz, TH + 2: my}, {TH: mz, TH + 2: -mx}, {TH: -my, TH + 1: mx})
        var = self.params.mag_noise_gauss ** 2
        innov = [mag[i] - pred[i] for i in range(3)]
        ratios = [state.test_ratio(rows[i], innov[i], var, self.params.mag_gate)
                  for i in range(3)]
        self.innovation = tuple(innov)
        self.test_ratio = max(ratios)
        if max(ratios) > 1.0:
            self.rejected += 1
            return False
        H = np.array(((0.0, -mz, my), (mz, 0.0, -mx), (-my, mx, 0.0)))
        state.fuse_block(TH, H, np.array(innov), np.full(3, var))
        state.inject()
        self.fused += 1
        return True
