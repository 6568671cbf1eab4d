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
        self.tau = (tau_pos_s,) * 3 + (tau_vel_s,) * 3
        self.enabled = tuple(tau > 0.0 for tau in self.tau)
        self.pending = [0.0] * 6
        self._seen: list[float] | None = None     # the state's correction sums, last seen
        self._resets = 0

    @staticmethod
    def _sums(state: ErrorState) -> list[float]:
        return [*state.corr_p, *state.corr_v]

    def _unseen(self, state: ErrorState) -> list[float]:
        """The corrections made since the last IMU sample (none after a reset)."""
        if self._seen is None or state.resets != self._resets:
            return [0.0] * 6
        now = self._sums(state)
        return [now[i] - self._seen[i] for i in range(6)]

    def advance(self, state: ErrorState, dt: float) -> None:
        """At an IMU sample, before its prediction: the corrections made since the last
        one join the pending ones, and ``dt`` of the decay passes."""
        if state.resets != self._resets:           # a reset: the output jumps with it
            self.pending = [0.0] * 6
            self._resets = state.resets
        else:
            new = self._unseen(state)
            pending, tau = self.pending, self.tau
            for i in range(6):
                if self.enabled[i]:
                    pending[i] = (pending[i] + new[i]) * math.exp(-dt / tau[i])
        self._seen = self._sums(state)

    def apply(self, out: tuple, state: ErrorState) -> tuple:
        """The filter's ``out`` (``x y z phi theta psi vx vy vz p q r``) less what has
        not been handed on yet."""
        if not any(self.enabled):
            return out
        unseen = self._unseen(state)
        held = [(self.pending[i] + unseen[i]) if self.enabled[i] else 0.0 for i in range(6)]
        return (out[0] - held[0], out[1] - held[1], out[2] - held[2], out[3], out[4], out[5],
                out[6] - held[3], out[7] - held[4], out[8] - held[5], out[9], out[10], out[11])
