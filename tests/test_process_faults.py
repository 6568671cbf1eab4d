"""Process faults with the processes real: a simulator or a controller killed with
SIGKILL and started again, a parameter file written while the controller is killed, and
logs that lose at most the last second."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import free_udp_ports, start_autopilot, start_sim
from pymavlink.dialects.v20 import ardupilotmega as M
from test_commands import collect, command

from octo_common.atomic_file import write_atomically
from octo_common.mavlink_udp import MavlinkUdp

ARM = M.MAV_CMD_COMPONENT_ARM_DISARM


def _gcs_link(gcs_local, gcs_remote):
    return MavlinkUdp(("127.0.0.1", gcs_remote), ("127.0.0.1", gcs_local), 255, 190)


def test_the_controller_recovers_when_the_simulator_comes_back(procs):
    """Killed mid-flight, the simulator is reported lost (CRITICAL, disarmed); started
    again (at its t = 0) it is taken as a restart: the link is up and the vehicle arms."""
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    gcs = _gcs_link(gcs_local, gcs_remote)
    sim = start_sim(procs, sim_port)
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote)
    assert fc.wait_for("simulator link up", 10.0), fc.output()
    assert command(gcs, ARM, 1.0)[0] == M.MAV_RESULT_ACCEPTED
    assert fc.wait_for("armed, holding", 2.0)
    time.sleep(1.0)
    sim.stop(signal.SIGKILL)
    assert fc.wait_for("simulator link lost", 2.0), fc.output()
    assert "disarmed" in fc.output()
    start_sim(procs, sim_port)
    assert fc.wait_for("simulator restarted", 5.0), fc.output()
    # the link-up notice follows the restart's in the same period; the output is read
    # line by line, so it is waited for rather than looked up at once
    assert fc.wait_for("simulator link up", 2.0, count=2), fc.output()
    ups = [line for line in fc.lines if "simulator link up" in line]
    assert len(ups) == 2, fc.output()
    assert command(gcs, ARM, 1.0)[0] == M.MAV_RESULT_ACCEPTED, fc.output()
    beats = [m for m in collect(gcs, 1.5) if m.get_type() == "HEARTBEAT"]
    assert beats and beats[-1].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert beats[-1].system_status == M.MAV_STATE_ACTIVE
    positions = [m for m in collect(gcs, 1.0) if m.get_type() == "LOCAL_POSITION_NED"]
    assert positions and all(abs(p.z) < 0.2 for p in positions)   # holding its hover again
    assert fc.p.poll() is None
    gcs.close()


def test_a_killed_controller_stops_the_motors_and_a_new_one_is_taken(procs):
    """SIGKILL of the controller: the simulator's motor timeout stops the motors; a
    controller started again (from another port) is taken once the old one is silent."""
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    sim = start_sim(procs, sim_port, "--scenario", "sitl/hover")
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--scenario", "sitl/hover")
    assert fc.wait_for("armed, flying", 10.0), fc.output()
    time.sleep(0.5)
    fc.stop(signal.SIGKILL)
    killed = time.monotonic()
    assert sim.wait_for("motor timeout", 2.0), sim.output()
    assert time.monotonic() - killed < 0.1 + 0.5
    fc2 = start_autopilot(procs, sim_port, gcs_local, gcs_remote)
    assert fc2.wait_for("simulator link up", 5.0), fc2.output() + "\n" + sim.output()
    assert sim.wait_for("controller connected from", 2.0, count=2), sim.output()
    connects = [line for line in sim.lines if "controller connected from" in line]
    assert len(connects) == 2, sim.output()
    assert sim.p.poll() is None


_WRITER = r"""
import sys
from octo_common.atomic_file import write_atomically
path = sys.argv[1]
i = 0
while True:
    i += 1
    write_atomically(path, "".join(f"P{j}: {i}\n" for j in range(200)) + f"END: {i}\n")
"""


def test_a_parameter_file_survives_sigkill_at_any_moment(tmp_path):
    """A process saving a table over and over, killed at random moments: the file is
    always one whole table (old or new), never a torn one."""
    path = tmp_path / "params.txt"
    write_atomically(path, "".join(f"P{j}: 0\n" for j in range(200)) + "END: 0\n")
    rng = __import__("random").Random(7)
    seen = set()
    for _ in range(20):
        p = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)])
        time.sleep(0.15 + rng.random() * 0.2)
        p.send_signal(signal.SIGKILL)
        p.wait()
        lines = path.read_text().splitlines()
        assert len(lines) == 201, len(lines)
        values = {line.split(": ")[1] for line in lines}
        assert len(values) == 1 and lines[-1].startswith("END: ")
        seen.add(lines[-1])
    assert len(seen) > 1                       # the kills did land between saves
    leftovers = [f for f in os.listdir(tmp_path) if f != "params.txt"]
    # a kill between the temporary file's creation and its rename leaves that file
    # behind; it is never the table
    assert all(f.startswith(".params.txt.") and f.endswith(".tmp") for f in leftovers)


def test_parameter_sets_survive_a_controller_killed_right_after(procs, tmp_path):
    """PARAM_SET answered, then SIGKILL: the controller started again has the value."""
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    gcs = _gcs_link(gcs_local, gcs_remote)
    param_file = tmp_path / "params.txt"
    start_sim(procs, sim_port)
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--param-file", str(param_file))
    assert fc.wait_for("simulator link up", 10.0), fc.output()
    gcs.send(M.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 3.25, M.MAV_PARAM_TYPE_REAL32))
    answers = [m for m in collect(gcs, 0.5) if m.get_type() == "PARAM_VALUE"
               and m.param_id == "MPC_XY_CRUISE"]
    assert answers and answers[-1].param_value == pytest.approx(3.25)
    fc.stop(signal.SIGKILL)
    assert "MPC_XY_CRUISE: 3.25" in param_file.read_text()
    fc2 = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--param-file", str(param_file))
    assert fc2.wait_for("simulator link up", 10.0), fc2.output()
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"MPC_XY_CRUISE", -1))
    answers = [m for m in collect(gcs, 0.5) if m.get_type() == "PARAM_VALUE"
               and m.param_id == "MPC_XY_CRUISE"]
    assert answers and answers[-1].param_value == pytest.approx(3.25)
    gcs.close()


def _tlog_last_stamp(path: Path) -> float:
    """The time stamp (s, UNIX) of the last whole record of a tlog."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(path))
    last = None
    while True:
        m = log.recv_match()
        if m is None:
            break
        last = m._timestamp
    return last


def test_a_killed_controller_loses_at_most_the_last_second_of_its_logs(procs, tmp_path):
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    gcs = _gcs_link(gcs_local, gcs_remote)
    csv_log = tmp_path / "fc.csv"
    start_sim(procs, sim_port)
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--tlog-dir", str(tmp_path),
                         "--log", str(csv_log))
    assert fc.wait_for("simulator link up", 10.0), fc.output()
    assert command(gcs, ARM, 1.0)[0] == M.MAV_RESULT_ACCEPTED
    armed = time.monotonic()
    assert fc.wait_for("armed, holding", 2.0)
    collect(gcs, 3.0)
    fc.stop(signal.SIGKILL)
    killed, killed_unix = time.monotonic(), time.time()
    tlogs = list(tmp_path.glob("*.tlog"))
    assert len(tlogs) == 1
    assert killed_unix - _tlog_last_stamp(tlogs[0]) <= 1.0
    rows = [r for r in csv_log.read_text().splitlines()[1:] if r.count(",") > 50]
    assert rows
    # the rows are stamped with the flight time since arming (400 Hz): at most the last
    # second is missing
    assert (killed - armed) - float(rows[-1].split(",")[0]) <= 1.0
    gcs.close()


def test_rows_written_before_the_loop_went_quiet_reach_the_disk(procs, tmp_path):
    """Armed, then disarmed (no more rows): a kill 1.5 s later loses none of the rows."""
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    gcs = _gcs_link(gcs_local, gcs_remote)
    csv_log = tmp_path / "fc.csv"
    start_sim(procs, sim_port)
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--log", str(csv_log))
    assert fc.wait_for("simulator link up", 10.0), fc.output()
    arm_sent = time.monotonic()
    assert command(gcs, ARM, 1.0)[0] == M.MAV_RESULT_ACCEPTED
    collect(gcs, 1.0)
    disarm_sent = time.monotonic()
    assert command(gcs, ARM, 0.0, 21196.0)[0] == M.MAV_RESULT_ACCEPTED     # forced
    collect(gcs, 1.5)
    fc.stop(signal.SIGKILL)
    rows = [r for r in csv_log.read_text().splitlines()[1:] if r.count(",") > 50]
    assert rows
    # the last row is the last control step before the disarm (each command is taken
    # within a few periods of being sent)
    assert float(rows[-1].split(",")[0]) >= (disarm_sent - arm_sent) - 0.1
    gcs.close()


def test_the_controller_killed_while_saving_leaves_a_whole_parameter_file(procs, tmp_path):
    """A ground station sets parameters as fast as they are answered (each accepted set
    is a save); the controller is killed at random moments: its file always loads, whole,
    into a table, and holds one of the values set."""
    from autopilot.parameters import ParameterTable
    from octo_common.params import load_params
    from octo_common.sitl_config import load_sitl
    rng = __import__("random").Random(3)
    param_file = tmp_path / "params.txt"
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    start_sim(procs, sim_port)
    values = [1.5 + 0.25 * i for i in range(8)]
    seen = set()
    for _ in range(4):
        gcs = _gcs_link(gcs_local, gcs_remote)
        fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--param-file",
                             str(param_file))
        assert fc.wait_for("simulator link up", 10.0), fc.output()
        end = time.monotonic() + 0.5 + rng.random()
        i = 0
        while time.monotonic() < end:
            gcs.send(M.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", values[i % 8],
                                                 M.MAV_PARAM_TYPE_REAL32))
            gcs.send(M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", values[i % 8],
                                                 M.MAV_PARAM_TYPE_REAL32))
            i += 1
            time.sleep(0.002)
        fc.stop(signal.SIGKILL)
        gcs.close()
        table = ParameterTable(load_params(), load_sitl())
        table.load(param_file)                        # raises on a torn file
        seen.add(table.get("MPC_XY_CRUISE"))
        assert table.get("MPC_XY_CRUISE") in values and table.get("MIS_TAKEOFF_ALT") in values
    assert len(seen) > 1
