"""The mission protocol through a running octo-autopilot, over real UDP with pymavlink."""

import math
import time

from pymavlink.dialects.v20 import ardupilotmega as M

HOME = (473977420, 85455940)


def wait_for(gcs, kind, timeout=3.0, **match):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for msgs, _ in gcs.receive():
            for m in msgs:
                if m.get_type() == kind and all(getattr(m, k) == v for k, v in match.items()):
                    return m
        time.sleep(0.005)
    raise AssertionError(f"no {kind} {match} within {timeout} s")


def waypoint(seq, dx=0, z=10.0, command=M.MAV_CMD_NAV_WAYPOINT):
    return M.MAVLink_mission_item_int_message(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                              command, 0, 1, 0.0, 1.0, 0.0, math.nan,
                                              HOME[0] + dx, HOME[1], z, 0)


def test_upload_download_clear_through_the_flight_controller(vehicle):
    gcs = vehicle
    wait_for(gcs, "HEARTBEAT", 5.0)
    items = [waypoint(0, command=M.MAV_CMD_NAV_TAKEOFF, z=5.0), waypoint(1, 400), waypoint(2, 800)]
    gcs.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
    for it in items:
        req = wait_for(gcs, "MISSION_REQUEST_INT", seq=it.seq)
        assert req.target_system == 255
        gcs.send(it)
    assert wait_for(gcs, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    # download
    gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert wait_for(gcs, "MISSION_COUNT").count == 3
    for seq in range(3):
        gcs.send(M.MAVLink_mission_request_int_message(1, 1, seq, 0))
        got = wait_for(gcs, "MISSION_ITEM_INT", seq=seq)
        assert got.command == items[seq].command and got.x == items[seq].x
    gcs.send(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, 0))
    # a bad item: the specific result, and the old mission is still there
    gcs.send(M.MAVLink_mission_count_message(1, 1, 1, 0))
    wait_for(gcs, "MISSION_REQUEST_INT", seq=0)
    bad = waypoint(0)
    bad.command = M.MAV_CMD_DO_SET_SERVO
    gcs.send(bad)
    assert wait_for(gcs, "MISSION_ACK").type == M.MAV_MISSION_UNSUPPORTED
    gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert wait_for(gcs, "MISSION_COUNT").count == 3
    # clear
    gcs.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
    assert wait_for(gcs, "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert wait_for(gcs, "MISSION_COUNT").count == 0
    assert gcs.autopilot.p.poll() is None
