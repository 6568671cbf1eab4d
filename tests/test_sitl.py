"""The two-process SITL, with real processes on loopback and free ports.

Each test starts ``octo-sim`` and ``octo-autopilot`` (or ``octo-sitl``) as OS
processes and talks to them over real UDP with pymavlink; nothing is mocked.
"""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import Proc, free_udp_ports, start_autopilot, start_sim
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from octo_common.flight_log import read_csv_log
from octo_common.mavlink_udp import MavlinkUdp
from octo_common.params import load_params
from octo_common.scenario import load_scenario
from octo_common.sitl_config import load_sitl
from sim_bridge.offline import fly
from sim_bridge.sitl import free_port_offset as sitl_free_port_offset


def free_port_offset() -> int:
    """An offset that makes every default SITL port free right now (random start, so that
    tests running side by side pick different blocks)."""
    start = int(np.random.default_rng().integers(1000, 8000))
    try:
        return sitl_free_port_offset(load_sitl(), start=start)
    except RuntimeError:
        pytest.skip("no free block of UDP ports")


def test_hover_through_two_processes(procs, tmp_path):
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    gcs = MavlinkUdp(("127.0.0.1", gcs_remote), None, 255, 190)
    start_sim(procs, sim_port, "--scenario", "sitl/hover")
    log, stats = tmp_path / "fc.csv", tmp_path / "stats.json"
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--scenario", "sitl/hover",
                         "--duration", "6", "--log", str(log), "--stats-json", str(stats))
    seen = set()
    end = time.monotonic() + 20.0
    while fc.p.poll() is None and time.monotonic() < end:
        for msgs, _ in gcs.receive():
            seen.update(m.get_type() for m in msgs)
        time.sleep(0.01)
    assert fc.p.wait(5) == 0, fc.output()
    assert "armed, flying sitl/hover" in fc.output()
    assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT"} <= seen
    data = read_csv_log(log)
    s = json.loads(stats.read_text())
    assert s["mode"] == "realtime" and s["finished"] is True
    # the flight ended at its duration, and the log holds every period flown before it
    # (how far the last logged state is from 6 s is the host's timing, not the log's)
    assert s["finished_at_s"] >= 6.0 - 1e-9
    assert len(data["t"]) == s["armed_cycles"] and s["log_rows_dropped"] == 0
    assert np.all(np.diff(data["t"]) >= 0.0) and data["t"][-1] < s["finished_at_s"]
    # climbed at 1 m/s to 2 m and holds it
    assert -data["z"][-1] == pytest.approx(2.0, abs=0.05)
    assert np.max(np.abs(data["x"])) < 0.05 and np.max(np.abs(data["y"])) < 0.05
    assert s["period_error_us"]["p99_us"] is not None and s["compute_us"]["p99_us"] is not None
    assert s["spin_us"] == pytest.approx(500.0)      # realtime.spin_s of params/sitl.yaml
    assert s["sim_link"]["states"] > 1000
    gcs.close()


#: The lockstep flight compared with the in-process one: paper/r2468's first 25 s (its
#: four rotors fail at 20 s): the climb, the failure, its detection and 5 s of flight
#: after it.  The equivalence is step by step (the same plant, the same faults at the
#: same periods, the same measurement draws); the paper's whole 95 s flight of it is
#: test_offline's (in process), and benchmarks/fly_over_the_wire.py flies it whole
#: through both processes.
LOCKSTEP_COMPARED_S = 25.0


def test_lockstep_flies_the_offline_trajectory(tmp_path):
    """paper/r2468 through both processes in lockstep equals the in-process flight to 1 mm
    at every step."""
    scenario = tmp_path / "r2468_25s.yaml"
    scenario.write_text(load_scenario("paper/r2468").path.read_text()
                        + f"duration_s: {LOCKSTEP_COMPARED_S}\n")
    off = free_port_offset()
    out = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", "--scenario", str(scenario),
                          "--lockstep", "--speedup", "max", "--no-twin", "--port-offset",
                          str(off), "--log", str(tmp_path / "a.csv"), "--json",
                          str(tmp_path / "m.json"), "--stats-json", str(tmp_path / "s.json")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    # where a lockstep period goes: the simulator's input and the control step for every
    # state served, the rest after the commands went out
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["mode"] == "lockstep"
    phases = s["phases_us"]
    assert phases["simulator_in"]["samples"] == phases["control"]["samples"] \
        == s["compute_us"]["samples"] >= round(LOCKSTEP_COMPARED_S * 400)
    assert all(phases[name]["samples"] >= phases["control"]["samples"]
               for name in ("gcs_in", "telemetry", "logs"))
    assert 0.0 < phases["control"]["p50_us"] <= s["compute_us"]["p50_us"]
    a = read_csv_log(tmp_path / "a.csv")
    b = fly(load_scenario(str(scenario)), load_params(profile="paper")).log
    assert len(a["t"]) == len(b["t"]) == round(LOCKSTEP_COMPARED_S * 400)
    np.testing.assert_allclose(a["t"], b["t"], atol=1e-9)
    dpos = np.sqrt((a["x"] - b["x"]) ** 2 + (a["y"] - b["y"]) ** 2 + (a["z"] - b["z"]) ** 2)
    assert np.max(dpos) <= 1e-3
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["lost"] is False and m["mode"] == "lockstep"
    assert [f["latency_s"] for f in m["fdi_latency_s"]] == [0.0025] * 4


def test_controller_reports_a_killed_simulator_and_keeps_running(procs, tmp_path):
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    gcs = MavlinkUdp(("127.0.0.1", gcs_remote), None, 255, 190)
    sim = start_sim(procs, sim_port, "--scenario", "sitl/hover")
    stats = tmp_path / "stats.json"
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--scenario", "sitl/hover",
                         "--stats-json", str(stats))
    assert fc.wait_for("armed, flying", 10.0), fc.output()
    time.sleep(1.0)
    sim.stop(signal.SIGKILL)
    killed = time.monotonic()
    assert fc.wait_for("simulator link lost", 3.0), fc.output()
    assert time.monotonic() - killed < 0.5 + 1.0
    critical = False
    end = time.monotonic() + 3.0
    while time.monotonic() < end and not critical:
        for msgs, _ in gcs.receive():
            critical |= any(m.get_type() == "HEARTBEAT" and
                            m.system_status == mavlink.MAV_STATE_CRITICAL for m in msgs)
        time.sleep(0.02)
    assert critical
    assert fc.p.poll() is None                    # still running
    assert fc.stop() == 0
    s = json.loads(stats.read_text())
    assert s["sim_link"]["link_losses"] == 1 and s["aborted"]
    gcs.close()


def test_refuses_to_arm_while_the_simulator_is_silent(procs):
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--scenario", "sitl/hover")
    assert fc.wait_for("arming refused: no state from the simulator", 5.0), fc.output()
    assert fc.p.poll() is None
    assert fc.stop() == 0


def test_garbage_and_foreign_frames_on_the_simulator_link_are_ignored(procs, tmp_path):
    sim_port, sim_local, gcs_local, gcs_remote = free_udp_ports(4)
    start_sim(procs, sim_port, "--scenario", "sitl/hover")
    log, stats = tmp_path / "fc.csv", tmp_path / "stats.json"
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--scenario", "sitl/hover",
                         "--duration", "5", "--sim-local-port", str(sim_local),
                         "--log", str(log), "--stats-json", str(stats))
    assert fc.wait_for("armed, flying", 10.0), fc.output()
    intruder = MavlinkUdp(("127.0.0.1", 0), ("127.0.0.1", sim_local), 42, 1)
    bogus_state = mavlink.MAVLink_hil_state_quaternion_message(
        10**12, [1.0, 0, 0, 0], 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    for _ in range(200):
        intruder.send_bytes(os.urandom(64))
        intruder.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        intruder.send(bogus_state)         # from system 42: must not be taken as the state
        intruder.send_bytes(intruder.pack(bogus_state)[:20])
        time.sleep(0.005)
    assert fc.p.wait(15) == 0, fc.output()
    s = json.loads(stats.read_text())
    # none of it came from the simulator's address: counted, never read as a state
    assert s["sim_link"]["other_address"] == 800
    data = read_csv_log(log)
    assert -data["z"][-1] == pytest.approx(2.0, abs=0.1)
    assert np.max(data["t"]) < 5.0               # the bogus time stamp was not adopted
    intruder.close()


def test_octo_sitl_reports_which_process_died(tmp_path):
    off = free_port_offset()
    p = Proc([sys.executable, "-m", "sim_bridge.sitl", "--port-offset", str(off)])
    try:
        assert p.wait_for("[fc]", 15.0), p.output()
        assert p.wait_for("MAVSDK:         udpin://0.0.0.0:", 1.0)
        children = open(f"/proc/{p.p.pid}/task/{p.p.pid}/children").read().split()
        sims = [c for c in children
                if "sim_bridge.cli" in open(f"/proc/{c}/cmdline").read().replace("\0", " ")]
        assert sims
        os.kill(int(sims[0]), signal.SIGKILL)
        assert p.p.wait(15) == 1
        assert "octo-sim exited unexpectedly" in p.output()
    finally:
        p.stop(signal.SIGKILL)


def test_octo_sitl_stops_both_on_sigterm():
    off = free_port_offset()
    p = Proc([sys.executable, "-m", "sim_bridge.sitl", "--port-offset", str(off)])
    try:
        assert p.wait_for("[fc]", 15.0), p.output()
        children = open(f"/proc/{p.p.pid}/task/{p.p.pid}/children").read().split()
        assert len(children) == 2
        p.p.send_signal(signal.SIGTERM)
        assert p.p.wait(15) == 0
        for c in children:
            assert not os.path.exists(f"/proc/{c}") or \
                open(f"/proc/{c}/stat").read().split()[2] == "Z"
    finally:
        p.stop(signal.SIGKILL)


def test_an_idle_simulator_keeps_the_link_up(procs):
    """Before arming the simulator only repeats its t = 0 state: that still shows the link
    is alive."""
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    start_sim(procs, sim_port)
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote)
    assert fc.wait_for("simulator link up", 10.0), fc.output()
    time.sleep(2.0)
    assert "simulator link lost" not in fc.output()
    assert fc.stop() == 0


SHORT_FAULT = """description: "hover at 2 m; rotors 2 and 6 fail at 3 s"
duration_s: 6.0
setpoints:
  - {t: 0.0, z: -2.0, rate: 2.0}
profile: paper
seed: 1
faults:
  - {t: 3.0, rotors: [2, 6], effectiveness: 0.0}
"""


def test_a_real_time_flight_shows_its_status_and_its_twin_flown_in_process(tmp_path):
    """The quick start's shape, on a short fault scenario in real time: the live status
    line while it flies (flight time, mode, altitude, rotors, authority, missed periods),
    and at the end the comparison with the fault-free twin flown in process: numbers, not
    nulls, and the block says how the twin was flown.  With --busy-wait, passed on to the
    controller, whose loop then spins for its whole period."""
    scenario = tmp_path / "short.yaml"
    scenario.write_text(SHORT_FAULT)
    out = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", "--scenario", str(scenario),
                          "--port-offset", str(free_port_offset()), "--tlog-dir", "",
                          "--busy-wait", "--stats-json", str(tmp_path / "stats.json"),
                          "--json", str(tmp_path / "m.json")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = out.stdout.splitlines()
    status = [line for line in lines if line.startswith("[fc] status: T+")]
    assert len(status) >= 8, out.stdout              # twice a second for 6 s
    assert all("AUTO.MISSION armed" in line and " missed " in line for line in status)
    assert any("rotors 1-8: ok FAIL ok ok ok FAIL ok ok  alloc full" in line
               for line in status), status
    block = "\n".join(lines[next(i for i, line in enumerate(lines)
                                 if "against its fault-free twin" in line):])
    assert "twin flown in process" in block
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["twin_flown"].startswith("flown in process")
    assert m["max_dpos_m"] is not None and m["max_datt_deg"] is not None
    assert f"largest position deviation  {m['max_dpos_m']:.3g} m" in block
    assert "lost                        no" in block and m["lost"] is False
    assert json.loads((tmp_path / "stats.json").read_text())["spin_us"] == pytest.approx(2500.0)


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")
def test_the_second_flight_runs_on_the_cpus_of_the_first(tmp_path):
    """octo-sitl narrows its own CPUs to the simulator's after pinning; the twin (its
    second flight) must still give the controller a CPU of its own and the simulator the
    others, as the first flight did (not one CPU for both)."""
    scenario = tmp_path / "short.yaml"
    scenario.write_text(SHORT_FAULT)
    out = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", "--scenario", str(scenario),
                          "--lockstep", "--speedup", "max", "--quiet", "--tlog-dir", "",
                          "--port-offset", str(free_port_offset()),
                          "--json", str(tmp_path / "m.json")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    pins = [line.split("CPUs: ")[1] for line in out.stdout.splitlines() if "CPUs: " in line]
    assert len(pins) == 2, out.stdout                 # the flight and its twin
    allowed = sorted(os.sched_getaffinity(0))
    for pin in pins:
        fc_part, sim_part = pin.split(", ")
        fc_cpus = set(map(int, fc_part.split()[-1].split(",")))
        sim_cpus = set(map(int, sim_part.split()[-1].split(",")))
        assert fc_cpus == {allowed[-1]} and sim_cpus == set(allowed[:-1]), pins
    assert pins[0] == pins[1]
    assert "[fc] status:" not in out.stdout           # --quiet


def test_a_1khz_controller_in_lockstep_flies_the_offline_trajectory(tmp_path):
    """--rate 1000: the same core at 1 kHz, through both processes in lockstep, equals the
    in-process flight at 1 kHz at every step, and detects the failure in one period."""
    scenario = tmp_path / "short.yaml"
    scenario.write_text(SHORT_FAULT)
    out = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", "--scenario", str(scenario),
                          "--lockstep", "--speedup", "max", "--rate", "1000", "--no-twin",
                          "--quiet", "--tlog-dir", "", "--port-offset", str(free_port_offset()),
                          "--log", str(tmp_path / "a.csv"), "--json", str(tmp_path / "m.json")],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    a = read_csv_log(tmp_path / "a.csv")
    b = fly(load_scenario(str(scenario)), load_params(profile="paper", rate_hz=1000.0)).log
    assert len(a["t"]) == len(b["t"]) == 6000
    dpos = np.sqrt((a["x"] - b["x"]) ** 2 + (a["y"] - b["y"]) ** 2 + (a["z"] - b["z"]) ** 2)
    assert np.max(dpos) <= 1e-3
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["controller_rate_hz"] == 1000.0 and m["lost"] is False
    assert [f["latency_s"] for f in m["fdi_latency_s"]] == [0.001, 0.001]


def test_a_lockstep_vehicle_armed_by_a_ground_station_flies(procs):
    """Lockstep without a scenario (a ground station flies it): the simulator holds time
    at 0 and repeats that state until armed controls come; the controller, armed by a
    COMMAND_LONG between two repeats, must answer the next one afresh (it answered each
    with its disarmed controls, and the flight never started)."""
    from conftest import _vehicle
    gcs = _vehicle(procs, "--profile", "realistic", lockstep="max")
    fc = gcs.autopilot
    try:
        gcs.send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                                      0, 1, 0, 0, 0, 0, 0, 0))
        assert fc.wait_for("armed, on the ground", 5.0), fc.output()
        flight_times = []
        end = time.monotonic() + 20.0
        while time.monotonic() < end and not (flight_times and flight_times[-1] >= 1.0):
            for msgs, _ in gcs.receive():
                flight_times += [m.value for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"
                                 and m.name == "T_FLIGHT"]
            time.sleep(0.01)
        assert flight_times and flight_times[-1] >= 1.0, (flight_times[-5:], fc.output())
        assert procs[0].wait_for("armed: the flight starts", 1.0), procs[0].output()
    finally:
        gcs.close()
