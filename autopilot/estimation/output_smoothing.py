"""The position and velocity the estimator hands on: the filter's, with the correction
each fusion makes fed in over a time constant, as EKF2's output predictor does
(``EKF2_TAU_POS`` and ``EKF2_TAU_VEL``, 0.25 s each by default).

A GPS fusion (10 Hz) moves the filter's position and velocity in one step.  Handed on as
it is, each step reaches the sliding-mode controller as a step in its state, which it
answers at once with a step in the rotor commands; through the motors' lag every such
transient also disturbs the fault detection's effectiveness estimates, whose small
errors the allocation then spreads over the rotors (measured in ``docs/estimation.md``).
Here the correction of a fusion is taken into a pending offset that the output still
carries, and that offset decays as ``exp(-dt / tau)`` with each IMU sample: the output
reaches the filter's state over ``tau``, and never moves by a whole correction in one
control period.  A reset (a position the GPS has forced, :meth:`ErrorState.
reset_position_velocity`) is not smoothed: the output jumps with the state, as EKF2's
does on a reset.  With ``tau`` 0 the output is the filter's state.

EKF2 propagates separate output states at the IMU rate and pulls them to its delayed
horizon's states with a proportional-integral feedback; this filter's state is already
at the present (:mod:`.gps_fusion` looks the past up instead of delaying the state), so
a decaying offset does the same here without a second state.  The attitude is handed on
as the filter has it.

Owns: the corrections not yet handed on, and their decay.
Must not: change the filter's state or covariance (the filter fuses on its own state;
only what it hands on is smoothed).
"""

from __future__ import annotations

import math

from autopilot.estimation.error_state import ErrorState


class OutputSmoothing:
    """The pending corrections of the output's position (N, E, D) and velocity (N, E, D)."""

    def __init__(self, tau_pos_s: float, tau_vel_s: float):
        if tau_pos_s < 0.0 or tau_vel_s < 0.0:
            raise ValueError(f"time constants must be >= 0, got {tau_pos_s}, {tau_vel_s}")
        self.tau_pos_s = tau_pos_s
        self.tau_vel_s = tau_vel_s
        self.pending = [0.0] * 6
        self._seen: tuple | None = None     # the state's correction sums at the last sample
        self._resets = 0
        self._dt: float | None = None
        self._decay = (0.0, 0.0)            # exp(-dt / tau) for position, velocity

    def _set_dt(self, dt: float) -> None:
        self._dt = dt
        self._decay = tuple(math.exp(-dt / tau) if tau > 0.0 else 0.0
                            for tau in (self.tau_pos_s, self.tau_vel_s))

    def advance(self, state: ErrorState, dt: float) -> None:
        """At an IMU sample, before its prediction: the corrections made since the last
        one join the pending ones, and ``dt`` of the decay passes."""
        sums, resets = state.corrections()
        seen = self._seen
        pending = self.pending
        if seen is None or resets != self._resets:       # a reset: the output jumps
            pending[:] = (0.0,) * 6
            self._resets = resets
        else:
            if dt != self._dt:
                self._set_dt(dt)
            fp, fv = self._decay
            for i in range(3):
                pending[i] = (pending[i] + (sums[i] - seen[i])) * fp
                pending[3 + i] = (pending[3 + i] + (sums[3 + i] - seen[3 + i])) * fv
        self._seen = sums

    def apply(self, out: tuple, state: ErrorState) -> tuple:
        """The filter's ``out`` (``x y z phi theta psi vx vy vz p q r``) less what has
        not been handed on yet: the pending corrections and those made since the last
        IMU sample."""
        on_p, on_v = self.tau_pos_s > 0.0, self.tau_vel_s > 0.0
        if not (on_p or on_v):
            return out
        seen = self._seen
        sums, resets = state.corrections()
        if seen is None or resets != self._resets:
            return out                       # nothing pending since the start or a reset
        pend = self.pending
        x, y, z = out[0], out[1], out[2]
        vx, vy, vz = out[6], out[7], out[8]
        if on_p:
            x -= pend[0] + (sums[0] - seen[0])
            y -= pend[1] + (sums[1] - seen[1])
            z -= pend[2] + (sums[2] - seen[2])
        if on_v:
            vx -= pend[3] + (sums[3] - seen[3])
            vy -= pend[4] + (sums[4] - seen[4])
            vz -= pend[5] + (sums[5] - seen[5])
        return (x, y, z, out[3], out[4], out[5], vx, vy, vz, out[9], out[10], out[11])
