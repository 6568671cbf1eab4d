"""Speed of the in-process flight: one 95 s flight at 400 Hz control and 1 kHz physics.

    python benchmarks/bench_offline.py [--repeat 5] [--profile paper] [--scenario paper/fault_free]

Prints the median wall time and real-time factor over the repeats (one process,
one thread), and the median cost of the two halves of a control period.  Each
repeat also integrates the plant alone for as many control periods as the
flight has, right after the flight: ``flight_over_plant`` is the median ratio of
the two, a figure that means the same on a faster or slower machine (and on a
noisy one, where a flight and the integration after it share the hour).  A
figure from one machine, not a promise: compare medians and ratios.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

from autopilot.control.core import FlightCore
from octo_common.params import load_params
from octo_common.scenario import load_scenario
from sim_bridge.offline import fly
from sim_bridge.plant import OctorotorPlant


def time_flight(scenario, params) -> float:
    t0 = time.perf_counter()
    fly(scenario, params)
    return time.perf_counter() - t0


def time_plant_alone(params, periods: int) -> float:
    """Wall time of ``periods`` control periods of the plant's integration alone, at hover
    (the same substeps, gusts and motor model a flight integrates)."""
    plant = OctorotorPlant(params.plant_vehicle, params.plant)
    period = params.controller.period_s
    cmd = plant.omega
    t0 = time.perf_counter()
    for _ in range(periods):
        plant.advance(cmd, period)
    return time.perf_counter() - t0


def hover(params):
    """A plant at hover and a flight core engaged on it: ``(plant, core, reference,
    period)``, the reference the fault-free scenario's at its start."""
    plant = OctorotorPlant(params.plant_vehicle, params.plant)
    core = FlightCore(params.vehicle, params.controller)
    core.engage(plant.state, plant.omega)
    reference = load_scenario("paper/fault_free").reference.at(0.0)
    return plant, core, reference, params.controller.period_s


def time_parts(params, n: int = 20000) -> dict:
    """Median-free micro figures: mean cost of plant.advance and core.step at hover."""
    plant, core, ref, period = hover(params)
    cmd = plant.omega
    t0 = time.perf_counter()
    for _ in range(n):
        plant.advance(cmd, period)
    t_plant = (time.perf_counter() - t0) / n
    state, meas = plant.state, plant.measured_rotor_speeds()
    t0 = time.perf_counter()
    for _ in range(n):
        core.step(state, meas, ref, period)
    t_core = (time.perf_counter() - t0) / n
    return {"plant_advance_us": round(t_plant * 1e6, 2), "core_step_us": round(t_core * 1e6, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--scenario", default="paper/fault_free")
    args = ap.parse_args()
    params = load_params(profile=args.profile)
    scenario = load_scenario(args.scenario)
    periods = round(scenario.duration_s * params.controller.rate_hz)
    walls, ratios = [], []
    for _ in range(args.repeat):
        walls.append(time_flight(scenario, params))
        ratios.append(walls[-1] / time_plant_alone(params, periods))
    median = statistics.median(walls)
    report = {
        "scenario": scenario.name,
        "profile": params.profile.name,
        "flight_s": scenario.duration_s,
        "controller_hz": params.controller.rate_hz,
        "plant_hz": params.plant.rate_hz,
        "repeats": args.repeat,
        "wall_s_median": round(median, 3),
        "wall_s_min": round(min(walls), 3),
        "wall_s_max": round(max(walls), 3),
        "rtf_median": round(scenario.duration_s / median, 1),
        "flight_over_plant_median": round(statistics.median(ratios), 2),
        **time_parts(params),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
