"""The in-process batch runner: the flight-control core and the plant, no network.

Both run at their real rates: the controller every ``1 / controller.rate_hz``,
the plant integrating each control period in ``ceil(period * plant.rate_hz)``
RK4 steps with the commands held.  Faults of the scenario are applied to the
plant at the start of the first control period at or after their time; the
core learns of them only through the measured rotor speeds (its FDI).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.config import Params
from autopilot.control.allocation import AUTHORITY_CODES
from autopilot.control.core import FlightCore
from autopilot.control.sliding_surface import ControllerDesign, design_controller
from autopilot.flight_log import FlightLog
from autopilot.scenario import FaultEvent, Scenario
from sim_bridge import metrics
from sim_bridge.plant import OctorotorPlant


@dataclass
class Flight:
    """One flown scenario: its log (columns) and the plant's final state."""

    scenario: Scenario
    seed: int
    log: dict
    final_state: tuple
    steps: int


def apply_fault(plant: OctorotorPlant, fault: FaultEvent) -> None:
    if fault.kind == "effectiveness":
        plant.set_effectiveness(fault.rotor, fault.effectiveness)
    elif fault.kind == "stuck":
        plant.set_stuck(fault.rotor, True)
    elif fault.kind == "restore":
        plant.restore(fault.rotor)
    else:  # the scenario loader only admits the kinds above
        raise ValueError(f"unknown fault type {fault.kind!r}")


def fly(scenario: Scenario, params: Params, seed: int | None = None,
        design: ControllerDesign | None = None, duration_s: float | None = None) -> Flight:
    """Fly ``scenario`` in process and return its log."""
    seed = scenario.seed if seed is None else seed
    period = params.controller.period_s
    duration = scenario.duration_s if duration_s is None else duration_s
    steps = int(round(duration / period))
    design = design if design is not None else design_controller(params.vehicle, params.controller)
    plant = OctorotorPlant(params.plant_vehicle, params.plant, seed=seed,
                           initial_position=scenario.initial_position)
    core = FlightCore(params.vehicle, params.controller, design)
    core.engage(plant.state, previous_command=plant.omega)
    reference = scenario.reference
    pending = list(scenario.faults)
    log = FlightLog(steps)
    for k in range(steps):
        t = k * period
        while pending and pending[0].t <= t + 1e-9:
            apply_fault(plant, pending.pop(0))
        state = plant.state
        omega_meas = plant.measured_rotor_speeds()
        ref = reference.at(t)
        out = core.step(state, omega_meas, ref, period)
        log.append((t, *state, *plant.omega, *out.w_est, ref.x, ref.y, ref.z,
                    *out.attitude_demand, *out.nu.tolist(), *out.omega_cmd,
                    *plant.effectiveness, float(out.saturated), AUTHORITY_CODES[out.authority]))
        plant.advance(out.omega_cmd, period)
        if not np.isfinite(plant.state[2]):
            break
    return Flight(scenario, seed, log.as_dict(), tuple(plant.state), log.n)


def flight_metrics(flight: Flight, params: Params, twin: Flight | None = None) -> dict:
    """The metrics JSON of ``octo-sim offline`` for a flight (and its twin, if flown)."""
    limits = params.controller.limits
    log = flight.log
    lost, reason, lost_t = metrics.loss_of_vehicle(log, limits.lost_tilt_deg,
                                                   limits.lost_altitude_error_m)
    result = {
        "scenario": flight.scenario.name,
        "profile": params.profile.name,
        "seed": flight.seed,
        "duration_s": round(flight.steps * params.controller.period_s, 6),
        "controller_rate_hz": params.controller.rate_hz,
        "plant_rate_hz": params.plant.rate_hz,
        "lost": lost,
        "lost_reason": reason,
        "max_omega": metrics.max_rotor_speed(log),
        "saturated_s": metrics.saturated_time(log, params.plant.ground),
        "allocation_authority_s": metrics.authority_time(log),
        "final_pos": [float(v) for v in flight.final_state[:3]],
        "rms_track_pos_m": metrics.rms_tracking_error(log),
        "max_dpos_m": None,
        "max_datt_deg": None,
        "fdi_latency_s": metrics.fdi_latencies(log, flight.scenario.faults),
        "fdi_false_alarms": metrics.fdi_false_alarms(log, params.controller.fdi.degraded_below),
    }
    if twin is not None:
        dpos, datt = metrics.deviation_from_twin(log, twin.log)
        twin_lost, twin_reason, _ = metrics.loss_of_vehicle(
            twin.log, limits.lost_tilt_deg, limits.lost_altitude_error_m)
        result["max_dpos_m"] = dpos
        result["max_datt_deg"] = datt
        result["twin"] = {
            "lost": twin_lost,
            "lost_reason": twin_reason,
            "max_omega": metrics.max_rotor_speed(twin.log),
            "final_pos": [float(v) for v in twin.final_state[:3]],
            "rms_track_pos_m": metrics.rms_tracking_error(twin.log),
            "fdi_false_alarms": metrics.fdi_false_alarms(
                twin.log, params.controller.fdi.degraded_below),
        }
    return result
