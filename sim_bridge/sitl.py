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
in real time.  With ``--sim-link-faults`` an ``octo-relay`` runs as a third child
between the controller and the simulator and impairs their link (loss, duplication,
reordering, delay; :mod:`sim_bridge.relay`); its counters join the metrics JSON.

Owns: the children of octo-sitl and their output.
Must not: fly or control anything itself, except the in-process twin.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from octo_common.cli import (
    OneLineParser,
    guarded,
    positive_arg,
    seed_arg,
    speedup_arg,
    write_json,
)
from octo_common.flight_log import COLUMNS, ESTIMATE_COLUMNS, read_csv_log, write_csv
from octo_common.loss import ground_contact_speed
from octo_common.metrics import Flight, comparison_block, flight_metrics
from octo_common.params import load_params
from octo_common.scenario import Scenario, load_scenario
from octo_common.sitl_config import load_sitl
from octo_common.status_line import STATUS_PREFIX, LiveLine
from sim_bridge.relay import FaultSpec, parse_fault_spec

EXIT_CHILD_DIED = 1
#: How long octo-sitl waits for octo-relay to say where it listens (s).
RELAY_STARTUP_S = 10.0
_RELAY_LISTENING = re.compile(r"octo-relay: listening on [0-9.]+:(\d+)")


#: How the flight controller's status lines start in its output.
FC_STATUS = f"octo-autopilot: {STATUS_PREFIX}"


class Child:
    """A child process whose output lines are forwarded with a prefix (through
    ``display``: the controller's status lines become the live status line)."""

    def __init__(self, name: str, argv: list[str], quiet: bool = False,
                 display: LiveLine | None = None):
        self.name = name
        self.display = display or LiveLine()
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
            if line.startswith(FC_STATUS):
                if not self.quiet:
                    text = line[len(FC_STATUS):]
                    self.display.status(text, plain=f"[{self.name}] {STATUS_PREFIX}{text}")
                continue
            if len(self.lines) < 2000:
                self.lines.append(line)
            if not self.quiet:
                self.display.line(f"[{self.name}] {line}")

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


def cpu_plan(cpus) -> tuple[set, set] | None:
    """The controller's CPU (the last one allowed) and everyone else's (the others); None
    on one CPU."""
    cpus = sorted(cpus)
    if len(cpus) < 2:
        return None
    return {cpus[-1]}, set(cpus[:-1])


def pin_cpus(cpus, controller_pid: int, simulator_pid: int, *other_pids: int) -> None:
    """Give the flight controller a CPU of its own and the simulator (with ``other_pids``,
    the relay) and this supervisor the others, so that nothing preempts the controller's
    loop; nothing on one CPU.  ``cpus`` is the set octo-sitl was started with (not the
    narrowed one it runs on after a first flight)."""
    plan = cpu_plan(cpus)
    if plan is None:
        return
    controller, others = plan
    try:
        os.sched_setaffinity(controller_pid, controller)
        for pid in (simulator_pid, *other_pids):
            os.sched_setaffinity(pid, others)
        os.sched_setaffinity(0, others)
    except OSError:
        pass          # a process already gone is reported by the supervision loop


def affinity_of(pid: int) -> str:
    try:
        return ",".join(map(str, sorted(os.sched_getaffinity(pid))))
    except OSError:
        return "-"


#: The profile of a flight flown from a ground station (no scenario): it has a ground,
#: and the simulator starts resting on it with the rotors stopped; the controller flies
#: on its EKF from the simulated sensors, as a real vehicle does (it arms once the
#: estimator has converged, about 20 s after the start).
GCS_PROFILE = "realistic_ekf"


class Sitl:
    def __init__(self, args):
        self.args = args
        self.sitl = load_sitl(args.params)
        self.scenario = load_scenario(args.scenario, args.params) if args.scenario else None
        # without a scenario: a flight from the ground, on the realistic plant and sensors
        self.profile = args.profile or (self.scenario.profile if self.scenario
                                        else GCS_PROFILE)
        self.params = load_params(args.params, profile=self.profile, rate_hz=args.rate)
        off = args.port_offset
        self.sim_port = self.sitl.sim.port + off
        self.gcs = [(link.local_port + off, link.remote.host, link.remote.port + off)
                    for link in self.sitl.gcs_links]
        self.children: list[Child] = []
        self.cpus = frozenset(os.sched_getaffinity(0))
        self.display = LiveLine()
        self.stopping = False
        self.faults: FaultSpec | None = args.sim_link_faults
        self.relay_stats: dict = {}          # "flight" / "twin" -> the relay's counters
        self.sim_lines: dict = {}            # twin? -> the simulator's output lines

    def note(self, text: str, error: bool = False) -> None:
        """A line of octo-sitl's own (above the live status line on a terminal)."""
        if self.display.tty or not error:
            for line in text.splitlines():
                self.display.line(line)
        else:
            print(text, file=sys.stderr, flush=True)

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
        if a.rate is not None:
            argv += ["--rate", f"{a.rate:g}"]
        return argv

    def sim_argv(self, twin: bool) -> list[str]:
        a = self.args
        argv = [sys.executable, "-m", "sim_bridge.cli", "run", "--port", str(self.sim_port),
                *self._common(twin)]
        if a.seed is not None:
            argv += ["--seed", str(a.seed)]
        if "--lockstep" in argv:
            argv += ["--speedup", a.speedup]
        if a.sim_signing_key:
            argv += ["--signing-key", a.sim_signing_key]
        return argv

    def relay_argv(self, stats: Path | None) -> list[str]:
        """octo-relay between the controller and the simulator, on any free port."""
        argv = [sys.executable, "-m", "sim_bridge.relay", "--listen", "127.0.0.1:0",
                "--to", f"127.0.0.1:{self.sim_port}", *self.faults.relay_arguments()]
        if self.faults.seed is None:
            seed = self.args.seed if self.args.seed is not None else (
                self.scenario.seed if self.scenario else None)
            if seed is not None:
                argv += ["--seed", str(seed)]
        if stats:
            argv += ["--stats-json", str(stats)]
        return argv

    def start_relay(self, quiet: bool, stats: Path | None) -> tuple[Child, int | None]:
        """Start octo-relay; returns it and the port it listens on (None: it did not
        start)."""
        relay = Child("relay", self.relay_argv(stats), quiet, self.display)
        self.children.append(relay)
        end = time.monotonic() + RELAY_STARTUP_S
        while time.monotonic() < end:
            for line in list(relay.lines):
                match = _RELAY_LISTENING.match(line)
                if match:
                    return relay, int(match.group(1))
            if relay.poll() is not None:
                break
            time.sleep(0.02)
        relay.stop()
        self.note(f"octo-sitl: octo-relay did not start (code {relay.proc.returncode}): "
                  + " / ".join(relay.lines[-3:]), error=True)
        return relay, None

    def autopilot_argv(self, twin: bool, log: Path | None, stats: str | None,
                       sim_port: int | None = None) -> list[str]:
        gcs = ",".join(f"{lp}:{host}:{rp}" for lp, host, rp in self.gcs)
        argv = [sys.executable, "-m", "autopilot.cli.autopilot",
                "--sim", f"127.0.0.1:{sim_port or self.sim_port}", "--gcs-ports", gcs,
                *self._common(twin)]
        if log:
            argv += ["--log", str(log)]
        if stats:
            argv += ["--stats-json", stats]
        if self.args.param_file and not twin:
            argv += ["--param-file", self.args.param_file]
        if self.args.tlog_dir and not twin:
            argv += ["--tlog-dir", self.args.tlog_dir]
        if self.args.signing_key:
            argv += ["--signing-key", self.args.signing_key]
        if self.args.signing_trusted_port is not None:
            argv += ["--signing-trusted-port",
                     str(self.args.signing_trusted_port + self.args.port_offset)]
        if self.args.sim_signing_key:
            argv += ["--sim-signing-key", self.args.sim_signing_key]
        if self.args.busy_wait:
            argv += ["--busy-wait"]
        argv += ["--status-lines"] if not (twin or self.args.quiet) else ["--quiet"]
        return argv

    # ----------------------------------------------------------------- run
    def fly(self, twin: bool, log: Path | None, stats: str | None,
            relay_stats: Path | None = None) -> int:
        """Run both processes (and the relay, with --sim-link-faults) until the controller
        finishes (or something dies)."""
        quiet = twin
        sim = Child("sim", self.sim_argv(twin), quiet, self.display)
        self.children = [sim]
        relay = relay_port = None
        try:
            if self.faults is not None:
                relay, relay_port = self.start_relay(quiet, relay_stats)
                if relay_port is None:
                    return EXIT_CHILD_DIED
            else:
                time.sleep(0.2)
            fc = Child("fc", self.autopilot_argv(twin, log, stats, relay_port), quiet,
                       self.display)
            self.children.append(fc)
            if self.args.pin:
                pin_cpus(self.cpus, fc.proc.pid, sim.proc.pid,
                         *([relay.proc.pid] if relay else []))
                self.note(f"octo-sitl: CPUs: octo-autopilot {affinity_of(fc.proc.pid)}, "
                          f"octo-sim {affinity_of(sim.proc.pid)}")
            while True:
                if self.stopping:
                    return 0
                rc_fc, rc_sim = fc.poll(), sim.poll()
                if rc_sim is not None and not (rc_fc is not None and rc_fc == 0):
                    self.note(f"octo-sitl: octo-sim exited unexpectedly (code {rc_sim}); "
                              "stopping octo-autopilot", error=True)
                    return EXIT_CHILD_DIED
                rc_relay = relay.poll() if relay is not None else None
                if rc_relay is not None and not (rc_fc is not None and rc_fc == 0):
                    self.note(f"octo-sitl: octo-relay exited unexpectedly (code {rc_relay}); "
                              "stopping octo-autopilot and octo-sim", error=True)
                    return EXIT_CHILD_DIED
                if rc_fc is not None:
                    if rc_fc != 0 or (self.scenario is None):
                        self.note(f"octo-sitl: octo-autopilot exited unexpectedly "
                                  f"(code {rc_fc}); stopping octo-sim", error=True)
                        return EXIT_CHILD_DIED
                    return 0
                time.sleep(0.05)
        finally:
            for child in reversed(self.children):
                child.stop()
            self.children = []
            self.sim_lines[twin] = sim.lines
            if relay_stats is not None and relay_stats.exists():
                self.relay_stats["twin" if twin else "flight"] = json.loads(
                    relay_stats.read_text())

    def run(self) -> int:
        a = self.args

        def stop(signum, frame):
            self.stopping = True
        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGTERM, stop)
        mode = "lockstep" if a.lockstep else "real time"
        what = f"scenario {self.scenario.name}" if self.scenario else "no scenario (GCS control)"
        self.note(f"octo-sitl: {what}, profile {self.profile}, {mode}; simulator on UDP "
                  f"{self.sim_port}")
        if self.faults is not None:
            self.note(f"octo-sitl: the simulator link runs through octo-relay: "
                      f"{self.faults.impairment.describe()}")
        self.note(connection_help([rp for _, _, rp in self.gcs]))
        with tempfile.TemporaryDirectory(prefix="octo-sitl-") as tmp:
            log = Path(tmp) / "flight.csv" if self.scenario else None
            relay_stats = Path(tmp) / "relay.json" if self.faults else None
            wall0 = time.perf_counter()
            rc = self.fly(False, log, a.stats_json, relay_stats)
            wall = time.perf_counter() - wall0
            if rc != 0 or self.scenario is None or self.stopping:
                return rc
            self.display.close()
            flight = self._flight_from_log(log, self.scenario)
            if flight is None:
                return EXIT_CHILD_DIED
            twin = twin_how = None
            if self.scenario.faults and a.twin is not False:
                if a.lockstep or a.twin:
                    self.note("octo-sitl: flying the fault-free twin the same way")
                    twin_log = Path(tmp) / "twin.csv"
                    rc = self.fly(True, twin_log, None,
                                  Path(tmp) / "relay-twin.json" if self.faults else None)
                    if rc != 0 or self.stopping:
                        return rc
                    twin = self._flight_from_log(twin_log, self.scenario.fault_free_twin())
                    if twin is None:
                        return EXIT_CHILD_DIED
                    twin_how = ("flown the same way, in lockstep" if a.lockstep
                                else "flown the same way, in real time")
                else:
                    self.note("octo-sitl: flying the fault-free twin in process")
                    twin = self.fly_twin_in_process()
                    twin_how = "flown in process with the same core, no network"
            self.report(flight, twin, wall, twin_how)
        return 0

    def _flight_from_log(self, log: Path, scenario: Scenario) -> Flight | None:
        """The flight the controller logged; None, said, when its log is missing, empty
        or unreadable (a controller that exited 0 without flying)."""
        try:
            return flight_from_log(log, scenario, self._seed())
        except (ValueError, RuntimeError) as exc:
            self.note(f"octo-sitl: octo-autopilot exited without a flight to report: {exc}",
                      error=True)
            return None

    def fly_twin_in_process(self) -> Flight:
        """The fault-free twin in this process (seconds, not a second real-time flight):
        the same core, plant, seed and schedule, without the network."""
        from sim_bridge.offline import fly
        twin = self.scenario.fault_free_twin()
        return fly(twin, self.params, self._seed())

    def _seed(self) -> int:
        return self.args.seed if self.args.seed is not None else self.scenario.seed

    def report(self, flight: Flight, twin: Flight | None, wall: float,
               twin_how: str | None = None) -> None:
        a = self.args
        result = flight_metrics(flight, self.params, twin)
        if result["lost"] and result["impact_speed_mps"] is None:
            # a lost vehicle on the ground: the simulator said how fast it hit
            result["impact_speed_mps"] = ground_contact_speed(self.sim_lines.get(False, ()))
        if twin is not None:
            result["twin_flown"] = twin_how
            how = "real time" if not a.lockstep else "lockstep"
            self.note(f"octo-sitl: the flight through both processes, in {how}:")
            for line in comparison_block(result, f"twin {twin_how}"):
                self.note("  " + line)
        result["wall_s"] = round(wall, 3)
        result["rtf"] = round(result["duration_s"] / wall, 2) if wall > 0 else None
        result["rtf_includes_twin"] = False
        result["mode"] = "lockstep" if a.lockstep else "realtime"
        if a.log:
            columns = COLUMNS + tuple(c for c in ESTIMATE_COLUMNS if c in flight.log)
            write_csv(a.log, columns, np.column_stack([flight.log[c] for c in columns]))
        if a.plot:
            from octo_common.figures import fault_events, write_figures
            write_figures(a.plot, flight.log, twin.log if twin else None,
                          title=f"{flight.scenario.name} ({self.profile}, SITL)",
                          events=fault_events(flight.scenario.faults))
        if a.stats_json and os.path.exists(a.stats_json):
            result["timing"] = json.loads(Path(a.stats_json).read_text())
        if self.faults is not None:
            result["sim_link_faults"] = {"impairment": dataclasses.asdict(
                self.faults.impairment), **self.relay_stats}
        write_json(result, a.json)


def sim_link_faults_arg(text: str) -> FaultSpec:
    try:
        return parse_fault_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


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
    ap.add_argument("--rate", type=positive_arg, metavar="HZ",
                    help="control-loop rate of the flight controller (default: rate_hz of "
                         "params/controller.yaml, 400; e.g. 1000)")
    ap.add_argument("--twin", action=argparse.BooleanOptionalAction, default=None,
                    help="fly the fault-free twin the same way, through both processes "
                         "(default: in lockstep; in real time the twin is flown in process "
                         "after the flight, --no-twin skips it)")
    ap.add_argument("--quiet", action="store_true",
                    help="no live status line (the controller's state, twice a second)")
    ap.add_argument("--busy-wait", action="store_true",
                    help="in real time, the flight controller spins for the whole period "
                         "instead of sleeping (octo-autopilot --busy-wait): a CPU fully "
                         "used, fewer late wakes on a virtual machine")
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
    ap.add_argument("--signing-key", metavar="FILE",
                    help="the flight controller's MAVLink 2 signing key for its GCS links "
                         "(octo-autopilot --signing-key)")
    ap.add_argument("--signing-trusted-port", type=int, metavar="PORT",
                    help="take SETUP_SIGNING on the GCS link with this local port "
                         "(octo-autopilot --signing-trusted-port; before --port-offset)")
    ap.add_argument("--sim-signing-key", metavar="FILE",
                    help="sign the simulator link both ways with this key file")
    ap.add_argument("--sim-link-faults", type=sim_link_faults_arg, metavar="SPEC",
                    help="run the simulator link through octo-relay, impaired both ways: "
                         "SPEC is loss=P,dup=P,reorder=P[,delay_ms=D,jitter_ms=J,"
                         "hold_ms=H,seed=N] (any subset; e.g. "
                         "loss=0.2,dup=0.05,reorder=0.05); the seed defaults to the "
                         "flight's; the relay's counters are in the metrics JSON "
                         "(sim_link_faults)")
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
