"""``octo-sim offline``'s metrics of a batch of flights, taken period by period instead of
from kept logs: :func:`octo_common.metrics.flight_metrics` for flights whose 95 s logs
(about 18 MB each) a batch of thousands could not keep.

Each metric is the one of :mod:`octo_common.metrics` reduced as the rows come: running
maxima (rotor speeds, the deviation from the twin flown in the same batch), counts
(saturated periods, authority levels, false-alarm periods and their episodes), a sum of
squares (the tracking error) and the first period that meets a test (each fault's
detection).  The criteria and thresholds are that module's own (``DETECTION_TOLERANCE``,
the ground rule of :func:`~octo_common.metrics.saturated_time`, the wrapped angle
differences of :func:`~octo_common.flight_log.deviation_series`);
``tests/test_batch_runner.py`` checks that the two give the same metrics.

Owns: the streamed metrics of a batch.
Must not: fly anything or keep a flight's rows.
"""

from __future__ import annotations

import math

import numpy as np

from octo_common.flight_log import AUTHORITY_CODES, wrap_pi
from octo_common.metrics import DETECTION_TOLERANCE


class MetricsSink:
    """Streams the rows of a batch into each flight's metrics.  ``faults`` are each
    flight's fault events, ``twins`` the index in the batch of each flight's fault-free
    twin (None: none)."""

    def __init__(self, n: int, faults, twins, *, ground: bool, degraded_below: float):
        self.n = n
        self.twins = np.array([-1 if t is None else t for t in twins])
        self.ground, self.degraded_below = ground, degraded_below
        self.t = [None, None]                       # the first two periods' times
        self.max_omega = np.full(n, -np.inf)
        self.saturated = np.zeros(n, dtype=np.int64)
        self.authority = np.zeros((len(AUTHORITY_CODES), n), dtype=np.int64)
        self.track_sq = np.zeros(n)
        self.max_dpos = np.full(n, np.nan)
        self.max_datt = np.full(n, np.nan)
        self.alarm_rows = np.zeros(n, dtype=np.int64)
        self.episodes = np.zeros(n, dtype=np.int64)
        self.lowest = np.ones(n)
        self._prev_alarm = np.zeros((8, n), dtype=bool)
        # every fault with a known effectiveness: flight, rotor column, time, value
        self.faults = [list(f) for f in faults]
        known = [(j, f.rotor - 1, f.t, f.true_effectiveness)
                 for j, fs in enumerate(self.faults) for f in fs
                 if f.true_effectiveness is not None]
        self._f_flight = np.array([k[0] for k in known], dtype=np.intp)
        self._f_rotor = np.array([k[1] for k in known], dtype=np.intp)
        self._f_t = np.array([k[2] for k in known], dtype=float)
        self._f_true = np.array([k[3] for k in known], dtype=float)
        self._f_latency = np.full(len(known), np.nan)
        self._f_open = np.ones(len(known), dtype=bool)     # not detected yet
        self._cols = np.arange(n)
        has = self.twins >= 0
        self._any_twin = bool(has.any())
        self._twin_j, self._twin_k = np.nonzero(has)[0], self.twins[has]

    def period(self, rows: np.ndarray, p, live: np.ndarray) -> None:
        """Take one period's rows (a :class:`~sim_bridge.batch.runner.PeriodRows`) of the
        flights ``live``."""
        t = p.t
        if self.t[1] is None:
            self.t[0 if self.t[0] is None else 1] = t
        X, w_est, w_true = p.X, p.w_est, p.w_true
        if live.all():                       # the usual period: no copies of the rows
            idx = slice(None)
            cols = self._cols
        else:
            idx = cols = np.nonzero(live)[0]
            X, w_est, w_true = X[:, idx], w_est[:, idx], w_true[:, idx]
        self.max_omega[idx] = np.maximum(self.max_omega[idx], p.omega[:, idx].max(axis=0))
        sat = p.saturated[idx] > 0.5
        if self.ground:
            sat &= ~((X[2] >= -1e-6) & (np.abs(X[8]) < 1e-6))
        self.saturated[idx] += sat
        self.authority[p.authority[idx].astype(np.intp), cols] += 1
        x_ref, y_ref, z_ref = p.ref
        self.track_sq[idx] += (X[0] - x_ref) ** 2 + (X[1] - y_ref) ** 2 + (X[2] - z_ref) ** 2
        # the deviation from the twin, while the twin flies (deviation_series)
        if self._any_twin:
            j, k = self._twin_j, self._twin_k
            if not live.all():
                ok = live[j] & live[k]
                j, k = j[ok], k[ok]
            P = p.X
            dpos = np.sqrt(sum((P[c, j] - P[c, k]) ** 2 for c in range(3)))
            datt = np.degrees(np.max(np.abs([wrap_pi(P[c, j] - P[c, k]) for c in range(3, 6)]),
                                     axis=0))
            self.max_dpos[j] = np.fmax(self.max_dpos[j], dpos)
            self.max_datt[j] = np.fmax(self.max_datt[j], datt)
        # false alarms (fdi_false_alarms): healthy rotors whose estimate fell
        healthy = w_true >= 1.0
        self.lowest[idx] = np.minimum(self.lowest[idx],
                                      np.where(healthy, w_est, np.inf).min(axis=0))
        alarm = healthy & (w_est < self.degraded_below)
        prev = self._prev_alarm[:, idx]
        self.alarm_rows[idx] += alarm.sum(axis=0)
        self.episodes[idx] += (alarm & ~prev).sum(axis=0)
        self._prev_alarm[:, idx] = alarm
        # the first period at or after each fault whose estimate is near the truth
        if self._f_open.any():
            open_ = self._f_open & live[self._f_flight] & (t >= self._f_t - 1e-9)
            if open_.any():
                f = np.nonzero(open_)[0]
                est = p.w_est[self._f_rotor[f], self._f_flight[f]]
                hit = np.abs(est - self._f_true[f]) <= DETECTION_TOLERANCE
                self._f_latency[f[hit]] = t - self._f_t[f[hit]]
                self._f_open[f[hit]] = False

    def _step(self) -> float:
        t0, t1 = self.t
        return float(t1 - t0) if t1 is not None else 0.0

    def _latencies(self, j: int) -> list:
        out, known = [], iter(np.nonzero(self._f_flight == j)[0])
        for fault in self.faults[j]:
            entry = {"t": fault.t, "rotor": fault.rotor, "type": fault.kind,
                     "effectiveness": fault.true_effectiveness, "latency_s": None}
            if fault.true_effectiveness is not None:
                latency = self._f_latency[next(known)]
                if not math.isnan(latency):
                    entry["latency_s"] = round(float(latency), 6)
            out.append(entry)
        return out

    def _alarms(self, j: int) -> dict:
        return {"episodes": int(self.episodes[j]),
                "seconds": round(float(self.alarm_rows[j]) * self._step(), 6),
                "lowest_healthy_estimate": float(self.lowest[j])}

    def metrics(self, j: int, outcome, params, scenario, seed, twin_outcome=None) -> dict:
        """Flight ``j``'s metrics JSON, as :func:`octo_common.metrics.flight_metrics`
        gives it for its log (and its twin's, when it has one in the batch)."""
        step = self._step()
        loss = outcome.loss
        result = {
            "scenario": scenario.name,
            "profile": params.profile.name,
            "seed": seed,
            "duration_s": round(outcome.steps * params.controller.period_s, 6),
            "controller_rate_hz": params.controller.rate_hz,
            "plant_rate_hz": params.plant.rate_hz,
            "lost": loss is not None,
            "lost_reason": loss.reason if loss is not None else None,
            "impact_speed_mps": outcome.impact_speed,
            "max_omega": float(self.max_omega[j]),
            "saturated_s": round(float(self.saturated[j]) * step, 6),
            "allocation_authority_s": {name: round(int(self.authority[code, j]) * step, 6)
                                       for name, code in AUTHORITY_CODES.items()
                                       if self.authority[code, j]},
            "final_pos": [float(v) for v in outcome.final_state[:3]],
            "rms_track_pos_m": math.sqrt(float(self.track_sq[j]) / outcome.steps),
            "max_dpos_m": None,
            "max_datt_deg": None,
            "fdi_latency_s": self._latencies(j),
            "fdi_false_alarms": self._alarms(j),
        }
        k = int(self.twins[j])
        if k >= 0 and twin_outcome is not None:
            twin_loss = twin_outcome.loss
            result["max_dpos_m"] = float(self.max_dpos[j])
            result["max_datt_deg"] = float(self.max_datt[j])
            result["twin"] = {
                "lost": twin_loss is not None,
                "lost_reason": twin_loss.reason if twin_loss is not None else None,
                "max_omega": float(self.max_omega[k]),
                "final_pos": [float(v) for v in twin_outcome.final_state[:3]],
                "rms_track_pos_m": math.sqrt(float(self.track_sq[k]) / twin_outcome.steps),
                "fdi_false_alarms": self._alarms(k),
            }
        return result
