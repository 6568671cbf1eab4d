"""The paper's scenarios flown in real time through a lossy simulator link:
``octo-sitl --scenario S --twin --sim-link-faults SPEC`` for each, an ``octo-relay``
between the controller and the simulator dropping, duplicating and reordering datagrams
both ways (the fault-free twin is flown through the same impairment, same relay seed).
Prints one JSON line per scenario as it finishes, then a Markdown table: lost, largest
deviation from the twin, false alarms, the relay's counters and the controller's view of
the link.

    python benchmarks/lossy_sim_link.py [SCENARIO ...] [--faults SPEC] [--port-offset N]

About 3.5 minutes per scenario (the flight and its twin, 95 s each, in real time).
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PAPER = ["paper/r2468", "paper/r1467", "paper/r1357_staggered", "paper/r2468_half_r13"]
DEFAULT_FAULTS = "loss=0.2,dup=0.05,reorder=0.05"


def fly(name: str, faults: str, port_offset: int) -> dict:
    """One scenario and its twin through the relay; the row of the table."""
    with tempfile.TemporaryDirectory(prefix="lossy-sim-link-") as tmp:
        metrics, stats = Path(tmp) / "m.json", Path(tmp) / "stats.json"
        t0 = time.monotonic()
        out = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", "--scenario", name,
                              "--twin", "--sim-link-faults", faults, "--port-offset",
                              str(port_offset), "--tlog-dir", "", "--stats-json", str(stats),
                              "--json", str(metrics)], capture_output=True, text=True)
        wall = round(time.monotonic() - t0, 1)
        if out.returncode != 0 or not metrics.exists():
            tail = " / ".join((out.stdout + out.stderr).strip().splitlines()[-3:])
            return {"scenario": name, "error": out.returncode, "detail": tail}
        m = json.loads(metrics.read_text())
    relay = m["sim_link_faults"]["flight"]
    link = m["timing"]["sim_link"]

    def share(direction: str, key: str) -> float:
        d = relay[direction]
        return round(d[key] / d["received"], 4) if d["received"] else None

    return {"scenario": name, "lost": m["lost"], "twin_lost": m["twin"]["lost"],
            "max_dpos_m": m["max_dpos_m"], "max_datt_deg": m["max_datt_deg"],
            "fdi_false_alarms": m["fdi_false_alarms"]["episodes"],
            "relay_up": {k: relay["up"][k] for k in
                         ("received", "dropped", "duplicated", "reordered")},
            "relay_down": {k: relay["down"][k] for k in
                           ("received", "dropped", "duplicated", "reordered")},
            "loss_up": share("up", "dropped"), "loss_down": share("down", "dropped"),
            "controller": {k: link[k] for k in ("states", "link_losses", "dropped_stale",
                                                 "lost_by_sequence", "late_by_sequence",
                                                 "duplicates_by_sequence") if k in link},
            "missed_periods": m["timing"].get("missed_periods"), "wall_s": wall}


def table(rows: list[dict]) -> str:
    lines = ["| scenario | lost | max dpos (m) | max datt (deg) | false alarms | relay up: "
             "recv / drop / dup / reord | relay down: recv / drop / dup / reord | "
             "fc: link losses, stale, lost by seq |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['scenario']} | error {r['error']}: {r['detail']} "
                         "| | | | | | |")
            continue
        up, down, fc = r["relay_up"], r["relay_down"], r["controller"]
        lines.append(
            f"| {r['scenario']} | {'yes' if r['lost'] else 'no'} | {r['max_dpos_m']:.2e} | "
            f"{r['max_datt_deg']:.3g} | {r['fdi_false_alarms']} | "
            f"{up['received']} / {up['dropped']} / {up['duplicated']} / {up['reordered']} | "
            f"{down['received']} / {down['dropped']} / {down['duplicated']} / "
            f"{down['reordered']} | {fc['link_losses']}, {fc['dropped_stale']}, "
            f"{fc['lost_by_sequence']} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=PAPER)
    ap.add_argument("--faults", default=DEFAULT_FAULTS, metavar="SPEC",
                    help=f"octo-sitl --sim-link-faults (default {DEFAULT_FAULTS})")
    ap.add_argument("--port-offset", type=int, default=800)
    args = ap.parse_args()
    rows = []
    for name in args.scenarios:
        rows.append(fly(name, args.faults, args.port_offset))
        print(json.dumps(rows[-1]), flush=True)
    print(f"\nsimulator link: {args.faults} (both ways; flight and twin alike)\n")
    print(table(rows))
    return 0 if all("error" not in r and not r["lost"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
