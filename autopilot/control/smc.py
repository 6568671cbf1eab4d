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
"""

from __future__ import annotations

import math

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


class SlidingModeController:
    """Holds the controller states ``x_c`` (integral action) and ``y_c`` (filtered demand)."""

    def __init__(self, design: ControllerDesign, switching: str = "implicit"):
        if switching not in SWITCHING_MODES:
            raise ValueError(f"switching must be one of {SWITCHING_MODES}, got {switching!r}")
        self.switching = switching
        self._phi_diag = np.diag(design.Phi_a).copy()
        self.design = design
        n_a = design.S_a.shape[1]
        # One product gives both the linear control and the switching function.
        self._K = np.vstack([design.L_a, design.S_a])            # 8 x 12
        self._Kc = np.vstack([design.L_c, np.zeros((N_OUTPUTS, N_OUTPUTS))])
        self._M_c = design.M_a[:, :N_OUTPUTS]                    # acts on x_c
        self._M_y = design.M_a[:, N_OUTPUTS:]                    # acts on z, phi, theta, psi
        self._gamma = np.diag(design.Gamma).copy()
        self._gamma_dt = None
        self._gamma_decay = None
        self.rho = design.rho
        self.delta = design.delta
        self.x_c = np.zeros(N_OUTPUTS)
        self.y_c = np.zeros(N_OUTPUTS)
        self.s_a = np.zeros(N_OUTPUTS)
        self._x_a = np.zeros(n_a)
        self.engaged = False

    def engage(self, x: np.ndarray) -> None:
        """Bumpless start (SPEC §7): ``y_c`` starts at the present outputs and ``x_c`` is
        chosen so that ``s_a = M_c x_c + M_y C_c x + x2 = 0``."""
        x = np.asarray(x, dtype=float)
        self.y_c = x[:N_OUTPUTS].copy()
        self.x_c = np.linalg.solve(self._M_c, -(self._M_y @ x[:N_OUTPUTS] + x[N_OUTPUTS:]))
        self.s_a = np.zeros(N_OUTPUTS)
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
        x_a = self._x_a
        x_a[:N_OUTPUTS] = self.x_c
        x_a[N_OUTPUTS:] = x
        both = self._K @ x_a + self._Kc @ self.y_c
        s_a = both[N_OUTPUTS:]
        if self.switching == "implicit":
            c = s_a + dt * (self._phi_diag * s_a)
            v_hat = both[:N_OUTPUTS] + implicit_switching_term(c, self.rho, self.delta, dt)
        else:
            norm = math.sqrt(float(s_a @ s_a))
            v_hat = both[:N_OUTPUTS] - (self.rho / (norm + self.delta)) * s_a
        self.s_a = s_a
        # eq. 44: x_c_dot = y_c - C_c x
        self.x_c = self.x_c + dt * (self.y_c - x[:N_OUTPUTS])
        # eq. 45: y_c_dot = Gamma (y_c - Y_c), exact over dt for a constant demand
        self.y_c = Y_c + self._decay(dt) * (self.y_c - Y_c)
        return v_hat
