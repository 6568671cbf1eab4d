"""Time per call of the constrained allocator (allocation.method: constrained).

    python benchmarks/bench_allocation.py [--calls 200] [--seed 1]

For every one of the 255 failure sets it allocates a sequence of ``--calls`` demands
that wander around hover and far beyond the rotor limits (a random walk of the
virtual control, as a control loop's demand moves), starting cold on each new set
(the problem is rebuilt and the solver starts without a warm start), and times each
call.  It prints the median, p99 and maximum time per call over all calls, over the
calls that needed the active-set solve (eq. 42 saturated or singular), and of the
fast hover test the core runs when the effectiveness changes; and the largest
iteration count.  A 400 Hz control period is 2500 us.  One process, one thread; a
figure from one machine, compare medians and ratios; both the wall time and the
thread's CPU time are printed (on a shared machine the wall time's tail is the
scheduler's).

The worst case.  A single slow call can be the allocator's own work or something that
happened during it: a garbage collection (timed here as the flight controller runs:
the objects of the start-up frozen, ``gc.freeze``), or the host stopping the process.
So the calls a collection ran during are counted apart, and the ``--replay`` slowest
calls are flown again, each ``--repeats`` times from a copy of the allocator as it was
before the call: the median of a call's replays is its own cost, and the largest of
those medians is the worst case of the allocator's work (``replayed_worst``), with the
iteration count of that call.
"""

from __future__ import annotations

import argparse
import copy
import gc
import heapq
import json
import platform
import statistics
import time

import numpy as np

from autopilot.control.constrained_allocation import ConstrainedAllocator, hover_test
from autopilot.control.effectiveness import trim_virtual_control, virtual_input_matrix
from autopilot.control.hover_feasibility import failure_set_effectiveness, failure_sets
from octo_common.params import load_params


def percentiles(times_s: list) -> dict:
    us = np.asarray(times_s) * 1e6
    return {"median_us": round(float(np.median(us)), 1),
            "p99_us": round(float(np.percentile(us, 99)), 1),
            "max_us": round(float(np.max(us)), 1)}


def timed(fn, *args):
    """``(wall seconds, thread CPU seconds)`` of one call: on a shared machine the wall
    time also counts the moments the process was not running; the CPU time does not."""
    c0, w0 = time.thread_time(), time.perf_counter()
    fn(*args)
    return time.perf_counter() - w0, time.thread_time() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=200, help="demands per failure set")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--replay", type=int, default=64, help="slowest calls replayed")
    ap.add_argument("--repeats", type=int, default=25, help="replays of each")
    args = ap.parse_args()
    params = load_params()
    v, al = params.vehicle, params.controller.allocation
    c = al.constrained
    B2 = virtual_input_matrix(v)
    trim = trim_virtual_control(v)
    units = (v.mass, v.Ixx, v.Iyy, v.Izz)
    rng = np.random.default_rng(args.seed)
    scale = np.array([4.0, 120.0, 120.0, 60.0])       # up to well beyond the limits
    every, solved, hover, iterations = [], [], [], []
    slowest: list = []             # heap of (cpu s, call number, allocator before, nu, w)
    collections = [0]

    def on_collection(phase, info):
        if phase == "start":
            collections[0] += 1

    gc.callbacks.append(on_collection)
    many_iterations = []           # (call number, allocator before, nu, w) of >= 5 iterations
    gc_calls = []                  # (wall, cpu) of the calls a collection ran during
    gc.collect()
    gc.freeze()                    # as the flight controller starts its loop
    n_call = 0
    for failed in failure_sets(8, 0):
        w = failure_set_effectiveness(failed)
        alloc = ConstrainedAllocator(B2, v.omega_min, v.omega_max, al.min_relative_eigenvalue,
                                     al.replan_tolerance, c.thrust_weight,
                                     c.roll_pitch_weight, c.yaw_weight, c.regularisation)
        hover.append(timed(hover_test, B2, w, v.omega_min, v.omega_max, trim, units))
        offset = rng.normal(size=4) * scale * 0.5
        for _ in range(args.calls):
            offset += rng.normal(size=4) * scale * 0.05
            nu = trim + offset
            before = copy.deepcopy(alloc)
            seen = collections[0]
            dt = timed(alloc.allocate, nu, w)
            n_call += 1
            if collections[0] != seen:
                gc_calls.append(dt)
            elif len(slowest) < args.replay:
                heapq.heappush(slowest, (dt[1], n_call, before, nu.copy(), w))
            elif dt[1] > slowest[0][0]:
                heapq.heapreplace(slowest, (dt[1], n_call, before, nu.copy(), w))
            every.append(dt)
            if alloc.last_iterations >= 5 and len(many_iterations) < 256:
                many_iterations.append((dt[1], n_call, before, nu.copy(), w))
            if alloc.last_iterations:
                solved.append(dt)
                iterations.append(alloc.last_iterations)
    replayed = []                  # (median cpu s of the replays, iterations, first cpu s)
    gc.callbacks.remove(on_collection)
    for first, _, before, nu, w in slowest + many_iterations:
        runs = []
        for _ in range(args.repeats):
            alloc = copy.deepcopy(before)
            runs.append(timed(alloc.allocate, nu, w)[1])
        replayed.append((statistics.median(runs), alloc.last_iterations, first))
    worst = max(replayed)

    def both(times):
        return {"calls": len(times), "wall": percentiles([t[0] for t in times]),
                "cpu": percentiles([t[1] for t in times])}

    report = {
        "failure_sets": len(failure_sets(8, 0)),
        "all_calls": both(every),
        "active_set_calls": both(solved),
        "hover_test": both(hover),
        "calls_with_a_collection": both(gc_calls) if gc_calls else {"calls": 0},
        "replayed_worst": {"calls_replayed": len(replayed),
                           "of_them_with_5_or_more_iterations": len(many_iterations),
                           "repeats": args.repeats,
                           "cpu_median_of_replays_us": round(worst[0] * 1e6, 1),
                           "iterations": worst[1],
                           "cpu_first_time_us": round(worst[2] * 1e6, 1),
                           "slowest_first_time_us": round(max(r[2] for r in replayed) * 1e6,
                                                          1)},
        "max_iterations": max(iterations),
        "median_iterations": statistics.median(iterations),
        "period_us": round(1e6 * params.controller.period_s, 1),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
