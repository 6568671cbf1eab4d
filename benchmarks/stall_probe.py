"""How often does this machine stop a running process for more than a millisecond?

    python benchmarks/stall_probe.py [--seconds 20] [--cpu N]

Spins on the monotonic clock doing a little numpy work (as a control loop does) and
records every gap above 1 ms between two consecutive readings, with the page faults
and context switches the process saw across it.  A gap with neither is time the
process was not running for reasons outside it (on a virtual machine, the host).
Such gaps bound what any fixed-rate loop on the machine can promise.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time

import numpy as np


def probe(seconds: float) -> dict:
    ns = time.monotonic_ns
    end = ns() + int(seconds * 1e9)
    x = np.random.default_rng(0).random(12)
    gaps = []
    before = resource.getrusage(resource.RUSAGE_SELF)
    last = ns()
    while True:
        now = ns()
        if now - last > 1_000_000:
            r = resource.getrusage(resource.RUSAGE_SELF)
            gaps.append({"ms": round((now - last) / 1e6, 3),
                         "page_faults": r.ru_minflt + r.ru_majflt - before.ru_minflt
                         - before.ru_majflt,
                         "context_switches": r.ru_nvcsw + r.ru_nivcsw - before.ru_nvcsw
                         - before.ru_nivcsw})
            before = r
            now = ns()
        last = now
        x = x + 1.0
        if now > end:
            break
    quiet = [g for g in gaps if g["page_faults"] == 0 and g["context_switches"] == 0]
    return {"seconds": seconds, "gaps_over_1ms": len(gaps),
            "gaps_without_faults_or_switches": len(quiet),
            "longest_ms": max((g["ms"] for g in gaps), default=0.0),
            "gaps": sorted(gaps, key=lambda g: -g["ms"])[:10]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--cpu", type=int, help="pin to this CPU")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    print(json.dumps(probe(args.seconds), indent=2))


if __name__ == "__main__":
    main()
