"""The sliding-mode virtual controller with integral action, run each control period.

Implements the prefilter (eq. 45), the integral states (eq. 44), the switching
function (eq. 48) and the virtual control (eq. 49 with the sigmoid smoothing of
paper §4):

    v_hat = L_a x_a + L_c y_c - rho * s_a / (||s_a|| + delta)

``v_hat`` is the deviation from hover; the allocator receives
``nu = v_hat + [-g, 0, 0, 0]`` (SPEC §6).

Sampling.  The reaching law makes ``s_a_dot = Phi_a s_a - rho s_a / (||s_a|| + delta)``.
Inside the boundary layer its gain is ``rho / delta = 1000 /s``; sampled every
``T = 2.5 ms`` and evaluated at the present ``s_a`` (``switching = "explicit"``)
that gain times ``T`` exceeds 2, so the sampled loop chatters at half the
control rate (a period-2 limit cycle of the rotor commands).  The default
``switching = "implicit"`` evaluates the switching term at the end of the
period instead (backward Euler, the implicit discretisation of sliding-mode
control of Acary & Brogliato): it solves

    s+ (1 + T rho / (||s+|| + delta)) = (I + T Phi_a) s_a

for ``s+`` in closed form and applies ``-rho s+ / (||s+|| + delta)``.  As
``T -> 0`` this is eq. 49 exactly; at 400 Hz it removes the numerical chatter
and leaves an effective boundary layer of ``delta + T rho``.

Owns: the running controller's integrator and prefilter states.
Must not: design gains (sliding_surface.py does) or allocate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.control.sliding_surface import N_OUTPUTS, ControllerDesign

SWITCHING_MODES = ("implicit", "explicit")


def implicit_switching_term(c: np.ndarray, rho: float, delta: float, dt: float) -> np.ndarray:
    """``-rho s+ / (||s+|| + delta)`` with ``s+ (1 + dt rho / (||s+|| + delta)) = c``.

    ``s+`` is parallel to ``c``; its norm ``sigma`` is the positive root of
    ``sigma^2 + (delta + dt rho - |c|) sigma - |c| delta = 0``.
    """
    c_norm = math.sqrt(float(c @ c))
    if c_norm == 0.0:
        return np.zeros_like(c)
    b = delta + dt * rho - c_norm
    sigma = 0.5 * (-b + math.sqrt(b * b + 4.0 * c_norm * delta))
    return (-rho * sigma / (c_norm * (sigma + delta))) * c


@dataclass(frozen=True)
class SmcLoop:
    """The running controller's matrices (for a batch of flights, :mod:`.batch_core`):
    ``K`` gives ``[L_a x_a + L_c y_c; s_a]`` from the buffer ``[x_c; x; y_c]``, ``M_c``
    and ``M_y`` the bumpless start, ``phi_diag`` and ``gamma`` the diagonals of
    ``Phi_a`` and ``Gamma``."""
    K: np.ndarray
    M_c: np.ndarray
    M_y: np.ndarray
    phi_diag: np.ndarray
    gamma: np.ndarray
    rho: float
    delta: float
    n_a: int
    switching: str


class SlidingModeController:
    """Holds the controller states ``x_c`` (integral action) and ``y_c`` (filtered demand).

    They live in one buffer ``[x_c; x; y_c]`` so that one matrix product gives
    both the linear control ``L_a x_a + L_c y_c`` and the switching function ``s_a``.
    """

    def __init__(self, design: ControllerDesign, switching: str = "implicit"):
        if switching not in SWITCHING_MODES:
            raise ValueError(f"switching must be one of {SWITCHING_MODES}, got {switching!r}")
        self.switching = switching
        self.design = design
        m = N_OUTPUTS
        n_a = design.S_a.shape[1]
        self._n_a = n_a
        # rows 0..3: [L_a  L_c] (linear control); rows 4..7: [S_a  0] (switching function)
        self._K = np.block([[design.L_a, design.L_c],
                            [design.S_a, np.zeros((m, m))]])
        self._M_c = design.M_a[:, :m]                    # acts on x_c
        self._M_y = design.M_a[:, m:]                    # acts on z, phi, theta, psi
        self._phi_diag = np.diag(design.Phi_a).copy()
        self._gamma = np.diag(design.Gamma).copy()
        self._gamma_dt = None
        self._gamma_decay = None
        self.rho = design.rho
        self.delta = design.delta
        self._buf = np.zeros(n_a + m)                    # [x_c; x; y_c]
        self.s_a = np.zeros(m)
        self.engaged = False

    def loop(self) -> SmcLoop:
        """This controller's matrices and switching (read-only copies)."""
        return SmcLoop(self._K.copy(), self._M_c.copy(), self._M_y.copy(),
                       self._phi_diag.copy(), self._gamma.copy(), self.rho, self.delta,
                       self._n_a, self.switching)

    def restore(self, buffer, engaged: bool) -> None:
        """Take up a controller's states ``[x_c; x; y_c]`` (a batch's hand-over)."""
        self._buf[:] = buffer
        self.engaged = bool(engaged)

    @property
    def x_c(self) -> np.ndarray:
        return self._buf[:N_OUTPUTS].copy()

    @property
    def y_c(self) -> np.ndarray:
        return self._buf[self._n_a:].copy()

    def engage(self, x: np.ndarray) -> None:
        """Bumpless start (SPEC §7): ``y_c`` starts at the present outputs and ``x_c`` is
        chosen so that ``s_a = M_c x_c + M_y C_c x + x2 = 0``."""
        m = N_OUTPUTS
        x = np.asarray(x, dtype=float)
        self._buf[m:self._n_a] = x
        self._buf[self._n_a:] = x[:m]
        self._buf[:m] = np.linalg.solve(self._M_c, -(self._M_y @ x[:m] + x[m:]))
        self.s_a = np.zeros(m)
        self.engaged = True

    def _decay(self, dt: float) -> np.ndarray:
        if dt != self._gamma_dt:
            self._gamma_dt = dt
            self._gamma_decay = np.exp(self._gamma * dt)
        return self._gamma_decay

    def update(self, x: np.ndarray, Y_c: np.ndarray, dt: float) -> np.ndarray:
        """One period: returns ``v_hat`` for the state ``x`` (eq. 6) and demand ``Y_c``;
        then advances ``x_c`` (eq. 44, forward Euler) and ``y_c`` (eq. 45, exact)."""
        if not self.engaged:
            self.engage(x)
        m, n_a = N_OUTPUTS, self._n_a
        buf = self._buf
        buf[m:n_a] = x
        both = self._K @ buf
        s_a = both[m:]
        if self.switching == "implicit":
            c = s_a + dt * (self._phi_diag * s_a)
            v_hat = both[:m] + implicit_switching_term(c, self.rho, self.delta, dt)
        else:
            norm = math.sqrt(float(s_a @ s_a))
            v_hat = both[:m] - (self.rho / (norm + self.delta)) * s_a
        self.s_a = s_a
        y_c = buf[n_a:]
        # eq. 44: x_c_dot = y_c - C_c x
        buf[:m] += dt * (y_c - buf[m:2 * m])
        # eq. 45: y_c_dot = Gamma (y_c - Y_c), exact over dt for a constant demand
        buf[n_a:] = Y_c + self._decay(dt) * (y_c - Y_c)
        return v_hat
