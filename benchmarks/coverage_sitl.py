"""Every failure set flown through both processes, against the same flight in process:
``octo-sitl`` for each set of failed rotors (all failing at one instant in a hover), in
lockstep (``--lockstep --speedup max``, the default) or in real time (``--realtime``),
and :func:`sim_bridge.offline.fly` for the same scenario.

For each set it checks what the coverage map checks in process (``tests/test_coverage.py``)
and what only the two-process runners can get wrong:

- ``octo-sitl`` exits 0, prints no traceback, and writes its metrics and its log;
- every rotor command in the log is finite and not negative;
- in lockstep: the log is the in-process flight's, row for row (the same times, the
  altitude within 1 mm), and both say lost or both not, for the same reason;
- in real time (the loop on its own clock, the simulator free-running, so not row for
  row): lost or not as in process, and a loss within 0.05 s of the in-process one.

    python benchmarks/coverage_sitl.py [--realtime] [--max-failed K] [--sets 12,2468]
        [--profile paper|realistic|realistic_ekf] [--duration S] [--jobs N] [--json OUT]

The flight: a climb to 2 m at 2 m/s, the rotors fail at 1.5 s, ``--duration`` (4 s)
in all, so a lost vehicle is lost (0.1-0.2 s after the failure) and a yaw-free one has
spun up (about 20 rad/s 0.4 s after it).  In lockstep about 2.5 s per set on one CPU
pair (starting the two interpreters and the design dominates; on realistic_ekf about
20 s, the estimator converging at rest first); ``--jobs 2`` flies two sets at once (in
real time then unpinned, ``--no-pin``, so that the two flights do not share one CPU).
Prints one line per set that fails a check, then the counts by number of failed rotors
and the wall time.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from autopilot.control.hover_feasibility import failure_sets
from octo_common.flight_log import read_csv_log
from octo_common.params import load_params
from octo_common.scenario import load_scenario
from octo_common.sitl_config import load_sitl
from sim_bridge.offline import fly
from sim_bridge.sitl import free_port_offset

SCENARIO = """description: "hover at 2 m; rotors {rotors} fail at 1.5 s"
duration_s: {duration}
setpoints:
  - {{t: 0.0, z: -2.0, rate: 2.0}}
profile: {profile}
seed: 1
faults: {faults}
"""
FAULT = "\n  - {{t: 1.5, rotors: {rotors}, effectiveness: 0.0}}"


def parse_sets(text: str) -> list[tuple]:
    """``12,2468,0``: rotor digits per set, 0 for none failed."""
    return [tuple(sorted(int(c) for c in word if c != "0")) for word in text.split(",") if word]


def check_set(failed: tuple, profile: str, duration: float, port_offset: int,
              realtime: bool = False, pin: bool = True) -> dict:
    """One set through ``octo-sitl`` (in lockstep, or ``realtime``) and in process; the
    checks it failed."""
    name = "r" + "".join(map(str, failed)) if failed else "fault_free"
    problems = []
    with tempfile.TemporaryDirectory(prefix="coverage-lockstep-") as tmp:
        tmp = Path(tmp)
        scenario = tmp / f"{name}.yaml"
        faults = FAULT.format(rotors=list(failed)) if failed else "[]"
        scenario.write_text(SCENARIO.format(rotors=list(failed), duration=duration,
                                            profile=profile, faults=faults))
        log, metrics = tmp / "a.csv", tmp / "m.json"
        pacing = [] if realtime else ["--lockstep", "--speedup", "max"]
        out = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", "--scenario",
                              str(scenario), "--profile", profile, *pacing, "--no-twin",
                              "--quiet", "--port-offset", str(port_offset), "--tlog-dir", "",
                              *([] if pin else ["--no-pin"]),
                              "--log", str(log), "--json", str(metrics)],
                             capture_output=True, text=True, timeout=600)
        text = out.stdout + out.stderr
        if out.returncode != 0:
            problems.append(f"exit {out.returncode}")
        if "Traceback" in text:
            problems.append("traceback")
        if not (log.exists() and metrics.exists()):
            problems.append("no log or metrics")
            return {"set": name, "failed": len(failed), "problems": problems,
                    "detail": text.strip()[-400:]}
        m = json.loads(metrics.read_text())
        a = read_csv_log(log)
        b = fly(load_scenario(str(scenario)), load_params(profile=profile))
    cmd = np.column_stack([a[f"omega_cmd{i}"] for i in range(1, 9)])
    if not np.all(np.isfinite(cmd)) or np.any(cmd < 0.0):
        problems.append("command not finite or negative")
    if realtime:
        if b.lost and m["lost"] and abs(a["t"][-1] - b.loss.t) > 0.05:
            problems.append(f"lost at {a['t'][-1]:.3f} s in real time, {b.loss.t:.3f} s "
                            "in process")
    elif len(a["t"]) != len(b.log["t"]):
        problems.append(f"{len(a['t'])} rows in lockstep, {len(b.log['t'])} in process")
    else:
        if np.max(np.abs(np.asarray(a["t"]) - b.log["t"])) > 1e-9:
            problems.append("times differ")
        dz = float(np.max(np.abs(np.asarray(a["z"]) - b.log["z"])))
        if not dz <= 1e-3:
            problems.append(f"altitude {dz:.3g} m from the in-process flight")
    reason_b = b.loss.reason if b.lost else None
    if m["lost"] != b.lost or (b.lost and not m["lost_reason"].startswith(b.loss.kind)):
        problems.append(f"lost {m['lost']} ({m['lost_reason']}) through octo-sitl, "
                        f"{b.lost} ({reason_b}) in process")
    return {"set": name, "failed": len(failed), "lost": bool(m["lost"]),
            "rows": len(a["t"]), "problems": problems}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--realtime", action="store_true",
                    help="fly in real time instead of lockstep")
    ap.add_argument("--max-failed", type=int, default=8, metavar="K")
    ap.add_argument("--sets", type=parse_sets, default=None, metavar="LIST",
                    help="only these sets, e.g. 12,2468 (rotor digits; 0 = none failed)")
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--duration", type=float, default=4.0, metavar="S")
    ap.add_argument("--jobs", type=int, default=1, metavar="N")
    ap.add_argument("--json", default=None, metavar="OUT")
    args = ap.parse_args()
    sets = args.sets or [()] + failure_sets(args.max_failed)
    offsets = [free_port_offset(load_sitl(), start=3000 + 400 * j) for j in range(args.jobs)]
    t0 = time.monotonic()
    free = list(offsets)

    def job(failed):
        offset = free.pop()
        try:
            return check_set(failed, args.profile, args.duration, offset,
                             realtime=args.realtime, pin=args.jobs == 1)
        finally:
            free.append(offset)

    rows = []
    with ThreadPoolExecutor(args.jobs) as pool:
        for row in pool.map(job, sets):
            rows.append(row)
            if row["problems"]:
                print(json.dumps(row), flush=True)
    wall = time.monotonic() - t0
    by_k: dict[int, dict] = {}
    for row in rows:
        k = by_k.setdefault(row.get("failed", 0), {"sets": 0, "lost": 0, "failed_checks": 0})
        k["sets"] += 1
        k["lost"] += bool(row.get("lost"))
        k["failed_checks"] += bool(row["problems"])
    print("| failed rotors | sets | lost (through octo-sitl) | sets failing a check |")
    print("|---|---|---|---|")
    for k in sorted(by_k):
        c = by_k[k]
        print(f"| {k} | {c['sets']} | {c['lost']} | {c['failed_checks']} |")
    bad = sum(bool(r["problems"]) for r in rows)
    runner = "real time" if args.realtime else "lockstep"
    print(f"{len(rows)} sets, {runner}, profile {args.profile}, {args.duration:g} s each, "
          f"{bad} failing a check, {wall:.0f} s wall on {args.jobs} job(s)")
    if args.json:
        Path(args.json).write_text(json.dumps({"profile": args.profile, "runner": runner,
                                               "rows": rows,
                                               "wall_s": round(wall, 1)}, indent=1))
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
