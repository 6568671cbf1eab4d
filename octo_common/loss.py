"""Loss of the vehicle, judged once per control period (SPEC §10: tilt beyond 60 degrees
or altitude error beyond 5 m, ``limits`` in controller.yaml).

A pure function of the (true) state and the altitude demand, and a small monitor that
latches the first loss.  It is the shared layer's, since whoever holds the true state
judges the loss: the in-process runner (:mod:`sim_bridge.offline`) calls it every
period, and the simulator can call it the same way.

:func:`octo_common.metrics.loss_of_vehicle` applies the same criterion to a whole log
after the fact; the two agree row for row.

How the simulator says the vehicle touched the ground (:func:`ground_contact_notice`),
and how ``octo-sitl`` reads the speed back from its output
(:func:`ground_contact_speed`): the impact speed of a lost vehicle's metrics, as the
in-process runner takes it from the plant.

Owns: the loss criterion, the latch of the first loss, the ground-contact notice.
Must not: decide what happens after a loss (the runner cuts the motors or ends the
flight), or touch a clock, a socket or a file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from octo_common.params import LimitParams


@dataclass(frozen=True)
class Loss:
    """The vehicle was lost at ``t``: ``kind`` is ``tilt``, ``altitude error`` or
    ``not finite``; ``reason`` the one line that says so."""

    t: float
    kind: str
    reason: str


def tilt_deg(phi: float, theta: float) -> float:
    """Angle between the body z axis and the vertical (deg)."""
    c = math.cos(phi) * math.cos(theta)
    return math.degrees(math.acos(-1.0 if c < -1.0 else (1.0 if c > 1.0 else c)))


def loss_of_vehicle(t: float, state, z_ref: float, limits: LimitParams) -> Loss | None:
    """The loss at ``state`` (``[x y z phi theta psi vx vy vz p q r]``) for the altitude
    demand ``z_ref``, or None while the vehicle is within the limits."""
    if not all(math.isfinite(v) for v in state):
        return Loss(t, "not finite", f"state not finite at t={t:.3f} s")
    tilt = tilt_deg(state[3], state[4])
    if tilt > limits.lost_tilt_deg:
        return Loss(t, "tilt", f"tilt {tilt:.1f} deg > {limits.lost_tilt_deg:g} at t={t:.3f} s")
    alt_err = abs(state[2] - z_ref)
    if alt_err > limits.lost_altitude_error_m:
        return Loss(t, "altitude error", f"altitude error {alt_err:.2f} m > "
                    f"{limits.lost_altitude_error_m:g} at t={t:.3f} s")
    return None


class LossMonitor:
    """Latches the first loss of a flight."""

    def __init__(self, limits: LimitParams):
        self.limits = limits
        self.loss: Loss | None = None

    @property
    def lost(self) -> bool:
        return self.loss is not None

    def check(self, t: float, state, z_ref: float) -> Loss | None:
        """The loss if the vehicle is lost now or was before (the first one), else None."""
        if self.loss is None:
            self.loss = loss_of_vehicle(t, state, z_ref, self.limits)
        return self.loss


#: The simulator's line when the vehicle touches the ground (a landing or an impact).
GROUND_CONTACT = "ground contact at "


def ground_contact_notice(speed_mps: float, t: float) -> str:
    return f"{GROUND_CONTACT}{speed_mps:.3f} m/s (t={t:.3f} s)"


def ground_contact_speed(lines) -> float | None:
    """The speed of the last ground contact said in ``lines`` (m/s), else None."""
    for line in reversed(lines):
        at = line.find(GROUND_CONTACT)
        if at >= 0:
            try:
                return float(line[at + len(GROUND_CONTACT):].split()[0])
            except (ValueError, IndexError):
                continue
    return None
