"""Campaign throughput and memory on this machine.

    python benchmarks/bench_campaign.py [throughput] [--seeds 2] [--duration 95] [--workers 2]
                                        [--batch-size N]
    python benchmarks/bench_campaign.py memory [--sizes 100,1000,10000] [--duration 0.05]

``throughput`` flies, in this one run:

1. the single-flight runner: ``paper/r2468`` and its fault-free twin with
   :func:`sim_bridge.offline.fly` in this process (what ``octo-sim offline`` does),
   the baseline of one campaign row;
2. the paper's four scenarios (``params/campaigns/paper_seeds.yaml``, the paper's
   controller only) under ``--seeds`` seeds, through ``octo-campaign``'s runner on a
   local Dask cluster of ``--workers`` processes, cluster start included;

and prints flights per hour (a flight: one row, the faulty flight with its twin), the
aggregate real-time factor (flight seconds of the rows per wall second, and of every
flight flown, twins included: the flights of one seed share theirs), the ratio to the
single-flight runner, the workers' peak RSS, and what 10,000 flights of 95 s would take
at that pace (the project's target: 15 minutes on 2 cores).  The paper profile flies in
groups (``sim_bridge.campaign.engine.run_batch``), so the batch size matters: by
default the runner's (up to 1,250 flights).

``memory`` runs a campaign of each size in a fresh process (short flights, no twins:
the number of flights is what is measured, not their length) and prints the peak RSS
of the client (plan, store, progress) and of the largest worker.

A figure from one machine, not a promise: run it on a quiet machine, and say how
loaded it was (the load average is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from octo_common.config_files import params_dir  # noqa: E402


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _quiet():
    return open(os.devnull, "w")


def single_flight(duration: float) -> dict:
    from autopilot.control.sliding_surface import design_controller
    from octo_common.metrics import flight_metrics
    from octo_common.params import load_params
    from octo_common.scenario import load_scenario
    from sim_bridge.offline import fly

    params = load_params(profile="paper")
    scenario = load_scenario("paper/r2468")
    t0, cpu0 = time.perf_counter(), time.process_time()
    design = design_controller(params.vehicle, params.controller)
    flight = fly(scenario, params, scenario.seed, design, duration)
    twin = fly(scenario.fault_free_twin(), params, scenario.seed, design, duration)
    flight_metrics(flight, params, twin)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    return {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
            "flights_per_hour": round(3600.0 / wall, 1),
            "rtf_flight": round(duration / wall, 2), "rtf_flown": round(2 * duration / wall, 2)}


def campaign_throughput(seeds: int, duration: float, workers: int,
                        batch_size: int | None) -> dict:
    from sim_bridge.campaign.executors import DaskExecutor
    from sim_bridge.campaign.runner import run_campaign
    from sim_bridge.campaign.spec import load_spec

    data = yaml.safe_load((params_dir() / "campaigns" / "paper_seeds.yaml").read_text())
    data.update(seeds=seeds, duration_s=duration, variants={"paper": {}})
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench_paper_seeds.yaml"
        path.write_text(yaml.safe_dump(data))
        spec = load_spec(str(path))
        t0 = time.perf_counter()
        with DaskExecutor(workers=workers) as executor:
            started = time.perf_counter() - t0
            # batches of whole seeds (four scenarios sharing their fault-free twin); by
            # default the runner's size for the engine
            summary = run_campaign(spec, Path(tmp) / "out", executor=executor,
                                   batch_size=batch_size, stream=_quiet(),
                                   command="bench_campaign.py")
            wall = time.perf_counter() - t0
            worker_rss = executor.client.run(_maxrss_mb)
            worker_cpu = executor.client.run(_cpu_s)
        rows = summary.flown
        twins = seeds
    return {"flights": rows, "workers": workers, "batch_size": summary.batch_size,
            "cluster_start_s": round(started, 2), "wall_s": round(wall, 2),
            "flights_per_hour": round(rows / wall * 3600.0, 1),
            "rtf_rows": round(rows * duration / wall, 2),
            "rtf_flown": round((rows + twins) * duration / wall, 2),
            "worker_peak_rss_mb": round(max(worker_rss.values()), 1),
            "client_peak_rss_mb": round(_maxrss_mb(), 1),
            # CPU time of the workers (their start included) per row: what the machine's
            # load does not change much
            "worker_cpu_s_per_flight": round(sum(worker_cpu.values()) / max(rows, 1), 2),
            "errors": summary.errors}


def memory_run(size: int, duration: float, workers: int) -> dict:
    """One campaign of ``size`` short flights (called in a fresh process)."""
    from sim_bridge.campaign.executors import DaskExecutor
    from sim_bridge.campaign.runner import run_campaign
    from sim_bridge.campaign.spec import load_spec

    spec_data = {"description": f"memory: {size} flights of {duration} s", "seed": 3,
                 "seeds": 1, "manoeuvre": "hover", "duration_s": duration, "twin": False,
                 "failures": [{"random_sets_of": 2, "draws": size, "t": 0.0}],
                 "variants": {"paper": {}}}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "memory.yaml"
        path.write_text(yaml.safe_dump(spec_data))
        spec = load_spec(str(path))
        t0 = time.perf_counter()
        with DaskExecutor(workers=workers) as executor:
            summary = run_campaign(spec, Path(tmp) / "out", executor=executor,
                                   stream=_quiet(), command="bench_campaign.py memory")
            worker_rss = executor.client.run(_maxrss_mb)
        wall = time.perf_counter() - t0
        store_mb = (Path(tmp) / "out" / "campaign.sqlite").stat().st_size / 2**20
    return {"flights": summary.flown, "flight_s": duration, "batch_size": summary.batch_size,
            "wall_s": round(wall, 1), "client_peak_rss_mb": round(_maxrss_mb(), 1),
            "worker_peak_rss_mb": round(max(worker_rss.values()), 1),
            "store_mb": round(store_mb, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", nargs="?", default="throughput",
                    choices=("throughput", "memory", "memory-run"))
    ap.add_argument("--seeds", type=int, default=2, help="throughput: seeds (4 flights each)")
    ap.add_argument("--duration", type=float, help="flight seconds (throughput 95, memory 0.05)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch-size", type=int, help="throughput: flights per batch "
                    "(default: the runner's)")
    ap.add_argument("--sizes", default="100,1000,10000", help="memory: campaign sizes")
    ap.add_argument("--size", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    machine = {"python": platform.python_version(), "cpus": os.cpu_count(),
               "load_average": [round(x, 2) for x in os.getloadavg()]}
    if args.what == "memory-run":
        print(json.dumps(memory_run(args.size, args.duration, args.workers)))
        return
    if args.what == "memory":
        duration = args.duration or 0.05
        results = []
        for size in (int(s) for s in args.sizes.split(",")):
            out = subprocess.run([sys.executable, __file__, "memory-run", "--size", str(size),
                                  "--duration", str(duration), "--workers",
                                  str(args.workers)], capture_output=True, text=True,
                                 check=True)
            results.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(json.dumps(results[-1]), file=sys.stderr, flush=True)
        print(json.dumps({"memory": results, "machine": machine
                          | {"load_average_after": [round(x, 2) for x in os.getloadavg()]}},
                         indent=2))
        return
    duration = args.duration or 95.0
    single = single_flight(duration)
    print(json.dumps({"single_flight_runner": single}), file=sys.stderr, flush=True)
    campaign = campaign_throughput(args.seeds, duration, args.workers, args.batch_size)
    ratio = campaign["flights_per_hour"] / single["flights_per_hour"]
    # the pace on an idle machine of --workers cores, from CPU time alone
    idle_fph = 3600.0 * args.workers / campaign["worker_cpu_s_per_flight"]
    target_h = 10_000 / campaign["flights_per_hour"] * (95.0 / duration)
    print(json.dumps({
        "flight_s": duration,
        "single_flight_runner": single,
        "campaign": campaign,
        "campaign_vs_single_flight_runner": round(ratio, 2),
        "single_flight_cpu_s_per_flight": single["cpu_s"],
        "flights_per_hour_on_idle_cores_from_cpu_time": round(idle_fph, 1),
        "10000_flights_of_95_s_hours": round(target_h, 1),
        "target_hours": 0.25,
        "machine": machine | {"load_average_after": [round(x, 2) for x in os.getloadavg()]},
    }, indent=2))


if __name__ == "__main__":
    main()
