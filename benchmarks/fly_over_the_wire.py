"""The paper's scenarios flown over MAVLink in real time, as a user flies them:
``octo-sitl --profile paper`` and ``octo-gcs fly paper/<each> --twin``, each flight
rebooting the simulation to its start.  Prints one row per scenario: lost, deviation
from the twin flown the same way, FDI latencies, false alarms.

    python benchmarks/fly_over_the_wire.py [SCENARIO ...] [--port-offset N]

About 3.5 minutes per scenario (the flight and its twin, 95 s each, in real time).
"""

import argparse
import json
import signal
import subprocess
import sys
import time

PAPER = ["paper/r2468", "paper/r1467", "paper/r1357_staggered", "paper/r2468_half_r13"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=PAPER)
    ap.add_argument("--port-offset", type=int, default=700)
    args = ap.parse_args()
    api_port = 14540 + args.port_offset
    sitl = subprocess.Popen([sys.executable, "-m", "sim_bridge.sitl", "--profile", "paper",
                             "--port-offset", str(args.port_offset), "--tlog-dir", ""],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows = []
    try:
        time.sleep(4.0)
        for name in args.scenarios:
            t0 = time.monotonic()
            out = subprocess.run([sys.executable, "-m", "gcs_tools.cli", "--connect",
                                  f"udpin:127.0.0.1:{api_port}", "fly", name, "--twin"],
                                 capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{name}: octo-gcs fly failed ({out.returncode}): {out.stderr}",
                      file=sys.stderr)
                rows.append({"scenario": name, "error": out.returncode})
                continue
            r = json.loads(out.stdout)
            rows.append({"scenario": name, "lost": r["lost"], "twin_lost": r["twin"]["lost"],
                         "max_dpos_m": r["max_dpos_m"], "max_datt_deg": r["max_datt_deg"],
                         "fdi_latency_s": sorted({f["latency_s"] for f in r["fdi_latency_s"]
                                                  if f["latency_s"] is not None}),
                         "fdi_false_alarms": r["fdi_false_alarms"]["episodes"],
                         "wall_s": round(time.monotonic() - t0, 1)})
            print(json.dumps(rows[-1]), flush=True)
    finally:
        sitl.send_signal(signal.SIGINT)
        try:
            sitl.wait(10)
        except subprocess.TimeoutExpired:
            sitl.kill()
    print("\n| scenario | lost | max dpos (m) | max datt (deg) | FDI latency (s) | false alarms |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['scenario']} | error {r['error']} | | | | |")
            continue
        print(f"| {r['scenario']} | {r['lost']} | {r['max_dpos_m']:.2e} | "
              f"{r['max_datt_deg']:.3f} | {r['fdi_latency_s']} | {r['fdi_false_alarms']} |")
    return 0 if all("error" not in r and not r["lost"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
