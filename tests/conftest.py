"""Fixtures and helpers shared by the tests; the real-process ones start the command-line
tools as OS processes on loopback and collect their output."""

import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from octo_common.params import load_params


@pytest.fixture(scope="session")
def paper_params():
    return load_params(profile="paper")


@pytest.fixture(scope="session")
def realistic_params():
    return load_params(profile="realistic")


def free_udp_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


class Proc:
    """A child process with its output collected line by line."""

    def __init__(self, argv):
        self.p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, bufsize=1, start_new_session=True)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, text: str, timeout: float, count: int = 1) -> bool:
        """True once `count` lines of the output hold `text` (False at the timeout)."""
        def seen() -> bool:
            return sum(text in line for line in self.lines) >= count
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if seen():
                return True
            if self.p.poll() is not None:
                time.sleep(0.1)
                return seen()
            time.sleep(0.02)
        return False

    def output(self) -> str:
        return "\n".join(self.lines)

    def stop(self, sig=signal.SIGTERM, timeout=10.0):
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self._t.join(2.0)
        return self.p.returncode


@pytest.fixture
def procs():
    started = []
    yield started
    for p in reversed(started):
        p.stop(signal.SIGKILL)


def start_sim(procs, port, *extra):
    p = Proc([sys.executable, "-m", "sim_bridge.cli", "run", "--port", str(port), *extra])
    procs.append(p)
    assert p.wait_for("listening", 10.0), p.output()
    return p


def start_autopilot(procs, sim_port, gcs_local, gcs_remote, *extra):
    p = Proc([sys.executable, "-m", "autopilot.cli.autopilot", "--sim", f"127.0.0.1:{sim_port}",
              "--gcs-ports", f"{gcs_local}:{gcs_remote}", *extra])
    procs.append(p)
    return p


def lockstep_args(speedup: str | None) -> tuple[tuple, tuple]:
    """The extra arguments of octo-sim and octo-autopilot for a lockstep flight at
    ``speedup`` ('max' or a number; None: real time, no extra arguments)."""
    if speedup is None:
        return (), ()
    return ("--lockstep", "--speedup", str(speedup)), ("--lockstep",)


def lockstep_speedup(request) -> str | None:
    """The speedup a test's ``lockstep`` marker asks for (None: the test flies in real
    time, unmarked or marked ``realtime``)."""
    if request.node.get_closest_marker("realtime") is not None:
        return None
    mark = request.node.get_closest_marker("lockstep")
    if mark is None:
        return None
    return str(mark.kwargs.get("speedup", mark.args[0] if mark.args else LOCKSTEP_SPEEDUP))


#: The default speedup of a ``lockstep`` test's vehicle: as fast as the two processes
#: answer each other.
LOCKSTEP_SPEEDUP = "max"


def _vehicle(procs, *profile, autopilot_args=(), lockstep: str | None = None):
    from octo_common.mavlink_udp import MavlinkUdp
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    gcs = MavlinkUdp(("127.0.0.1", gcs_remote), ("127.0.0.1", gcs_local), 255, 190)
    sim_extra, fc_extra = lockstep_args(lockstep)
    start_sim(procs, sim_port, *profile, *sim_extra)
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, *profile, *fc_extra,
                         *autopilot_args)
    assert fc.wait_for("simulator link up", 10.0), fc.output()
    gcs.autopilot = fc
    return gcs


@pytest.fixture
def vehicle(procs, request):
    """A disarmed octo-autopilot beside an octo-sim hovering in the paper's groundless
    world, and a GCS link to it (system 255, component 190) bound where the vehicle's GCS
    link sends.  In lockstep for a test marked ``lockstep`` (``speedup=``), else in real
    time."""
    gcs = _vehicle(procs, lockstep=lockstep_speedup(request))
    yield gcs
    gcs.close()


@pytest.fixture
def grounded_vehicle(procs, request):
    """As ``vehicle``, on the realistic profile: resting on the ground, rotors stopped."""
    gcs = _vehicle(procs, "--profile", "realistic", lockstep=lockstep_speedup(request))
    yield gcs
    gcs.close()


@pytest.fixture(scope="module")
def module_procs():
    """As ``procs``, for the processes a whole module shares."""
    started = []
    yield started
    for p in reversed(started):
        p.stop(signal.SIGKILL)


@pytest.fixture(scope="module")
def _shared_vehicle(module_procs):
    gcs = _vehicle(module_procs)
    yield gcs
    gcs.close()


@pytest.fixture
def shared_vehicle(_shared_vehicle):
    """One ``vehicle`` (real time, disarmed, hovering in the paper's world) for the tests
    of a module that only read it or ask it things that change nothing; what is waiting
    on its GCS link is drained before each test, and each test ends with the vehicle as
    it found it (the process still running)."""
    gcs = _shared_vehicle
    assert gcs.autopilot.p.poll() is None, gcs.autopilot.output()
    while gcs.receive_datagrams():
        pass
    yield gcs
    assert gcs.autopilot.p.poll() is None, gcs.autopilot.output()


#: Bounds of a binomial count that a correct implementation leaves with probability
#: 1e-6 (two-sided): tight enough to catch a wrong rate, never flaky.
BINOMIAL_ALPHA = 1e-6


def binomial_bounds(n: int, p: float) -> tuple[float, float]:
    from scipy import stats

    return stats.binom.interval(1.0 - BINOMIAL_ALPHA, n, p)


#: The share of a real-time flight's control periods the host may take from the
#: controller (``missed_by_host_stall`` of its statistics) before a bound on how it
#: flew is no longer the code's to meet: through a stall the vehicle flies on its last
#: command, whatever the code does.
HOST_STALL_SHARE = 0.05


def host_stall_reason(stats: dict) -> str | None:
    """Why a real-time flight's quality cannot be judged (None: it can): the host stopped
    the controller in more than HOST_STALL_SHARE of its periods (measured).  A test asks
    it when a bound on the flight failed: a bound that holds is judged whatever the host
    did."""
    stalled, cycles = stats["missed_by_host_stall"], stats["cycles"]
    if stalled > HOST_STALL_SHARE * (stalled + cycles):
        return (f"the host stopped the controller for {stalled} of {stalled + cycles} "
                f"periods (more than {HOST_STALL_SHARE:.0%}): how it flew through them is "
                f"not judged (what does not depend on it held)")
    return None
