"""Flight metrics: the paper's "no visible change in performance" as numbers (SPEC §10).

All functions work on a flight log: a mapping from column name to a 1-D array,
one row per control step (the columns of ``octo-sim offline --log``).
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.flight_log import N_ROTORS, deviation_series

OMEGA = [f"omega{i}" for i in range(1, N_ROTORS + 1)]
W_EST = [f"w_est{i}" for i in range(1, N_ROTORS + 1)]
W_TRUE = [f"w_true{i}" for i in range(1, N_ROTORS + 1)]
#: A fault is "detected" once the estimate is this close to the true effectiveness.
DETECTION_TOLERANCE = 0.05


def tilt_deg(log) -> np.ndarray:
    """Angle between the body z axis and the vertical."""
    c = np.cos(log["phi"]) * np.cos(log["theta"])
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def loss_of_vehicle(log, lost_tilt_deg: float, lost_altitude_error_m: float):
    """(lost, reason, time): tilt beyond the limit or altitude error beyond the limit."""
    tilt = tilt_deg(log)
    alt_err = np.abs(log["z"] - log["z_ref"])
    bad_tilt = np.flatnonzero(~(tilt <= lost_tilt_deg))          # NaN counts as lost
    bad_alt = np.flatnonzero(~(alt_err <= lost_altitude_error_m))
    first = [(idx[0], why) for idx, why in ((bad_tilt, "tilt"), (bad_alt, "altitude error"))
             if idx.size]
    if not first:
        return False, None, None
    k, why = min(first)
    t = float(log["t"][k])
    if why == "tilt":
        detail = f"tilt {tilt[k]:.1f} deg > {lost_tilt_deg:g} at t={t:.3f} s"
    else:
        detail = f"altitude error {alt_err[k]:.2f} m > {lost_altitude_error_m:g} at t={t:.3f} s"
    return True, detail, t


def rms_tracking_error(log) -> float:
    """RMS of the distance between the position and the (unfiltered) position demand."""
    d2 = ((log["x"] - log["x_ref"]) ** 2 + (log["y"] - log["y_ref"]) ** 2
          + (log["z"] - log["z_ref"]) ** 2)
    return float(math.sqrt(np.mean(d2)))


def max_rotor_speed(log) -> float:
    return float(np.max(np.column_stack([log[c] for c in OMEGA])))


def deviation_from_twin(log, twin) -> tuple[float, float]:
    """Largest position difference (m) and largest Euler-angle difference (deg) from the
    twin over the whole flight."""
    dpos, datt = deviation_series(log, twin)
    return float(np.nanmax(dpos)), float(np.nanmax(datt))


def fdi_latencies(log, faults) -> list[dict]:
    """Per injected fault: the time from injection until the rotor's estimate is within
    :data:`DETECTION_TOLERANCE` of the true effectiveness (None if never, or unknown)."""
    t = log["t"]
    out = []
    for fault in faults:
        true_w = fault.true_effectiveness
        entry = {"t": fault.t, "rotor": fault.rotor, "type": fault.kind,
                 "effectiveness": true_w, "latency_s": None}
        if true_w is not None:
            est = log[W_EST[fault.rotor - 1]]
            after = np.flatnonzero((t >= fault.t - 1e-9)
                                   & (np.abs(est - true_w) <= DETECTION_TOLERANCE))
            if after.size:
                entry["latency_s"] = round(float(t[after[0]] - fault.t), 6)
        out.append(entry)
    return out


def fdi_false_alarms(log, degraded_below: float) -> dict:
    """Healthy rotors (true effectiveness 1) whose estimate fell below ``degraded_below``:
    how many separate episodes, their total duration and the lowest healthy estimate."""
    dt = float(log["t"][1] - log["t"][0]) if len(log["t"]) > 1 else 0.0
    episodes = 0
    seconds = 0.0
    lowest = 1.0
    for est_col, true_col in zip(W_EST, W_TRUE):
        healthy = log[true_col] >= 1.0
        if not np.any(healthy):
            continue
        est = log[est_col]
        lowest = min(lowest, float(np.min(est[healthy])))
        alarm = healthy & (est < degraded_below)
        seconds += float(np.count_nonzero(alarm)) * dt
        episodes += int(np.count_nonzero(alarm[1:] & ~alarm[:-1]) + int(alarm[0]))
    return {"episodes": episodes, "seconds": round(seconds, 6), "lowest_healthy_estimate": lowest}


def saturated_time(log, ground: bool) -> float:
    """Seconds with a usable rotor's allocation clipped, while airborne (with a ground,
    steps resting on it, ``z >= 0`` and no vertical speed, do not count)."""
    sat = log["saturated"] > 0.5
    if ground:
        sat &= ~((log["z"] >= -1e-6) & (np.abs(log["vz"]) < 1e-6))
    return round(float(np.count_nonzero(sat)) * _step(log), 6)


def authority_time(log) -> dict:
    """Seconds flown at each allocation authority level."""
    from autopilot.control.allocation import AUTHORITY_CODES
    out = {}
    for name, code in AUTHORITY_CODES.items():
        n = int(np.count_nonzero(log["authority"] == code))
        if n:
            out[name] = round(n * _step(log), 6)
    return out


def _step(log) -> float:
    t = log["t"]
    return float(t[1] - t[0]) if len(t) > 1 else 0.0
