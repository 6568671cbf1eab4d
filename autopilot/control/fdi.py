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
normalised residual detects a change.  The estimate then restarts at the mean
of the raw samples after the change (those of the alarm's run nearer the new
level than the old) and averages the samples that follow until the smoothing
filter is the slower of the two.
``w_i = clip(eta_hat, 0, 1)^2``.
Below ``min_expected_speed`` the ratio is not judged and the estimate is held.

Late commands.  The command applied over the last period may reach the rotor late (the
simulator link, a loaded machine).  So the measured change is judged against every
command of the last ``max_command_delay_s``: the rotor is taken to follow the one of
them (between their smallest and largest value, ``c_lo .. c_hi``) that best explains
it, ``c_eff = clip(x / ((1 - a) eta_hat), c_lo, c_hi)`` with ``x = Omega_meas[k] -
a Omega_meas[k-1]``; below ``min_expected_speed`` it is not judged.  With a steady
command (hover, a fault at any steady flight) the window collapses to that command,
so detection is as immediate as without it; a step command (a spin-up from rest)
is judged once the window has moved past it.  When the commands come once per control
period (``command_period_s``) the window holds the commands of every period, including
those of periods that brought no measurement (:meth:`RotorSpeedFdi.add_command`: a lossy
simulator link), since the next measurement may reflect any of them.

Owns: the effectiveness estimate and its change detector.
Must not: read a clock (the caller gives the time step) or see the plant's truth.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from octo_common.params import FdiParams

#: Longest CUSUM run kept per rotor and direction (bounds memory; runs are short).
MAX_RUN = 64


@dataclass(frozen=True)
class FdiState:
    """What the estimator carries from one measurement to the next: enough to take up a
    flight another estimator followed (a batch's hand-over, :mod:`.batch_core`)."""
    dt: float | None
    eta: tuple
    last_meas: tuple | None
    commands: tuple            # the late-command window, oldest first
    cusum: tuple               # per rotor: (upward, downward) statistic
    runs: tuple                # per rotor: (upward, downward) raw samples of the run
    since_change: tuple
    changes: int


def step_constants(dt: float, tau: float, params: FdiParams) -> tuple[float, float, float]:
    """For a time step ``dt``: the motor model's ``a = exp(-dt / tau)`` (0 without a
    lag), the raw estimate's noise gain ``sqrt(1 + a^2) / (1 - a)`` and the smoothing
    filter's gain ``dt / (smoothing_time_s + dt)``."""
    if tau > 0.0:
        a = math.exp(-dt / tau)
        gain = math.sqrt(1.0 + a * a) / (1.0 - a)
    else:
        a, gain = 0.0, 1.0
    ts = params.smoothing_time_s
    return a, gain, (dt / (ts + dt) if ts > 0.0 else 1.0)


def post_change_mean(run_raw: list, before: float) -> tuple[float, int]:
    """Mean and count of the raw samples after the change that raised an alarm.

    Walking back from the newest sample, a sample belongs to the new level while it is
    nearer the mean of the samples after it than the old estimate ``before``.
    """
    total, count = run_raw[-1], 1
    for raw in reversed(run_raw[:-1]):
        if abs(raw - total / count) >= abs(raw - before):
            break
        total += raw
        count += 1
    return total / count, count


class RotorSpeedFdi:
    """Effectiveness estimator for ``n`` rotors."""

    def __init__(self, params: FdiParams, motor_time_constant_s: float, n_rotors: int = 8,
                 command_period_s: float | None = None):
        self.params = params
        self.tau = motor_time_constant_s
        self.n = n_rotors
        #: the commands come once per this period (None: once per measurement)
        self.command_period_s = command_period_s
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
        self._commands: deque = deque(maxlen=self._window())
        # per rotor and direction: the current CUSUM run (statistic and raw samples)
        self._g = [[0.0, 0.0] for _ in range(n)]
        self._run_raw = [([], []) for _ in range(n)]
        self._since_change = [math.inf] * n
        self.changes = 0

    @property
    def w(self) -> tuple:
        """The effectiveness estimates ``w_i = clip(eta_i, 0, 1)^2``."""
        return self._w

    def _window(self) -> int:
        """The commands kept: those of the last ``max_command_delay_s``, and this one."""
        dt = self.command_period_s or self._dt or 0.0
        if dt <= 0.0:
            return 1
        return 1 + math.ceil(self.params.max_command_delay_s / dt - 1e-9)

    def _set_dt(self, dt: float) -> None:
        self._dt = dt
        self._commands = deque(self._commands, maxlen=self._window())
        self._a, self._noise_gain, self._alpha = step_constants(dt, self.tau, self.params)

    def restore(self, state: FdiState) -> None:
        """Take up where ``state`` left off (the estimate, the window, the change
        detector)."""
        self.reset()
        if state.dt is not None:
            self._set_dt(state.dt)
        self.eta = list(state.eta)
        self._w = tuple(min(max(e, 0.0), 1.0) ** 2 for e in self.eta)
        self._last_meas = None if state.last_meas is None else list(state.last_meas)
        self._commands = deque(state.commands, maxlen=self._window())
        self._g = [list(pair) for pair in state.cusum]
        self._run_raw = [(list(up), list(down)) for up, down in state.runs]
        self._since_change = list(state.since_change)
        self.changes = state.changes

    def add_command(self, commanded) -> None:
        """A command applied over a period that brought no measurement: kept in the window,
        so that the next measurement is judged against it too (it may reflect it)."""
        self._commands.append(commanded)

    def update(self, measured, commanded, dt: float) -> tuple:
        """Take the rotor speeds measured now and the (limited) commands that were applied
        over the last ``dt``; return the effectiveness estimates ``w_1 .. w_n``."""
        if dt != self._dt:
            self._set_dt(dt)
        last = self._last_meas
        self._last_meas = list(measured)
        commands = self._commands
        commands.append(commanded)
        if last is None and self._a > 0.0:
            return self._w
        if len(commands) > 1:
            per_rotor = tuple(zip(*commands))
            c_lo = [min(c) for c in per_rotor]
            c_hi = [max(c) for c in per_rotor]
        else:
            c_lo = c_hi = commanded
        p = self.params
        a = self._a
        gain = 1.0 - a
        sigma0 = p.speed_noise_std * self._noise_gain
        k, h = p.cusum_drift, p.cusum_threshold
        alpha = self._alpha
        min_speed = p.min_expected_speed
        eta = self.eta
        changed = False
        for i in range(self.n):
            est = eta[i]
            x = measured[i] - a * last[i] if a > 0.0 else measured[i]
            lo, hi = c_lo[i], c_hi[i]
            if lo == hi:
                c = lo
            else:                     # the command of the window that explains x best
                c = x / (gain * est) if est > 0.0 else hi
                c = lo if c < lo else (hi if c > hi else c)
            if c < min_speed:
                continue              # too slow to judge: hold the estimate
            raw = x / (gain * c)
            z = (raw - est) * c / sigma0          # residual in standard deviations
            g = self._g[i]
            alarm = False
            for d, step in ((0, z - k), (1, -z - k)):     # 0: upward change, 1: downward
                gd = g[d] + step
                run_raw = self._run_raw[i][d]
                if gd > 0.0:
                    g[d] = gd
                    if len(run_raw) == MAX_RUN:
                        del run_raw[0]
                    run_raw.append(raw)
                    alarm = alarm or gd > h
                else:
                    g[d] = 0.0
                    if run_raw:
                        run_raw.clear()
            if alarm:
                d = 0 if g[0] > h else 1
                mean, count = post_change_mean(self._run_raw[i][d], est)
                new = min(max(mean, 0.0), 1.0)
                self._since_change[i] = count
                for dd in (0, 1):
                    g[dd] = 0.0
                    self._run_raw[i][dd].clear()
                self.changes += 1
            else:
                n_since = self._since_change[i] + 1
                self._since_change[i] = n_since
                new = est + max(alpha, 1.0 / n_since) * (raw - est)
            if new != est:
                eta[i] = new
                changed = True
        if changed:
            self._w = tuple(min(max(e, 0.0), 1.0) ** 2 for e in eta)
        return self._w
