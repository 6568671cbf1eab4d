"""Commands through a running octo-autopilot: exactly one COMMAND_ACK each, the
messages requested, stream intervals, and QGroundControl's first connect steps."""

import math
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

#: the tests share the module's vehicle: one pytest-xdist worker runs them all
pytestmark = pytest.mark.xdist_group("test_commands")


def collect(gcs, seconds):
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for msgs, _ in gcs.receive():
            out.extend(msgs)
        time.sleep(0.005)
    return out


def command(gcs, cmd, *params, use_int=False):
    p = list(params) + [0.0] * (7 - len(params))
    if use_int:
        gcs.send(M.MAVLink_command_int_message(1, 1, 0, cmd, 0, 0, *p[:4], int(p[4]),
                                               int(p[5]), p[6]))
    else:
        gcs.send(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))
    got = collect(gcs, 0.4)
    acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == cmd]
    assert len(acks) == 1, [m.get_type() for m in got]
    assert acks[0].target_system == 255 and acks[0].target_component == 190
    return acks[0].result, got


def test_autopilot_version_by_request_message_and_capabilities(shared_vehicle):
    vehicle = shared_vehicle
    result, got = command(vehicle, M.MAV_CMD_REQUEST_MESSAGE,
                          M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert result == M.MAV_RESULT_ACCEPTED
    version = [m for m in got if m.get_type() == "AUTOPILOT_VERSION"]
    assert len(version) == 1
    # exactly what is implemented, nothing more (no FTP, no SET_ATTITUDE_TARGET, ...)
    assert version[0].capabilities == (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                                       | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                                       | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                                       | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
    result, got = command(vehicle, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1, use_int=True)
    assert result == M.MAV_RESULT_ACCEPTED
    assert any(m.get_type() == "AUTOPILOT_VERSION" for m in got)


def test_unknown_commands_and_bad_parameters(shared_vehicle):
    vehicle = shared_vehicle
    assert command(vehicle, 31999)[0] == M.MAV_RESULT_UNSUPPORTED
    assert command(vehicle, M.MAV_CMD_REQUEST_MESSAGE, math.nan)[0] == M.MAV_RESULT_DENIED
    assert command(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 1.5)[0] == M.MAV_RESULT_DENIED
    assert command(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE,
                   -5.0)[0] == M.MAV_RESULT_DENIED
    assert command(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT,
                   -1.0)[0] == M.MAV_RESULT_DENIED


def test_qgc_connect_steps_are_answered(shared_vehicle):
    vehicle = shared_vehicle
    """SPEC §11: AUTOPILOT_VERSION, AVAILABLE_MODES (435: sent, in the development
    dialect, so unknown to this client's), component information (395), the parameter
    list, the mission download -- each answered, none left to time out."""
    result, _ = command(vehicle, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert result == M.MAV_RESULT_ACCEPTED
    result, got = command(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 435, 1)
    assert result == M.MAV_RESULT_ACCEPTED and any(m.get_type() == "UNKNOWN_435" for m in got)
    assert command(vehicle, M.MAV_CMD_REQUEST_MESSAGE, 395)[0] == M.MAV_RESULT_UNSUPPORTED
    vehicle.send(M.MAVLink_param_request_list_message(1, 1))
    got = collect(vehicle, 1.0)
    values = [m for m in got if m.get_type() == "PARAM_VALUE"]
    assert values and len({m.param_index for m in values}) == values[0].param_count
    vehicle.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    got = collect(vehicle, 0.5)
    assert any(m.get_type() == "MISSION_COUNT" for m in got)


def test_set_message_interval_changes_the_stream(vehicle):
    def attitude_rate():
        got = collect(vehicle, 1.0)
        return sum(m.get_type() == "ATTITUDE" for m in got)

    assert attitude_rate() > 35                                 # 50 Hz by default
    result, _ = command(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE,
                        100_000.0)                              # 10 Hz
    assert result == M.MAV_RESULT_ACCEPTED
    assert 6 <= attitude_rate() <= 14
    assert command(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE,
                   -1.0)[0] == M.MAV_RESULT_ACCEPTED
    assert attitude_rate() == 0
    assert command(vehicle, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE,
                   0.0)[0] == M.MAV_RESULT_ACCEPTED             # back to the default
    assert attitude_rate() > 35


def test_mavlink_ftp_is_refused_at_once(shared_vehicle):
    vehicle = shared_vehicle
    """MAVProxy asks for the parameters over FTP first and retries for ~11 s unless the
    vehicle NAKs: an OpenFileRO gets a NAK naming the request."""
    path = b"@PARAM/param.pck"
    req = (7).to_bytes(2, "little") + bytes([0, 4, len(path), 0, 0, 0]) + bytes(4) + path
    vehicle.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(req.ljust(251, b"\0"))))
    got = [m for m in collect(vehicle, 0.5) if m.get_type() == "FILE_TRANSFER_PROTOCOL"]
    assert len(got) == 1
    reply = bytes(got[0].payload)
    assert int.from_bytes(reply[0:2], "little") == 8         # sequence answered
    assert reply[3] == 129 and reply[5] == 4                  # NAK of OpenFileRO
    assert reply[4] == 1 and reply[12] == 7                   # one byte: UnknownCommand
    assert got[0].target_system == 255


def test_arm_hold_and_disarm_by_command(vehicle):
    result, got = command(vehicle, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert result == M.MAV_RESULT_ACCEPTED
    assert vehicle.autopilot.wait_for("armed, holding", 2.0)
    beats = [m for m in collect(vehicle, 2.5) if m.get_type() == "HEARTBEAT"]
    assert beats and beats[-1].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert beats[-1].system_status == M.MAV_STATE_ACTIVE
    positions = [m for m in collect(vehicle, 1.0) if m.get_type() == "LOCAL_POSITION_NED"]
    assert positions and all(abs(p.z) < 0.1 and abs(p.x) < 0.1 for p in positions)  # it holds
    assert command(vehicle, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)[0] == M.MAV_RESULT_ACCEPTED
    assert command(vehicle, M.MAV_CMD_COMPONENT_ARM_DISARM, 7.0)[0] == M.MAV_RESULT_DENIED
    # hovering (this profile has no ground): a plain disarm is refused, a forced one taken
    assert command(vehicle, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)[0] == M.MAV_RESULT_DENIED
    assert command(vehicle, M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0,
                   21196.0)[0] == M.MAV_RESULT_ACCEPTED
    beats = [m for m in collect(vehicle, 1.2) if m.get_type() == "HEARTBEAT"]
    assert beats and not beats[-1].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_arming_is_refused_with_a_reason_while_the_simulator_is_silent(procs):
    from conftest import free_udp_ports, start_autopilot

    from octo_common.mavlink_udp import MavlinkUdp
    sim_port, gcs_local, gcs_remote = free_udp_ports(3)
    gcs = MavlinkUdp(("127.0.0.1", gcs_remote), ("127.0.0.1", gcs_local), 255, 190)
    fc = start_autopilot(procs, sim_port, gcs_local, gcs_remote)
    assert fc.wait_for("GCS links", 10.0)
    result, got = command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert result == M.MAV_RESULT_DENIED
    texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
    assert any("arming refused: no state from the simulator" in t for t in texts), texts
    gcs.close()


def test_disarm_in_the_air_needs_force():
    """In process (no flight needed): armed 5 m above where it armed, a plain disarm is
    refused and a forced one accepted."""
    from conftest import free_udp_ports

    from autopilot.flight_controller import FlightController
    from octo_common import hil
    from octo_common.params import load_params
    from octo_common.sitl_config import load_sitl
    (gcs_local,) = free_udp_ports(1)
    fc = FlightController(load_params(), load_sitl(), gcs_ports=[(gcs_local, "127.0.0.1", 9)],
                          out=lambda *a, **k: None)
    fc.sim_link.receive_state(hil.StateSample(0, (0.0, 0.0, -5.0) + (0.0,) * 9, (225.0,) * 8,
                                              0, 0, 0, (0, 0, -9.8)))
    commander = fc.commander
    assert commander.try_arm()
    assert not commander.landed()
    assert commander.arm_disarm_command(0.0, 0.0) == M.MAV_RESULT_DENIED and commander.armed
    assert commander.arm_disarm_command(0.0, float(21196)) == M.MAV_RESULT_ACCEPTED
    assert not commander.armed


def test_available_modes_in_the_development_dialect_one_at_a_time_as_qgc_asks(shared_vehicle):
    vehicle = shared_vehicle
    """AVAILABLE_MODES read by a pymavlink client on the development dialect (where the
    message is defined): QGC asks for mode 1, 2, ... until mode_index == number_modes;
    index 0 sends them all; an index past the last is DENIED (as PX4).  The fields are
    PX4's for a multicopter."""
    from pymavlink.dialects.v20 import development as D

    from octo_common import modes
    parser = D.MAVLink(None)
    sender = D.MAVLink(None, 255, 190)

    def request(index, wait=0.4):
        vehicle.send_bytes(D.MAVLink_command_long_message(
            1, 1, D.MAV_CMD_REQUEST_MESSAGE, 0, D.MAVLINK_MSG_ID_AVAILABLE_MODES, index,
            0, 0, 0, 0, 0).pack(sender))
        got, end = [], time.monotonic() + wait
        while time.monotonic() < end:
            for data, _ in vehicle.receive_datagrams():
                got.extend(parser.parse_buffer(data) or [])
            acks = [m for m in got if m.get_type() == "COMMAND_ACK"
                    and m.command == D.MAV_CMD_REQUEST_MESSAGE]
            if acks and (acks[0].result != D.MAV_RESULT_ACCEPTED
                         or any(m.get_type() == "AVAILABLE_MODES" for m in got)):
                break
            time.sleep(0.005)
        assert len(acks) == 1, [m.get_type() for m in got]
        return acks[0].result, [m for m in got if m.get_type() == "AVAILABLE_MODES"]

    listed, index = [], 1
    while True:
        result, got = request(index)
        assert result == D.MAV_RESULT_ACCEPTED and len(got) == 1
        m = got[0]
        assert m.mode_index == index and m.get_srcSystem() == 1
        listed.append(m)
        if m.mode_index >= m.number_modes:
            break
        index += 1
        assert index <= 20
    assert [m.custom_mode for m in listed] == [mode.custom_mode for mode in modes.SUPPORTED]
    assert {m.number_modes for m in listed} == {len(modes.SUPPORTED)}
    by_mode = {modes.from_custom_mode(m.custom_mode): m for m in listed}
    expected = {
        modes.POSCTL: (D.MAV_STANDARD_MODE_POSITION_HOLD, 0, ""),
        modes.ALTCTL: (D.MAV_STANDARD_MODE_ALTITUDE_HOLD, 0, ""),
        modes.TAKEOFF: (D.MAV_STANDARD_MODE_TAKEOFF, D.MAV_MODE_PROPERTY_ADVANCED, ""),
        modes.LOITER: (D.MAV_STANDARD_MODE_NON_STANDARD, D.MAV_MODE_PROPERTY_ADVANCED, "Hold"),
        modes.MISSION: (D.MAV_STANDARD_MODE_MISSION, D.MAV_MODE_PROPERTY_ADVANCED, ""),
        modes.RTL: (D.MAV_STANDARD_MODE_SAFE_RECOVERY, D.MAV_MODE_PROPERTY_ADVANCED, ""),
        modes.LAND: (D.MAV_STANDARD_MODE_LAND, D.MAV_MODE_PROPERTY_ADVANCED, ""),
        modes.OFFBOARD: (D.MAV_STANDARD_MODE_NON_STANDARD, D.MAV_MODE_PROPERTY_ADVANCED,
                         "Offboard"),
    }
    assert {mode: (m.standard_mode, m.properties, m.mode_name)
            for mode, m in by_mode.items()} == expected
    result, every = request(0, wait=0.6)
    assert result == D.MAV_RESULT_ACCEPTED
    assert [(m.mode_index, m.custom_mode) for m in every] == \
        [(m.mode_index, m.custom_mode) for m in listed]
    for bad in (len(modes.SUPPORTED) + 1, -1, 1.5):
        assert request(bad) == (D.MAV_RESULT_DENIED, [])
    assert vehicle.autopilot.p.poll() is None
