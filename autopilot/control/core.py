"""The flight-control core the flight controller runs every period (paper Fig. 1).

Position loop -> sliding-mode virtual controller -> effectiveness-weighted
allocation, with the FDI feeding ``W``.  Pure: the caller supplies the state,
the measured rotor speeds, the reference and the period, and applies the
returned rotor-speed commands.  The same object runs in the real-time flight
controller, in lockstep and in the in-process batch runner.

Beyond the paper: ``allocation.method`` picks eq. 42 or the constrained allocation,
and when the effectiveness leaves no hover with zero yaw moment
(:mod:`.yaw_authority`) the core gives yaw up and flies the yaw-free controller
(:mod:`.yaw_free`) until yaw can be held again; the output says so (``mode``,
``spin_rate``, ``mode_event``).  With every hover it meets holding yaw, the core runs
the paper's path exactly as before.

Owns: the sequence of one control period (PD, SMC, allocation, FDI).
Must not: read a clock, a socket or a global; it is the same object in every runner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.control.allocation import AUTHORITY_LEVELS, EffectivenessWeightedAllocator
from autopilot.control.constrained_allocation import ConstrainedAllocator
from autopilot.control.effectiveness import trim_virtual_control
from autopilot.control.fdi import RotorSpeedFdi
from autopilot.control.position import attitude_demand
from autopilot.control.sliding_surface import ControllerDesign, design_controller
from autopilot.control.smc import SlidingModeController
from autopilot.control.yaw_authority import YAW_FREE, YAW_REGAINED, YawAuthorityMonitor
from autopilot.control.yaw_free import YawFreeController
from octo_common.params import ControllerParams
from octo_common.scenario import Reference
from octo_common.vehicle import VehicleParams

FDI_MODES = ("estimate", "off", "manual")


@dataclass(frozen=True)
class CoreOutput:
    omega_cmd: tuple        # rotor-speed commands (rad/s)
    nu: np.ndarray          # total virtual control, trim included
    attitude_demand: tuple  # (phi_c, theta_c, psi_c) into the inner loop, before the prefilter
    w_est: tuple            # effectiveness used by the allocator
    authority: str          # allocation authority level
    saturated: bool
    mode: str = "full"      # "full" (the paper's design) or "yaw_free" (yaw given up, spinning)
    spin_rate: float = 0.0  # body yaw rate r (rad/s) the core flew on
    mode_event: str | None = None   # "yaw_given_up" / "yaw_regained" on the period of a switch


def wrap_angle(angle: float) -> float:
    """Angle in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def fdi_period(fdi, omega_meas, last_command, dt: float):
    """The FDI's estimate this period: updated from the rotor speeds measured now against
    the last command, or, without a measurement (a lost state), the estimate held and the
    command kept in its window (the next measurement may reflect it).  ``fdi`` is a
    :class:`RotorSpeedFdi` or its batched form (:mod:`.batch_fdi`)."""
    if omega_meas is not None and last_command is not None:
        return fdi.update(omega_meas, last_command, dt)
    if last_command is not None:
        fdi.add_command(last_command)
    return fdi.w


class FlightCore:
    def __init__(self, vehicle: VehicleParams, controller: ControllerParams,
                 design: ControllerDesign | None = None):
        self.vehicle = vehicle
        self.params = controller
        self.design = design if design is not None else design_controller(vehicle, controller)
        self.smc = SlidingModeController(self.design, controller.sliding_mode.switching)
        self._make_allocators(vehicle, controller)
        self.fdi = RotorSpeedFdi(controller.fdi, vehicle.motor_time_constant_s,
                                 command_period_s=controller.period_s)
        self.fdi_mode = "estimate"
        self.manual_w = (1.0,) * 8
        self._trim = trim_virtual_control(vehicle)
        self._failed_below = controller.fdi.failed_below
        self._probe = min(controller.fdi.probe_speed_rad_s, vehicle.omega_max)
        self._g = vehicle.g
        self._last_cmd: tuple | None = None
        self._x = np.zeros(8)
        self._Y_c = np.zeros(4)

    def _make_allocators(self, vehicle: VehicleParams, controller: ControllerParams) -> None:
        """The allocator (eq. 42 or constrained), the yaw-free controller, its allocator
        and the monitor that switches between them."""
        al = controller.allocation
        B2 = self.design.B2
        self.allocation_method = al.method
        if al.method == "constrained":
            c = al.constrained
            self.allocator = ConstrainedAllocator(
                B2, vehicle.omega_min, vehicle.omega_max, al.min_relative_eigenvalue,
                al.replan_tolerance, c.thrust_weight, c.roll_pitch_weight, c.yaw_weight,
                c.regularisation)
            # the yaw row then asks for the yaw moment the spin is left with, lowest priority
            self.yaw_free_allocator = self.allocator
        else:
            self.allocator = EffectivenessWeightedAllocator(
                B2, vehicle.omega_min, vehicle.omega_max, al.min_relative_eigenvalue,
                al.replan_tolerance)
            # eq. 42 on thrust, roll and pitch only (the guard's no_yaw level, and below)
            self.yaw_free_allocator = EffectivenessWeightedAllocator(
                B2, vehicle.omega_min, vehicle.omega_max, al.min_relative_eigenvalue,
                al.replan_tolerance, levels=AUTHORITY_LEVELS[1:])
        yf = controller.yaw_free
        self.yaw_free_params = yf
        self.yaw_monitor = (YawAuthorityMonitor(
            B2, vehicle.omega_min, vehicle.omega_max, trim_virtual_control(vehicle),
            (vehicle.mass, vehicle.Ixx, vehicle.Iyy, vehicle.Izz), yf.give_up_yaw_moment_N_m,
            yf.regain_yaw_moment_N_m, yf.rejudge_tolerance) if yf.enabled else None)
        self.yaw_free = YawFreeController(self.design, vehicle, controller.sliding_mode.switching,
                                          yf.motor_lag_compensation, yf.max_lag_gain)
        self.mode = "full"

    @property
    def probe_speed(self) -> float:
        """The speed a rotor judged failed is still spun at (rad/s)."""
        return self._probe

    def set_last_command(self, command) -> None:
        """The command last sent to the rotors, for the FDI's next comparison (a flight
        taken up from a batch; :meth:`engage` sets it at a start)."""
        self._last_cmd = None if command is None else tuple(command)

    def engage(self, state, previous_command=None) -> None:
        """Start (or restart) the controller bumplessly at ``state``; ``previous_command`` is
        what the rotors were last told (for the FDI's first comparison)."""
        self.smc.engage(self._design_state(state, psi_ref=state[5]))
        self.fdi.reset()
        if self.yaw_monitor is not None:
            self.yaw_monitor.reset()
        self.mode = "full"
        self._last_cmd = tuple(previous_command) if previous_command is not None else None

    def _design_state(self, state, psi_ref: float) -> np.ndarray:
        x = self._x
        x[0:3] = state[2:5]                       # z, phi, theta
        x[3] = psi_ref + wrap_angle(state[5] - psi_ref)
        x[4:8] = state[8:12]                      # z_dot, p, q, r
        return x

    def effectiveness(self, omega_meas, dt: float) -> tuple:
        """The ``W`` for this period: the FDI's estimate from the rotor speeds measured now
        (held when there is no new measurement), or the manual values, or all healthy."""
        w = fdi_period(self.fdi, omega_meas, self._last_cmd, dt)
        if self.fdi_mode == "estimate":
            return w
        if self.fdi_mode == "manual":
            return self.manual_w
        return (1.0,) * 8

    def step(self, state, omega_meas, ref: Reference, dt: float,
             meas_dt: float | None = None) -> CoreOutput:
        """One control period.  ``state`` is ``[x y z phi theta psi vx vy vz p q r]``;
        ``omega_meas`` the rotor speeds measured since the last period (None: none new),
        ``meas_dt`` the time since the previous measurement (default ``dt``)."""
        w = self.effectiveness(omega_meas, dt if meas_dt is None else meas_dt)
        authority = self.yaw_monitor.update(w) if self.yaw_monitor is not None else None
        return self.fly_period(state, omega_meas, ref, dt, w, authority)

    def fly_period(self, state, omega_meas, ref: Reference, dt: float, w,
                   authority) -> CoreOutput:
        """The rest of :meth:`step` once this period's effectiveness ``w`` is estimated
        and the yaw monitor has judged it (``authority``; None without a monitor): a
        batch of flights (:mod:`.batch_core`) hands a flight over here."""
        event = None
        if authority is not None:
            event = authority.event
            self.mode = authority.mode
            if self.mode == YAW_FREE:
                return self._step_yaw_free(state, omega_meas, ref, dt, w, authority)
            if event == YAW_REGAINED:
                self.smc.engage(self._design_state(state, psi_ref=ref.psi))   # bumpless
        phi_c, theta_c = attitude_demand(ref.x - state[0], ref.y - state[1],
                                         state[6] - ref.vx, state[7] - ref.vy, state[5],
                                         self.params.position, self._g, ref.ax, ref.ay)
        x = self._design_state(state, ref.psi)
        Y_c = self._Y_c
        Y_c[:] = (ref.z, phi_c, theta_c, ref.psi)
        if not self.smc.engaged:
            self.smc.engage(x)
        v_hat = self.smc.update(x, Y_c, dt)
        nu = v_hat + self._trim
        alloc = self.allocator.allocate(nu, w)
        omega_cmd = self._probed(alloc.omega_cmd, w)
        self._last_cmd = omega_cmd
        return CoreOutput(omega_cmd, nu, (phi_c, theta_c, ref.psi), w,
                          alloc.authority, alloc.saturated, "full", float(state[11]), event)

    def _probed(self, omega_cmd: tuple, w) -> tuple:
        """Rotors judged failed get no share, but are spun at the probe speed so that the
        FDI sees them if they come back."""
        if min(w) <= self._failed_below:
            probe = self._probe
            omega_cmd = tuple(max(c, probe) if wi <= self._failed_below else c
                              for c, wi in zip(omega_cmd, w))
        return omega_cmd

    def _step_yaw_free(self, state, omega_meas, ref: Reference, dt: float, w,
                       authority) -> CoreOutput:
        """One period with yaw given up (docs/yaw_free_flight.md): the position loop's
        demands at zero heading are the thrust-axis demands of the yaw-free controller."""
        if authority.event is not None or not self.yaw_free.smc.engaged:
            self.yaw_free.engage(state)                               # bumpless
        phi_c, theta_c = attitude_demand(ref.x - state[0], ref.y - state[1],
                                         state[6] - ref.vx, state[7] - ref.vy, 0.0,
                                         self.params.position, self._g, ref.ax, ref.ay)
        rotors = omega_meas if omega_meas is not None else self._last_cmd
        nu = self.yaw_free.update(state, rotors, ref.z, phi_c, theta_c, authority.yaw_moment,
                                  dt)
        alloc = self.yaw_free_allocator.allocate(nu, w)
        omega_cmd = self._probed(alloc.omega_cmd, w)
        self._last_cmd = omega_cmd
        return CoreOutput(omega_cmd, nu, (phi_c, theta_c, 0.0), w, alloc.authority,
                          alloc.saturated, YAW_FREE, float(state[11]), authority.event)
