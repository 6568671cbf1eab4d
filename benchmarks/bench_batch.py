"""The batched core and plant's pace per flight against the single-flight path.

    python benchmarks/bench_batch.py [--flights 100 1000 4000] [--seconds 2] [--profile paper]

Flies the paper's r2468 reference (the climb) for ``--seconds`` with every flight of a
batch losing the Fig. 4 set at half time, through :class:`~sim_bridge.batch.plant.
BatchedPlant` and :class:`~autopilot.control.batch_core.BatchedFlightCore`, and the same
flight alone through the scalar plant and core, in the same run; prints the time per
flight and control period of each, and their ratio.  No logging and no metrics: the
step of control and physics alone.

    python benchmarks/bench_batch.py --campaign-group [--seeds 300]

flies what a campaign worker flies: one group of ``params/campaigns/paper_seeds.yaml``
(the paper's four scenarios under ``--seeds`` seeds, and their twins) through
:func:`sim_bridge.campaign.engine.fly_group` (batched plant, core, FDI and streamed
metrics), at two flight lengths (2 and 6 s, the faults moved 19 s earlier), and prints
the CPU time per flight-period (from the difference, so that the set-up drops out) and
the set-up's.  CPU time, not wall time: it moves less with the host's load.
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


def campaign_group(seeds: int) -> None:
    import dataclasses
    import tempfile
    from pathlib import Path

    import yaml

    from octo_common.config_files import params_dir
    from sim_bridge.campaign.engine import fly_group
    from sim_bridge.campaign.plan import plan
    from sim_bridge.campaign.spec import load_spec

    data = yaml.safe_load((params_dir() / "campaigns" / "paper_seeds.yaml").read_text())
    data.update(seeds=seeds, duration_s=60.0, variants={"paper": {}})
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "group.yaml"
        path.write_text(yaml.safe_dump(data))
        jobs = plan(load_spec(str(path)))

    def shortened(duration):
        return [dataclasses.replace(j, duration_s=duration, faults=tuple(
            (max(0.0, f[0] - 19.0),) + tuple(f[1:]) for f in j.faults)) for j in jobs]
    fly_group(shortened(0.1)[:8])                      # imports and caches
    cpu = {}
    for duration in (2.0, 6.0):
        c0 = time.process_time()
        fly_group(shortened(duration))
        cpu[duration] = time.process_time() - c0
    flown = len(jobs) + seeds                          # one twin per seed
    rate = load_params(profile="paper").controller.rate_hz
    per = (cpu[6.0] - cpu[2.0]) / (flown * 4.0 * rate)
    setup = cpu[2.0] - per * flown * 2.0 * rate
    print(f"a group of {flown} flights ({len(jobs)} rows and their twins): "
          f"{per * 1e6:.2f} us of CPU per flight-period, set-up {setup:.1f} s of CPU")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, nargs="+", default=[100, 1000, 4000])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--campaign-group", action="store_true",
                    help="time one campaign group with its streamed metrics")
    ap.add_argument("--seeds", type=int, default=300, help="--campaign-group: seeds")
    args = ap.parse_args()
    if args.campaign_group:
        campaign_group(args.seeds)
        return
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
