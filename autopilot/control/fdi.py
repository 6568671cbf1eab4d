"""Rotor-effectiveness estimates from measured rotor speeds (paper §4.1, SPEC §9).

The paper obtains ``w_i`` "by directly comparing the demanded and the actual
rotor speed".  With the fault model of eq. 13 the rotor heads for
``eta_i * Omega_cmd`` with ``eta_i = sqrt(w_i)``; through a first-order motor
lag of time constant ``tau`` sampled every ``dt``:

    Omega[k] = a Omega[k-1] + (1 - a) eta Omega_cmd[k-1],      a = exp(-dt / tau)

Inverting this motor model gives a raw estimate of where the rotor is heading,
one sample after the fact (``a = 0`` without lag: the plain speed ratio):

    eta_raw[k] = (Omega_meas[k] - a Omega_meas[k-1]) / ((1 - a) Omega_cmd[k-1])

That inversion amplifies measurement noise (its standard deviation is
``sigma sqrt(1 + a^2) / ((1 - a) Omega_cmd)``), so the estimate is held steady
by a smoothing filter and moved at once only when a two-sided CUSUM test on the
normalised residual detects a change; the estimate then restarts at the mean
of the raw samples since the change began.  ``w_i = clip(eta_hat, 0, 1)^2``.
Below ``min_expected_speed`` the ratio is not judged and the estimate is held.
"""

from __future__ import annotations

import math

from autopilot.config import FdiParams


class RotorSpeedFdi:
    """Effectiveness estimator for ``n`` rotors."""

    def __init__(self, params: FdiParams, motor_time_constant_s: float, n_rotors: int = 8):
        self.params = params
        self.tau = motor_time_constant_s
        self.n = n_rotors
        self._dt = None
        self._a = 0.0
        self._noise_gain = 1.0
        self.reset()

    def reset(self) -> None:
        """Forget everything: all rotors healthy."""
        n = self.n
        self.eta = [1.0] * n
        self._w = (1.0,) * n
        self._last_meas: list | None = None
        self._g_up = [0.0] * n
        self._g_down = [0.0] * n
        self._sum_up = [0.0] * n
        self._sum_down = [0.0] * n
        self._n_up = [0] * n
        self._n_down = [0] * n
        self.changes = 0

    @property
    def w(self) -> tuple:
        """The effectiveness estimates ``w_i = clip(eta_i, 0, 1)^2``."""
        return self._w

    def _set_dt(self, dt: float) -> None:
        self._dt = dt
        if self.tau > 0.0:
            a = math.exp(-dt / self.tau)
            self._a = a
            self._noise_gain = math.sqrt(1.0 + a * a) / (1.0 - a)
        else:
            self._a = 0.0
            self._noise_gain = 1.0
        ts = self.params.smoothing_time_s
        self._alpha = dt / (ts + dt) if ts > 0.0 else 1.0

    def update(self, measured, commanded, dt: float) -> tuple:
        """Take the rotor speeds measured now and the (limited) commands that were applied
        over the last ``dt``; return the effectiveness estimates ``w_1 .. w_n``."""
        if dt != self._dt:
            self._set_dt(dt)
        last = self._last_meas
        self._last_meas = list(measured)
        if last is None and self._a > 0.0:
            return self._w
        p = self.params
        a = self._a
        gain = 1.0 - a
        sigma0 = p.speed_noise_std * self._noise_gain
        k, h = p.cusum_drift, p.cusum_threshold
        alpha = self._alpha
        min_speed = p.min_expected_speed
        eta = self.eta
        g_up, g_down = self._g_up, self._g_down
        changed = False
        for i in range(self.n):
            c = commanded[i]
            if c < min_speed:
                continue              # too slow to judge: hold the estimate
            raw = (measured[i] - a * last[i]) / (gain * c) if a > 0.0 else measured[i] / c
            est = eta[i]
            z = (raw - est) * c / sigma0          # residual in standard deviations
            gu = g_up[i] + z - k
            gd = g_down[i] - z - k
            if gu > 0.0:
                g_up[i] = gu
                self._sum_up[i] += raw
                self._n_up[i] += 1
            elif g_up[i] != 0.0 or self._n_up[i]:
                g_up[i], self._sum_up[i], self._n_up[i] = 0.0, 0.0, 0
            if gd > 0.0:
                g_down[i] = gd
                self._sum_down[i] += raw
                self._n_down[i] += 1
            elif g_down[i] != 0.0 or self._n_down[i]:
                g_down[i], self._sum_down[i], self._n_down[i] = 0.0, 0.0, 0
            if gu > h or gd > h:
                # a change: restart at the mean of the raw samples since it began
                new = (self._sum_up[i] / self._n_up[i] if gu > h
                       else self._sum_down[i] / self._n_down[i])
                new = min(max(new, 0.0), 1.0)
                g_up[i] = g_down[i] = 0.0
                self._sum_up[i] = self._sum_down[i] = 0.0
                self._n_up[i] = self._n_down[i] = 0
                self.changes += 1
            else:
                new = est + alpha * (raw - est)
            if new != est:
                eta[i] = new
                changed = True
        if changed:
            self._w = tuple(min(max(e, 0.0), 1.0) ** 2 for e in eta)
        return self._w
