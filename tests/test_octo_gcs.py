"""octo-gcs, the ground-station command line: its file formats (pure), its link against a
scripted vehicle (retries, IN_PROGRESS, the GCS heartbeat), and the command line run as a
process against the real vehicle (an octo-autopilot beside an octo-sim on the realistic
profile, resting on the ground)."""

import json
import math
import signal
import subprocess
import sys
import threading
import time

import pytest
from conftest import LOCKSTEP_SPEEDUP, free_udp_ports, lockstep_args, start_autopilot, start_sim

from gcs_tools import params_file, plan_file
from gcs_tools.link import (
    M,
    UsageError,
    Vehicle,
    coerce_param_value,
    format_float32,
)
from gcs_tools.params_file import ParamsFileError
from gcs_tools.plan_file import MissionFileError, MissionItem
from octo_common.mavlink_udp import MavlinkUdp
from octo_common.param_encoding import encode_value

HOME_LAT, HOME_LON = 47.397742, 8.545594
NAN = math.nan


# ============================================================================ helpers
def run_gcs(url, *args, timeout=90.0, check_rc=None):
    """octo-gcs as a process; never a traceback."""
    argv = [sys.executable, "-m", "gcs_tools.cli", "--connect", url, *map(str, args)]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout)
    assert "Traceback" not in r.stderr, r.stderr
    if check_rc is not None:
        assert r.returncode == check_rc, (args, r.returncode, r.stdout, r.stderr)
    return r


def ok(url, *args, **kw):
    return run_gcs(url, *args, check_rc=0, **kw)


class Running:
    def __init__(self, url, fc):
        self.url, self.fc = url, fc

    def __call__(self, *args, rc=0, **kw):
        return run_gcs(self.url, *args, check_rc=rc, **kw)

    def status(self):
        return json.loads(self("status", "--json").stdout)


@pytest.fixture
def vehicle(procs):
    """A grounded vehicle (realistic profile); octo-gcs connects where it sends.  It flies
    in lockstep at full speed: what these tests check is octo-gcs's side of the protocol
    and the flights it commands, on the simulator's clock."""
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    sim_extra, fc_extra = lockstep_args(LOCKSTEP_SPEEDUP)
    start_sim(procs, sim_port, "--profile", "realistic", *sim_extra)
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote, "--profile", "realistic",
                         *fc_extra)
    assert fc.wait_for("simulator link up", 10.0), fc.output()
    return Running(f"udpin:127.0.0.1:{gcs_remote}", fc)


def wait_status(v, predicate, timeout, what):
    end = time.monotonic() + timeout
    s = None
    while time.monotonic() < end:
        s = v.status()
        if predicate(s):
            return s
        time.sleep(0.3)
    raise AssertionError(f"not {what} within {timeout} s: {s}\n{v.fc.output()[-3000:]}")


def sample_items():
    return [
        MissionItem(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    (0, 0, 0, NAN, HOME_LAT, HOME_LON, 3.0)),
        MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    (1.0, 0.5, 0, NAN, 47.3977869, 8.5456603, 3.5)),
        MissionItem(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION,
                    (1, 2.0, -1, 0, 0, 0, 0)),
        MissionItem(M.MAV_CMD_NAV_LAND, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    (0, 0, 0, NAN, 47.3977869, 8.5456603, 0.0)),
    ]


def same_items(a, b):
    return len(a) == len(b) and all(x.same(y) for x, y in zip(a, b))


# ====================================================================== pure: formats
def test_params_file_round_trip_in_qgc_format():
    params = [("MIS_TAKEOFF_ALT", 2.5, 9), ("COM_DL_LOSS_T", 10, 6), ("BAT_LOW_THR", 0.15, 9),
              ("NEG_INT", -7, 6), ("TINY", 1e-7, 9), ("BIG", 500.0, 9)]
    text = params_file.format_params_file(params, 1, 1, version="0.1.0 dev")
    lines = text.splitlines()
    assert lines[0] == "# Onboard parameters for Vehicle 1"
    assert "# Vehicle-Id Component-Id Name Value Type" in lines
    assert "1\t1\tBAT_LOW_THR\t0.15\t9" in lines           # shortest float32 text
    assert "1\t1\tCOM_DL_LOSS_T\t10\t6" in lines
    assert "1\t1\tBIG\t500\t9" in lines
    back = {p.name: p for p in params_file.parse_params_file(text)}
    assert set(back) == {p[0] for p in params}
    for name, value, ptype in params:
        assert back[name].type == ptype
        if ptype == 6:
            assert back[name].value == value and isinstance(back[name].value, int)
        else:
            assert format_float32(back[name].value) == format_float32(value)


def test_params_file_reads_what_qgc_writes():
    text = ("# Onboard parameters for Vehicle 1\n#\n# Stack: PX4 Pro\n#\n"
            "# Vehicle-Id Component-Id Name Value Type\n"
            "1\t1\tBAT_LOW_THR\t0.150000005960464478\t9\n"
            "1\t1\tSYS_AUTOSTART\t4001\t6\n\n"
            "1\t1\tMOT_DIR\t-1\t2\n")
    got = params_file.parse_params_file(text)
    assert [(p.name, p.value, p.type, p.line) for p in got] == [
        ("BAT_LOW_THR", 0.150000005960464478, 9, 6), ("SYS_AUTOSTART", 4001, 6, 7),
        ("MOT_DIR", -1, 2, 9)]


@pytest.mark.parametrize("line, reason", [
    ("1\t1\tMIS_TAKEOFF_ALT\t2.5", "expected 5 tab-separated fields"),
    ("1\t1\tMIS_TAKEOFF_ALT\tabc\t9", "expected a number"),
    ("1\t1\tMIS_TAKEOFF_ALT\tnan\t9", "not a finite number"),
    ("1\t1\tCOM_DL_LOSS_T\t10.5\t6", "needs an integer"),
    ("1\t1\tSMALL\t300\t1", "does not fit UINT8"),
    ("1\t1\tX\t1\t10", "REAL64"),
    ("1\t1\tX\t1\t42", "unknown MAV_PARAM_TYPE 42"),
    ("1\t1\tA_NAME_LONGER_THAN_16\t1\t9", "bad parameter name"),
    ("300\t1\tX\t1\t9", "vehicle id"),
    ("1\tx\tX\t1\t9", "component id"),
    ("1\t1\tX\t1\tREAL32", "MAV_PARAM_TYPE number"),
])
def test_params_file_refuses_a_bad_line_by_its_number(line, reason):
    text = f"# header\n1\t1\tGOOD\t1\t9\n\n{line}\n1\t1\tLATER\t2\t9\n"
    with pytest.raises(ParamsFileError) as err:
        params_file.parse_params_file(text, "f.params")
    assert err.value.line == 4
    assert reason in str(err.value)
    assert str(err.value).startswith("f.params: line 4: ")


def test_params_file_refuses_a_name_given_twice():
    with pytest.raises(ParamsFileError, match=r"line 3: X given twice \(also line 1\)"):
        params_file.parse_params_file("1\t1\tX\t1\t9\n1\t1\tY\t1\t9\n1\t1\tX\t2\t9\n")


def test_coerce_param_value_by_type():
    assert coerce_param_value("N", "12", 6) == 12
    assert coerce_param_value("N", "12.0", 6) == 12
    assert coerce_param_value("F", "0.25", 9) == 0.25
    for bad, ptype in (("1.5", 6), ("x", 9), ("1e10", 6), ("inf", 6)):
        with pytest.raises(UsageError):
            coerce_param_value("N", bad, ptype)


def test_plan_round_trip_keeps_every_item():
    items = sample_items()
    text = plan_file.format_plan(items, (HOME_LAT, HOME_LON, 488.0))
    doc = json.loads(text)
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    mission = doc["mission"]
    assert mission["plannedHomePosition"] == [HOME_LAT, HOME_LON, 488]
    assert mission["firmwareType"] == M.MAV_AUTOPILOT_PX4
    first = mission["items"][0]
    assert first["type"] == "SimpleItem" and first["doJumpId"] == 1
    assert first["params"][3] is None                      # NaN is null, as QGC writes it
    assert same_items(plan_file.parse_plan(text), items)


def test_plan_do_jump_names_a_do_jump_id_in_the_file_and_a_seq_on_the_wire():
    items = sample_items()[:2] + [MissionItem(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION,
                                              (1, 3, 0, 0, 0, 0, 0))]
    doc = json.loads(plan_file.format_plan(items))
    assert doc["mission"]["items"][2]["params"][0] == 2       # item seq 1 is doJumpId 2
    assert plan_file.parse_plan(json.dumps(doc))[2].params[0] == 1


def test_plan_reads_a_qgc_file():
    text = json.dumps({
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "mission": {"firmwareType": 12, "version": 2, "plannedHomePosition": [47.39, 8.54, 488],
                    "items": [
                        {"AMSLAltAboveTerrain": None, "Altitude": 16, "AltitudeMode": 1,
                         "autoContinue": True, "command": 22, "doJumpId": 1, "frame": 3,
                         "params": [0, 0, 0, None, 47.3977507, 8.5456074, 16],
                         "type": "SimpleItem"},
                        {"autoContinue": False, "command": 16, "doJumpId": 2, "frame": 3,
                         "params": [0, 0, 0, None, 47.399199, 8.546214, 16],
                         "type": "SimpleItem"}]}})
    items = plan_file.parse_plan(text)
    assert [(i.command, i.frame, i.autocontinue) for i in items] == [(22, 3, True),
                                                                     (16, 3, False)]
    assert items[0].params[4] == 47.3977507 and math.isnan(items[0].params[3])


@pytest.mark.parametrize("change, reason", [
    (lambda d: d.update(fileType="Mission"), "not a QGroundControl plan"),
    (lambda d: d["mission"].pop("items"), "no \"items\" list"),
    (lambda d: d["mission"]["items"].append({"type": "ComplexItem",
                                             "complexItemType": "survey"}),
     "mission item 5: a ComplexItem (survey) is not supported"),
    (lambda d: d["mission"]["items"][1].update(params=[0, 0, 0]), "list of 7 numbers"),
    (lambda d: d["mission"]["items"][1].update(params=[0, 0, 0, 0, "x", 0, 0]),
     "mission item 2: param5 must be a number"),
    (lambda d: d["mission"]["items"][1].pop("command"), "mission item 2: no 'command'"),
    (lambda d: d["mission"]["items"][1].update(params=[0, 0, 0, 0, 1000.0, 0, 0]),
     "does not fit MISSION_ITEM_INT"),
    (lambda d: d["mission"]["items"][1].update(doJumpId=1), "doJumpId 1 also used"),
])
def test_plan_refuses_bad_files_with_a_reason(change, reason):
    doc = json.loads(plan_file.format_plan(sample_items()))
    change(doc)
    with pytest.raises(MissionFileError) as err:
        plan_file.parse_plan(json.dumps(doc), "m.plan")
    assert reason in str(err.value)


def test_plan_json_syntax_error_names_the_line():
    text = '{\n  "fileType": "Plan",\n  "mission": {\n    "items": [,]\n  }\n}\n'
    with pytest.raises(MissionFileError, match=r"m.plan: line 4 column \d+: not valid JSON"):
        plan_file.parse_plan(text, "m.plan")


def test_wpl_round_trip_and_layout():
    items = sample_items()
    text = plan_file.format_wpl(items)
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    fields = lines[2].split("\t")
    assert len(fields) == 12
    assert fields[:4] == ["1", "0", "3", "16"] and fields[8:] == ["47.3977869", "8.5456603",
                                                                   "3.5", "1"]
    assert same_items(plan_file.parse_wpl(text), items)


def test_wpl_lines_are_the_items_as_they_are():
    # an ArduPilot-style file: seq 0 is home; as PX4, it is uploaded as item 0
    text = ("QGC WPL 110\n"
            "0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1\n"
            "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t5\t1\n")
    items = plan_file.parse_wpl(text)
    assert [i.command for i in items] == [16, 22]
    assert items[0].current and not items[1].current


@pytest.mark.parametrize("body, line, reason", [
    ("0\t0\t3\t16\t0\t0\t0\t0\t47.3\t8.5\t3\n", 2, "expected 12 tab-separated fields"),
    ("0\t0\t3\tWP\t0\t0\t0\t0\t47.3\t8.5\t3\t1\n", 2, "command: expected an integer"),
    ("0\t0\t3\t16\t0\t0\t0\t0\t47.3\tx\t3\t1\n", 2, "y: expected a number"),
    ("0\t0\t3\t16\t0\t0\t0\t0\t47.3\t8.5\t3\t1\n2\t0\t3\t16\t0\t0\t0\t0\t47.3\t8.5\t3\t1\n",
     3, "seq 2 out of order (expected 1)"),
    ("0\t0\t3\t16\t0\t0\t0\t0\t47.3\t8.5\t3\t7\n", 2, "must be 0 or 1"),
])
def test_wpl_refuses_a_bad_line_by_its_number(body, line, reason):
    with pytest.raises(MissionFileError) as err:
        plan_file.parse_wpl("QGC WPL 110\n" + body, "m.txt")
    assert err.value.where == f"line {line}"
    assert reason in str(err.value)


def test_wpl_needs_its_header():
    with pytest.raises(MissionFileError, match="m.txt: line 1: expected the header"):
        plan_file.parse_wpl("QGC WPL 120\n", "m.txt")


def test_mission_item_int_round_trip():
    for it in sample_items():
        msg = plan_file.item_message(it, 3, 1, 1)
        assert msg.seq == 3 and msg.mission_type == 0
        mav = M.MAVLink(None, 255, 190)
        back = mav.decode(bytearray(msg.pack(mav)))
        assert plan_file.item_from_message(back).same(it)


def test_format_float32_is_short_and_exact():
    assert format_float32(0.15000000596046448) == "0.15"
    assert format_float32(500.0) == "500"
    assert format_float32(2.5) == "2.5"


# ============================================================ the CLI without a vehicle
def test_unreachable_vehicle_exits_3_quickly():
    (port,) = free_udp_ports(1)
    t0 = time.monotonic()
    r = run_gcs(f"udpin:127.0.0.1:{port}", "status", "--timeout", "1")
    assert r.returncode == 3
    assert time.monotonic() - t0 < 6.0
    assert f"no vehicle heard on udpin:127.0.0.1:{port} within 1 s" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("args, text", [
    (["inject", "9", "--off"], "rotors are 1..8"),
    (["inject", "1"], "one of the arguments"),
    (["inject", "1", "--effectiveness", "1.5"], "must be in [0, 1]"),
    (["fdi", "--manual", "1,1,1"], "expected 8 comma-separated values"),
    (["mode", "acro"], "unknown mode 'acro'"),
    (["takeoff", "nan"], "finite"),
    (["params"], "required"),
])
def test_bad_usage_exits_2_without_contacting_anything(args, text):
    (port,) = free_udp_ports(1)
    r = run_gcs(f"udpin:127.0.0.1:{port}", *args, "--timeout", "5")
    assert r.returncode == 2, r.stderr
    assert text in r.stderr


def test_bad_files_are_refused_before_connecting(tmp_path):
    (port,) = free_udp_ports(1)
    url = f"udpin:127.0.0.1:{port}"
    bad_params = tmp_path / "bad.params"
    bad_params.write_text("# header\n1\t1\tMIS_TAKEOFF_ALT\t3\t9\n1\t1\tCOM_DL_LOSS_T\t1.5\t6\n")
    r = run_gcs(url, "params", "load", bad_params, "--timeout", "5")
    assert r.returncode == 2
    assert f"{bad_params}: line 3: COM_DL_LOSS_T" in r.stderr
    survey = json.loads(plan_file.format_plan(sample_items()))
    survey["mission"]["items"].append({"type": "ComplexItem", "complexItemType": "survey"})
    plan = tmp_path / "survey.plan"
    plan.write_text(json.dumps(survey))
    r = run_gcs(url, "mission", "upload", plan, "--timeout", "5")
    assert r.returncode == 2 and "ComplexItem (survey) is not supported" in r.stderr
    r = run_gcs(url, "mission", "upload", tmp_path / "missing.plan", "--timeout", "5")
    assert r.returncode == 2 and "no such file" in r.stderr


def test_ctrl_c_while_waiting_is_no_traceback():
    (port,) = free_udp_ports(1)
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "--connect",
                          f"udpin:127.0.0.1:{port}", "status", "--timeout", "30"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.5)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=10)
    assert p.returncode == 130
    assert "Traceback" not in err and "interrupted" in err


# ==================================================== the link against a scripted vehicle
class ScriptedVehicle:
    """A vehicle that sends HEARTBEATs to the GCS port and answers COMMAND_LONG by a script
    (a function of the command message and how many came before it)."""

    def __init__(self, gcs_port, answer):
        (port,) = free_udp_ports(1)
        self.link = MavlinkUdp(("127.0.0.1", port), ("127.0.0.1", gcs_port), 1, 1)
        self.answer = answer
        self.commands = []
        self.gcs_heartbeats = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        next_beat = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_beat:
                self.link.send(M.MAVLink_heartbeat_message(
                    M.MAV_TYPE_OCTOROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_STANDBY, 3))
                next_beat = now + 0.2
            for data, _ in self.link.receive_datagrams():
                for m in self.link.parse_datagram(data):
                    self.seen(m, data)
            time.sleep(0.005)

    def seen(self, m, data):
        if m.get_type() == "HEARTBEAT" and m.type == M.MAV_TYPE_GCS:
            self.gcs_heartbeats.append((time.monotonic(), m, data[0]))
        else:
            self.commands.append(m)
            for reply in self.answer(m, len(self.commands) - 1):
                self.link.send(reply)

    def close(self):
        self._stop.set()
        self._t.join(2)
        self.link.close()


def _ack(m, result, progress=0):
    return M.MAVLink_command_ack_message(m.command, result, progress, 0, 255, 190)


def _scripted(answer):
    (gcs_port,) = free_udp_ports(1)
    fake = ScriptedVehicle(gcs_port, answer)
    v = Vehicle.connect(f"udpin:127.0.0.1:{gcs_port}", 5.0)
    return fake, v


def test_gcs_heartbeat_at_1hz_as_255_190_in_mavlink2():
    fake, v = _scripted(lambda m, n: [])
    try:
        time.sleep(3.2)
        beats = list(fake.gcs_heartbeats)
    finally:
        v.close()
        fake.close()
    assert 3 <= len(beats) <= 5
    gaps = [b[0] - a[0] for a, b in zip(beats, beats[1:])]
    assert all(0.8 < g < 1.2 for g in gaps), gaps
    for _, m, magic in beats:
        assert (m.get_srcSystem(), m.get_srcComponent()) == (255, 190)
        assert magic == 0xFD                                   # MAVLink 2
        assert m.autopilot == M.MAV_AUTOPILOT_INVALID


def test_command_is_retried_with_the_confirmation_counting_up():
    arms = []

    def answer(m, n):
        if m.get_type() != "COMMAND_LONG" or m.command != M.MAV_CMD_COMPONENT_ARM_DISARM:
            return []
        arms.append(m)
        return [] if len(arms) < 3 else [_ack(m, M.MAV_RESULT_ACCEPTED)]
    fake, v = _scripted(answer)
    try:
        res = v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, ack_timeout=0.3)
    finally:
        v.close()
        fake.close()
    assert res.accepted
    assert [c.confirmation for c in arms] == [0, 1, 2]
    assert all(c.param1 == 1 for c in arms)


def test_param_list_asks_again_for_what_the_stream_lost():
    table = [("A", 1.5, 9), ("B", 7, 6), ("C", -2, 6), ("D", 0.25, 9), ("E", 3.0, 9)]

    def value(i):
        name, v, t = table[i]
        return M.MAVLink_param_value_message(name.encode(), encode_value(v, t), t,
                                             len(table), i)

    def answer(m, n):
        if m.get_type() == "PARAM_REQUEST_LIST":
            return [value(i) for i in (0, 1, 3)]           # 2 and 4 lost
        if m.get_type() == "PARAM_REQUEST_READ" and m.param_index >= 0:
            return [value(m.param_index)]
        return []
    fake, v = _scripted(answer)
    try:
        params = v.param_list(quiet_s=0.3)
    finally:
        v.close()
        fake.close()
    assert [(p.name, p.value, p.index) for p in params] == [
        ("A", 1.5, 0), ("B", 7, 1), ("C", -2, 2), ("D", 0.25, 3), ("E", 3.0, 4)]
    reads = [m.param_index for m in fake.commands if m.get_type() == "PARAM_REQUEST_READ"]
    assert reads == [2, 4]


def test_in_progress_waits_for_the_final_ack_and_a_refusal_carries_its_reason():
    def answer(m, n):
        if m.get_type() != "COMMAND_LONG" or m.command == M.MAV_CMD_REQUEST_MESSAGE:
            return []
        if m.command == M.MAV_CMD_INJECT_FAILURE:
            return [_ack(m, M.MAV_RESULT_IN_PROGRESS)]
        return [M.MAVLink_statustext_message(M.MAV_SEVERITY_WARNING, b"no, because"),
                _ack(m, M.MAV_RESULT_DENIED)]
    fake, v = _scripted(answer)
    try:
        def late_final():
            time.sleep(1.5)            # longer than the ack timeout: no resend meanwhile
            fake.link.send(M.MAVLink_command_ack_message(M.MAV_CMD_INJECT_FAILURE,
                                                         M.MAV_RESULT_ACCEPTED, 100, 0,
                                                         255, 190))
        threading.Thread(target=late_final, daemon=True).start()
        res = v.command(M.MAV_CMD_INJECT_FAILURE, 101, 1, 3, 0, ack_timeout=0.5)
        assert res.accepted
        assert [m.command for m in fake.commands if m.get_type() == "COMMAND_LONG"
                and m.command == M.MAV_CMD_INJECT_FAILURE] == [M.MAV_CMD_INJECT_FAILURE]
        res = v.command(M.MAV_CMD_NAV_LAND, check=False)
        assert res.name == "MAV_RESULT_DENIED" and res.texts == ("no, because",)
    finally:
        v.close()
        fake.close()


# ============================================================= against the real vehicle
def test_status_json_of_the_grounded_vehicle(vehicle):
    s = vehicle.status()
    assert (s["system"], s["component"]) == (1, 1)
    assert (s["autopilot"], s["vehicle_type"]) == ("PX4", "OCTOROTOR")
    assert s["mode"] == "POSCTL" and s["armed"] is False
    assert s["system_status"] == "STANDBY" and s["landed_state"] == "ON_GROUND"
    assert abs(s["relative_alt_m"]) < 0.05
    assert abs(s["global"]["lat_deg"] - HOME_LAT) < 1e-6
    assert s["battery"]["voltage_v"] > 14 and s["battery"]["remaining_pct"] > 90
    assert len(s["rotor_speeds_rad_s"]) == 8 and max(s["rotor_speeds_rad_s"]) < 20
    assert set(s["attitude_deg"]) == {"roll", "pitch", "yaw"}
    assert len(s["effectiveness"]) == 8
    text = vehicle("status").stdout
    assert "POSCTL" in text and "ON_GROUND" in text and "rad/s" in text
    r = vehicle("--system", "7", "--timeout", "1.5", "status", rc=3)
    assert "no system 7 heard" in r.stderr
    r = vehicle("mission", "start", rc=4)
    assert "no mission" in r.stderr


def test_params_get_set_and_refusals(vehicle):
    assert vehicle("params", "get", "MIS_TAKEOFF_ALT").stdout.split() == ["MIS_TAKEOFF_ALT",
                                                                          "2.5"]
    r = vehicle("params", "set", "MIS_TAKEOFF_ALT", "3.25")
    assert r.stdout.strip() == "MIS_TAKEOFF_ALT: 2.5 -> 3.25"
    r = vehicle("params", "set", "MIS_TAKEOFF_ALT", "500", rc=4)
    assert "MIS_TAKEOFF_ALT" in r.stderr and "outside" in r.stderr
    assert "kept 3.25" in r.stderr
    # INT32 travels bytewise
    assert vehicle("params", "set", "COM_DL_LOSS_T", "12").stdout.strip() == \
        "COM_DL_LOSS_T: 10 -> 12"
    assert vehicle("params", "get", "COM_DL_LOSS_T").stdout.split()[1] == "12"
    r = vehicle("params", "set", "COM_DL_LOSS_T", "7.5", rc=2)
    assert "expected an integer" in r.stderr
    r = vehicle("params", "get", "NO_SUCH_PARAM", rc=4)
    assert "no parameter NO_SUCH_PARAM" in r.stderr
    listing = vehicle("params", "list", "MIS_*").stdout.splitlines()
    assert listing == ["MIS_TAKEOFF_ALT  3.25"]


def test_params_save_and_load(vehicle, tmp_path):
    saved = tmp_path / "vehicle.params"
    r = vehicle("params", "save", saved)
    entries = {p.name: p for p in params_file.read_params_file(saved)}
    assert f"saved {len(entries)} parameters" in r.stdout
    assert len(entries) == len(vehicle("params", "list").stdout.splitlines())
    assert (entries["MIS_TAKEOFF_ALT"].value, entries["MIS_TAKEOFF_ALT"].type) == (2.5, 9)
    assert (entries["COM_DL_LOSS_T"].value, entries["COM_DL_LOSS_T"].type) == (10, 6)
    text = saved.read_text()
    assert text.startswith("# Onboard parameters for Vehicle 1\n")
    # the same file again changes nothing
    r = vehicle("params", "load", saved)
    assert r.stdout.strip().endswith(f"0 set, {len(entries)} unchanged, 0 refused")
    # two changes, one of them refused by the vehicle
    edited = tmp_path / "edited.params"
    edited.write_text(text.replace("\tMIS_TAKEOFF_ALT\t2.5\t", "\tMIS_TAKEOFF_ALT\t4\t")
                          .replace("\tCOM_DL_LOSS_T\t10\t", "\tCOM_DL_LOSS_T\t1\t"))
    r = vehicle("params", "load", edited, rc=4)
    assert "MIS_TAKEOFF_ALT: 2.5 -> 4" in r.stdout
    assert "1 set" in r.stdout and "1 refused" in r.stdout
    assert "COM_DL_LOSS_T" in r.stderr and "outside" in r.stderr
    assert vehicle("params", "get", "MIS_TAKEOFF_ALT").stdout.split()[1] == "4"
    # a bad line or a parameter the vehicle does not have: nothing is sent
    for bad, reason in (("\tMPC_XY_CRUISE\t5\t", "\tMPC_XY_CRUISE\tfast\t"),
                        ("\tMPC_XY_CRUISE\t5\t", "\tMPC_XY_CRUIZE\t5\t")):
        broken = tmp_path / "broken.params"
        broken.write_text(text.replace("\tMIS_TAKEOFF_ALT\t2.5\t", "\tMIS_TAKEOFF_ALT\t6\t")
                              .replace(bad, reason))
        number = next(i for i, line in enumerate(broken.read_text().splitlines(), 1)
                      if reason in line)
        r = vehicle("params", "load", broken, rc=2)
        assert f"line {number}:" in r.stderr, r.stderr
        assert vehicle("params", "get", "MIS_TAKEOFF_ALT").stdout.split()[1] == "4"


def test_mission_upload_and_download_plan_and_wpl(vehicle, tmp_path):
    items = sample_items()
    plan = tmp_path / "square.plan"
    plan.write_text(plan_file.format_plan(items))
    assert vehicle("mission", "upload", plan).stdout.strip() == "uploaded 4 mission items"
    back = tmp_path / "back.plan"
    assert "downloaded 4 mission items" in vehicle("mission", "download", back).stdout
    doc = json.loads(back.read_text())
    assert abs(doc["mission"]["plannedHomePosition"][0] - HOME_LAT) < 1e-6
    assert same_items(plan_file.parse_plan(back.read_text()), items)
    # WPL on stdout, and a WPL file uploaded as it is
    stdout_wpl = vehicle("mission", "download").stdout
    assert same_items(plan_file.parse_wpl(stdout_wpl), items)
    wpl = tmp_path / "two.txt"
    wpl.write_text(plan_file.format_wpl(items[:2]))
    vehicle("mission", "upload", wpl)
    vehicle("mission", "download", tmp_path / "two_back.waypoints")
    assert same_items(plan_file.read_mission(tmp_path / "two_back.waypoints"), items[:2])
    # an item the vehicle does not fly: its MAV_MISSION_RESULT and the item
    bad = items[:1] + [MissionItem(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                   (5000.0, 0, 0, NAN, HOME_LAT, HOME_LON, 3.0))]
    wpl.write_text(plan_file.format_wpl(bad))
    r = vehicle("mission", "upload", wpl, rc=4)
    assert "MAV_MISSION_INVALID_PARAM1" in r.stderr and "item 1" in r.stderr
    assert "NAV_WAYPOINT" in r.stderr
    assert same_items(plan_file.parse_wpl(vehicle("mission", "download").stdout), items[:2])
    # started on the ground (disarmed), the vehicle is in AUTO.MISSION and waits to arm
    assert vehicle("mission", "start").stdout.strip() == "mission started at item 0"
    assert vehicle.status()["mode"] == "AUTO.MISSION"
    vehicle("mode", "position")
    assert vehicle("mission", "clear").stdout.strip() == "mission cleared"
    assert plan_file.parse_wpl(vehicle("mission", "download").stdout) == []
    r = vehicle("mode", "mission", rc=4)
    assert "no mission" in r.stderr


def arm_for_a_takeoff(vehicle):
    """Arm, for a takeoff that a second octo-gcs commands.  In lockstep at full speed the
    10 s the vehicle gives itself to take off after arming (COM_DISARM_PRFLT, as PX4)
    pass in well under a wall second on the ground, less than starting octo-gcs again
    takes on a loaded machine; so the auto-disarm is turned off first (0, as PX4)."""
    assert vehicle("params", "set", "COM_DISARM_PRFLT", "0").returncode == 0
    assert vehicle("arm").stdout.strip() == "armed"


def test_arm_takeoff_hold_and_land(vehicle):
    r = vehicle("takeoff", "2", rc=4)                     # not armed: the vehicle says why
    assert "MAV_RESULT_DENIED" in r.stderr and "not armed" in r.stderr
    arm_for_a_takeoff(vehicle)
    r = vehicle("takeoff", "2", "--wait", timeout=60)
    assert "reached" in r.stdout
    s = vehicle.status()
    assert s["armed"] and s["landed_state"] == "IN_AIR"
    assert abs(s["relative_alt_m"] - 2.0) < 0.35
    assert vehicle("mode", "hold").stdout.strip() == "mode AUTO.LOITER"
    r = vehicle("disarm", rc=4)
    assert "in flight" in r.stderr
    assert vehicle("land", "--wait", timeout=60).stdout.split()[-1] == "landed"
    wait_status(vehicle, lambda s: not s["armed"] and s["landed_state"] == "ON_GROUND", 10,
                "disarmed on the ground")


def test_watch_prints_a_line_per_update_until_ctrl_c(vehicle):
    p = subprocess.Popen([sys.executable, "-m", "gcs_tools.cli", "--connect", vehicle.url,
                          "watch"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = []
    t0 = time.monotonic()
    while len(lines) < 6 and time.monotonic() - t0 < 15:
        lines.append(p.stdout.readline())
    elapsed = time.monotonic() - t0
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=10)
    assert p.returncode == 0 and "Traceback" not in err
    assert all("POSCTL disarmed" in line for line in lines[1:]), lines
    # the live status line of octo-autopilot: every rotor healthy, full authority
    assert all("rotors 1-8: ok ok ok ok ok ok ok ok  alloc full" in line
               for line in lines[1:]), lines
    assert elapsed < 6.0                                   # about 4 lines a second


def test_inject_and_fdi_on_the_ground(vehicle):
    """Needs the vehicle side of MAV_CMD_INJECT_FAILURE and the FDI parameters."""
    out = vehicle("fdi").stdout
    assert "FDI_MODE  1 (estimate)" in out
    r = vehicle("inject", "3", "--effectiveness", "0.5")
    assert r.stdout.strip() == "rotor 3 at effectiveness 0.5"
    vehicle("inject", "0", "--restore")
    out = vehicle("fdi", "--manual", "1,1,0.5,1,1,1,1,0.25").stdout
    assert "FDI_MODE  2 (manual)" in out
    assert out.splitlines()[-1].split()[1:] == ["1.000", "1.000", "0.500", "1.000", "1.000",
                                               "1.000", "1.000", "0.250"]
    assert "FDI_MODE  1 (estimate)" in vehicle("fdi", "--estimate").stdout
    assert "estimates reset" in vehicle("fdi", "--reset").stdout
    vehicle("params", "set", "SYS_FAILURE_EN", "0")
    r = vehicle("inject", "1", "--off", rc=4)
    assert "MAV_RESULT_DENIED" in r.stderr and "SYS_FAILURE_EN" in r.stderr


def test_a_rotor_killed_in_the_hover_is_seen_by_the_fdi(vehicle):
    """Needs the vehicle side of MAV_CMD_INJECT_FAILURE and the FDI_W* stream."""
    arm_for_a_takeoff(vehicle)
    vehicle("takeoff", "2", "--wait", timeout=60)
    assert vehicle("inject", "2", "--off").stdout.strip() == "rotor 2 off"
    s = wait_status(vehicle, lambda s: s["effectiveness"][1] is not None
                    and s["effectiveness"][1] < 0.1, 5, "rotor 2 seen failed")
    assert all(w > 0.8 for i, w in enumerate(s["effectiveness"]) if i != 1)
    assert s["rotor_speeds_rad_s"][1] < 100
    time.sleep(2.0)
    s = vehicle.status()
    assert s["landed_state"] == "IN_AIR" and abs(s["relative_alt_m"] - 2.0) < 0.5
    assert any("rotor 2" in t["text"] for t in s["statustext"]) or \
        "rotor 2 failed" in vehicle.fc.output()
    vehicle("inject", "2", "--restore")
    vehicle("land", "--wait", timeout=60)
