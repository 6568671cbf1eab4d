"""``octo-sitl``: the simulator and the flight controller as two processes, one command.

Starts ``octo-sim`` and ``octo-autopilot`` (separate OS processes talking MAVLink
over UDP), prefixes and forwards their output, prints where a ground station
connects, stops both cleanly on Ctrl-C or SIGTERM, and exits non-zero, saying
which, if either dies.  With ``--scenario`` the controller flies the scenario's
setpoint schedule on vehicle time and the simulator applies its faults on
simulation time; when the flight ends the metrics JSON of ``octo-sim offline``
is computed from the controller's log (``w_true`` filled in from the fault
schedule the simulator applied).  For a scenario with faults the fault-free twin
is flown the same way afterwards: by default in lockstep, on request (``--twin``)
in real time.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from autopilot.cli.common import OneLineParser, guarded, seed_arg, speedup_arg, write_json
from autopilot.config import load_params, load_sitl
from autopilot.flight_log import COLUMNS, read_csv_log, write_csv
from autopilot.scenario import Scenario, load_scenario
from sim_bridge.offline import Flight, flight_metrics

EXIT_CHILD_DIED = 1


class Child:
    """A child process whose output lines are forwarded with a prefix."""

    def __init__(self, name: str, argv: list[str], quiet: bool = False):
        self.name = name
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, text=True, bufsize=1,
                                     start_new_session=True)
        self.quiet = quiet
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._forward, daemon=True)
        self._thread.start()

    def _forward(self) -> None:
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            if len(self.lines) < 2000:
                self.lines.append(line)
            if not self.quiet:
                print(f"[{self.name}] {line}", flush=True)

    def poll(self):
        return self.proc.poll()

    def stop(self, timeout: float = 5.0) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._thread.join(1.0)
        return self.proc.returncode


def connection_help(gcs_remote_ports: list[int]) -> str:
    qgc, api = (gcs_remote_ports + [None, None])[:2]
    lines = ["ground stations:"]
    if qgc:
        lines.append(f"  QGroundControl: UDP {qgc} (its default; the vehicle sends there)")
        lines.append(f"  MAVProxy:       mavproxy.py --master=udpin:127.0.0.1:{qgc}")
    if api:
        lines.append(f"  MAVSDK:         udpin://0.0.0.0:{api}")
        lines.append(f"  pymavlink:      mavutil.mavlink_connection('udpin:127.0.0.1:{api}')")
        lines.append(f"  octo-gcs:       octo-gcs --connect udpin:127.0.0.1:{api} status")
    return "\n".join(lines)


def fill_true_effectiveness(log: dict, scenario: Scenario) -> None:
    """``w_true`` as the simulator applies the schedule: from the first control step at or
    after each fault's time (a stuck rotor's effectiveness is unknown: NaN)."""
    t = log["t"]
    w = np.ones((len(t), 8))
    for fault in scenario.faults:
        after = t >= fault.t - 1e-9
        value = fault.true_effectiveness
        w[after, fault.rotor - 1] = np.nan if value is None else value
    for i in range(8):
        log[f"w_true{i + 1}"] = w[:, i]


def flight_from_log(path: Path, scenario: Scenario, seed: int) -> Flight:
    log = read_csv_log(path)
    if len(log.get("t", ())) == 0:
        raise RuntimeError(f"the flight log {path} is empty: nothing was flown")
    fill_true_effectiveness(log, scenario)
    final = tuple(float(log[c][-1]) for c in COLUMNS[1:13])
    return Flight(scenario, seed, log, final, len(log["t"]))


def free_port_offset(sitl, start: int = 1000, stop: int = 9000, step: int = 37) -> int:
    """An offset that makes every port ``octo-sitl --port-offset`` would use free now."""
    bases = [sitl.sim.port] + [p for link in sitl.gcs_links
                               for p in (link.local_port, link.remote.port)]
    for off in range(start, stop, step):
        socks = []
        try:
            for base in bases:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + off))
            return off
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no block of free UDP ports")


def pin_cpus(controller_pid: int, simulator_pid: int) -> None:
    """Give the flight controller a CPU of its own (the last one allowed) and the simulator
    and this supervisor the others, so that nothing preempts the controller's loop;
    nothing on one CPU."""
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        return
    try:
        os.sched_setaffinity(controller_pid, {cpus[-1]})
        os.sched_setaffinity(simulator_pid, set(cpus[:-1]))
        os.sched_setaffinity(0, set(cpus[:-1]))
    except OSError:
        pass          # a process already gone is reported by the supervision loop


#: The profile of a flight flown from a ground station (no scenario): it has a ground,
#: and the simulator starts resting on it with the rotors stopped.
GCS_PROFILE = "realistic"


class Sitl:
    def __init__(self, args):
        self.args = args
        self.sitl = load_sitl(args.params)
        self.scenario = load_scenario(args.scenario, args.params) if args.scenario else None
        # without a scenario: a flight from the ground, on the realistic plant
        self.profile = args.profile or (self.scenario.profile if self.scenario
                                        else GCS_PROFILE)
        self.params = load_params(args.params, profile=self.profile)
        off = args.port_offset
        self.sim_port = self.sitl.sim.port + off
        self.gcs = [(link.local_port + off, link.remote.host, link.remote.port + off)
                    for link in self.sitl.gcs_links]
        self.children: list[Child] = []
        self.stopping = False

    # ---------------------------------------------------------------- argv
    def _common(self, twin: bool) -> list[str]:
        a = self.args
        argv = ["--profile", self.profile]
        if a.params:
            argv += ["--params", a.params]
        if self.scenario:
            argv += ["--scenario", a.scenario]
            if twin:
                argv += ["--twin"]
        if a.lockstep:
            argv += ["--lockstep"]
        return argv

    def sim_argv(self, twin: bool) -> list[str]:
        a = self.args
        argv = [sys.executable, "-m", "sim_bridge.cli", "run", "--port", str(self.sim_port),
                *self._common(twin)]
        if a.seed is not None:
            argv += ["--seed", str(a.seed)]
        if "--lockstep" in argv:
            argv += ["--speedup", a.speedup]
        return argv

    def autopilot_argv(self, twin: bool, log: Path | None, stats: str | None) -> list[str]:
        gcs = ",".join(f"{lp}:{host}:{rp}" for lp, host, rp in self.gcs)
        argv = [sys.executable, "-m", "autopilot.cli.autopilot",
                "--sim", f"127.0.0.1:{self.sim_port}", "--gcs-ports", gcs, *self._common(twin)]
        if log:
            argv += ["--log", str(log)]
        if stats:
            argv += ["--stats-json", stats]
        if self.args.param_file and not twin:
            argv += ["--param-file", self.args.param_file]
        if self.args.tlog_dir and not twin:
            argv += ["--tlog-dir", self.args.tlog_dir]
        return argv

    # ----------------------------------------------------------------- run
    def fly(self, twin: bool, log: Path | None, stats: str | None) -> int:
        """Run both processes until the controller finishes (or something dies)."""
        quiet = twin
        sim = Child("sim", self.sim_argv(twin), quiet)
        self.children = [sim]
        time.sleep(0.2)
        fc = Child("fc", self.autopilot_argv(twin, log, stats), quiet)
        self.children.append(fc)
        if self.args.pin:
            pin_cpus(fc.proc.pid, sim.proc.pid)
        try:
            while True:
                if self.stopping:
                    return 0
                rc_fc, rc_sim = fc.poll(), sim.poll()
                if rc_sim is not None and not (rc_fc is not None and rc_fc == 0):
                    print(f"octo-sitl: octo-sim exited unexpectedly (code {rc_sim}); "
                          "stopping octo-autopilot", file=sys.stderr, flush=True)
                    return EXIT_CHILD_DIED
                if rc_fc is not None:
                    if rc_fc != 0 or (self.scenario is None):
                        print(f"octo-sitl: octo-autopilot exited unexpectedly (code {rc_fc});"
                              " stopping octo-sim", file=sys.stderr, flush=True)
                        return EXIT_CHILD_DIED
                    return 0
                time.sleep(0.05)
        finally:
            for child in reversed(self.children):
                child.stop()
            self.children = []

    def run(self) -> int:
        a = self.args

        def stop(signum, frame):
            self.stopping = True
        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGTERM, stop)
        mode = "lockstep" if a.lockstep else "real time"
        what = f"scenario {self.scenario.name}" if self.scenario else "no scenario (GCS control)"
        print(f"octo-sitl: {what}, profile {self.profile}, {mode}; simulator on UDP "
              f"{self.sim_port}", flush=True)
        print(connection_help([rp for _, _, rp in self.gcs]), flush=True)
        with tempfile.TemporaryDirectory(prefix="octo-sitl-") as tmp:
            log = Path(tmp) / "flight.csv" if self.scenario else None
            wall0 = time.perf_counter()
            rc = self.fly(False, log, a.stats_json)
            wall = time.perf_counter() - wall0
            if rc != 0 or self.scenario is None or self.stopping:
                return rc
            flight = flight_from_log(log, self.scenario, self._seed())
            twin = None
            if self.scenario.faults and a.twin is not False and (a.lockstep or a.twin):
                print("octo-sitl: flying the fault-free twin", flush=True)
                twin_log = Path(tmp) / "twin.csv"
                rc = self.fly(True, twin_log, None)
                if rc != 0 or self.stopping:
                    return rc
                twin = flight_from_log(twin_log, self.scenario.fault_free_twin(), self._seed())
            self.report(flight, twin, wall)
        return 0

    def _seed(self) -> int:
        return self.args.seed if self.args.seed is not None else self.scenario.seed

    def report(self, flight: Flight, twin: Flight | None, wall: float) -> None:
        a = self.args
        result = flight_metrics(flight, self.params, twin)
        result["wall_s"] = round(wall, 3)
        result["rtf"] = round(result["duration_s"] / wall, 2) if wall > 0 else None
        result["rtf_includes_twin"] = False
        result["mode"] = "lockstep" if a.lockstep else "realtime"
        if a.log:
            write_csv(a.log, COLUMNS, np.column_stack([flight.log[c] for c in COLUMNS]))
        if a.plot:
            from gcs_tools.figures import write_figures
            from sim_bridge.cli import fault_events
            write_figures(a.plot, flight.log, twin.log if twin else None,
                          title=f"{flight.scenario.name} ({self.profile}, SITL)",
                          events=fault_events(flight.scenario.faults))
        if a.stats_json and os.path.exists(a.stats_json):
            result["timing"] = json.loads(Path(a.stats_json).read_text())
        write_json(result, a.json)


@guarded
def main(argv=None) -> int:
    """Start the simulator and the flight controller and fly."""
    ap = OneLineParser(prog="octo-sitl", description=main.__doc__)
    ap.add_argument("--scenario", help="fly this scenario (e.g. paper/r2468); without it the "
                                       "vehicle waits for a ground station")
    ap.add_argument("--profile", help="plant profile (default: the scenario's, else "
                                      f"{GCS_PROFILE})")
    ap.add_argument("--seed", type=seed_arg, help="seed for gusts and noise")
    ap.add_argument("--params", metavar="DIR", help="parameter directory (default: shipped)")
    ap.add_argument("--lockstep", action="store_true",
                    help="the simulator steps only with the controls for each step")
    ap.add_argument("--speedup", default="1",
                    help="lockstep pace: a factor of real time, or 'max'")
    ap.add_argument("--twin", action=argparse.BooleanOptionalAction, default=None,
                    help="also fly the fault-free twin (default: in lockstep only)")
    ap.add_argument("--pin", action=argparse.BooleanOptionalAction, default=True,
                    help="pin the controller and the simulator to separate CPUs (default)")
    ap.add_argument("--port-offset", type=int, default=0, metavar="N",
                    help="add N to every UDP port (several SITLs side by side)")
    ap.add_argument("--json", metavar="OUT", help="metrics JSON here ('-' = stdout, default)")
    ap.add_argument("--log", metavar="FILE.csv", help="write the flight's CSV log")
    ap.add_argument("--plot", metavar="DIR", help="write paper-style figures")
    ap.add_argument("--stats-json", metavar="FILE", help="the controller's timing statistics")
    ap.add_argument("--tlog-dir", metavar="DIR", default="logs",
                    help="the flight controller writes a telemetry log (.tlog) per flight "
                         "here (default: logs; '' for none)")
    ap.add_argument("--param-file", metavar="FILE",
                    help="keep the controller's MAVLink parameters in FILE across runs")
    args = ap.parse_args(argv)
    try:
        speedup_arg(args.speedup)
    except argparse.ArgumentTypeError as exc:
        ap.error(f"argument --speedup: {exc}")
    if not 0 <= args.port_offset <= 10000:
        ap.error("--port-offset must be in 0..10000")
    return Sitl(args).run()


if __name__ == "__main__":
    sys.exit(main())
