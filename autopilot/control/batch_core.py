"""The flight-control core of many flights at once: :class:`~autopilot.control.core.
FlightCore` vectorised over a flight axis, for flights that share a vehicle design and
controller parameters (a campaign's variant) and differ in everything else.

A period of the paper's path is one pass of array arithmetic over the flights: the
x-y PD (:func:`~autopilot.control.position.attitude_demand`), the sliding-mode
controller (:class:`~autopilot.control.smc.SlidingModeController`, implicit or explicit
switching), eq. 42 with its guard (:class:`~autopilot.control.allocation.
EffectivenessWeightedAllocator`), the probe of failed rotors and the FDI
(:mod:`.batch_fdi`).  The decisions taken only when an estimate moves are taken by the
scalar modules themselves, per flight, when its estimate has moved: the allocation
matrix and authority level of each flight are the scalar allocator's plan for its ``w``
(a pure function of ``w``, kept per ``w``), and whether yaw is held is the judgement of
the flight's own :class:`~autopilot.control.yaw_authority.YawAuthorityMonitor` (its
scalar core is made when its estimate first leaves all ones).  What the batch does not
fly (yaw given up, the constrained allocation, the manual FDI mode) it hands over:
:meth:`scalar_core` gives a :class:`FlightCore` in the flight's exact state, which flies
the flight on.

Where the arithmetic is the scalar modules' written again on arrays, the two are
tested against each other (``tests/test_batch_core.py``: every output of every flight
to 1e-9 over flights that trip the FDI and change authority).

Owns: the controller states of a batch of flights.
Must not: read a clock, a socket or a global; integrate a plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.control.batch_fdi import BatchedRotorSpeedFdi
from autopilot.control.core import FlightCore, fdi_period
from autopilot.control.effectiveness import trim_virtual_control
from autopilot.control.sliding_surface import N_OUTPUTS, ControllerDesign, design_controller
from autopilot.control.yaw_authority import YAW_FREE
from octo_common.batch_arith import ConstantProduct, sum_rows
from octo_common.batch_trig import sincos
from octo_common.flight_log import AUTHORITY_CODES
from octo_common.params import ControllerParams
from octo_common.scenario import Reference
from octo_common.vehicle import VehicleParams

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class BatchOutput:
    """One period's outputs of every flight (columns are flights)."""
    omega_cmd: np.ndarray        # (8, N) rotor-speed commands (rad/s)
    nu: np.ndarray               # (4, N) total virtual control, trim included
    attitude_demand: np.ndarray  # (3, N) phi_c, theta_c, psi_c
    w_est: np.ndarray            # (8, N) the effectiveness the allocator used
    authority: np.ndarray        # (N,) AUTHORITY_CODES
    saturated: np.ndarray        # (N,) bool
    yaw_free: np.ndarray         # (N,) bool: flights whose monitor gave yaw up this period


class BatchedFlightCore:
    """``n_flights`` flight cores of one vehicle design and controller."""

    def __init__(self, vehicle: VehicleParams, controller: ControllerParams, n_flights: int,
                 design: ControllerDesign | None = None):
        if controller.allocation.method != "pseudo_inverse":
            raise ValueError("the batched core flies eq. 42 (allocation.method "
                             f"pseudo_inverse), not {controller.allocation.method!r}")
        self.vehicle, self.params, self.n = vehicle, controller, n_flights
        design = design if design is not None else design_controller(vehicle, controller)
        self.design = design
        # a scalar core of this design: its allocator plans eq. 42 for every flight (a
        # plan is a pure function of w, kept per w); a flight's own scalar core is made
        # when it needs one (its yaw monitor judges a w that is not all ones; a hand-over)
        self._template = FlightCore(vehicle, controller, design)
        self._cores: dict = {}
        self._plans: dict = {}
        loop = self._template.smc.loop()
        self._switching = loop.switching
        self._K_times = ConstantProduct(loop.K)       # K @ buf, in order
        self._M_c, self._M_y = loop.M_c, loop.M_y
        self._phi_diag = loop.phi_diag[:, None]
        self._gamma = loop.gamma[:, None]
        self._decay_dt, self._decay = None, None
        self._rho, self._delta = loop.rho, loop.delta
        self._n_a = loop.n_a
        self.fdi = BatchedRotorSpeedFdi(controller.fdi, vehicle.motor_time_constant_s,
                                        n_flights, controller.period_s)
        self.fdi_mode = "estimate"
        self._trim = trim_virtual_control(vehicle)[:, None]
        self._failed_below = controller.fdi.failed_below
        self._probe = self._template.probe_speed
        self._g = vehicle.g
        al = self._template.allocator
        self._u_min, self._u_max = al.u_min, al.u_max
        self._buf = np.zeros((self._n_a + N_OUTPUTS, n_flights))
        self._engaged = np.zeros(n_flights, dtype=bool)
        self._last_cmd: np.ndarray | None = None
        # per flight: the allocation plan (padded to the 4 axes) and the w it was made for
        self._matrix = np.zeros((4, 8, n_flights))     # axis k: column k, (8, N)
        self._plan_w = np.full((8, n_flights), np.nan)
        self._authority = np.zeros(n_flights, dtype=np.int64)
        self._judged_w = np.full((8, n_flights), np.nan)     # the yaw monitor's last w
        self.yaw_free = np.zeros(n_flights, dtype=bool)
        #: flight -> the yaw monitor's judgement that gave yaw up (to hand it over)
        self.handed_over: dict = {}

    def core(self, j: int) -> FlightCore:
        """Flight ``j``'s own scalar core (made the first time it is asked for)."""
        core = self._cores.get(j)
        if core is None:
            core = self._cores[j] = FlightCore(self.vehicle, self.params, self.design)
        return core

    # -------------------------------------------------------------- engaging

    def _design_state(self, X: np.ndarray, psi_ref) -> np.ndarray:
        """``[z phi theta psi z_dot p q r]`` of each flight (``FlightCore._design_state``)."""
        psi = psi_ref + ((X[5] - psi_ref + math.pi) % _TWO_PI - math.pi)
        return np.vstack((X[2:5], np.broadcast_to(psi, (self.n,))[None, :], X[8:12]))

    def _engage_smc(self, x: np.ndarray, which: np.ndarray) -> None:
        """Bumpless start of the flights ``which`` (``SlidingModeController.engage``)."""
        m, n_a = N_OUTPUTS, self._n_a
        buf = self._buf
        xs = x[:, which]
        buf[m:n_a, which] = xs
        buf[n_a:, which] = xs[:m]
        for j in np.nonzero(which)[0]:           # as the scalar one does, flight by flight
            x_j = x[:, j]
            buf[:m, j] = np.linalg.solve(self._M_c, -(self._M_y @ x_j[:m] + x_j[m:]))
        self._engaged[which] = True

    def engage(self, X: np.ndarray, previous_command: np.ndarray | None = None) -> None:
        """Start every flight bumplessly at its state ``X`` (``(12, N)``)."""
        self._engage_smc(self._design_state(X, X[5]), np.ones(self.n, dtype=bool))
        self.fdi.reset()
        for core in self._cores.values():
            if core.yaw_monitor is not None:
                core.yaw_monitor.reset()
        self._judged_w[:] = np.nan
        self._last_cmd = (None if previous_command is None
                          else np.array(previous_command, dtype=float))

    # -------------------------------------------------------------- a period

    def _effectiveness(self, omega_meas, dt: float) -> np.ndarray:
        w = fdi_period(self.fdi, omega_meas, self._last_cmd, dt)
        if self.fdi_mode == "estimate":
            return w
        if self.fdi_mode == "off":
            return np.ones((8, self.n))
        raise ValueError(f"the batched core has no FDI mode {self.fdi_mode!r}")

    def _judge_yaw(self, w: np.ndarray) -> None:
        """Each flight's monitor judges its ``w`` when it moved enough to be judged again
        (``YawAuthorityMonitor._needs_judging``, on arrays)."""
        monitor = self._template.yaw_monitor
        if monitor is None:
            return
        old = self._judged_w
        never = np.isnan(old[0])
        with np.errstate(invalid="ignore"):
            moved = np.any((np.abs(w - old) > monitor.tolerance) | ((w == 0.0) != (old == 0.0)),
                           axis=0)
        due = np.where(never, np.any(w < 1.0, axis=0), moved) & ~self.yaw_free
        for j in np.nonzero(due)[0]:
            authority = self.core(j).yaw_monitor.update(tuple(w[:, j].tolist()))
            self._judged_w[:, j] = w[:, j]
            if authority.mode == YAW_FREE:
                self.yaw_free[j] = True
                self.handed_over[j] = authority

    def _plan(self, w: np.ndarray) -> None:
        """Re-plan eq. 42 for the flights whose ``w`` moved past ``replan_tolerance``
        (``EffectivenessWeightedAllocator._needs_plan``), each with its own allocator."""
        old = self._plan_w
        tol = self.params.allocation.replan_tolerance
        with np.errstate(invalid="ignore"):
            due = np.isnan(old[0]) | np.any((np.abs(w - old) > tol)
                                             | ((w == 0.0) != (old == 0.0)), axis=0)
        due &= ~self.yaw_free                  # a flight handed over is its scalar core's
        for j in np.nonzero(due)[0]:
            key = tuple(w[:, j].tolist())
            known = self._plans.get(key)
            if known is None:
                plan, rows, authority = self._template.allocator.replan(key)
                matrix = np.zeros((8, 4))
                matrix[:, list(rows)] = plan
                known = self._plans[key] = (matrix, AUTHORITY_CODES[authority])
                if len(self._plans) > 4096:                  # bounded: the oldest go
                    del self._plans[next(iter(self._plans))]
            matrix, authority = known
            self._matrix[:, :, j] = matrix.T
            self._plan_w[:, j] = w[:, j]
            self._authority[j] = authority

    def _attitude_demand(self, X: np.ndarray, ref: Reference) -> tuple:
        """The x-y PD of every flight (``position.attitude_demand``, on arrays)."""
        params, g = self.params.position, self._g
        e_x, e_y = ref.x - X[0], ref.y - X[1]
        v_x, v_y = X[6] - ref.vx, X[7] - ref.vy
        psi = X[5]
        s, c = sincos(psi)
        ef, er = c * e_x + s * e_y, -s * e_x + c * e_y
        vf, vr = c * v_x + s * v_y, -s * v_x + c * v_y
        out_f = params.kp[0] * ef - params.kd[0] * vf
        out_r = params.kp[1] * er - params.kd[1] * vr
        if params.output_unit == "deg":
            theta_c, phi_c = -np.radians(out_f), np.radians(out_r)
        else:
            theta_c, phi_c = -out_f / g, out_r / g
        if np.any(ref.ax) or np.any(ref.ay):
            af, ar = c * ref.ax + s * ref.ay, -s * ref.ax + c * ref.ay
            theta_c = theta_c - np.arctan(af / g)
            phi_c = phi_c + np.arctan(ar / g)
        limit = math.radians(params.tilt_limit_deg)
        tilt = np.hypot(theta_c, phi_c)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(tilt > limit, limit / tilt, 1.0)
        return np.where(tilt > limit, phi_c * scale, phi_c), np.where(
            tilt > limit, theta_c * scale, theta_c)

    def _smc_update(self, x: np.ndarray, Y_c: np.ndarray, dt: float) -> np.ndarray:
        """``SlidingModeController.update`` of every flight: ``v_hat`` ``(4, N)``."""
        m, n_a = N_OUTPUTS, self._n_a
        buf = self._buf
        buf[m:n_a] = x
        both = self._K_times(buf)
        s_a = both[m:]
        if self._switching == "implicit":
            c = s_a + dt * (self._phi_diag * s_a)
            c_norm = np.sqrt(sum_rows(c * c))
            b = self._delta + dt * self._rho - c_norm
            sigma = 0.5 * (-b + np.sqrt(b * b + 4.0 * c_norm * self._delta))
            with np.errstate(invalid="ignore", divide="ignore"):
                gain = np.where(c_norm == 0.0, 0.0,
                                -self._rho * sigma / (c_norm * (sigma + self._delta)))
            v_hat = both[:m] + gain * c
        else:
            norm = np.sqrt(sum_rows(s_a * s_a))
            v_hat = both[:m] - (self._rho / (norm + self._delta)) * s_a
        y_c = buf[n_a:].copy()
        buf[:m] += dt * (y_c - buf[m:2 * m])
        if dt != self._decay_dt:
            self._decay_dt, self._decay = dt, np.exp(self._gamma * dt)
        buf[n_a:] = Y_c + self._decay * (y_c - Y_c)
        return v_hat

    def step(self, X: np.ndarray, omega_meas: np.ndarray | None, ref: Reference,
             dt: float, meas_dt: float | None = None) -> BatchOutput:
        """One control period of every flight flown here (``FlightCore.step``); the
        flights that gave yaw up this period are marked in ``yaw_free`` and get no command
        from the batch (zeros): hand each to :meth:`scalar_core`."""
        w = self._effectiveness(omega_meas, dt if meas_dt is None else meas_dt)
        self._judge_yaw(w)
        phi_c, theta_c = self._attitude_demand(X, ref)
        x = self._design_state(X, ref.psi)
        n = self.n
        Y_c = np.vstack((np.broadcast_to(ref.z, (n,)), phi_c, theta_c,
                         np.broadcast_to(ref.psi, (n,))))
        if not self._engaged.all():
            self._engage_smc(x, ~self._engaged)
        v_hat = self._smc_update(x, Y_c, dt)
        nu = v_hat + self._trim
        self._plan(w)
        matrix = self._matrix
        u = matrix[0] * nu[0]
        for k in range(1, 4):
            u += matrix[k] * nu[k]
        if not math.isfinite(float(u.sum())):      # rare: find the flights (or an overflow)
            bad = ~np.all(np.isfinite(u), axis=0)
            u[:, bad] = 0.0
        out_of_range = (u < self._u_min) | (u > self._u_max)
        saturated = np.any(out_of_range & (self._plan_w > 0.0), axis=0)
        omega = np.sqrt(np.clip(u, self._u_min, self._u_max))
        failed = w <= self._failed_below
        if failed.any():
            omega = np.where(failed, np.maximum(omega, self._probe), omega)
        if self.yaw_free.any():
            omega = np.where(self.yaw_free[None, :], 0.0, omega)
        self._last_cmd = omega
        psi_c = np.broadcast_to(ref.psi, (n,))
        return BatchOutput(omega, nu, np.vstack((phi_c, theta_c, psi_c)), w,
                           self._authority.copy(), saturated, self.yaw_free.copy())

    # -------------------------------------------------------------- hand-over

    def scalar_core(self, j: int) -> FlightCore:
        """Flight ``j``'s :class:`FlightCore`, in the state the batch left it in (the SMC,
        the FDI, the allocation plan, the yaw monitor, the last command).  For a flight
        that gave yaw up in this period's :meth:`step`, fly this period with
        ``core.fly_period(state, omega_meas, ref, dt, w, batch.handed_over[j])`` (the
        FDI and the monitor have run), and the next ones with ``core.step``."""
        core = self.core(j)
        if not np.isnan(self._plan_w[0, j]):         # its allocator: the batch's last plan
            core.allocator.replan(self._plan_w[:, j].tolist())
        core.smc.restore(self._buf[:, j], self._engaged[j])
        core.fdi.restore(self.fdi.state_of(j))
        core.fdi_mode = self.fdi_mode
        core.set_last_command(None if self._last_cmd is None else self._last_cmd[:, j].tolist())
        return core
