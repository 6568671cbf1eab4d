"""Effectiveness-weighted control allocation with a singularity guard (paper eq. 14-18, 42).

    u = W B2^T (B2 W^2 B2^T)^-1 nu,      W = diag(w_1 .. w_8)       (eq. 42, SPEC §6)

so that ``B2 W u = nu``: the rotors, as effective as the FDI says they are,
deliver the demanded virtual control.  ``nu`` is the *total* virtual control,
trim included, and ``Omega_cmd = sqrt(clip(u, Omega_min^2, Omega_max^2))``.

``B2 W^2 B2^T`` is singular when the remaining rotors cannot produce all four
axes (for this airframe: both rotors of a pair lost).  It is never inverted
blindly: when its smallest eigenvalue, normalised by the healthy matrix's,
falls below a threshold, the allocator gives up yaw first (thrust, roll and
pitch with the same weighted pseudo-inverse), then roll and pitch (thrust only),
and says so in :attr:`Allocation.authority`.

Owns: the allocation matrix and its authority level.
Must not: read a clock, estimate effectiveness, or know about links.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from octo_common.flight_log import AUTHORITY_CODES, AUTHORITY_NAMES  # noqa: F401

#: Axes allocated at each authority level, best first.
AUTHORITY_LEVELS = (
    ("full", (0, 1, 2, 3)),
    ("no_yaw", (0, 1, 2)),
    ("thrust_only", (0,)),
)
AUTHORITY_NONE = "none"
assert tuple(name for name, _ in AUTHORITY_LEVELS) + (AUTHORITY_NONE,) == AUTHORITY_NAMES


@dataclass(frozen=True)
class Allocation:
    omega_cmd: tuple          # rotor-speed commands, rad/s, within the speed limits
    u: np.ndarray             # unclipped allocation u = Omega^2 (eq. 42)
    authority: str            # "full", "no_yaw", "thrust_only" or "none"
    saturated: bool           # a usable rotor's demand was outside the speed limits


class _AxisSet:
    """The rows of ``B2`` allocated at one authority level, normalised once so that the
    healthy ``B W^2 B^T`` has a unit diagonal (``Bn = D B``)."""

    def __init__(self, B2: np.ndarray, rows: tuple):
        self.rows = rows
        B = B2[list(rows)]
        self.scale = 1.0 / np.sqrt(np.einsum("ij,ij->i", B, B))     # D
        self.Bn = B * self.scale[:, None]
        self.lam_healthy = float(np.linalg.eigvalsh(self.Bn @ self.Bn.T)[0])

    def gram(self, w: np.ndarray) -> np.ndarray:
        """``D B W^2 B^T D``."""
        return (self.Bn * (w * w)) @ self.Bn.T

    def relative_min_eigenvalue(self, w: np.ndarray) -> float:
        return float(np.linalg.eigvalsh(self.gram(w))[0]) / self.lam_healthy

    def pseudo_inverse(self, w: np.ndarray, gram: np.ndarray | None = None) -> np.ndarray:
        """``W B^T (B W^2 B^T)^-1 = W Bn^T (Bn W^2 Bn^T)^-1 D``."""
        gram = self.gram(w) if gram is None else gram
        return ((self.Bn.T * w[:, None]) @ np.linalg.inv(gram)) * self.scale[None, :]


def relative_min_eigenvalue(B2: np.ndarray, w: np.ndarray, rows=(0, 1, 2, 3)) -> float:
    """Smallest eigenvalue of ``B2_r W^2 B2_r^T`` after normalising by the healthy matrix's
    diagonal, divided by the healthy one's: 1 for ``W = I``, 0 when singular."""
    return _AxisSet(B2, tuple(rows)).relative_min_eigenvalue(np.asarray(w, dtype=float))


def weighted_pseudo_inverse(B: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``W B^T (B W^2 B^T)^-1`` (eq. 16 with the square of eq. 42)."""
    w = np.asarray(w, dtype=float)
    G = (B * (w * w)) @ B.T
    return (B.T * w[:, None]) @ np.linalg.inv(G)


class EffectivenessWeightedAllocator:
    """Eq. 42 with the guard; the matrix is recomputed only when ``W`` changes."""

    def __init__(self, B2: np.ndarray, omega_min: float, omega_max: float,
                 min_relative_eigenvalue: float, replan_tolerance: float = 0.0,
                 levels=AUTHORITY_LEVELS):
        self.B2 = np.asarray(B2, dtype=float)
        self.n_rotors = self.B2.shape[1]
        self.u_min = omega_min * omega_min
        self.u_max = omega_max * omega_max
        self.omega_min = omega_min
        self.omega_max = omega_max
        self.min_relative_eigenvalue = min_relative_eigenvalue
        self.replan_tolerance = replan_tolerance
        # the authority levels tried, best first (yaw-free flight starts at no_yaw)
        self._axis_sets = [(name, _AxisSet(self.B2, rows)) for name, rows in levels]
        self._w_key: tuple | None = None
        self._matrix = np.zeros((self.n_rotors, 4))
        self._rows: tuple = ()
        self.authority = "full"

    def _plan(self, w: np.ndarray) -> None:
        for name, axes in self._axis_sets:
            gram = axes.gram(w)
            lam = float(np.linalg.eigvalsh(gram)[0]) / axes.lam_healthy
            if lam >= self.min_relative_eigenvalue:
                self._matrix = axes.pseudo_inverse(w, gram)
                self._rows = axes.rows
                self.authority = name
                return
        self._matrix = np.zeros((self.n_rotors, 0))
        self._rows = ()
        self.authority = AUTHORITY_NONE

    def replan(self, w) -> tuple:
        """Solve eq. 42 for the effectiveness ``w`` now (:meth:`allocate` does when ``w``
        has moved): returns the allocation matrix, the rows of ``nu`` it takes and the
        authority level."""
        key = tuple(w)
        self._w_key = key
        self._plan(np.clip(np.asarray(key, dtype=float), 0.0, 1.0))
        return self._matrix, self._rows, self.authority

    def _needs_plan(self, key: tuple) -> bool:
        old = self._w_key
        if old is None:
            return True
        if key == old:
            return False
        tol = self.replan_tolerance
        return any(abs(a - b) > tol or (a == 0.0) != (b == 0.0) for a, b in zip(key, old))

    def allocate(self, nu: np.ndarray, w) -> Allocation:
        """Eq. 42 for the total virtual control ``nu`` and the effectiveness ``w``: the
        matrix is re-solved when ``w`` moved by more than ``replan_tolerance``."""
        key = tuple(w)
        if self._needs_plan(key):
            self.replan(key)
        key = self._w_key
        if self._rows == (0, 1, 2, 3):
            u = self._matrix @ nu
        elif self._rows:
            u = self._matrix @ nu[list(self._rows)]
        else:
            u = np.zeros(self.n_rotors)
        u_list = u.tolist()
        if not all(map(math.isfinite, u_list)):
            # cannot happen with a guarded matrix and a finite demand; never fly NaN
            u = np.zeros(self.n_rotors)
            u_list = u.tolist()
        lo, hi = self.u_min, self.u_max
        saturated = False
        omega = []
        for ui, wi in zip(u_list, key):
            if ui < lo or ui > hi:
                saturated = saturated or wi > 0.0
                ui = lo if ui < lo else hi
            omega.append(math.sqrt(ui))
        return Allocation(tuple(omega), u, self.authority, saturated)
