"""Which hover a set of rotor effectivenesses leaves: a linear program over the hover
equilibrium (SPEC §13; Mueller & D'Andrea's relaxed hover, IJRR 35(8), 2016).

Owns the classification and nothing else.  With the rotor map ``B_Om`` of eq. 5, the
effectiveness ``w`` of eq. 13 (rotor ``i`` delivers ``w_i u_i``) and the commands
``u_i = Omega_i^2`` within ``[Omega_min^2, Omega_max^2]``, an untilted hover needs

    thrust = m g,   roll moment = 0,   pitch moment = 0,          (yaw-free hover)
    and also        yaw moment  = 0                               (full hover).

Two LPs (scipy ``linprog``, HiGHS) give the smallest and the largest yaw moment of a
yaw-free hover; a full hover exists when that interval holds 0, and the smallest yaw
moment left is the interval's distance from 0.  Pure: no state, no I/O; it runs off
the control loop (coverage, tests, documentation), while the flight-control core
uses the equivalent fast test of :mod:`.constrained_allocation`.

Owns: the hover LP's classification of an effectiveness (full, yaw-free only, none).
Must not: run in the control loop (the core uses constrained_allocation's fast test)
or hold state.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from autopilot.control.effectiveness import N_ROTORS, rotor_map
from octo_common.vehicle import VehicleParams

FULL_HOVER = "full"
YAW_FREE_HOVER = "yaw_free"
NO_HOVER = "none"
HOVER_CLASSES = (FULL_HOVER, YAW_FREE_HOVER, NO_HOVER)


@dataclass(frozen=True)
class HoverFeasibility:
    """The hover a set of effectivenesses admits.

    ``kind`` is ``full`` (all four axes held), ``yaw_free`` (thrust, roll and pitch held,
    a yaw moment left) or ``none``; ``yaw_moment_range`` the yaw moments (N m, FRD) of
    the yaw-free hovers (None without one); ``min_yaw_moment`` the smallest magnitude
    among them (0 for a full hover, None without a hover)."""

    kind: str
    yaw_moment_range: tuple | None
    min_yaw_moment: float | None

    @property
    def yaw_free_exists(self) -> bool:
        return self.kind != NO_HOVER


def _yaw_extreme(A_eq, b_eq, yaw_row, bounds, sense: float) -> float | None:
    from scipy.optimize import linprog  # here: importing it costs a process 0.4 s

    res = linprog(sense * yaw_row, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status != 0:
        return None
    return float(yaw_row @ res.x)


def hover_feasibility(w, vehicle: VehicleParams, tolerance: float = 1e-9) -> HoverFeasibility:
    """Classify the effectiveness ``w`` (8 values in [0, 1]) by the hover it admits.

    ``tolerance`` is relative to the yaw moment of one rotor at full speed: a yaw-free
    hover whose yaw range reaches within it of 0 counts as a full hover."""
    w = np.clip(np.asarray(w, dtype=float), 0.0, 1.0)
    if w.shape != (N_ROTORS,):
        raise ValueError(f"expected {N_ROTORS} effectivenesses, got shape {w.shape}")
    u_max = vehicle.omega_max ** 2
    # scaled variables x = u / u_max in [u_min / u_max, 1]: every row is O(1)
    B = rotor_map(vehicle) * w[None, :] * u_max
    bounds = [(vehicle.omega_min ** 2 / u_max, 1.0)] * N_ROTORS
    A_eq, yaw_row = B[:3], B[3]
    b_eq = np.array([vehicle.mass * vehicle.g, 0.0, 0.0])
    lo = _yaw_extreme(A_eq, b_eq, yaw_row, bounds, 1.0)
    if lo is None:
        return HoverFeasibility(NO_HOVER, None, None)
    hi = _yaw_extreme(A_eq, b_eq, yaw_row, bounds, -1.0)
    if hi is None:                    # cannot happen when the first LP was feasible
        hi = lo
    tol = tolerance * vehicle.d * u_max
    if lo <= tol and hi >= -tol:
        return HoverFeasibility(FULL_HOVER, (lo, hi), 0.0)
    return HoverFeasibility(YAW_FREE_HOVER, (lo, hi), min(abs(lo), abs(hi)))


def failure_set_effectiveness(failed) -> tuple:
    """The effectiveness of the eight rotors when the (1-based) rotors ``failed`` are off."""
    failed = set(failed)
    for rotor in failed:
        if not 1 <= rotor <= N_ROTORS:
            raise ValueError(f"rotor must be 1..{N_ROTORS}, got {rotor!r}")
    return tuple(0.0 if i in failed else 1.0 for i in range(1, N_ROTORS + 1))


def failure_sets(max_failed: int = N_ROTORS, min_failed: int = 1) -> list[tuple]:
    """Every set of ``min_failed..max_failed`` failed rotors, fewest first, each sorted."""
    return [c for k in range(min_failed, max_failed + 1)
            for c in itertools.combinations(range(1, N_ROTORS + 1), k)]


def classify_failure_set(failed, vehicle: VehicleParams) -> HoverFeasibility:
    """:func:`hover_feasibility` for the rotors ``failed`` off and the others healthy."""
    return hover_feasibility(failure_set_effectiveness(failed), vehicle)
