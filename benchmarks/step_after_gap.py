"""What does one control step cost when it runs once per period instead of back to back?

    python benchmarks/step_after_gap.py [--steps 4000] [--gaps-ms 0.1,0.25,0.5,1,2.5,5]

Runs ``FlightCore.step`` (the control law, the allocation and the FDI, at hover on the
paper profile) back to back, then once per gap: between two steps the process either
sleeps to the next deadline (as the real-time loop does) or spins on the clock (as
``--busy-wait`` does).  Prints the median wall and thread CPU time of one step for each.
The step does the same arithmetic every time, so any difference is what the machine
charges for running code that has not run for a while.  On a machine that keeps a
process's caches and predictors across a few milliseconds, the figures are flat.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

from bench_offline import hover  # (this folder: the script's own, first on the path)

from octo_common.params import load_params


def hover_step(params):
    """A function that runs one control step at hover and returns its wall and thread
    CPU time (us)."""
    plant, core, reference, period = hover(params)
    state, measured = plant.state, plant.measured_rotor_speeds()

    def step() -> tuple[float, float]:
        cpu0, wall0 = time.thread_time_ns(), time.perf_counter_ns()
        core.step(state, measured, reference, period)
        return (time.perf_counter_ns() - wall0) * 1e-3, (time.thread_time_ns() - cpu0) * 1e-3

    return step


def run(step, steps: int, gap_s: float | None, spin: bool) -> dict:
    """Median cost of ``steps`` steps, one per ``gap_s`` (None: back to back)."""
    walls, cpus = [], []
    deadline = time.perf_counter()
    for _ in range(steps):
        if gap_s is not None:
            deadline += gap_s
            if spin:
                while time.perf_counter() < deadline:
                    pass
            else:
                wait = deadline - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
        wall, cpu = step()
        walls.append(wall)
        cpus.append(cpu)
    return {"wall_p50_us": round(statistics.median(walls), 1),
            "cpu_p50_us": round(statistics.median(cpus), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--gaps-ms", default="0.1,0.25,0.5,1,2.5,5",
                    help="comma-separated gaps between steps (ms)")
    ap.add_argument("--seconds-per-gap", type=float, default=8.0,
                    help="at most this long at each gap (fewer steps at long gaps)")
    args = ap.parse_args()
    step = hover_step(load_params(profile="paper"))
    rows = [{"gap_ms": None, "between": "nothing", **run(step, args.steps, None, False)}]
    for gap_ms in (float(g) for g in args.gaps_ms.split(",")):
        gap_s = gap_ms * 1e-3
        steps = max(1, min(args.steps, int(args.seconds_per_gap / gap_s)))
        for spin in (False, True):
            rows.append({"gap_ms": gap_ms, "between": "spin" if spin else "sleep",
                         **run(step, steps, gap_s, spin)})
    print(json.dumps({"rows": rows, "python": platform.python_version(),
                      "machine": platform.machine()}, indent=1))


if __name__ == "__main__":
    main()
