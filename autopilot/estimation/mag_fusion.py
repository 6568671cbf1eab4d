"""Magnetometer fusion: the samples averaged, the mean fused every
``mag_fusion_period_s``.

The samples of one mean are taken in different attitudes: a vehicle spinning yaw-free at
23 rad/s turns 66 degrees in a 50 ms mean.  Each sample is therefore rotated into NED
with the attitude estimate of its own time as it is added, and the mean is rotated back
into the body with the attitude of the fusion: the mean is then the field as the
magnetometer would read it at the fusion, whatever the vehicle did in between (only the
gyro-integrated rotation between the two times enters; a still vehicle's mean is the
plain mean).  A mean summed in the body frame would lag the attitude and shorten the
field's horizontal part, and ``3axis`` fusion would read both as a tilt.

``3axis`` (the default) fuses the three field components against the site's known
Earth field rotated into the body (``m_b = R^T m_ned``, ``d m_b / d theta = [m_b x]``
for the body-frame attitude error): the field's direction tells the tilt as well as the
heading, which separates a tilt from a horizontal accelerometer bias about the axes the
field is not along.  ``heading`` fuses the tilt-compensated heading alone (EKF2's yaw
fusion).  Each has an innovation gate (``mag_gate`` / ``heading_gate``).  The heading of
one sample also gives the filter its initial yaw (:meth:`MagFusion.heading`).

Owns: the known field, the running mean of the samples (in NED), the magnetometer's latest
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

    def add(self, mag: tuple, q: list) -> None:
        """One sample into the running mean, rotated into NED by ``q``, the attitude
        estimate (body -> NED) at the sample's time."""
        R = quat_to_rotation(*q)
        mx, my, mz = mag
        m = self._sum
        m[0] += R[0][0] * mx + R[0][1] * my + R[0][2] * mz
        m[1] += R[1][0] * mx + R[1][1] * my + R[1][2] * mz
        m[2] += R[2][0] * mx + R[2][1] * my + R[2][2] * mz
        self._n += 1

    def due(self, t_usec: int) -> bool:
        """A mean is waiting and the fusion period has passed since the last one."""
        return bool(self._n) and (self._fused_us is None
                                  or t_usec - self._fused_us >= self._period_us - 1)

    def fuse_mean(self, state: ErrorState, t_usec: int) -> bool:
        """Fuse the mean of the samples since the last fusion and start a new one; True
        when it passed its gate."""
        n = self._n
        R = quat_to_rotation(*state.q)
        sx, sy, sz = (v / n for v in self._sum)
        mean = tuple(R[0][i] * sx + R[1][i] * sy + R[2][i] * sz for i in range(3))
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
