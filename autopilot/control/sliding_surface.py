"""Sliding-mode design with integral action (paper §3.2 and §4, eq. 20-28 and 44-49).

Everything here runs once, when the controller is designed: the augmented
system (eq. 46-47), the quadratic-optimal sliding surface ``S_a = [M_a I4]``
(Edwards & Spurgeon, Utkin), and the gains of the linear part of the virtual
control, ``L_a`` and ``L_c``.

Owns: the design: M_a, L_a, L_c and the poles.
Must not: run the controller (smc.py does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control.effectiveness import design_model, hover_speed, virtual_input_matrix
from octo_common.params import ControllerParams
from octo_common.vehicle import VehicleParams

#: Tracked outputs ``y = C_c x``: z, phi, theta, psi (eq. 44).
N_OUTPUTS = 4


@dataclass(frozen=True, eq=False)
class AugmentedSystem:
    """``x_a = [x_c; x]`` with ``x_c_dot = y_c - C_c x`` (eq. 44, 46-47)."""

    A_a: np.ndarray   # 12 x 12
    B_a: np.ndarray   # 12 x 4
    B_c: np.ndarray   # 12 x 4
    C_c: np.ndarray   # 4 x 8


def augmented_system(A: np.ndarray, B_v: np.ndarray) -> AugmentedSystem:
    """Eq. 47: ``A_a = [[0, -C_c], [0, A]]``, ``B_a = [0; B_v]``, ``B_c = [I4; 0]``."""
    n = A.shape[0]
    m = N_OUTPUTS
    C_c = np.hstack([np.eye(m), np.zeros((m, n - m))])
    A_a = np.zeros((m + n, m + n))
    A_a[:m, m:] = -C_c
    A_a[m:, m:] = A
    B_a = np.vstack([np.zeros((m, B_v.shape[1])), B_v])
    B_c = np.vstack([np.eye(m), np.zeros((n, m))])
    return AugmentedSystem(A_a, B_a, B_c, C_c)


@dataclass(frozen=True, eq=False)
class QuadraticOptimalSurface:
    M: np.ndarray         # 4 x 8, so that S = [M I4]
    P: np.ndarray         # Riccati solution of the reduced-order problem
    poles: np.ndarray     # eigenvalues of A11 - A12 M, the reduced-order sliding motion


def quadratic_optimal_surface(A_a: np.ndarray, B_a: np.ndarray, Q: np.ndarray
                              ) -> QuadraticOptimalSurface:
    """The sliding surface minimising ``int x_a^T Q x_a dt`` during sliding.

    The system must be in regular form, ``B_a = [0; B_2]`` with ``B_2`` invertible
    (here ``I4``, eq. 19).  Partition ``x_a = [x1; x2]`` with ``x2`` the last ``m``
    states; ``x2`` acts as the control of the reduced system ``x1_dot = A11 x1 + A12 x2``.
    With ``Q = [[Q11, Q12], [Q12^T, Q22]]``, ``A_hat = A11 - A12 Q22^-1 Q12^T``,
    ``Q_hat = Q11 - Q12 Q22^-1 Q12^T``, P solves
    ``P A_hat + A_hat^T P - P A12 Q22^-1 A12^T P + Q_hat = 0`` and
    ``M = Q22^-1 (A12^T P + Q12^T)`` (SPEC §7).
    """
    m = B_a.shape[1]
    k = A_a.shape[0] - m
    B_top, B_2 = B_a[:k], B_a[k:]
    if np.any(B_top != 0.0) or not np.allclose(B_2, np.eye(m)):
        raise ValueError("quadratic-optimal design needs regular form B_a = [0; I]")
    if not np.allclose(Q, Q.T):
        raise ValueError("Q must be symmetric")
    if np.min(np.linalg.eigvalsh(Q)) <= 0.0:
        raise ValueError("Q must be positive definite")
    A11, A12 = A_a[:k, :k], A_a[:k, k:]
    Q11, Q12, Q22 = Q[:k, :k], Q[:k, k:], Q[k:, k:]
    Q22_inv = np.linalg.inv(Q22)
    A_hat = A11 - A12 @ Q22_inv @ Q12.T
    Q_hat = Q11 - Q12 @ Q22_inv @ Q12.T
    import scipy.linalg  # here: a process that only imports this module skips it

    P = scipy.linalg.solve_continuous_are(A_hat, A12, Q_hat, Q22)
    M = Q22_inv @ (A12.T @ P + Q12.T)
    poles = np.linalg.eigvals(A11 - A12 @ M)
    return QuadraticOptimalSurface(M, P, poles)


@dataclass(frozen=True, eq=False)
class ControllerDesign:
    """The designed sliding-mode controller and the allocation input matrix."""

    system: AugmentedSystem
    M_a: np.ndarray       # 4 x 8
    S_a: np.ndarray       # 4 x 12, S_a = [M_a I4] (eq. 48)
    L_a: np.ndarray       # 4 x 12, -(S_a A_a - Phi_a S_a)
    L_c: np.ndarray       # 4 x 4, -S_a B_c
    Phi_a: np.ndarray
    Gamma: np.ndarray
    rho: float
    delta: float
    poles: np.ndarray
    B2: np.ndarray        # 4 x 8 (eq. 12)
    hover_speed: float

    def sorted_poles(self) -> np.ndarray:
        """Poles slowest first, each conjugate pair together (for display and tests)."""
        return np.array(sorted(self.poles, key=lambda p: (-round(p.real, 9), abs(p.imag), p.imag)))


def linear_gains(system: AugmentedSystem, S_a: np.ndarray, Phi_a: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """``L_a = -(S_a A_a - Phi_a S_a)`` and ``L_c = -S_a B_c`` (SPEC §7; the paper prints
    ``-M_a B_c``, whose dimensions do not match).  With ``S_a B_a = I`` they give
    ``s_a_dot = Phi_a s_a - rho s_a / (||s_a|| + delta)``."""
    L_a = -(S_a @ system.A_a - Phi_a @ S_a)
    L_c = -S_a @ system.B_c
    return L_a, L_c


def design_controller(vehicle: VehicleParams, controller: ControllerParams) -> ControllerDesign:
    """Design the whole virtual controller from the parameter files."""
    sm = controller.sliding_mode
    A, B_v = design_model()
    system = augmented_system(A, B_v)
    surface = quadratic_optimal_surface(system.A_a, system.B_a, np.diag(sm.Q_diag))
    S_a = np.hstack([surface.M, np.eye(N_OUTPUTS)])
    Phi_a = np.diag(sm.Phi_a_diag)
    L_a, L_c = linear_gains(system, S_a, Phi_a)
    return ControllerDesign(
        system=system, M_a=surface.M, S_a=S_a, L_a=L_a, L_c=L_c, Phi_a=Phi_a,
        Gamma=np.diag(sm.Gamma_diag), rho=sm.rho, delta=sm.delta, poles=surface.poles,
        B2=virtual_input_matrix(vehicle), hover_speed=hover_speed(vehicle),
    )
