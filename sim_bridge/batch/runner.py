"""Many in-process flights at once: :func:`sim_bridge.offline.fly`, flight for flight,
on the batched plant and core.

The flights of a batch share the controller (its parameters and design), the plant's
rate and ground, the manoeuvre (the reference schedule) and the duration; each has its
own faults, seed, gusts, noise and model error (its own :class:`~octo_common.params.
Params` for the plant).  A period is :meth:`sim_bridge.offline.FlightRun.run`'s, in the
same order: the faults due, the loss on the ground, the core (batched; a flight that
gives yaw up goes on in its scalar core), the log row, the loss check, the plant.  A
lost flight is terminated as there (motors off; without a ground it ends at the loss,
with one when it is on the ground) and its loss is judged by the scalar criterion
(:func:`octo_common.loss.loss_of_vehicle`) on the flights a vectorised test flags.
Each flight comes back as the :class:`~octo_common.metrics.Flight` that ``fly`` returns,
log included, so :func:`octo_common.metrics.flight_metrics` gives its metrics
(``tests/test_batch_runner.py`` compares the two runners flight by flight).

Flights on an estimator (``estimator: ekf``) are not flown here yet: the caller flies
them with ``fly``.

Owns: the in-process loop of a batch of flights.
Must not: import anything of the flight controller but its pure core; plan, store or
report campaigns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from autopilot.control.batch_core import BatchedFlightCore
from autopilot.control.sliding_surface import ControllerDesign
from octo_common.batch_trig import sincos
from octo_common.flight_log import AUTHORITY_CODES, COLUMNS, MODE_CODES
from octo_common.loss import loss_of_vehicle
from octo_common.metrics import Flight
from octo_common.params import Params, estimator_source
from octo_common.scenario import Scenario

from .metrics import MetricsSink
from .plant import BatchedPlant

_NONE = AUTHORITY_CODES["none"]
_YAW_FREE = MODE_CODES["yaw_free"]


def batchable(params: Params) -> str | None:
    """Why flights with ``params`` cannot be flown in a batch (None: they can)."""
    source = estimator_source(params)
    if source != "truth":
        return f"estimator {source!r} (the batch flies on the truth)"
    if params.controller.allocation.method != "pseudo_inverse":
        return f"allocation {params.controller.allocation.method!r} (the batch flies eq. 42)"
    return None


@dataclass(frozen=True)
class PeriodRows:
    """One period's log rows of every flight, by their :data:`~octo_common.flight_log.
    COLUMNS` (flights are columns; ``ref`` is the position demand all share)."""
    t: float
    X: np.ndarray            # (12, N)
    omega: np.ndarray        # (8, N)
    w_est: np.ndarray        # (8, N)
    ref: tuple               # (x_ref, y_ref, z_ref)
    att: np.ndarray          # (3, N)
    nu: np.ndarray           # (4, N)
    cmd: np.ndarray          # (8, N)
    w_true: np.ndarray       # (8, N)
    saturated: np.ndarray    # (N,) 0/1
    authority: np.ndarray    # (N,) AUTHORITY_CODES
    mode: np.ndarray         # (N,) MODE_CODES
    spin: np.ndarray         # (N,)


@dataclass
class Outcome:
    """How a flight of a batch ended: its loss, impact speed, final state and rows."""
    loss: object
    impact_speed: float | None
    final_state: tuple
    steps: int


class LogSink:
    """Keeps every row of every flight (the logs :func:`fly_batch` returns)."""

    def __init__(self, steps: int, n: int):
        self._log = np.empty((steps, len(COLUMNS), n))
        self._cols = np.arange(n)

    def period(self, k_rows: np.ndarray, p: PeriodRows, live: np.ndarray) -> None:
        n = live.size
        row = np.vstack((np.full(n, p.t), p.X, p.omega, p.w_est,
                         np.broadcast_to(np.asarray(p.ref)[:, None], (3, n)), p.att, p.nu,
                         p.cmd, p.w_true, p.saturated, p.authority, p.mode, p.spin))
        self._log[k_rows[live], :, self._cols[live]] = row[:, live].T

    def log(self, j: int, rows: int) -> dict:
        data = self._log[:rows, :, j]
        return {c: data[:, i].copy() for i, c in enumerate(COLUMNS)}


def fly_batch(scenarios: Sequence[Scenario], params: Sequence[Params],
              seeds: Sequence[int] | None = None, design: ControllerDesign | None = None,
              duration_s: float | None = None, *, fdi_mode: str = "estimate") -> list[Flight]:
    """Fly ``scenarios`` (each with its ``params``; ``seeds`` default to the scenarios')
    at once and return each one's :class:`Flight`, as :func:`sim_bridge.offline.fly`
    would."""
    seeds = [s.seed for s in scenarios] if seeds is None else list(seeds)
    sink: list = []

    def make_sink(steps, n):
        sink.append(LogSink(steps, n))
        return sink[0]
    outcomes = fly_outcomes(scenarios, params, seeds, design, duration_s, fdi_mode=fdi_mode,
                            make_sink=make_sink)
    return [Flight(s, seed, sink[0].log(j, o.steps), o.final_state, o.steps, None, o.loss,
                   o.impact_speed)
            for j, (s, seed, o) in enumerate(zip(scenarios, seeds, outcomes))]


def fly_batch_metrics(scenarios: Sequence[Scenario], params: Sequence[Params],
                      twins: Sequence[int | None], seeds: Sequence[int] | None = None,
                      design: ControllerDesign | None = None, duration_s: float | None = None,
                      *, fdi_mode: str = "estimate") -> list[dict]:
    """Fly ``scenarios`` at once and return each one's metrics JSON (the one of
    :func:`octo_common.metrics.flight_metrics`), streamed without keeping logs;
    ``twins[j]`` is the index of flight ``j``'s fault-free twin in the batch (None:
    none)."""
    seeds = [s.seed for s in scenarios] if seeds is None else list(seeds)
    first = params[0]
    sink = MetricsSink(len(scenarios), [s.faults for s in scenarios], twins,
                       ground=first.plant.ground,
                       degraded_below=first.controller.fdi.degraded_below)
    outcomes = fly_outcomes(scenarios, params, seeds, design, duration_s, fdi_mode=fdi_mode,
                            make_sink=lambda steps, n: sink)
    return [sink.metrics(j, o, p, s, seed, outcomes[t] if t is not None else None)
            for j, (s, p, seed, o, t) in enumerate(zip(scenarios, params, seeds, outcomes,
                                                       twins))]


def fly_outcomes(scenarios: Sequence[Scenario], params: Sequence[Params],
                 seeds: Sequence[int], design: ControllerDesign | None,
                 duration_s: float | None, *, fdi_mode: str, make_sink) -> list[Outcome]:
    """The batch's loop: each period's rows go to the sink ``make_sink(steps, n)`` gives
    (``sink.period(rows_so_far, PeriodRows, live)``)."""
    n = len(scenarios)
    if n == 0 or len(params) != n:
        raise ValueError("one Params per scenario, at least one scenario")
    first = params[0]
    # what batchable judges (the profile's estimator, the allocation), once per distinct
    # profile and controller: flights of a campaign have their own Params each
    judged: set = set()
    for p in params:
        if p.controller != first.controller or p.vehicle != first.vehicle:
            raise ValueError("the flights of a batch share the controller and its vehicle")
        key = (id(p.profile), str(p.source))
        if key not in judged:
            why = batchable(p)
            if why is not None:
                raise ValueError(f"cannot fly in a batch: {why}")
            judged.add(key)
    if any(s.setpoints != scenarios[0].setpoints
           or s.initial_position != scenarios[0].initial_position for s in scenarios):
        raise ValueError("the flights of a batch share the manoeuvre")
    period = first.controller.period_s
    duration = scenarios[0].duration_s if duration_s is None else duration_s
    if duration_s is None and len({s.duration_s for s in scenarios}) != 1:
        raise ValueError("the flights of a batch share the duration")
    steps = int(round(duration / period))
    limits = first.controller.limits
    ground = first.plant.ground

    plant = BatchedPlant([p.plant_vehicle for p in params], [p.plant for p in params], seeds,
                         [s.initial_position for s in scenarios])
    core = BatchedFlightCore(first.vehicle, first.controller, n, design)
    core.fdi_mode = fdi_mode
    core.engage(plant.X, previous_command=plant.omega)
    reference = scenarios[0].reference
    pending = [sorted(s.faults, key=lambda f: f.t) for s in scenarios]
    next_fault = np.array([f[0].t if f else math.inf for f in pending])

    sink = make_sink(steps, n)
    rows = np.zeros(n, dtype=np.int64)              # rows logged per flight
    lost = np.zeros(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    losses: list = [None] * n
    impact = [None] * n
    final = [None] * n
    handed: dict = {}                               # flight -> its scalar core
    last_w = np.ones((8, n))
    last_mode = np.zeros(n)
    cos_tilt_limit = math.cos(math.radians(limits.lost_tilt_deg))
    motors_off = np.zeros(8)

    for k in range(steps):
        t = k * period
        for j in np.nonzero(next_fault <= t + 1e-9)[0]:
            queue = pending[j]
            while queue and queue[0].t <= t + 1e-9:
                plant.apply_fault(j, queue.pop(0))
            next_fault[j] = queue[0].t if queue else math.inf
        X = plant.X
        landed = lost & plant.on_ground & ~done
        for j in np.nonzero(landed)[0]:
            impact[j] = float(plant.last_impact_speed[j])
            final[j] = tuple(X[:, j].tolist())
            done[j] = True
        if done.all():
            break
        ref = reference.at(t)
        meas = plant.measured_rotor_speeds()
        out = core.step(X, meas, ref, period)
        cmd, att, nu, w_est = out.omega_cmd, out.attitude_demand, out.nu, out.w_est
        sat, authority, mode = out.saturated.astype(float), out.authority.astype(float), \
            np.zeros(n)
        if lost.any() or out.yaw_free.any():        # rows to edit: the core's own copies
            cmd, att, nu, w_est = cmd.copy(), att.copy(), nu.copy(), w_est.copy()
        for j in np.nonzero(out.yaw_free & ~lost)[0]:
            state_j, meas_j = tuple(X[:, j].tolist()), tuple(meas[:, j].tolist())
            if j not in handed:
                handed[j] = core.scalar_core(j)
                o = handed[j].fly_period(state_j, meas_j, ref, period,
                                         tuple(out.w_est[:, j].tolist()), core.handed_over[j])
            else:
                o = handed[j].step(state_j, meas_j, ref, period)
            cmd[:, j], att[:, j], nu[:, j], w_est[:, j] = (o.omega_cmd, o.attitude_demand,
                                                           o.nu, o.w_est)
            sat[j], authority[j] = float(o.saturated), AUTHORITY_CODES[o.authority]
            mode[j] = MODE_CODES[o.mode]
        spin = X[11]                                # the plant's next state is a new array
        if lost.any():                              # flight termination: motors off
            cmd[:, lost] = motors_off[:, None]
            att[:, lost], nu[:, lost], sat[lost] = 0.0, 0.0, 0.0
            authority[lost], w_est[:, lost], mode[lost] = _NONE, last_w[:, lost], \
                last_mode[lost]
        if lost.any():
            flying = ~lost
            last_w[:, flying], last_mode[flying] = w_est[:, flying], mode[flying]
        else:
            last_w[:], last_mode[:] = w_est, mode
        live = ~done
        sink.period(rows, PeriodRows(t, X, plant.omega, w_est, (ref.x, ref.y, ref.z), att, nu,
                                     cmd, plant.w, sat, authority, mode, spin), live)
        rows += live
        # the loss, judged on this period's state by the scalar criterion where a
        # vectorised test flags it (tilt within 1e-9 of the limit's cosine, altitude
        # error within 1e-9 m of its limit, or not finite)
        with np.errstate(invalid="ignore"):
            flagged = live & ~lost & ~(
                (sincos(X[3])[1] * sincos(X[4])[1] > cos_tilt_limit + 1e-9)
                & (np.abs(X[2] - ref.z) < limits.lost_altitude_error_m - 1e-9))
        for j in np.nonzero(flagged)[0]:
            loss = loss_of_vehicle(t, tuple(X[:, j].tolist()), ref.z, limits)
            if loss is not None:
                losses[j], lost[j] = loss, True
                if not ground:
                    final[j] = tuple(X[:, j].tolist())
                    done[j] = True                  # no ground: the flight ends at the loss
        if done.all():
            break
        plant.advance(cmd, period)      # a flight lost this period: its last command

    return [Outcome(losses[j], impact[j],
                    final[j] if final[j] is not None else tuple(plant.X[:, j].tolist()),
                    int(rows[j])) for j in range(n)]
