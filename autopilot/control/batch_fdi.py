"""The rotor-effectiveness estimator of many flights at once: :class:`~autopilot.control.
fdi.RotorSpeedFdi` vectorised over a flight axis (paper §4.1, SPEC §9).

Every per-rotor quantity of the scalar estimator is an ``(8, N)`` array here: the
estimates ``eta``, the last measurement, the CUSUM statistics of both directions and
the samples since the last change; the commands of the late-command window are a list
of ``(8, N)`` arrays; each CUSUM run's raw samples are kept oldest first in ``MAX_RUN``
slots per rotor, direction and flight (a full run shifted by one, as the scalar list drops
its oldest).  The common path of a period (the motor-model inversion, the
window's best command, the CUSUM steps, the smoothing) is the scalar estimator's
arithmetic on arrays, rotor by rotor and flight by flight in the same order of
operations; an alarm (rare: a detected change) takes the estimate to the post-change
mean with the scalar module's own :func:`~autopilot.control.fdi.post_change_mean`, on
the run's samples in their order.  So each flight's estimate is the scalar one's
(``tests/test_batch_fdi.py`` compares them on flights with faults, noise and late
commands).

Owns: the effectiveness estimates of a batch of flights.
Must not: read a clock or see the plants' truth.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.control.fdi import MAX_RUN, FdiState, post_change_mean, step_constants
from octo_common.params import FdiParams


class BatchedRotorSpeedFdi:
    """Effectiveness estimators of ``n_flights`` flights of ``n_rotors`` rotors, the
    commands coming once per ``command_period_s`` (as the flight core's)."""

    def __init__(self, params: FdiParams, motor_time_constant_s: float, n_flights: int,
                 command_period_s: float, n_rotors: int = 8):
        self.params = params
        self.tau = motor_time_constant_s
        self.n = n_rotors
        self.n_flights = n_flights
        self.command_period_s = command_period_s
        dt = command_period_s
        self._window = (1 + math.ceil(params.max_command_delay_s / dt - 1e-9)
                        if dt > 0.0 else 1)
        self._dt = None
        self._a = 0.0
        self._noise_gain = 1.0
        self._alpha = 1.0
        self.reset()

    def reset(self) -> None:
        shape = (self.n, self.n_flights)
        self.eta = np.ones(shape)
        self.w = np.ones(shape)
        self._last_meas: np.ndarray | None = None
        self._commands: list = []                     # oldest first, at most the window
        self._g = np.zeros((2,) + shape)
        self._run = np.zeros((2,) + shape + (MAX_RUN,))
        self._run_len = np.zeros((2,) + shape, dtype=np.intp)
        self._since_change = np.full(shape, math.inf)
        self.changes = np.zeros(self.n_flights, dtype=np.int64)

    def _set_dt(self, dt: float) -> None:
        self._dt = dt
        self._a, self._noise_gain, self._alpha = step_constants(dt, self.tau, self.params)

    def add_command(self, commanded: np.ndarray) -> None:
        """A command applied over a period that brought no measurement (kept in the
        window, as :meth:`RotorSpeedFdi.add_command`)."""
        self._push(np.asarray(commanded, dtype=float))

    def _push(self, commanded: np.ndarray) -> None:
        self._commands.append(commanded)
        if len(self._commands) > self._window:
            del self._commands[0]

    def _run_samples(self, d: int, i: int, j: int) -> list:
        """The raw samples of a CUSUM run, oldest first (as the scalar estimator's list)."""
        return self._run[d, i, j, :int(self._run_len[d, i, j])].tolist()

    def state_of(self, j: int) -> FdiState:
        """Flight ``j``'s estimator state, for its scalar estimator
        (:meth:`RotorSpeedFdi.restore`)."""
        return FdiState(
            dt=self._dt, eta=tuple(self.eta[:, j].tolist()),
            last_meas=None if self._last_meas is None
            else tuple(self._last_meas[:, j].tolist()),
            commands=tuple(tuple(c[:, j].tolist()) for c in self._commands),
            cusum=tuple((float(self._g[0, i, j]), float(self._g[1, i, j]))
                        for i in range(self.n)),
            runs=tuple((self._run_samples(0, i, j), self._run_samples(1, i, j))
                       for i in range(self.n)),
            since_change=tuple(self._since_change[:, j].tolist()),
            changes=int(self.changes[j]))

    def update(self, measured: np.ndarray, commanded: np.ndarray, dt: float) -> np.ndarray:
        """Take the ``(8, N)`` rotor speeds measured now and the commands applied over the
        last ``dt``; return the ``(8, N)`` estimates ``w`` (:meth:`RotorSpeedFdi.update`)."""
        if dt != self._dt:
            self._set_dt(dt)
        measured = np.asarray(measured, dtype=float)
        commanded = np.asarray(commanded, dtype=float)
        last = self._last_meas
        self._last_meas = measured.copy()
        self._push(commanded)
        a = self._a
        if last is None and a > 0.0:
            return self.w
        commands = self._commands
        c_lo = c_hi = commands[0]
        for c in commands[1:]:
            c_lo, c_hi = np.minimum(c_lo, c), np.maximum(c_hi, c)
        p = self.params
        gain = 1.0 - a
        sigma0 = p.speed_noise_std * self._noise_gain
        k, h = p.cusum_drift, p.cusum_threshold
        eta = self.eta
        with np.errstate(divide="ignore", invalid="ignore"):
            x = measured - a * last if a > 0.0 else measured
            best = np.where(eta > 0.0, x / (gain * eta), c_hi)
            best = np.where(best < c_lo, c_lo, np.where(best > c_hi, c_hi, best))
            c = np.where(c_lo == c_hi, c_lo, best)
            judged = c >= p.min_expected_speed          # else: hold the estimate
            raw = x / (gain * c)
            z = (raw - eta) * c / sigma0
        g = self._g
        alarm = np.zeros_like(judged)
        for d, step in ((0, z - k), (1, -z - k)):
            gd = g[d] + step
            positive = gd > 0.0
            grow = judged & positive
            reset = judged & ~positive
            g[d] = np.where(grow, gd, np.where(reset, 0.0, g[d]))
            self._append(d, grow, raw)
            if reset.any():
                self._run_len[d] *= ~reset
            alarm |= grow & (gd > h)
        n_since = self._since_change + 1.0
        with np.errstate(invalid="ignore"):
            smoothed = eta + np.maximum(self._alpha, 1.0 / n_since) * (raw - eta)
        calm = judged & ~alarm
        new = np.where(calm, smoothed, eta)
        self._since_change = np.where(calm, n_since, self._since_change)
        for i, j in zip(*np.nonzero(alarm)):          # rare: a detected change
            d = 0 if g[0, i, j] > h else 1
            mean, count = post_change_mean(self._run_samples(d, i, j), float(eta[i, j]))
            new[i, j] = min(max(mean, 0.0), 1.0)
            self._since_change[i, j] = count
            g[:, i, j] = 0.0
            self._run_len[:, i, j] = 0
            self.changes[j] += 1
        changed = np.any(new != eta, axis=0)
        self.eta = new
        if changed.any():
            clipped = np.minimum(np.maximum(new, 0.0), 1.0)
            self.w = np.where(changed[None, :], clipped * clipped, self.w)
        return self.w

    def _append(self, d: int, mask: np.ndarray, raw: np.ndarray) -> None:
        """Append ``raw`` to the runs of direction ``d`` where ``mask`` (dropping a full
        run's oldest sample, as the scalar estimator's list).  A run is kept oldest first
        from its slot 0; a full one (rare: runs are short) is shifted by one."""
        if not mask.any():
            return
        ii, jj = np.nonzero(mask)
        length = self._run_len[d]
        at = length[ii, jj]
        full = at == MAX_RUN
        if full.any():
            fi, fj = ii[full], jj[full]
            self._run[d, fi, fj, :-1] = self._run[d, fi, fj, 1:]
            at = np.where(full, MAX_RUN - 1, at)
        self._run[d, ii, jj, at] = raw[ii, jj]
        length[ii, jj] = at + 1
