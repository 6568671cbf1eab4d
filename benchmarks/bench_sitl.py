"""The two-process SITL measured: real-time loop timing, lockstep speed, memory.

    python benchmarks/bench_sitl.py realtime [--rate 1000] [--busy-wait]   # one 95 s flight
    python benchmarks/bench_sitl.py lockstep [--repeat 3]
    python benchmarks/bench_sitl.py memory [--minutes 30]

``realtime`` flies paper/fault_free through ``octo-sitl`` in real time and prints
the controller's timing statistics (period error, compute time, missed periods)
and the flight's metrics.  ``lockstep`` flies paper/r2468 in lockstep at full
speed and prints the median wall time and real-time factor.  ``memory`` flies a
long hover-and-move flight in lockstep at full speed and samples the resident
memory of both processes.  Figures from one machine, not promises.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from octo_common.sitl_config import load_sitl
from sim_bridge.sitl import free_port_offset


def free_offset() -> int:
    return free_port_offset(load_sitl(), start=2000)


def sitl(*args: str) -> tuple[dict, float, str]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "m.json"
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", *args, "--json", str(out),
                               "--port-offset", str(free_offset())],
                              capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(proc.stdout[-2000:] + proc.stderr[-2000:])
        return json.loads(out.read_text()), wall, proc.stdout


def realtime(args) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "stats.json"
        metrics, wall, _ = sitl("--scenario", args.scenario, "--stats-json", str(stats),
                                "--rate", f"{args.rate:g}", "--quiet", "--no-twin",
                                *(["--busy-wait"] if args.busy_wait else []))
        timing = json.loads(stats.read_text())
    return {
        "flight": f"{args.scenario}, real time, {args.rate:g} Hz controller, 1 kHz plant"
                  + (", busy-wait" if args.busy_wait else ""),
        "spin_us": timing["spin_us"],
        "period_error_us": timing["period_error_us"],
        "compute_us": timing["compute_us"],
        "compute_cpu_us": timing["compute_cpu_us"],
        "state_to_command_us": timing["state_to_command_us"],
        "phases_us": {k: {"p50": v["p50_us"], "p99": v["p99_us"]}
                      for k, v in timing["phases_us"].items()},
        "missed_periods": timing["missed_periods"],
        "missed_by_overrun": timing["missed_by_overrun"],
        "missed_by_host_stall": timing["missed_by_host_stall"],
        "host_stalls_late_us": timing["host_stalls_late_us"],
        "cycles": timing["cycles"],
        "sim_link": timing["sim_link"],
        "lost": metrics["lost"], "final_pos": metrics["final_pos"],
        "max_omega": metrics["max_omega"], "wall_s": round(wall, 2),
    }


def lockstep(args) -> dict:
    walls, flights = [], []
    for _ in range(args.repeat):
        metrics, wall, out = sitl("--scenario", "paper/r2468", "--lockstep", "--speedup", "max",
                                  "--no-twin")
        walls.append(wall)
        # the simulator's own summary: wall time from its start to its stop
        found = re.findall(r"octo-sim: stopped at .* wall ([0-9.]+) s", out)
        if found:
            flights.append(float(found[-1]))
    median = statistics.median(walls)
    report = {"flight": "paper/r2468, lockstep, speedup max (95 s of flight)",
              "command_wall_s": [round(w, 2) for w in walls],
              "command_wall_s_median": round(median, 2),
              "command_rtf_median": round(95.0 / median, 1), "lost": metrics["lost"]}
    if flights:
        fm = statistics.median(flights)
        report |= {"simulator_wall_s": flights, "simulator_wall_s_median": fm,
                   "flight_rtf_median": round(95.0 / fm, 1)}
    return report


def rss_kb(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def long_scenario(path: Path, minutes: float) -> None:
    duration = minutes * 60.0
    lines = [f"description: \"{minutes:g} minutes of hover and moves\"",
             f"duration_s: {duration}", "profile: paper", "seed: 1", "faults: []",
             "setpoints:", "  - {t: 0.0, z: -5.0, rate: 1.0}"]
    t, k = 20.0, 0
    corners = [(5.0, 0.0), (5.0, 5.0), (0.0, 5.0), (0.0, 0.0)]
    while t < duration - 20.0:
        x, y = corners[k % 4]
        lines.append(f"  - {{t: {t}, x: {x}, y: {y}}}")
        t += 30.0
        k += 1
    path.write_text("\n".join(lines) + "\n")


def memory(args) -> dict:
    off = free_offset()
    port = 4560 + off
    with tempfile.TemporaryDirectory() as tmp:
        scen = Path(tmp) / "long.yaml"
        long_scenario(scen, args.minutes)
        sim = subprocess.Popen([sys.executable, "-m", "sim_bridge.cli", "run", "--port", str(port),
                                "--scenario", str(scen), "--lockstep", "--speedup", "max"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(0.5)
        fc = subprocess.Popen([sys.executable, "-m", "autopilot.cli.autopilot", "--sim",
                               f"127.0.0.1:{port}", "--gcs-ports",
                               f"{18570 + off}:{14550 + off}", "--scenario", str(scen),
                               "--lockstep", "--log", str(Path(tmp) / "log.csv")],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        samples = []
        t0 = time.perf_counter()
        while fc.poll() is None:
            samples.append((round(time.perf_counter() - t0, 1), rss_kb(fc.pid), rss_kb(sim.pid)))
            time.sleep(args.every)
        sim.terminate()
        sim.wait(10)
        log_mb = (Path(tmp) / "log.csv").stat().st_size / 1e6
    good = [s for s in samples if s[1] and s[2]]
    first = good[min(2, len(good) - 1)]
    last = good[-1]
    return {"flight_minutes": args.minutes, "wall_s": round(time.perf_counter() - t0, 1),
            "rss_kb_controller": {"early": first[1], "end": last[1],
                                  "max": max(s[1] for s in good)},
            "rss_kb_simulator": {"early": first[2], "end": last[2],
                                 "max": max(s[2] for s in good)},
            "log_mb_on_disk": round(log_mb, 1), "samples": len(good),
            "note": "early = the third sample, after start-up"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    rt = sub.add_parser("realtime")
    rt.add_argument("--rate", type=float, default=400.0, help="control rate (Hz)")
    rt.add_argument("--scenario", default="paper/fault_free")
    rt.add_argument("--busy-wait", action="store_true",
                    help="the controller spins for the whole period (octo-sitl --busy-wait)")
    lk = sub.add_parser("lockstep")
    lk.add_argument("--repeat", type=int, default=3)
    mem = sub.add_parser("memory")
    mem.add_argument("--minutes", type=float, default=30.0)
    mem.add_argument("--every", type=float, default=5.0, help="sampling period (wall s)")
    args = ap.parse_args()
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    print(json.dumps({"realtime": realtime, "lockstep": lockstep, "memory": memory}[args.what](
        args), indent=2))


if __name__ == "__main__":
    main()
