"""The batched core and plant's pace per flight against the single-flight path.

    python benchmarks/bench_batch.py [--flights 100 1000 4000] [--seconds 2] [--profile paper]

Flies the paper's r2468 reference (the climb) for ``--seconds`` with every flight of a
batch losing the Fig. 4 set at half time, through :class:`~sim_bridge.batch.plant.
BatchedPlant` and :class:`~autopilot.control.batch_core.BatchedFlightCore`, and the same
flight alone through the scalar plant and core, in the same run; prints the time per
flight and control period of each, and their ratio.  No logging and no metrics: the
step of control and physics alone (the campaign engine does not use the batch yet).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from autopilot.control.batch_core import BatchedFlightCore
from autopilot.control.core import FlightCore
from octo_common.params import load_params
from octo_common.scenario import FaultEvent, load_scenario
from sim_bridge.batch.plant import BatchedPlant
from sim_bridge.plant import OctorotorPlant

FIG4 = (2, 4, 6, 8)


def fly_batch(params, n: int, steps: int) -> float:
    period = params.controller.period_s
    reference = load_scenario("paper/r2468").reference
    plant = BatchedPlant(params.plant_vehicle, params.plant, list(range(n)))
    core = BatchedFlightCore(params.vehicle, params.controller, n)
    core.engage(plant.X, previous_command=plant.omega)
    t0 = time.perf_counter()
    for k in range(steps):
        if k == steps // 2:
            for j in range(n):
                for rotor in FIG4:
                    plant.apply_fault(j, FaultEvent(k * period, rotor, "effectiveness", 0.0))
        out = core.step(plant.X, plant.measured_rotor_speeds(), reference.at(k * period),
                        period)
        plant.advance(out.omega_cmd, period)
    return time.perf_counter() - t0


def fly_alone(params, steps: int) -> float:
    period = params.controller.period_s
    reference = load_scenario("paper/r2468").reference
    plant = OctorotorPlant(params.plant_vehicle, params.plant, seed=0)
    core = FlightCore(params.vehicle, params.controller)
    core.engage(plant.state, previous_command=plant.omega)
    t0 = time.perf_counter()
    for k in range(steps):
        if k == steps // 2:
            for rotor in FIG4:
                plant.apply_fault(FaultEvent(k * period, rotor, "effectiveness", 0.0))
        out = core.step(plant.state, plant.measured_rotor_speeds(), reference.at(k * period),
                        period)
        plant.advance(out.omega_cmd, period)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, nargs="+", default=[100, 1000, 4000])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    params = load_params(profile=args.profile)
    steps = int(round(args.seconds / params.controller.period_s))
    alone = np.median([fly_alone(params, steps) for _ in range(args.repeat)]) / steps
    print(f"profile {args.profile}, {steps} periods of {params.controller.period_s * 1e3:g} ms"
          f" (median of {args.repeat})")
    print(f"alone: {alone * 1e6:7.1f} us per flight-period "
          f"({params.controller.period_s / alone:6.0f}x real time on one core)")
    for n in args.flights:
        each = np.median([fly_batch(params, n, steps) for _ in range(args.repeat)]) / steps / n
        print(f"batch of {n:5d}: {each * 1e6:6.2f} us per flight-period, {alone / each:5.1f}x "
              f"the flight alone ({params.controller.period_s / each:6.0f}x real time "
              f"on one core)")


if __name__ == "__main__":
    main()
