"""The octorotor plant of many flights at once: :class:`~sim_bridge.plant.OctorotorPlant`
vectorised over a flight axis.

Each flight has its own vehicle (a campaign's model error), seed, gusts, rotor-speed
noise, faults and state; the batch shares the time, the step and the plant's options
(rate, ground).  Every quantity that is one number per flight in the scalar plant is an
array over the flights here: the state is ``(12, N)``, the rotor speeds ``(8, N)``.

One source for the physics: the body is integrated by
:func:`sim_bridge.plant.rk4_substep`, the very expressions the scalar plant runs, here
on numpy arrays; the motor model and the ground contact repeat the scalar plant's
arithmetic in the same order on arrays, and the sine and cosine are
:mod:`octo_common.batch_trig`'s (numpy's SIMD tangent; an ulp or two from the C library's
that the scalar plant calls, the same bits near zero).  The random inputs come from each
flight's own streams, drawn as the scalar plant draws them (each flight's
:class:`~sim_bridge.gusts.GustGenerator` chunks; its rotor-speed noise generator, drawn
ahead in blocks, which gives the same numbers as one draw per measurement).  So a
flight of a batch is the flight the scalar plant flies (``tests/test_batch_plant.py``
compares them step by step).  A flight tilted past the scalar plant's tumbling limit is
integrated alone by :func:`sim_bridge.tumbling.advance_tumbling`, as there.

Owns: the true states, rotor speeds and faults of a batch of flights.
Must not: read a clock, a socket or a controller's state; hold more than one batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from octo_common.batch_arith import sum_rows
from octo_common.batch_trig import PairedTrig
from octo_common.params import PlantParams
from octo_common.scenario import FaultEvent
from octo_common.vehicle import VehicleParams
from sim_bridge.gusts import CHUNK_SIZE
from sim_bridge.plant import N_ROTORS, OctorotorPlant, rk4_substep, rotor_index
from sim_bridge.tumbling import TUMBLING_COS_THETA, advance_tumbling

#: Rotor-speed measurements drawn ahead per flight (one block of noise per flight).
NOISE_BLOCK = 1024


class BatchedPlant:
    """``N`` octorotor plants flown in step.

    ``vehicles`` and ``plants`` give each flight's vehicle and plant options (or one for
    all), ``seeds`` each flight's seed, ``initial_positions`` each flight's start.  The
    plant options must agree on the rate and the ground; gusts, noise and the vehicle
    may differ.  A scalar plant per flight is built once, for its public faces: its
    :class:`~sim_bridge.plant.PlantConstants`, its step plan, its gust chunks and noise
    draws (:meth:`~sim_bridge.plant.OctorotorPlant.draw_speed_noise`), and the tumbling
    path; the batch does not step it."""

    def __init__(self, vehicles: Sequence[VehicleParams] | VehicleParams,
                 plants: Sequence[PlantParams] | PlantParams, seeds: Sequence[int],
                 initial_positions: Sequence | None = None):
        n = len(seeds)
        if n == 0:
            raise ValueError("a batch needs at least one flight")
        vehicles = [vehicles] * n if isinstance(vehicles, VehicleParams) else list(vehicles)
        plants = [plants] * n if isinstance(plants, PlantParams) else list(plants)
        positions = ([(0.0, 0.0, 0.0)] * n if initial_positions is None
                     else list(initial_positions))
        if not len(vehicles) == len(plants) == len(positions) == n:
            raise ValueError("one vehicle, plant and initial position per flight")
        if len({(float(p.rate_hz), bool(p.ground)) for p in plants}) != 1:
            raise ValueError("the flights of a batch share the plant rate and the ground")
        self.n = n
        self.flights = [OctorotorPlant(v, p, seed=s, initial_position=pos)
                        for v, p, s, pos in zip(vehicles, plants, seeds, positions)]
        f = self.flights
        c = [pl.constants for pl in f]

        def per_flight(name):
            return np.array([getattr(k, name) for k in c], dtype=float)

        def rows(name):                       # (8, N)
            return np.array([getattr(k, name) for k in c], dtype=float).T.copy()

        self._rate_hz = c[0].rate_hz
        self._ground = c[0].ground
        self._g = per_flight("g")
        self._k_t = per_flight("k_t")
        self._row_p, self._row_q, self._row_r = rows("row_p"), rows("row_q"), rows("row_r")
        self._row_s = rows("row_s")
        self._j_p, self._j_q = per_flight("j_p"), per_flight("j_q")
        self._consts = (self._g, per_flight("c_p"), per_flight("c_q"), per_flight("c_r"),
                        per_flight("k_r"))
        self._omega_min, self._omega_max = per_flight("omega_min"), per_flight("omega_max")
        self._tau_m = per_flight("tau_m")
        self._any_lag = bool(np.any(self._tau_m > 0.0))
        self._noise_std = per_flight("noise_std")
        self._noisy = bool(np.any(self._noise_std > 0.0))
        self._noise: np.ndarray | None = None          # (NOISE_BLOCK, 8, N)
        self._noise_next = NOISE_BLOCK
        self._gust_on = np.array([k.gust_on for k in c])
        self._any_gust = bool(self._gust_on.any())
        self._gust_chunk_index = -1
        self._gust_chunk: np.ndarray | None = None     # (CHUNK_SIZE, 3, N)
        self._gust_ts = f[0].gusts.sample_time_s
        if len({pl.gusts.sample_time_s for pl in f}) != 1:
            raise ValueError("the flights of a batch share the gust sample time")

        self.t = 0.0
        self.X = np.array([pl.state for pl in f], dtype=float).T.copy()     # (12, N)
        self.omega = np.array([pl.omega for pl in f], dtype=float).T.copy()  # (8, N)
        self.w = np.ones((N_ROTORS, n))
        self._sqrt_w = np.ones((N_ROTORS, n))
        self.stuck = np.zeros((N_ROTORS, n), dtype=bool)
        self.on_ground = np.array([pl.on_ground for pl in f])
        self.last_impact_speed = np.full(n, np.nan)
        self.last_impact_t = np.full(n, np.nan)
        self._plan_dt = None

    # ----------------------------------------------------------------- faults

    def apply_fault(self, flight: int, fault: FaultEvent) -> None:
        """Apply a scenario's fault to flight ``flight``'s rotor (as the scalar plant)."""
        i = rotor_index(fault.rotor)
        if fault.kind == "effectiveness":
            w = float(fault.effectiveness)
            if not (math.isfinite(w) and 0.0 <= w <= 1.0):
                raise ValueError(f"effectiveness must be in [0, 1], got {w}")
            self.w[i, flight] = w
            self._sqrt_w[i, flight] = math.sqrt(w)
        elif fault.kind == "stuck":
            self.stuck[i, flight] = True
        elif fault.kind == "restore":
            self.stuck[i, flight] = False
            self.w[i, flight] = 1.0
            self._sqrt_w[i, flight] = 1.0
        else:
            raise ValueError(f"unknown fault type {fault.kind!r}")

    # ---------------------------------------------------------------- sensors

    def measured_rotor_speeds(self) -> np.ndarray:
        """``(8, N)``: each flight's rotor speeds plus its noise draw, clipped at 0 (the
        scalar plant's :meth:`~sim_bridge.plant.OctorotorPlant.measured_rotor_speeds`,
        one draw per call and flight)."""
        if not self._noisy:
            return self.omega.copy()
        if self._noise_next == NOISE_BLOCK:
            block = np.zeros((NOISE_BLOCK, N_ROTORS, self.n))
            for j, pl in enumerate(self.flights):
                if pl.constants.noise_std > 0.0:
                    block[:, :, j] = pl.draw_speed_noise(NOISE_BLOCK)
            self._noise = block
            self._noise_next = 0
        noise = self._noise[self._noise_next]
        self._noise_next += 1
        return np.maximum(0.0, self.omega + noise)

    # ------------------------------------------------------------ integration

    def _make_plan(self, dt: float) -> tuple:
        """The scalar plant's plan (substeps, step sizes) and the motor-lag factors of
        every flight at the RK4 stage times, ``(2 n + 1, N)`` (0 without a lag)."""
        plan = self.flights[0].step_plan(dt)
        n, h = plan[0], plan[1]
        s = np.array([0.5 * h * k for k in range(2 * n)] + [dt])[:, None]
        tau = self._tau_m[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            lag = np.where(tau > 0.0, np.exp(-s / np.where(tau > 0.0, tau, 1.0)), 0.0)
        self._plan_dt, self._plan, self._lag = dt, plan, lag
        return plan

    def _gust(self, t: float) -> tuple:
        """``(3, N)`` gusts held at ``t`` (each flight's sequence)."""
        k = math.floor(t / self._gust_ts + 1e-9)
        chunk_index, j = divmod(k, CHUNK_SIZE)
        if chunk_index != self._gust_chunk_index:
            self._gust_chunk = np.stack([pl.gusts.chunk(chunk_index) for pl in self.flights],
                                        axis=-1)
            self._gust_chunk_index = chunk_index
        g = self._gust_chunk[j]
        return g[0], g[1], g[2]

    def advance(self, omega_cmd: np.ndarray, dt: float) -> None:
        """Fly ``dt`` seconds with each flight's 8 commands (``(8, N)``, rad/s) held
        (:meth:`sim_bridge.plant.OctorotorPlant.advance`, flight by flight)."""
        cmd = np.asarray(omega_cmd, dtype=float)
        if cmd.shape != (N_ROTORS, self.n):
            raise ValueError(f"expected commands of shape {(N_ROTORS, self.n)}, got {cmd.shape}")
        if not np.all(np.isfinite(cmd)):
            j = int(np.nonzero(~np.all(np.isfinite(cmd), axis=0))[0][0])
            raise ValueError(f"flight {j}: a rotor command is not finite: {cmd[:, j]}")
        plan = self._plan if dt == self._plan_dt else self._make_plan(dt)
        n, h, hh, h6, h2_6, offsets, _ = plan
        lag = self._lag

        # ---- motor model (the scalar plant's, on arrays)
        lo, hi = self._omega_min, self._omega_max
        target = self._sqrt_w * np.where(cmd > hi, hi, np.where(cmd < lo, lo, cmd))
        omega = self.omega
        target = np.where(self.stuck, omega, target)
        uu = target * target
        kt = self._k_t
        rp, rq, rr, rs = self._row_p, self._row_q, self._row_r, self._row_s
        at, ap, aq, ar = kt * sum_rows(uu), sum_rows(rp * uu), sum_rows(rq * uu), \
            sum_rows(rr * uu)
        as_ = sum_rows(rs * target)
        if self._any_lag:
            diff = omega - target
            ud = 2.0 * target * diff
            dd = diff * diff
            bt, ct_ = kt * sum_rows(ud), kt * sum_rows(dd)
            bp, cp = sum_rows(rp * ud), sum_rows(rp * dd)
            bq, cq = sum_rows(rq * ud), sum_rows(rq * dd)
            br, cr = sum_rows(rr * ud), sum_rows(rr * dd)
            bs = sum_rows(rs * diff)
            stage = []
            for e in lag:
                om_r = as_ + bs * e
                stage.append((at + e * (bt + e * ct_), ap + e * (bp + e * cp),
                              aq + e * (bq + e * cq), ar + e * (br + e * cr),
                              self._j_p * om_r, self._j_q * om_r))
            omega_after = target + diff * lag[-1]
        else:
            # no motor lag in any flight: every stage's factor is 0, and the terms it
            # multiplies (finite) add nothing, so each stage is the commanded forces
            stage = [(at, ap, aq, ar, self._j_p * as_, self._j_q * as_)] * len(lag)
            omega_after = target

        # ---- body: the scalar plant's RK4 substep on arrays
        t0 = self.t
        X = self.X
        tumbling = np.nonzero(np.cos(X[4]) < TUMBLING_COS_THETA)[0]
        # a copy: the substep adds in place (``x += ...`` on arrays), and X must stay
        # this step's start (the tumbling flights start from it; a failed step keeps it)
        x, y, z, phi, th, psi, vx, vy, vz, p, q, r = X.copy()
        on_ground = self.on_ground.copy()
        impact_speed = np.full(self.n, np.nan)
        impact_t = np.full(self.n, np.nan)
        zero = np.zeros(self.n)
        wp = wq = wr = zero
        k = 0
        trig = PairedTrig()
        with np.errstate(all="ignore"):
            for j in range(n):
                if self._any_gust:
                    wp, wq, wr = self._gust(t0 + offsets[j])
                (x, y, z, phi, th, psi, vx, vy, vz, p, q, r) = rk4_substep(
                    x, y, z, phi, th, psi, vx, vy, vz, p, q, r, stage[k], stage[k + 1],
                    stage[k + 2], wp, wq, wr, h, hh, h6, h2_6, self._consts, trig.sin,
                    trig.cos)
                k += 2
                if self._ground:
                    rest = (z >= 0.0) & (vz >= 0.0)
                    new = rest & ~on_ground
                    if new.any():
                        speed = np.sqrt(vx * vx + vy * vy + vz * vz)
                        impact_speed = np.where(new, speed, impact_speed)
                        impact_t = np.where(new, t0 + offsets[j] + h, impact_t)
                    if rest.any():
                        z, vx, vy, vz, phi, th, p, q, r = (
                            np.where(rest, 0.0, v) for v in (z, vx, vy, vz, phi, th, p, q, r))
                    on_ground = rest
        new_X = np.array([x, y, z, phi, th, psi, vx, vy, vz, p, q, r])
        for i in tumbling:                 # rare: a lost vehicle tumbling
            pl = self.flights[i]
            flight_stage = [tuple(float(v[i]) for v in s) for s in stage]
            gust = pl.gusts.sample if pl.constants.gust_on else None
            consts = tuple(float(c[i]) for c in self._consts)
            state, og, impact = advance_tumbling(tuple(X[:, i].tolist()), flight_stage, plan,
                                                 t0, consts, gust, self._ground,
                                                 bool(self.on_ground[i]))
            new_X[:, i] = state
            on_ground[i] = og
            impact_speed[i], impact_t[i] = impact if impact is not None else (np.nan, np.nan)
        if not math.isfinite(float(new_X.sum())):      # rare: find the flight
            i = int(np.nonzero(~np.all(np.isfinite(new_X), axis=0))[0][0])
            raise FloatingPointError(f"flight {i}: plant state stopped being finite at "
                                     f"t={t0 + dt:.4f} s: {new_X[:, i]} (a plant bug)")
        self.X = new_X
        self.omega = omega_after
        self.on_ground = on_ground
        hit = ~np.isnan(impact_speed)
        if hit.any():
            self.last_impact_speed = np.where(hit, impact_speed, self.last_impact_speed)
            self.last_impact_t = np.where(hit, impact_t, self.last_impact_t)
        self.t = t0 + dt
