"""``octo-relay`` on real UDP sockets, and flights through it with the real processes on
loopback: the simulator link at 20 % loss both ways with duplication and reordering,
the simulator link cut, and the GCS link (its loss failsafe) under loss and delay and
cut.  Nothing is mocked; the relay's decisions on their own are test_relay.py's."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import (
    Proc,
    binomial_bounds,
    free_udp_ports,
    host_stall_reason,
    start_autopilot,
    start_sim,
)
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot.flight_controller import FlightController
from octo_common import hil
from octo_common.flight_log import read_csv_log
from octo_common.mavlink_codec import Mavlink2Writer
from octo_common.mavlink_udp import MavlinkUdp
from octo_common.param_encoding import encode_value
from octo_common.params import load_params
from octo_common.sitl_config import load_sitl

SITL = load_sitl()


def start_relay(procs, listen_port: int, to_port: int, *extra) -> tuple[Proc, int]:
    p = Proc([sys.executable, "-m", "sim_bridge.relay", "--listen", f"127.0.0.1:{listen_port}",
              "--to", f"127.0.0.1:{to_port}", *extra])
    procs.append(p)
    assert p.wait_for("octo-relay: listening on", 10.0), p.output()
    port = int(re.search(r"listening on 127\.0\.0\.1:(\d+)", p.output()).group(1))
    return p, port


def udp_socket(port: int = 0) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(2.0)
    return s


def test_relays_both_ways_and_follows_a_new_client(procs, tmp_path):
    server, client_a, client_b, stranger = (udp_socket() for _ in range(4))
    stats_path = tmp_path / "relay.json"
    relay, port = start_relay(procs, 0, server.getsockname()[1], "--seed", "1",
                              "--stats-json", str(stats_path))
    try:
        client_a.sendto(b"a1", ("127.0.0.1", port))
        data, relay_side = server.recvfrom(100)
        assert data == b"a1"
        server.sendto(b"to a", relay_side)
        assert client_a.recvfrom(100) == (b"to a", ("127.0.0.1", port))
        client_b.sendto(b"b1", ("127.0.0.1", port))             # a new client
        assert server.recvfrom(100) == (b"b1", relay_side)       # from the same socket
        server.sendto(b"to b", relay_side)
        assert client_b.recvfrom(100)[0] == b"to b"
        stranger.sendto(b"not the server", relay_side)           # ignored, counted
        server.sendto(b"to b again", relay_side)
        assert client_b.recvfrom(100)[0] == b"to b again"
        client_a.settimeout(0.2)
        with pytest.raises(socket.timeout):                      # a is no longer served
            client_a.recvfrom(100)
    finally:
        for s in (server, client_a, client_b, stranger):
            s.close()
    assert relay.stop() == 0
    out = relay.output()
    assert re.search(r"client 127\.0\.0\.1:\d+ \(was 127\.0\.0\.1:\d+\)", out)
    assert "up: received 2, forwarded 2, dropped 0" in out
    s = json.loads(stats_path.read_text())
    assert s["clients_seen"] == 2 and s["foreign"] == 1
    assert s["up"]["sent"] == 2 and s["down"]["received"] == 3 and s["down"]["sent"] == 3


def test_listening_beyond_loopback_warns_and_sigint_exits_0():
    p = subprocess.Popen([sys.executable, "-m", "sim_bridge.relay", "--listen", "0.0.0.0:0",
                          "--to", "127.0.0.1:5000"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        assert "listening on 0.0.0.0:" in p.stdout.readline()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=10)
        assert p.returncode == 0
        assert "beyond this machine" in err
        assert "octo-relay: up: received 0" in out
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


# --------------------------------------------------- the controller's choice of state
def test_the_controller_keeps_the_newest_state_when_an_older_one_comes_last():
    """A reordering link can deliver the state of t = 2 ms before that of t = 1 ms within
    one cycle: the controller takes t = 2 ms (by time stamp, not by arrival)."""
    sim_port, = free_udp_ports(1)
    sim = MavlinkUdp(("127.0.0.1", sim_port), None, SITL.sim_system_id,
                     SITL.sim_component_id)
    fc = FlightController(load_params(profile="paper"), SITL,
                          sim_endpoint=("127.0.0.1", sim_port), gcs_ports=[],
                          out=lambda *a, **k: None)
    home = hil.Home(SITL.home_lat_deg, SITL.home_lon_deg, SITL.home_alt_m)
    writer = Mavlink2Writer(SITL.sim_system_id, SITL.sim_component_id)

    def state(t_usec):
        return hil.state_datagram(writer, t_usec, np.zeros(12), [225.0] * 8,
                                  [0.0, 0.0, -9.81], home)

    try:
        first, second, third = state(1000), state(2000), state(3000)
        to_fc = ("127.0.0.1", fc.sim_link.local_port)
        for data in (first, third, second):            # 3 ms overtook 2 ms
            sim.send_bytes(data, to_fc)
        time.sleep(0.05)
        assert fc.sim_link.poll().fresh is True
        assert fc.sim_link.sample.time_usec == 3000
        assert fc.sim_link.counters.superseded == 2 and fc.sim_link.counters.dropped_stale == 0
        # the skipped ones are accounted for in arrival order: t = 2 ms came late (its 4
        # frames), nothing is lost or repeated
        c = fc.sim_link.udp.counters
        assert (c.lost, c.late, c.duplicates) == (0, 4, 0)
        sim.send_bytes(second, to_fc)                   # a duplicate of an old state
        time.sleep(0.05)
        assert fc.sim_link.poll().fresh is False
        assert fc.sim_link.sample.time_usec == 3000 and fc.sim_link.counters.dropped_stale == 1
        assert fc.sim_link.udp.counters.duplicates == 4 and fc.sim_link.udp.counters.lost == 0
    finally:
        sim.close()
        fc.sim_link.close()


def test_sequence_numbers_tell_late_frames_and_duplicates_from_lost_ones():
    """A frame that comes after a later one fills its gap again (late, not lost); one
    seen before is a duplicate; one from before the first frame heard is not counted.
    Across the wrap of the 8-bit sequence number too."""
    sender = MavlinkUdp(("127.0.0.1", 0), None, 1, 25)
    receiver = MavlinkUdp(("127.0.0.1", 0), None, 1, 1)
    try:
        sender.writer.seq = 250
        frames = [sender.pack(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
                  for _ in range(12)]                  # sequence numbers 250..255, 0..5
        order = [1, 0, 3, 2, 2, 7, 5, 6, 11, 8]        # 0: before the first heard
        for k in order:
            assert len(receiver.parse_datagram(frames[k])) == 1
        c = receiver.counters
        # never came: 4, 9, 10; came late: 2, 5, 6, 8; twice: 2
        assert (c.lost, c.late, c.duplicates) == (3, 4, 1)
        assert c.as_dict()["lost_by_sequence"] == 3
    finally:
        sender.close()
        receiver.close()


@pytest.mark.parametrize("told_of_the_lost_period", [True, False])
def test_a_lost_state_does_not_make_the_fdi_judge_against_the_wrong_commands(
        told_of_the_lost_period):
    """A period without a state (lost on the link) still sent a command; the next state
    may show the rotors following it.  The FDI keeps that command in its window
    (``add_command``, as the core does for a period without a measurement), so a healthy
    rotor still reads 1; without it, the same measurement reads as a 10 % loss."""
    from autopilot.control.fdi import RotorSpeedFdi
    params = load_params(profile="paper").controller
    dt = params.period_s
    fdi = RotorSpeedFdi(params.fdi, 0.0, command_period_s=dt)
    commands = [220.0 + 2.0 * k for k in range(30)]
    commands[19] = 200.0                               # the lost period's command
    for k in range(1, 20):                             # the rotors follow at once
        fdi.update([commands[k - 1]] * 8, [commands[k - 1]] * 8, dt)
    if told_of_the_lost_period:
        fdi.add_command([commands[19]] * 8)            # period 20: no state
    # period 21: the state shows the rotors at the lost period's command
    w = fdi.update([commands[19]] * 8, [commands[20]] * 8, 2 * dt)
    if told_of_the_lost_period:
        assert min(w) > 0.999
    else:
        assert max(w) < 0.9


# ----------------------------------------------- flights through the relay, real time
HOVER_S = 6.0


def test_hover_through_a_lossy_duplicating_reordering_simulator_link(procs, tmp_path):
    """20 % loss both ways, 5 % duplication, 5 % reordering: the link is never declared
    lost and the hover is held as tightly as without the relay
    (test_sitl.test_hover_through_two_processes: 2 m within 5 cm, x and y within 5 cm).
    That tolerance is honest here: the state comes at 1 kHz and the controller runs at
    400 Hz, so at 20 % loss most cycles still have a fresh state (96 % measured; all but
    0.2^2.5 = 2 % in theory), and a lost command only holds the previous one 2.5 ms
    longer.  Measured: 2 m within 2 mm, x and y within 0.2 mm."""
    sim_port, relay_port, gcs_local, gcs_remote = free_udp_ports(4)
    sim_stats = tmp_path / "sim.json"
    sim = start_sim(procs, sim_port, "--scenario", "sitl/hover", "--stats-json",
                    str(sim_stats))
    relay_stats = tmp_path / "relay.json"
    relay, _ = start_relay(procs, relay_port, sim_port, "--loss", "0.2", "--dup", "0.05",
                           "--reorder", "0.05", "--seed", "11",
                           "--stats-json", str(relay_stats))
    log, fc_stats = tmp_path / "fc.csv", tmp_path / "stats.json"
    fc = start_autopilot(procs, relay_port, gcs_local, gcs_remote, "--scenario",
                         "sitl/hover", "--duration", str(HOVER_S), "--log", str(log),
                         "--stats-json", str(fc_stats))
    assert fc.p.wait(30) == 0, fc.output()
    assert relay.stop() == 0
    assert sim.stop() == 0, sim.output()
    assert "armed, flying sitl/hover" in fc.output()
    assert "simulator link lost" not in fc.output(), fc.output()
    data = read_csv_log(log)
    s = json.loads(fc_stats.read_text())
    assert s["finished"] is True and s["aborted"] is None
    link = s["sim_link"]
    assert link["link_losses"] == 0
    r = json.loads(relay_stats.read_text())
    for direction in ("up", "down"):
        d = r[direction]
        lo, hi = binomial_bounds(d["received"], 0.2)
        assert lo <= d["dropped"] <= hi, d
        assert d["duplicated"] > 0 and d["reordered"] > 0, d
    # the controller saw the loss and the duplicates, and did not count reordered
    # datagrams as lost: no more frames lost by sequence than the relay dropped (each
    # state datagram has 4 frames; the relay also counts what it dropped after the
    # controller stopped)
    frames_dropped = 4 * r["down"]["dropped"]
    assert 0.8 * frames_dropped < link["lost_by_sequence"] <= frames_dropped
    assert link["duplicates_by_sequence"] > 0
    assert -data["z"][-1] == pytest.approx(2.0, abs=0.05)
    assert not re.search(r"rotor \d failed", fc.output())
    # The rest is what the link alone does to a real-time flight, judged when the host
    # ran the processes: a host that stops the controller or the simulator (measured:
    # the controller's periods missed by host stalls, the simulator's overruns) delays
    # states and commands whatever the link does, past the FDI's 20 ms window of late
    # commands when it stops them long enough.
    stalls = (s["missed_by_host_stall"], json.loads(sim_stats.read_text())["overruns"])
    if stalls != (0, 0):
        pytest.skip(f"the host stalled the processes (controller periods, simulator "
                    f"overruns: {stalls}): the link's effect on the timing is not judged "
                    f"(what does not depend on it held)")
    assert data["t"][-1] == pytest.approx(HOVER_S - 0.0025, abs=0.003)
    assert np.max(np.abs(data["x"])) < 0.05 and np.max(np.abs(data["y"])) < 0.05
    tilt = np.degrees(np.hypot(data["phi"], data["theta"]))
    assert np.max(tilt) < 1.0
    # no false alarm: a lost state's command stays in the FDI's window
    assert min(np.min(data[f"w_est{i}"]) for i in range(1, 9)) > 0.99
    # the controller ran on fresh states nearly every cycle
    assert link["states"] > 0.9 * HOVER_S * 400


def test_a_cut_simulator_link_is_declared_lost_within_the_timeout(procs, tmp_path):
    """Through the relay, the link is up and the vehicle flies; cut (every datagram
    dropped), the controller declares the simulator link lost after ``link_timeout_s``
    (0.5 s) and disarms, and keeps running; the simulator stops the motors."""
    sim_port, relay_port, gcs_local, gcs_remote = free_udp_ports(4)
    sim = start_sim(procs, sim_port, "--scenario", "sitl/hover")
    relay_stats = tmp_path / "relay.json"
    relay, _ = start_relay(procs, relay_port, sim_port, "--seed", "2",
                           "--stats-json", str(relay_stats))
    fc_stats = tmp_path / "stats.json"
    fc = start_autopilot(procs, relay_port, gcs_local, gcs_remote, "--scenario",
                         "sitl/hover", "--stats-json", str(fc_stats))
    assert fc.wait_for("armed, flying", 10.0), fc.output()
    time.sleep(1.0)
    relay.p.send_signal(signal.SIGUSR1)
    assert relay.wait_for("link cut", 2.0), relay.output()
    cut = time.monotonic()
    assert fc.wait_for("simulator link lost", 2.0), fc.output()
    declared = time.monotonic() - cut
    timeout = SITL.link_timeout_s
    assert timeout - 0.1 < declared < timeout + 0.5, declared
    assert "disarmed" in fc.output()
    assert sim.wait_for("motor timeout", 2.0), sim.output()
    assert fc.p.poll() is None                       # still running
    assert fc.stop() == 0 and relay.stop() == 0
    s = json.loads(fc_stats.read_text())
    assert s["sim_link"]["link_losses"] == 1 and "simulator link lost" in s["aborted"]
    r = json.loads(relay_stats.read_text())
    assert r["up"]["cut"] > 0 and r["down"]["cut"] > 0
    assert r["up"]["dropped"] == r["up"]["cut"] and r["down"]["dropped"] == r["down"]["cut"]


# ------------------------------------------------------------ the GCS link's failsafe
COM_DL_LOSS_T = 5                    # s, the smallest PX4 allows
LOSSY_WINDOW_S = 8.0                 # longer than COM_DL_LOSS_T


class HeartbeatingGcs:
    """A pymavlink ground station (system 255, component 190) listening where the
    vehicle's GCS link sends (here: through the relay), answering whoever sent to it,
    with a GCS HEARTBEAT at 1 Hz once it has heard the vehicle."""

    def __init__(self, port: int):
        self.link = MavlinkUdp(("127.0.0.1", port), None, 255, 190, follow_sender=True)
        self.heard = 0
        self.next_beat = 0.0

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            for msgs, _ in self.link.receive():
                self.heard += len(msgs)
            if self.link.remote is not None and now >= self.next_beat:
                self.link.send(M.MAVLink_heartbeat_message(
                    M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
                self.next_beat = max(self.next_beat + 1.0, now) if self.next_beat \
                    else now + 1.0
            if now >= end:
                return
            time.sleep(0.005)


def api_request(api: MavlinkUdp, gcs: HeartbeatingGcs, msg, answer: str) -> None:
    """Send ``msg`` on the direct API link and wait for the answer of type ``answer``,
    keeping the GCS behind the relay beating meanwhile.  The API link sends no HEARTBEAT:
    only the ground station behind the relay keeps the GCS link alive."""
    api.send(msg)
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        gcs.pump(0.02)
        for msgs, _ in api.receive():
            if any(m.get_type() == answer for m in msgs):
                return
    raise AssertionError(f"no {answer} for {msg.get_type()}")


def vehicle_record(tlog_dir) -> tuple[list[float], list[tuple[float, str]]]:
    """From the vehicle's telemetry log (both directions of its GCS links, stamped when
    the vehicle received or sent them): the times of the GCS HEARTBEATs it received and
    its STATUSTEXTs."""
    from pymavlink import mavutil
    (path,) = list(tlog_dir.glob("*.tlog"))
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    beats, texts = [], []
    while (m := log.recv_match()) is not None:
        if m.get_type() == "HEARTBEAT" and m.type == M.MAV_TYPE_GCS:
            beats.append(m._timestamp)
        elif m.get_type() == "STATUSTEXT":
            texts.append((m._timestamp, m.text))
    return beats, texts


def test_gcs_link_loss_failsafe_under_loss_and_delay_and_when_cut(procs, tmp_path):
    """A GCS behind the relay (20 % loss and 50 ms delay both ways) beats at 1 Hz: over
    8 s (> COM_DL_LOSS_T = 5 s) in the air there is no false GCS-loss failsafe.  Cut
    (every datagram dropped), the failsafe (NAV_DLL_ACT = 1: hold) fires COM_DL_LOSS_T
    after the last heartbeat the vehicle received (from its telemetry log); restored,
    the link is regained.  Parameters and arming go over the API link, which sends no
    heartbeat.

    With the seed given the relay's decisions on the GCS's heartbeats are fixed; for any
    seed a false failsafe needs 4 or more heartbeats lost in a row within the window
    (0.2^4 = 0.16 % per heartbeat)."""
    sim_port, gcs_local, relay_port, gcs_port, api_local, api_remote = free_udp_ports(6)
    start_sim(procs, sim_port)                       # paper profile: hovering, groundless
    relay_stats = tmp_path / "relay.json"
    relay, _ = start_relay(procs, relay_port, gcs_port, "--loss", "0.2", "--delay-ms",
                           "50", "--seed", "4", "--stats-json", str(relay_stats))
    tlog_dir = tmp_path / "tlog"
    fc = Proc([sys.executable, "-m", "autopilot.cli.autopilot", "--sim",
               f"127.0.0.1:{sim_port}", "--gcs-ports",
               f"{gcs_local}:{relay_port},{api_local}:{api_remote}",
               "--tlog-dir", str(tlog_dir)])
    procs.append(fc)
    api = MavlinkUdp(("127.0.0.1", api_remote), ("127.0.0.1", api_local), 255, 191)
    gcs = HeartbeatingGcs(gcs_port)
    try:
        assert fc.wait_for("simulator link up", 10.0), fc.output()
        gcs.pump(1.5)
        assert gcs.heard > 0 and gcs.link.remote is not None      # through the relay
        for name, value in (("COM_DL_LOSS_T", COM_DL_LOSS_T), ("NAV_DLL_ACT", 1)):
            api_request(api, gcs, M.MAVLink_param_set_message(
                1, 1, name.encode(), encode_value(value, M.MAV_PARAM_TYPE_INT32),
                M.MAV_PARAM_TYPE_INT32), "PARAM_VALUE")
        api_request(api, gcs, M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), "COMMAND_ACK")
        assert fc.wait_for("armed, holding", 2.0), fc.output()
        armed = time.time()
        gcs.pump(LOSSY_WINDOW_S)
        assert "GCS link lost" not in fc.output(), fc.output()
        relay.p.send_signal(signal.SIGUSR1)
        assert relay.wait_for("link cut", 2.0), relay.output()
        cut = time.time()
        gcs.pump(COM_DL_LOSS_T + 1.5)
        assert "GCS link lost for 5 s: hold" in fc.output(), fc.output()
        relay.p.send_signal(signal.SIGUSR1)
        assert relay.wait_for("link restored", 2.0), relay.output()
        gcs.pump(2.0)
        assert fc.wait_for("GCS link regained", 1.0), fc.output()
    finally:
        gcs.link.close()
        api.close()
    assert fc.stop() == 0 and relay.stop() == 0
    beats, texts = vehicle_record(tlog_dir)
    lossy = [t for t in beats if armed <= t <= cut]
    assert len(lossy) >= 0.5 * LOSSY_WINDOW_S
    assert max(np.diff([armed, *lossy, cut])) < COM_DL_LOSS_T     # never silent that long
    # one STATUSTEXT per GCS link, sent in the same cycle
    lost_at = min(t for t, text in texts if text.startswith("GCS link lost"))
    last_beat = max(t for t in beats if t < lost_at)
    assert COM_DL_LOSS_T < lost_at - last_beat < COM_DL_LOSS_T + 0.1, lost_at - last_beat
    assert last_beat < cut + 0.1                     # nothing came through the cut
    r = json.loads(relay_stats.read_text())
    # the heartbeats (down: GCS to vehicle) and the telemetry (up) were really impaired
    for direction in ("up", "down"):
        d = r[direction]
        assert d["dropped"] - d["cut"] > 0 and d["delayed"] == d["forwarded"], d


# ----------------------------------------------------------------- through octo-sitl
def test_octo_sitl_flies_through_the_relay_and_reports_its_counters(tmp_path):
    """``octo-sitl --sim-link-faults``: a third child between the controller and the
    simulator; the metrics JSON carries the relay's counters (a 3 s climb to 1 m)."""
    from test_sitl import free_port_offset
    scenario = tmp_path / "short.yaml"
    scenario.write_text('description: "climb to 1 m"\nduration_s: 3.0\n'
                        "setpoints:\n  - {t: 0.0, z: -1.0, rate: 1.0}\n"
                        "profile: paper\nseed: 1\nfaults: []\n")
    out = subprocess.run([sys.executable, "-m", "sim_bridge.sitl", "--scenario", str(scenario),
                          "--sim-link-faults", "loss=0.2,dup=0.05,reorder=0.05,seed=5",
                          "--port-offset", str(free_port_offset()), "--tlog-dir", "",
                          "--stats-json", str(tmp_path / "stats.json"),
                          "--json", str(tmp_path / "m.json")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "[relay] octo-relay: listening on 127.0.0.1:" in out.stdout
    assert "simulator link runs through octo-relay: loss 0.2, dup 0.05, reorder 0.05" \
        in out.stdout
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["lost"] is False
    assert m["timing"]["sim_link"]["link_losses"] == 0
    faults = m["sim_link_faults"]
    assert faults["impairment"]["loss"] == 0.2 and faults["flight"]["seed"] == 5
    for direction in ("up", "down"):
        d = faults["flight"][direction]
        lo, hi = binomial_bounds(d["received"], 0.2)
        assert lo <= d["dropped"] <= hi and d["duplicated"] > 0 and d["reordered"] > 0
    assert "twin" not in faults                      # no faults: no twin
    z = m["final_pos"][2]
    stalled = host_stall_reason(m["timing"]) if abs(z + 1.0) > 0.05 else None
    if stalled is not None:
        pytest.skip(f"ended at {-z:.3f} m, not 1 m within 0.05 m, and {stalled}")
    assert z == pytest.approx(-1.0, abs=0.05)


def test_octo_sitl_reports_a_dead_relay(tmp_path):
    from test_sitl import free_port_offset
    p = Proc([sys.executable, "-m", "sim_bridge.sitl", "--port-offset",
              str(free_port_offset()), "--tlog-dir", "", "--sim-link-faults", "loss=0.1"])
    try:
        assert p.wait_for("[relay] octo-relay: client", 15.0), p.output()
        children = open(f"/proc/{p.p.pid}/task/{p.p.pid}/children").read().split()
        assert len(children) == 3
        relays = [c for c in children
                  if "sim_bridge.relay" in open(f"/proc/{c}/cmdline").read().replace("\0", " ")]
        assert len(relays) == 1
        os.kill(int(relays[0]), signal.SIGKILL)
        assert p.p.wait(15) == 1
        assert "octo-relay exited unexpectedly (code -9)" in p.output()
    finally:
        p.stop(signal.SIGKILL)
