"""The nonlinear octorotor plant (SPEC §3-4).

Pure computation: no sockets, clocks or threads.  The state is

    X = [x y z phi theta psi vx vy vz p q r]

(NED position and velocity, ZYX Euler angles, FRD body rates) and

    d/dt [x y z]    = [vx vy vz]
    d/dt [vx vy vz] = [0 0 g] - (tau1 / m) R(phi, theta, psi) [0 0 1]^T
    phi_dot         = p + (q sin phi + r cos phi) tan theta
    theta_dot       = q cos phi - r sin phi
    psi_dot         = (q sin phi + r cos phi) / cos theta
    I w_dot         = tau_{2..4} - w x (I w) - w x [0 0 Jr Omega_r] - [0 0 k_r r] + I gust

with ``tau = B_Om u``, ``u_i = Omega_i^2`` (eq. 5) and
``Omega_r = sum_i s_i Omega_i`` (eq. 4).  Written out for the diagonal inertia:

    p_dot = ((Iyy - Izz) q r - Jr q Omega_r + tau2) / Ixx + gust_p
    q_dot = ((Izz - Ixx) p r + Jr p Omega_r + tau3) / Iyy + gust_q
    r_dot = ((Ixx - Iyy) p q + tau4 - k_r r) / Izz + gust_r

``k_r`` is the aerodynamic yaw damping of the rotors and the airframe
(``vehicle.yaw_damping``, ``yaw_damping_N_m_s_rad`` in vehicle.yaml, which derives its
value; ``docs/yaw_free_flight.md``): without it a vehicle left with a yaw moment it
cannot cancel spins up without bound, with it it settles at ``r = tau4 / k_r``.

Rotor ``i`` heads for ``sqrt(w_i) * clip(Omega_cmd,i)`` so that without motor lag
``Omega_i^2 = w_i Omega_cmd,i^2`` (eq. 13); with a time constant ``tau_m`` it
follows a first-order lag, integrated exactly.  The body is integrated with
classical RK4 on ``ceil(dt * rate_hz)`` equal substeps per call, the commands
held constant (zero-order hold) over the call.

The integrator is written out on Python floats: it runs about 10^5 substeps
per simulated flight, and numpy's per-call overhead on 12-element arrays
would dominate.  A vehicle tilted beyond 70 degrees (lost, tumbling) is integrated
on a quaternion instead (:mod:`sim_bridge.tumbling`), since the Euler-angle rates
are singular at 90 degrees of pitch; the state stays in Euler angles.  The state is
always finite: a step that would make it non-finite raises ``FloatingPointError``
(a bug, never a flight outcome) and leaves the plant as it was.

Owns: the vehicle's true state, rotor speeds and faults.
Must not: read a clock, a socket or the controller's state.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from operator import mul

import numpy as np

from octo_common.attitude import euler_to_quaternion
from octo_common.params import PlantParams
from octo_common.scenario import FaultEvent
from octo_common.vehicle import VehicleParams

from .gusts import GustGenerator
from .tumbling import TUMBLING_COS_THETA, advance_tumbling

N_ROTORS = 8

#: Seed-sequence tag of the rotor-speed measurement noise stream.
NOISE_STREAM = 7919

_sin = math.sin
_cos = math.cos
_exp = math.exp


def rk4_substep(x, y, z, phi, th, psi, vx, vy, vz, p, q, r, s1, s2, s4, wp, wq, wr,
                h, hh, h6, h2_6, consts, sin=_sin, cos=_cos):
    """One classical RK4 substep of length ``h`` of the body equations (SPEC §4),
    unrolled: the rotor forces ``s1``, ``s2``, ``s4`` at the substep's start, middle and
    end (:meth:`OctorotorPlant._forces`' tuples), the gust ``wp, wq, wr`` held over it,
    ``hh = h / 2``, ``h6 = h / 6``, ``h2_6 = h^2 / 6``, ``consts`` ``(g, c_p, c_q, c_r,
    k_r)``.  Returns the 12 state values at its end.

    Written on plain arithmetic so that the same expressions integrate one flight on
    Python floats (``sin``, ``cos``: :mod:`math`'s) and a batch of flights on numpy arrays
    (:mod:`sim_bridge.batch.plant`, with :class:`octo_common.batch_trig.PairedTrig`'s,
    which needs each ``cos(a)`` right after the ``sin(a)`` of the same angle)."""
    g, c_p, c_q, c_r, k_r = consts
    ft1, fp1, fq1, fr1, gp1, gq1 = s1
    ft2, fp2, fq2, fr2, gp2, gq2 = s2
    ft4, fp4, fq4, fr4, gp4, gq4 = s4
    # k1 at (phi, th, psi, p, q, r)
    sf = sin(phi)
    cf = cos(phi)
    st = sin(th)
    ct = cos(th)
    ss = sin(psi)
    cs = cos(psi)
    a = cf * st
    ax1 = -ft1 * (a * cs + sf * ss)
    ay1 = -ft1 * (a * ss - sf * cs)
    az1 = g - ft1 * cf * ct
    w = q * sf + r * cf
    dpsi1 = w / ct
    dphi1 = p + dpsi1 * st
    dth1 = q * cf - r * sf
    dp1 = q * (c_p * r - gp1) + fp1 + wp
    dq1 = p * (c_q * r + gq1) + fq1 + wq
    dr1 = c_r * p * q + fr1 + wr - k_r * r

    # k2 at the midpoint along k1
    phi_ = phi + hh * dphi1
    th_ = th + hh * dth1
    psi_ = psi + hh * dpsi1
    p_ = p + hh * dp1
    q_ = q + hh * dq1
    r_ = r + hh * dr1
    sf = sin(phi_)
    cf = cos(phi_)
    st = sin(th_)
    ct = cos(th_)
    ss = sin(psi_)
    cs = cos(psi_)
    a = cf * st
    ax2 = -ft2 * (a * cs + sf * ss)
    ay2 = -ft2 * (a * ss - sf * cs)
    az2 = g - ft2 * cf * ct
    w = q_ * sf + r_ * cf
    dpsi2 = w / ct
    dphi2 = p_ + dpsi2 * st
    dth2 = q_ * cf - r_ * sf
    dp2 = q_ * (c_p * r_ - gp2) + fp2 + wp
    dq2 = p_ * (c_q * r_ + gq2) + fq2 + wq
    dr2 = c_r * p_ * q_ + fr2 + wr - k_r * r_

    # k3 at the midpoint along k2
    phi_ = phi + hh * dphi2
    th_ = th + hh * dth2
    psi_ = psi + hh * dpsi2
    p_ = p + hh * dp2
    q_ = q + hh * dq2
    r_ = r + hh * dr2
    sf = sin(phi_)
    cf = cos(phi_)
    st = sin(th_)
    ct = cos(th_)
    ss = sin(psi_)
    cs = cos(psi_)
    a = cf * st
    ax3 = -ft2 * (a * cs + sf * ss)
    ay3 = -ft2 * (a * ss - sf * cs)
    az3 = g - ft2 * cf * ct
    w = q_ * sf + r_ * cf
    dpsi3 = w / ct
    dphi3 = p_ + dpsi3 * st
    dth3 = q_ * cf - r_ * sf
    dp3 = q_ * (c_p * r_ - gp2) + fp2 + wp
    dq3 = p_ * (c_q * r_ + gq2) + fq2 + wq
    dr3 = c_r * p_ * q_ + fr2 + wr - k_r * r_

    # k4 at the end along k3
    phi_ = phi + h * dphi3
    th_ = th + h * dth3
    psi_ = psi + h * dpsi3
    p_ = p + h * dp3
    q_ = q + h * dq3
    r_ = r + h * dr3
    sf = sin(phi_)
    cf = cos(phi_)
    st = sin(th_)
    ct = cos(th_)
    ss = sin(psi_)
    cs = cos(psi_)
    a = cf * st
    ax4 = -ft4 * (a * cs + sf * ss)
    ay4 = -ft4 * (a * ss - sf * cs)
    az4 = g - ft4 * cf * ct
    w = q_ * sf + r_ * cf
    dpsi4 = w / ct
    dphi4 = p_ + dpsi4 * st
    dth4 = q_ * cf - r_ * sf
    dp4 = q_ * (c_p * r_ - gp4) + fp4 + wp
    dq4 = p_ * (c_q * r_ + gq4) + fq4 + wq
    dr4 = c_r * p_ * q_ + fr4 + wr - k_r * r_

    # Position stages are v + c h a_k, so the position update needs
    # only the velocity stages: x + h v + h^2/6 (a1 + a2 + a3).
    x += h * vx + h2_6 * (ax1 + ax2 + ax3)
    y += h * vy + h2_6 * (ay1 + ay2 + ay3)
    z += h * vz + h2_6 * (az1 + az2 + az3)
    vx += h6 * (ax1 + 2.0 * (ax2 + ax3) + ax4)
    vy += h6 * (ay1 + 2.0 * (ay2 + ay3) + ay4)
    vz += h6 * (az1 + 2.0 * (az2 + az3) + az4)
    phi += h6 * (dphi1 + 2.0 * (dphi2 + dphi3) + dphi4)
    th += h6 * (dth1 + 2.0 * (dth2 + dth3) + dth4)
    psi += h6 * (dpsi1 + 2.0 * (dpsi2 + dpsi3) + dpsi4)
    p += h6 * (dp1 + 2.0 * (dp2 + dp3) + dp4)
    q += h6 * (dq1 + 2.0 * (dq2 + dq3) + dq4)
    r += h6 * (dr1 + 2.0 * (dr2 + dr3) + dr4)

    return (x, y, z, phi, th, psi, vx, vy, vz, p, q, r)


def rotor_index(rotor) -> int:
    """The 0-based index of rotor ``rotor`` (an integer 1..8), or a ValueError."""
    try:
        n = 0 if isinstance(rotor, bool) else operator.index(rotor)
    except TypeError:
        n = 0
    if not 1 <= n <= N_ROTORS:
        raise ValueError(f"rotor must be an integer 1..{N_ROTORS}, got {rotor!r}")
    return n - 1


@dataclass(frozen=True)
class PlantConstants:
    """The numbers a plant integrates with, derived once from its vehicle and options:
    what :mod:`sim_bridge.batch.plant` reads of each flight's plant."""
    rate_hz: float
    ground: bool
    g: float
    k_t: float                 # b / m: thrust acceleration per sum of Omega^2
    row_p: tuple               # B_Om's roll row / Ixx
    row_q: tuple               # pitch row / Iyy
    row_r: tuple               # yaw row / Izz
    row_s: tuple               # Omega_r's signs (eq. 4)
    j_p: float                 # Jr / Ixx
    j_q: float                 # Jr / Iyy
    c_p: float                 # (Iyy - Izz) / Ixx
    c_q: float                 # (Izz - Ixx) / Iyy
    c_r: float                 # (Ixx - Iyy) / Izz
    k_r: float                 # yaw damping / Izz
    omega_min: float
    omega_max: float
    tau_m: float               # motor time constant (0: none)
    noise_std: float           # rotor-speed measurement noise (rad/s)
    gust_on: bool


class OctorotorPlant:
    """The octorotor of SPEC §4 with rotor faults (eq. 13), motor lag and gusts.

    ``vehicle`` is the vehicle the simulator flies, taken as given (for a profile
    with a model error pass :attr:`octo_common.params.Params.plant_vehicle`);
    ``plant`` holds the simulator options (rate, ground, gusts, sensor noise).
    ``seed`` (default ``plant.seed``) seeds the gusts and, through a separate
    stream, the rotor-speed measurement noise.
    ``initial_rotor_speed`` is the speed of every rotor at ``t = 0``; ``None`` is
    the hover speed ``sqrt(m g / (8 b))``, ``0`` a vehicle resting with motors off.
    """

    def __init__(self, vehicle: VehicleParams, plant: PlantParams, seed: int | None = None,
                 initial_position=(0.0, 0.0, 0.0), initial_rotor_speed: float | None = None):
        self.vehicle = vehicle
        self.params = plant
        seed = plant.seed if seed is None else seed
        if isinstance(seed, bool):
            raise TypeError("seed must be an integer, got a boolean")
        seed = operator.index(seed)
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.seed = seed

        rate = float(plant.rate_hz)
        if not math.isfinite(rate) or rate <= 0.0:
            raise ValueError(f"plant rate must be finite and > 0, got {rate}")
        self._rate_hz = rate

        # ---- vehicle constants (SPEC §2), all plain floats
        m = float(vehicle.mass)
        ixx, iyy, izz = float(vehicle.Ixx), float(vehicle.Iyy), float(vehicle.Izz)
        b, d, jr, arm = float(vehicle.b), float(vehicle.d), float(vehicle.Jr), float(vehicle.l)
        self._g = float(vehicle.g)
        self._m = m
        self._inertia = (ixx, iyy, izz)
        self._c_p = (iyy - izz) / ixx
        self._c_q = (izz - ixx) / iyy
        self._c_r = (ixx - iyy) / izz
        self._omega_min = float(vehicle.omega_min)
        self._omega_max = float(vehicle.omega_max)
        self._tau_m = float(vehicle.motor_time_constant_s)

        # ---- rotor map B_Om (SPEC §3, eq. 5) and Omega_r signs (eq. 4)
        roll = tuple(float(s) for s in vehicle.roll_signs)
        pitch = tuple(float(s) for s in vehicle.pitch_signs)
        yaw = tuple(float(s) for s in vehicle.yaw_signs)
        spin = tuple(float(s) for s in vehicle.spin_signs)
        for name, row in (("roll", roll), ("pitch", pitch), ("yaw", yaw), ("spin", spin)):
            if len(row) != N_ROTORS:
                raise ValueError(f"{name} signs: expected {N_ROTORS} entries, got {len(row)}")
        self.rotor_map = (
            (b,) * N_ROTORS,
            tuple(b * arm * s for s in roll),
            tuple(b * arm * s for s in pitch),
            tuple(d * s for s in yaw),
        )
        self.spin_signs = spin
        # Rows pre-divided by the mass or the inertia: they give the accelerations
        # ft = tau1/m, fp = tau2/Ixx, fq = tau3/Iyy, fr = tau4/Izz directly.
        self._k_t = b / m
        self._row_p = tuple(b * arm * s / ixx for s in roll)
        self._row_q = tuple(b * arm * s / iyy for s in pitch)
        self._row_r = tuple(d * s / izz for s in yaw)
        self._row_s = spin
        self._j_p = jr / ixx          # gp = Jr Omega_r / Ixx
        self._j_q = jr / iyy          # gq = Jr Omega_r / Iyy
        self._k_r = float(vehicle.yaw_damping) / izz    # yaw damping k_r / Izz
        self._body_consts = (self._g, self._c_p, self._c_q, self._c_r, self._k_r)

        # ---- disturbances and sensors
        gp = plant.gusts
        self.gusts = GustGenerator(gp.power, gp.sample_time_s, seed, gp.enabled)
        self._gust_on = bool(gp.enabled and gp.power > 0.0)
        noise = float(plant.rotor_speed_noise_std)
        if not math.isfinite(noise) or noise < 0.0:
            raise ValueError(f"rotor-speed noise std must be finite and >= 0, got {noise}")
        self._noise_std = noise
        self._noise_rng = np.random.default_rng([seed, NOISE_STREAM])
        self._ground = bool(plant.ground)
        self.constants = PlantConstants(
            rate, self._ground, self._g, self._k_t, self._row_p, self._row_q, self._row_r,
            self._row_s, self._j_p, self._j_q, self._c_p, self._c_q, self._c_r, self._k_r,
            self._omega_min, self._omega_max, self._tau_m, noise, self._gust_on)

        # ---- initial condition
        pos = tuple(float(v) for v in initial_position)
        if len(pos) != 3 or not all(math.isfinite(v) for v in pos):
            raise ValueError(f"initial position must be 3 finite numbers, got {initial_position!r}")
        if self._ground and pos[2] > 0.0:
            raise ValueError(f"initial position is below the ground (z = {pos[2]} > 0, NED)")
        if initial_rotor_speed is None:
            s0 = self.hover_speed
        else:
            s0 = float(initial_rotor_speed)
            if not math.isfinite(s0) or s0 < 0.0:
                raise ValueError(f"initial rotor speed must be finite and >= 0, got {s0}")
        self.t = 0.0
        self._state = (pos[0], pos[1], pos[2]) + (0.0,) * 9
        self._omega = [s0] * N_ROTORS
        self._w = [1.0] * N_ROTORS
        self._sqrt_w = [1.0] * N_ROTORS
        self._stuck = [False] * N_ROTORS
        self._any_stuck = False
        self._on_ground = self._ground and pos[2] >= 0.0
        self._f_end = self._forces(self._omega)
        self._plan_dt = None
        self._plan = None
        #: speed (m/s) at the last touchdown from the air, and its time (None: none yet)
        self.last_impact_speed: float | None = None
        self.last_impact_t: float | None = None

    # ------------------------------------------------------------------ state

    @property
    def hover_speed(self) -> float:
        """Rotor speed at which eight rotors carry the weight: ``sqrt(m g / (8 b))``."""
        return math.sqrt(self._m * self._g / (N_ROTORS * self.vehicle.b))

    @property
    def state(self) -> tuple:
        """``(x, y, z, phi, theta, psi, vx, vy, vz, p, q, r)``: NED, ZYX Euler, FRD rates.

        The Euler angles are integrated as they are, not wrapped (``psi`` may leave
        ``(-pi, pi]``).
        """
        return self._state

    @state.setter
    def state(self, value) -> None:
        values = tuple(float(v) for v in value)
        if len(values) != 12 or not all(math.isfinite(v) for v in values):
            raise ValueError("state must be 12 finite numbers")
        self._state = values
        self._on_ground = self._ground and values[2] >= 0.0 and values[8] >= 0.0

    @property
    def omega(self) -> list:
        """The 8 actual rotor speeds (rad/s), rotor 1 first (a copy)."""
        return list(self._omega)

    @omega.setter
    def omega(self, value) -> None:
        values = [float(v) for v in value]
        if len(values) != N_ROTORS or not all(math.isfinite(v) and v >= 0.0 for v in values):
            raise ValueError(f"rotor speeds must be {N_ROTORS} finite numbers >= 0")
        self._omega = values
        self._f_end = self._forces(values)

    @property
    def on_ground(self) -> bool:
        """True while the vehicle rests on the ground (SPEC §4 ground option)."""
        return self._on_ground

    # ----------------------------------------------------------------- faults

    def set_effectiveness(self, rotor: int, w: float) -> None:
        """Set rotor ``rotor``'s (1-based) effectiveness ``w`` in [0, 1] (eq. 13).

        The rotor then heads for ``sqrt(w) * Omega_cmd``: ``Omega^2 = w Omega_cmd^2``.
        """
        i = rotor_index(rotor)
        try:
            w = float(w)
        except (TypeError, ValueError):
            raise ValueError(f"effectiveness must be a number, got {w!r}") from None
        if not (math.isfinite(w) and 0.0 <= w <= 1.0):
            raise ValueError(f"effectiveness must be in [0, 1], got {w}")
        self._w[i] = w
        self._sqrt_w[i] = math.sqrt(w)

    def set_stuck(self, rotor: int, stuck: bool = True) -> None:
        """Freeze rotor ``rotor`` (1-based) at its current actual speed, or release it."""
        i = rotor_index(rotor)
        self._stuck[i] = bool(stuck)
        self._any_stuck = any(self._stuck)

    def restore(self, rotor: int) -> None:
        """Clear any fault on rotor ``rotor`` (1-based): not stuck, effectiveness 1."""
        i = rotor_index(rotor)
        self._stuck[i] = False
        self._any_stuck = any(self._stuck)
        self._w[i] = 1.0
        self._sqrt_w[i] = 1.0

    def apply_fault(self, fault: FaultEvent) -> None:
        """Apply a scenario's fault (an effectiveness, stuck, or restore) to its rotor."""
        if fault.kind == "effectiveness":
            self.set_effectiveness(fault.rotor, fault.effectiveness)
        elif fault.kind == "stuck":
            self.set_stuck(fault.rotor, True)
        elif fault.kind == "restore":
            self.restore(fault.rotor)
        else:  # the scenario loader only admits the kinds above
            raise ValueError(f"unknown fault type {fault.kind!r}")

    @property
    def effectiveness(self) -> tuple:
        """The effectiveness ``w_i`` of rotors 1..8."""
        return tuple(self._w)

    @property
    def stuck(self) -> tuple:
        """Whether each of rotors 1..8 is stuck."""
        return tuple(self._stuck)

    # ---------------------------------------------------------------- sensors

    def measured_rotor_speeds(self) -> list:
        """The 8 rotor speeds as the ESC telemetry reads them (SPEC §9).

        The actual speeds plus Gaussian noise of std ``plant.rotor_speed_noise_std``
        (a fresh draw per call), clipped at 0.  With zero std, the exact speeds.
        """
        if self._noise_std == 0.0:
            return list(self._omega)
        noise = self._noise_rng.normal(0.0, self._noise_std, N_ROTORS).tolist()
        return [max(0.0, o + n) for o, n in zip(self._omega, noise)]

    def draw_speed_noise(self, count: int) -> np.ndarray:
        """The noise of the next ``count`` calls of :meth:`measured_rotor_speeds`, drawn
        now, ``(count, 8)`` (the same numbers those calls would draw one by one; the
        batched plant draws ahead with it, and then must not call them)."""
        return self._noise_rng.normal(0.0, self._noise_std, (count, N_ROTORS))

    def acceleration_ned(self) -> tuple:
        """``d/dt [vx vy vz]`` (m/s^2, NED, gravity included) at the current state.

        Evaluated with the rotor speeds at the end of the last step; while the
        vehicle rests on the ground the ground's reaction cancels a net push into it.
        """
        ft = self._f_end[0]
        _, _, _, phi, theta, psi = self._state[:6]
        sf, cf = _sin(phi), _cos(phi)
        st, ct = _sin(theta), _cos(theta)
        ss, cs = _sin(psi), _cos(psi)
        ax = -ft * (cf * st * cs + sf * ss)
        ay = -ft * (cf * st * ss - sf * cs)
        az = self._g - ft * cf * ct
        if self._on_ground:
            return (0.0, 0.0, min(0.0, az))
        return (ax, ay, az)

    def specific_force_body(self) -> tuple:
        """What an accelerometer reads (m/s^2, FRD): ``R^T (a - [0, 0, g])``."""
        ax, ay, az = self.acceleration_ned()
        az -= self._g
        _, _, _, phi, theta, psi = self._state[:6]
        sf, cf = _sin(phi), _cos(phi)
        st, ct = _sin(theta), _cos(theta)
        ss, cs = _sin(psi), _cos(psi)
        # Columns of R (ZYX, body to NED) dotted with a - g e3.
        fx = ct * cs * ax + ct * ss * ay - st * az
        fy = (sf * st * cs - cf * ss) * ax + (sf * st * ss + cf * cs) * ay + sf * ct * az
        fz = (cf * st * cs + sf * ss) * ax + (cf * st * ss - sf * cs) * ay + cf * ct * az
        return (fx, fy, fz)

    def quaternion(self) -> tuple:
        """Attitude quaternion ``(w, x, y, z)`` of the ZYX Euler angles, body to NED."""
        _, _, _, phi, theta, psi = self._state[:6]
        return euler_to_quaternion(phi, theta, psi)

    # ------------------------------------------------------------- the model

    def wrench(self, rotor_speeds=None) -> tuple:
        """``tau = B_Om u``, ``u_i = Omega_i^2`` (eq. 5): thrust (N) and FRD torques (N m).

        ``rotor_speeds`` defaults to the actual speeds.
        """
        om = self._omega if rotor_speeds is None else [float(v) for v in rotor_speeds]
        u = [o * o for o in om]
        return tuple(sum(map(mul, row, u)) for row in self.rotor_map)

    def rotor_momentum_speed(self, rotor_speeds=None) -> float:
        """``Omega_r = sum_i s_i Omega_i`` (eq. 4), rad/s."""
        om = self._omega if rotor_speeds is None else [float(v) for v in rotor_speeds]
        return sum(map(mul, self.spin_signs, om))

    def derivative(self, state=None, rotor_speeds=None, gust=(0.0, 0.0, 0.0)) -> tuple:
        """``dX/dt`` of SPEC §4 (12 values) at ``state`` with ``rotor_speeds`` and ``gust``.

        A direct transcription of the equations, for analysis and checking; the
        integrator in :meth:`advance` evaluates the same expressions inline.
        """
        x = self._state if state is None else tuple(float(v) for v in state)
        _, _, _, phi, theta, psi, vx, vy, vz, p, q, r = x
        tau1, tau2, tau3, tau4 = self.wrench(rotor_speeds)
        om_r = self.rotor_momentum_speed(rotor_speeds)
        ixx, iyy, izz = self._inertia
        jr = float(self.vehicle.Jr)
        m, g = self._m, self._g
        sf, cf = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        ss, cs = math.sin(psi), math.cos(psi)
        # R [0 0 1]^T: third column of the ZYX rotation
        e3 = (cf * st * cs + sf * ss, cf * st * ss - sf * cs, cf * ct)
        return (
            vx, vy, vz,
            p + (q * sf + r * cf) * st / ct,
            q * cf - r * sf,
            (q * sf + r * cf) / ct,
            -tau1 / m * e3[0],
            -tau1 / m * e3[1],
            g - tau1 / m * e3[2],
            ((iyy - izz) * q * r - jr * q * om_r + tau2) / ixx + gust[0],
            ((izz - ixx) * p * r + jr * p * om_r + tau3) / iyy + gust[1],
            ((ixx - iyy) * p * q + tau4) / izz - self._k_r * r + gust[2],
        )

    def _forces(self, om) -> tuple:
        """Accelerations from rotor speeds ``om``: (tau1/m, tau2/Ixx, tau3/Iyy,
        tau4/Izz, Jr Omega_r/Ixx, Jr Omega_r/Iyy)."""
        u = [o * o for o in om]
        om_r = sum(map(mul, self._row_s, om))
        return (self._k_t * sum(u), sum(map(mul, self._row_p, u)),
                sum(map(mul, self._row_q, u)), sum(map(mul, self._row_r, u)),
                self._j_p * om_r, self._j_q * om_r)

    def step_plan(self, dt: float) -> tuple:
        """Substep count, step-size constants and motor-lag factors for step ``dt``:
        ``(n, h, h/2, h/6, h^2/6, substep offsets, lag factors or None)``."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"step must be finite and > 0, got {dt}")
        n = max(1, math.ceil(dt * self._rate_hz - 1e-9))
        h = dt / n
        if self._tau_m > 0.0:
            # exp(-s / tau_m) at s = 0, h/2, h, ..., n h: the RK4 stage times
            lag = [_exp(-(0.5 * h * k) / self._tau_m) for k in range(2 * n)]
            lag.append(_exp(-dt / self._tau_m))
        else:
            lag = None
        plan = (n, h, 0.5 * h, h / 6.0, h * h / 6.0, [j * h for j in range(n)], lag)
        self._plan_dt = dt
        self._plan = plan
        return plan

    # ------------------------------------------------------------ integration

    def step_physics(self, omega_cmd) -> None:
        """One physics step of ``1 / plant.rate_hz`` (a free-running simulator)."""
        self.advance(omega_cmd, 1.0 / self._rate_hz)

    def advance(self, omega_cmd, dt: float) -> None:
        """Fly ``dt`` seconds with the 8 rotor-speed commands held constant (SPEC §4).

        Commands (rad/s) are clipped to ``[omega_min, omega_max]``; rotor ``i``
        heads for ``sqrt(w_i)`` times its clipped command (eq. 13), through the
        exact solution of the first-order motor lag when ``tau_m > 0``.  The body
        is integrated with classical RK4 on ``ceil(dt * rate_hz)`` equal substeps;
        the gust is sampled at each substep's start and held over it; the ground
        contact is applied after each substep.  Non-finite commands raise
        ``ValueError``.
        """
        cmd = list(map(float, omega_cmd))
        if len(cmd) != N_ROTORS:
            raise ValueError(f"expected {N_ROTORS} rotor commands, got {len(cmd)}")
        total = sum(cmd)
        if total - total != 0.0:
            for i, c in enumerate(cmd):
                if not math.isfinite(c):
                    raise ValueError(f"rotor {i + 1} command is not finite: {c}")
        plan = self._plan if dt == self._plan_dt else self.step_plan(dt)
        n, h, hh, h6, h2_6, offsets, lag = plan

        # ---- motor model: targets sqrt(w_i) * clip(cmd_i); stuck rotors hold
        lo, hi = self._omega_min, self._omega_max
        target = [sw * (hi if c > hi else (lo if c < lo else c))
                  for sw, c in zip(self._sqrt_w, cmd)]
        omega = self._omega
        before = (omega, self._f_end)          # restored if the step fails
        if self._any_stuck:
            for i, s in enumerate(self._stuck):
                if s:
                    target[i] = omega[i]
        if lag is None or omega == target:
            forces = self._forces(target)
            stage = [forces] * (2 * n + 1)
            self._omega = target
        else:
            # Omega_i(s) = T_i + D_i E(s), E(s) = exp(-s / tau_m), so every row of
            # B_Om u is A + B E + C E^2 and Omega_r is A_s + B_s E.
            diff = [o - t for o, t in zip(omega, target)]
            uu = [t * t for t in target]
            ud = [2.0 * t * e for t, e in zip(target, diff)]
            dd = [e * e for e in diff]
            kt = self._k_t
            rp, rq, rr, rs = self._row_p, self._row_q, self._row_r, self._row_s
            at, bt, ct_ = kt * sum(uu), kt * sum(ud), kt * sum(dd)
            ap, bp, cp = sum(map(mul, rp, uu)), sum(map(mul, rp, ud)), sum(map(mul, rp, dd))
            aq, bq, cq = sum(map(mul, rq, uu)), sum(map(mul, rq, ud)), sum(map(mul, rq, dd))
            ar, br, cr = sum(map(mul, rr, uu)), sum(map(mul, rr, ud)), sum(map(mul, rr, dd))
            as_, bs = sum(map(mul, rs, target)), sum(map(mul, rs, diff))
            jp, jq = self._j_p, self._j_q
            stage = []
            for e in lag:
                om_r = as_ + bs * e
                stage.append((at + e * (bt + e * ct_), ap + e * (bp + e * cp),
                              aq + e * (bq + e * cq), ar + e * (br + e * cr),
                              jp * om_r, jq * om_r))
            e = lag[-1]
            self._omega = [t + d_ * e for t, d_ in zip(target, diff)]
        self._f_end = stage[-1]

        # ---- body: classical RK4, unrolled (SPEC §4)
        consts = self._body_consts
        ground = self._ground
        on_ground = self._on_ground
        gust_on = self._gust_on
        gust = self.gusts.sample
        wp = wq = wr = 0.0
        t0 = self.t
        x, y, z, phi, th, psi, vx, vy, vz, p, q, r = self._state
        impact = None
        if _cos(th) < TUMBLING_COS_THETA:
            state, on_ground, impact = advance_tumbling(
                self._state, stage, plan, t0, consts,
                gust if gust_on else None, ground, on_ground)
            self._commit(state, on_ground, impact, t0 + dt, before)
            return
        k = 0
        for j in range(n):
            if gust_on:
                wp, wq, wr = gust(t0 + offsets[j])
            (x, y, z, phi, th, psi, vx, vy, vz, p, q, r) = rk4_substep(
                x, y, z, phi, th, psi, vx, vy, vz, p, q, r, stage[k], stage[k + 1],
                stage[k + 2], wp, wq, wr, h, hh, h6, h2_6, consts)
            k += 2
            # Flat ground at z = 0: on or into it (not climbing away), rest level.
            if ground:
                if z >= 0.0 and vz >= 0.0:
                    if not on_ground:
                        impact = (math.sqrt(vx * vx + vy * vy + vz * vz), t0 + offsets[j] + h)
                    z = vx = vy = vz = phi = th = p = q = r = 0.0
                    on_ground = True
                else:
                    on_ground = False

        self._commit((x, y, z, phi, th, psi, vx, vy, vz, p, q, r), on_ground, impact, t0 + dt,
                     before)

    def _commit(self, state: tuple, on_ground: bool, impact, t: float, before: tuple) -> None:
        """Take the state at the end of a step, after checking that it is finite."""
        total = sum(state)
        if total - total != 0.0:
            self._omega, self._f_end = before
            raise FloatingPointError(
                f"plant state stopped being finite at t={t:.4f} s: {state} (a plant bug)")
        self._state = state
        self._on_ground = on_ground
        if impact is not None:
            self.last_impact_speed, self.last_impact_t = impact
        self.t = t
