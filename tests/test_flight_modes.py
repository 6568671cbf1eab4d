"""Flights driven from a ground station with pymavlink, against the real processes (an
octo-autopilot and an octo-sim on the realistic profile, starting on the ground): arming,
takeoff, modes, a mission flown to the end, landing with auto-disarm, offboard, and the
refusals.

They fly in lockstep (the vehicle's clock is the simulator's, so a flight is the same
whatever the machine's load, and on a quiet machine faster than real time); what they
check is the protocol and the navigation, and how long the vehicle flies is measured in
flight time (``T_FLIGHT``), not wall time.  The GCS link-loss failsafe, whose timer is
wall time (PX4's ``COM_DL_LOSS_T``), flies in real time."""

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from octo_common import hil, modes
from octo_common.param_encoding import encode_value
from octo_common.sitl_config import load_sitl

SITL = load_sitl()
HOME = hil.Home(SITL.home_lat_deg, SITL.home_lon_deg, SITL.home_alt_m)

pytestmark = pytest.mark.lockstep


class Ground:
    """A pymavlink ground station on the vehicle's GCS link that keeps the latest message
    of each type."""

    def __init__(self, link):
        self.link = link
        self.latest: dict = {}
        self.seen: list = []

    def pump(self, seconds=0.0):
        end = time.monotonic() + seconds
        while True:
            for msgs, _ in self.link.receive():
                for m in msgs:
                    self.latest[m.get_type()] = m
                    self.seen.append(m)
            if time.monotonic() >= end:
                return
            time.sleep(0.005)

    def wait(self, predicate, timeout, what):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.02)
            if predicate(self):
                return
        raise AssertionError(f"not {what} within {timeout} s; last: "
                             f"{ {k: str(v) for k, v in self.latest.items()} }\n"
                             f"{self.link.autopilot.output()}")

    def command(self, cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        start = len(self.seen)
        self.link.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            self.pump(0.02)
            acks = [m for m in self.seen[start:] if m.get_type() == "COMMAND_ACK"
                    and m.command == cmd]
            if acks:
                self.pump(0.1)
                acks = [m for m in self.seen[start:] if m.get_type() == "COMMAND_ACK"
                        and m.command == cmd]
                assert len(acks) == 1
                return acks[0].result
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    def fast_telemetry(self):
        """The streams a test watches, at rates that still sample a lockstep flight
        flown faster than real time (the streams' rates are wall time): HEARTBEAT (the
        mode) and EXTENDED_SYS_STATE at 20 Hz, GLOBAL_POSITION_INT at 50 Hz,
        BATTERY_STATUS at 10 Hz."""
        for msg_id, hz in ((M.MAVLINK_MSG_ID_HEARTBEAT, 20),
                           (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 20),
                           (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50),
                           (M.MAVLINK_MSG_ID_BATTERY_STATUS, 10)):
            assert self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id,
                                1e6 / hz) == M.MAV_RESULT_ACCEPTED

    def flight_time(self):
        """The vehicle's flight time (T_FLIGHT, simulation time since arming; None if it
        has not reported one)."""
        values = [m.value for m in self.seen[-400:] if m.get_type() == "NAMED_VALUE_FLOAT"
                  and m.name == "T_FLIGHT"]
        return values[-1] if values else None

    def wait_flying(self, predicate, seconds, what):
        """As :meth:`wait`, with a bound in flight time: ``predicate`` must hold within
        ``seconds`` of flight (T_FLIGHT; in real time that is about wall time, in
        lockstep it is the simulator's, whatever the machine's load)."""
        start = None
        wall_end = time.monotonic() + 30.0 + 20.0 * seconds
        while time.monotonic() < wall_end:
            self.pump(0.02)
            if predicate(self):
                return
            t = self.flight_time()
            if t is not None:
                start = t if start is None else start
                if t - start > seconds:
                    break
        raise AssertionError(f"not {what} within {seconds} s of flight; last: "
                             f"{ {k: str(v) for k, v in self.latest.items()} }\n"
                             f"{self.link.autopilot.output()}")

    def fly(self, seconds, timeout=None, during=None):
        """Pump until the vehicle has flown ``seconds`` more of flight time (in lockstep
        that is not wall time); ``during()`` is called every pump (a setpoint stream)."""
        self.wait(lambda g: g.flight_time() is not None, 5.0, "a flight time")
        until = self.flight_time() + seconds
        end = time.monotonic() + (timeout if timeout is not None else 10.0 + 10.0 * seconds)
        while self.flight_time() < until:
            assert time.monotonic() < end, f"{seconds} s of flight not flown in time"
            if during is not None:
                during()
            self.pump(0.02)

    def texts(self):
        return [m.text for m in self.seen if m.get_type() == "STATUSTEXT"]

    def mode(self):
        hb = self.latest.get("HEARTBEAT")
        return modes.from_custom_mode(hb.custom_mode) if hb else None

    def armed(self):
        hb = self.latest.get("HEARTBEAT")
        return bool(hb and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def height(self):
        return self.latest["GLOBAL_POSITION_INT"].relative_alt * 1e-3

    def landed_state(self):
        ext = self.latest.get("EXTENDED_SYS_STATE")
        return ext.landed_state if ext else None

    def set_mode(self, mode):
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            mode.main, mode.sub)

    def set_param(self, name, value, param_type=M.MAV_PARAM_TYPE_REAL32):
        start = len(self.seen)
        self.link.send(M.MAVLink_param_set_message(1, 1, name.encode(),
                                                   encode_value(value, param_type), param_type))
        self.wait(lambda g: any(m.get_type() == "PARAM_VALUE" and m.param_id == name
                                for m in g.seen[start:]), 3.0, f"{name} answered")

    def beat(self):
        self.link.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID,
                                                   0, 0, 0, 3))

    def take_off(self, height):
        assert self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
        assert self.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6,
                            HOME.alt_m + height) == M.MAV_RESULT_ACCEPTED
        self.wait_flying(lambda g: g.mode() == modes.LOITER, 15.0, "holding after the takeoff")

    def upload(self, items):
        self.link.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
        for it in items:
            self.wait(lambda g, seq=it.seq: any(m.get_type() == "MISSION_REQUEST_INT"
                                                and m.seq == seq for m in g.seen[-50:]),
                      3.0, f"asked for item {it.seq}")
            self.link.send(it)
        self.wait(lambda g: "MISSION_ACK" in g.latest, 3.0, "mission acknowledged")
        return self.latest.pop("MISSION_ACK").type


def item(seq, north, east, alt, command=M.MAV_CMD_NAV_WAYPOINT, hold=0.0, radius=0.5):
    lat, lon, _ = hil.ned_to_global(HOME, north, east, 0.0)
    return M.MAVLink_mission_item_int_message(
        1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, 0, 1, hold, radius, 0.0,
        math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), alt, 0)


def test_takeoff_mission_and_landing_from_the_ground(grounded_vehicle):
    g = Ground(grounded_vehicle)
    g.wait(lambda g: "EXTENDED_SYS_STATE" in g.latest and "HEARTBEAT" in g.latest, 5.0,
           "telemetry")
    g.fast_telemetry()
    assert g.landed_state() == M.MAV_LANDED_STATE_ON_GROUND
    assert g.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6,
                     HOME.alt_m + 3.0) == M.MAV_RESULT_DENIED           # not armed
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
    g.wait(lambda g: g.armed(), 2.0, "armed")
    assert g.latest["ESC_TELEMETRY_1_TO_4"].rpm[0] < 100               # still stopped
    # param7 is AMSL (PX4): 3 m above home
    assert g.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6,
                     HOME.alt_m - 10.0) == M.MAV_RESULT_DENIED          # below home
    assert any("is below home" in t for t in g.texts())
    assert g.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6,
                     HOME.alt_m + 3.0) == M.MAV_RESULT_ACCEPTED
    g.wait(lambda g: g.mode() == modes.TAKEOFF, 2.0, "in AUTO.TAKEOFF")
    g.wait_flying(lambda g: g.mode() == modes.LOITER, 15.0, "holding after the takeoff")
    g.fly(1.0)
    assert abs(g.height() - 3.0) < 0.2
    assert g.landed_state() == M.MAV_LANDED_STATE_IN_AIR
    # a square mission, 5 m sides, and back
    items = [item(0, 5.0, 0.0, 3.0), item(1, 5.0, 5.0, 3.0, hold=1.0), item(2, 0.0, 5.0, 4.0),
             item(3, 0.0, 0.0, 3.0)]
    assert g.upload(items) == M.MAV_MISSION_ACCEPTED
    assert g.command(M.MAV_CMD_MISSION_START, 0, 3) == M.MAV_RESULT_ACCEPTED
    g.wait(lambda g: g.mode() == modes.MISSION, 2.0, "in AUTO.MISSION")

    def reached(g):
        return [m.seq for m in g.seen if m.get_type() == "MISSION_ITEM_REACHED"]
    g.wait_flying(lambda g: reached(g) == [0, 1, 2, 3], 60.0, "every item reached")
    g.wait_flying(lambda g: g.mode() == modes.LOITER, 5.0, "holding after the mission")
    current = g.latest["MISSION_CURRENT"]
    assert current.total == 4 and current.mission_state == M.MISSION_STATE_COMPLETE
    g.fly(2.0)
    pos = g.latest["LOCAL_POSITION_NED"]
    assert math.hypot(pos.x, pos.y) < 0.5 and abs(pos.z + 3.0) < 0.3
    # land here: touchdown, motors stopped, disarmed by itself
    assert g.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    g.wait(lambda g: g.mode() == modes.LAND, 2.0, "in AUTO.LAND")
    g.wait_flying(lambda g: not g.armed(), 25.0, "disarmed after landing")
    assert g.landed_state() == M.MAV_LANDED_STATE_ON_GROUND
    assert "landed" in g.texts()
    assert abs(g.height()) < 0.1


def test_modes_and_their_refusals(grounded_vehicle):
    g = Ground(grounded_vehicle)
    g.wait(lambda g: "HEARTBEAT" in g.latest, 5.0, "a heartbeat")
    g.fast_telemetry()
    assert g.mode() == modes.POSCTL
    assert g.set_mode(modes.MISSION) == M.MAV_RESULT_DENIED             # no mission
    assert any("no mission uploaded" in t for t in g.texts())
    assert g.set_mode(modes.OFFBOARD) == M.MAV_RESULT_DENIED            # no setpoints
    assert g.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                     5, 0) == M.MAV_RESULT_DENIED                         # ACRO: not flown
    assert g.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 50.0) == M.MAV_RESULT_DENIED
    assert g.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0) == M.MAV_RESULT_ACCEPTED
    assert g.set_mode(modes.ALTCTL) == M.MAV_RESULT_ACCEPTED
    g.wait(lambda g: g.mode() == modes.ALTCTL, 2.0, "ALTCTL in the heartbeat")
    # QGC's way: the SET_MODE message, no ack
    g.link.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                           modes.LOITER.custom_mode))
    g.wait(lambda g: g.mode() == modes.LOITER, 2.0, "AUTO.LOITER in the heartbeat")
    assert g.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_DENIED          # not flying
    assert g.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, 0, 0,
                     math.nan) == M.MAV_RESULT_DENIED
    assert g.command(M.MAV_CMD_PREFLIGHT_STORAGE, 1) == M.MAV_RESULT_FAILED   # no file
    assert g.command(M.MAV_CMD_PREFLIGHT_STORAGE, 7) == M.MAV_RESULT_DENIED
    # TIMESYNC is answered with our clock, and the request's ts1 echoed
    g.link.send(M.MAVLink_timesync_message(0, 123456789))
    g.wait(lambda g: "TIMESYNC" in g.latest, 2.0, "a TIMESYNC answer")
    assert g.latest["TIMESYNC"].ts1 == 123456789 and g.latest["TIMESYNC"].tc1 > 0
    assert g.link.autopilot.p.poll() is None


# flight time at the wall's pace: the setpoints (every pump, 20 ms of wall time) must
# arrive within 1 s of flight time, so a test process starved for 0.5 s of wall time on
# a loaded host lost the stream at speedup 2
@pytest.mark.lockstep(speedup=1)
def test_offboard_velocity_then_the_stream_stops_and_it_holds(grounded_vehicle):
    g = Ground(grounded_vehicle)
    g.wait(lambda g: "HEARTBEAT" in g.latest, 5.0, "a heartbeat")
    g.fast_telemetry()
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == M.MAV_RESULT_ACCEPTED
    assert g.command(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_ACCEPTED
    g.wait_flying(lambda g: g.mode() == modes.LOITER, 15.0, "holding after the takeoff")

    def setpoint():      # 1 m/s north, velocity only
        g.link.send(M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, 1.0, 0.0, 0.0,
            0, 0, 0, 0, 0))
    for _ in range(5):
        setpoint()
        g.pump(0.05)
    assert g.set_mode(modes.OFFBOARD) == M.MAV_RESULT_ACCEPTED
    g.fly(4.0, during=setpoint)
    g.pump(0.05)
    assert g.mode() == modes.OFFBOARD
    assert abs(g.latest["LOCAL_POSITION_NED"].vx - 1.0) < 0.2
    # the stream stops: COM_OBL_RC_ACT 0 holds position (POSCTL)
    g.wait_flying(lambda g: g.mode() == modes.POSCTL, 3.0, "the offboard-loss failsafe")
    assert any("offboard setpoints lost" in t for t in g.texts())
    g.fly(4.0)
    assert abs(g.latest["LOCAL_POSITION_NED"].vx) < 0.2
    assert g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == M.MAV_RESULT_DENIED   # flying


def test_reposition_then_rtl_returns_home_at_the_return_altitude_and_lands(grounded_vehicle):
    g = Ground(grounded_vehicle)
    g.wait(lambda g: "HEARTBEAT" in g.latest, 5.0, "a heartbeat")
    g.fast_telemetry()
    g.set_param("RTL_RETURN_ALT", 4.0)
    g.take_off(2.0)
    # DO_REPOSITION as COMMAND_INT (QGC's "go to location"), 6 m north, 2.5 m above home
    lat, lon, _ = hil.ned_to_global(HOME, 6.0, 0.0, 0.0)
    g.link.send(M.MAVLink_command_int_message(
        1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0, -1,
        M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan, int(round(lat * 1e7)),
        int(round(lon * 1e7)), 2.5))
    g.wait(lambda g: any(m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_DO_REPOSITION
                         and m.result == M.MAV_RESULT_ACCEPTED for m in g.seen), 2.0,
           "DO_REPOSITION accepted")
    g.wait_flying(lambda g: abs(g.latest["LOCAL_POSITION_NED"].x - 6.0) < 0.3
                  and abs(g.height() - 2.5) < 0.2, 20.0, "at the new position")
    assert g.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    g.wait(lambda g: g.mode() == modes.RTL, 2.0, "in AUTO.RTL")
    g.wait_flying(lambda g: not g.armed(), 40.0, "landed and disarmed at home")
    heights = [m.relative_alt * 1e-3 for m in g.seen if m.get_type() == "GLOBAL_POSITION_INT"]
    assert 3.8 < max(heights) < 4.5                    # climbed to RTL_RETURN_ALT first
    pos = g.latest["LOCAL_POSITION_NED"]
    assert math.hypot(pos.x, pos.y) < 0.3 and abs(pos.z) < 0.1


@pytest.mark.realtime            # COM_DL_LOSS_T is wall time, as PX4's
def test_gcs_link_loss_triggers_nav_dll_act(grounded_vehicle):
    g = Ground(grounded_vehicle)
    g.wait(lambda g: "HEARTBEAT" in g.latest, 5.0, "a heartbeat")
    g.set_param("COM_DL_LOSS_T", 5, M.MAV_PARAM_TYPE_INT32)
    g.set_param("NAV_DLL_ACT", 3, M.MAV_PARAM_TYPE_INT32)             # land
    g.beat()
    g.take_off(2.0)
    for _ in range(20):                                 # a GCS that is there ...
        g.beat()
        g.pump(0.1)
    assert g.mode() == modes.LOITER
    t0 = time.monotonic()                               # ... and then is not
    g.wait(lambda g: g.mode() == modes.LAND, 8.0, "the link-loss failsafe")
    assert time.monotonic() - t0 > 4.0
    assert any("GCS link lost" in t for t in g.texts())
    g.wait(lambda g: not g.armed(), 20.0, "landed and disarmed")
    g.beat()
    g.wait(lambda g: any("GCS link regained" in t for t in g.texts()), 2.0, "regained")


def test_the_battery_runs_down_warns_and_lands_at_critical(grounded_vehicle):
    g = Ground(grounded_vehicle)
    g.wait(lambda g: "BATTERY_STATUS" in g.latest, 5.0, "BATTERY_STATUS")
    g.fast_telemetry()
    assert g.latest["BATTERY_STATUS"].battery_remaining == 100
    g.set_param("SIM_BAT_MIN_PCT", 0.0)
    g.set_param("SIM_BAT_DRAIN", 15.0)                 # a full pack lasts 15 s of hover
    g.set_param("COM_LOW_BAT_ACT", 2, M.MAV_PARAM_TYPE_INT32)        # land at critical
    g.take_off(2.0)
    g.wait_flying(lambda g: any("Low battery" in t for t in g.texts()), 30.0,
                  "the low warning")
    assert g.mode() == modes.LOITER
    g.wait_flying(lambda g: g.mode() == modes.LAND, 10.0, "landing at critical")
    assert any("Critical battery" in t for t in g.texts())
    g.wait_flying(lambda g: not g.armed(), 20.0, "landed and disarmed")
    remaining = [m.battery_remaining for m in g.seen if m.get_type() == "BATTERY_STATUS"]
    assert remaining == sorted(remaining, reverse=True) and remaining[-1] < 10
    status = g.latest["SYS_STATUS"]
    assert status.battery_remaining == remaining[-1] or abs(
        status.battery_remaining - remaining[-1]) <= 2


def test_preflight_storage_reads_writes_and_resets_the_parameter_file(procs, tmp_path):
    from conftest import LOCKSTEP_SPEEDUP, _vehicle
    path = tmp_path / "params.yaml"
    g = Ground(_vehicle(procs, autopilot_args=("--param-file", str(path)),
                        lockstep=LOCKSTEP_SPEEDUP))
    g.wait(lambda g: "HEARTBEAT" in g.latest, 5.0, "a heartbeat")
    g.fast_telemetry()
    g.set_param("MPC_XY_CRUISE", 3.0)
    assert "MPC_XY_CRUISE: 3" in path.read_text()
    path.write_text("MPC_XY_CRUISE: 4.0\n")             # edited by hand
    assert g.command(M.MAV_CMD_PREFLIGHT_STORAGE, 0) == M.MAV_RESULT_ACCEPTED     # read
    g.link.send(M.MAVLink_param_request_read_message(1, 1, b"MPC_XY_CRUISE", -1))
    g.wait(lambda g: g.latest.get("PARAM_VALUE") is not None
           and g.latest["PARAM_VALUE"].param_value == 4.0, 2.0, "the file's value")
    assert g.command(M.MAV_CMD_PREFLIGHT_STORAGE, 2) == M.MAV_RESULT_ACCEPTED     # reset
    assert "MPC_XY_CRUISE" not in path.read_text()
    assert g.command(M.MAV_CMD_PREFLIGHT_STORAGE, 1) == M.MAV_RESULT_ACCEPTED     # write
    g.link.close()


def test_each_flight_has_a_telemetry_log_that_mavlogdump_reads(procs, tmp_path):
    import shutil
    import subprocess
    import sys

    from conftest import LOCKSTEP_SPEEDUP, _vehicle
    g = Ground(_vehicle(procs, "--profile", "realistic",
                        autopilot_args=("--tlog-dir", str(tmp_path / "logs")),
                        lockstep=LOCKSTEP_SPEEDUP))
    g.wait(lambda g: "HEARTBEAT" in g.latest, 5.0, "a heartbeat")
    g.fast_telemetry()
    assert not (tmp_path / "logs").exists()               # no flight, no log
    g.take_off(1.5)
    assert g.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    g.wait_flying(lambda g: not g.armed(), 20.0, "landed and disarmed")
    logs = sorted((tmp_path / "logs").glob("*.tlog"))
    assert len(logs) == 1
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(logs[0]))
    kinds, commands = set(), []
    while (m := log.recv_match()) is not None:
        kinds.add(m.get_type())
        if m.get_type() == "COMMAND_LONG":
            commands.append(m.command)                     # what the ground sent ...
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "COMMAND_ACK",
            "STATUSTEXT"} <= kinds                          # ... and what the vehicle did
    assert M.MAV_CMD_NAV_TAKEOFF in commands and M.MAV_CMD_NAV_LAND in commands
    dump = shutil.which("mavlogdump.py")
    if dump:
        out = subprocess.run([sys.executable, dump, "--types", "HEARTBEAT", str(logs[0])],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0 and "HEARTBEAT" in out.stdout
