"""The mission protocol state machine (vehicle side), message by message."""

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from autopilot.mission import MissionServer, validate_item

GCS = (255, 190)
HOME = (473977420, 85455940)


def from_gcs(msg):
    """A received message, as pymavlink hands it over (with its sender)."""
    mav = M.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
    return M.MAVLink(None).parse_buffer(msg.pack(mav))[0]


def item(seq, command=M.MAV_CMD_NAV_WAYPOINT, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
         p1=0.0, p2=1.0, x=HOME[0], y=HOME[1], z=10.0, legacy=False):
    if legacy:
        return from_gcs(M.MAVLink_mission_item_message(1, 1, seq, frame, command, 0, 1, p1, p2,
                                                       0, math.nan, x * 1e-7, y * 1e-7, z, 0))
    return from_gcs(M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, p1, p2,
                                                       0, math.nan, x, y, z, 0))


def upload(server, items, now=0.0):
    out = server.handle(from_gcs(M.MAVLink_mission_count_message(1, 1, len(items), 0)), now)
    replies = [out]
    for it in items:
        assert out and out[-1].get_type() == "MISSION_REQUEST_INT"
        assert out[-1].seq == it.seq
        out = server.handle(it, now)
        replies.append(out)
    return out


def test_upload_then_download_round_trip():
    s = MissionServer(1, 1)
    items = [item(0, M.MAV_CMD_NAV_TAKEOFF, z=5.0),
             item(1, x=HOME[0] + 500, z=5.0),
             item(2, M.MAV_CMD_DO_CHANGE_SPEED, frame=M.MAV_FRAME_MISSION, p1=1, p2=3.0, x=0, y=0,
                  z=0),
             item(3, M.MAV_CMD_NAV_LOITER_TIME, p1=5.0, z=5.0),
             item(4, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=M.MAV_FRAME_MISSION, x=0, y=0, z=0)]
    out = upload(s, items)
    assert [m.get_type() for m in out] == ["MISSION_ACK"]
    assert out[0].type == M.MAV_MISSION_ACCEPTED and out[0].target_system == GCS[0]
    assert len(s.items) == 5
    count = s.handle(from_gcs(M.MAVLink_mission_request_list_message(1, 1, 0)), 0.0)
    assert count[0].get_type() == "MISSION_COUNT" and count[0].count == 5
    got = [s.handle(from_gcs(M.MAVLink_mission_request_int_message(1, 1, i, 0)), 0.0)[0]
           for i in range(5)]
    assert [g.command for g in got] == [i.command for i in items]
    assert got[1].x == HOME[0] + 500 and got[0].current == 1 and got[1].current == 0
    # the legacy MISSION_REQUEST is answered with MISSION_ITEM_INT
    legacy = s.handle(from_gcs(M.MAVLink_mission_request_message(1, 1, 3, 0)), 0.0)[0]
    assert legacy.get_type() == "MISSION_ITEM_INT" and legacy.param1 == 5.0


def test_legacy_float_items_are_accepted():
    s = MissionServer(1, 1)
    out = upload(s, [item(0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT, legacy=True)])
    assert out[0].type == M.MAV_MISSION_ACCEPTED
    # MISSION_ITEM carries degrees as float32: about 4e-6 deg (0.4 m) at this latitude
    assert abs(s.items[0].x - HOME[0]) <= 40


@pytest.mark.parametrize("bad,result", [
    (dict(command=M.MAV_CMD_DO_SET_SERVO), M.MAV_MISSION_UNSUPPORTED),
    (dict(frame=M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME),
    (dict(p1=-3.0), M.MAV_MISSION_INVALID_PARAM1),
    (dict(p2=-1.0), M.MAV_MISSION_INVALID_PARAM2),
    (dict(x=950_000_000), M.MAV_MISSION_INVALID_PARAM5_X),
    (dict(y=-1_900_000_000), M.MAV_MISSION_INVALID_PARAM6_Y),
    (dict(z=math.nan), M.MAV_MISSION_INVALID_PARAM7),
])
def test_a_bad_item_gets_its_result_and_the_old_mission_stays(bad, result):
    s = MissionServer(1, 1)
    assert upload(s, [item(0), item(1)])[0].type == M.MAV_MISSION_ACCEPTED
    old = s.items
    out = upload(s, [item(0), item(1, **bad), item(2)][:2])
    assert out[0].get_type() == "MISSION_ACK" and out[0].type == result
    assert s.items == old and not s.busy


def test_unanswered_requests_are_repeated_then_cancelled():
    s = MissionServer(1, 1, timeout_s=1.0, retries=3)
    s.handle(from_gcs(M.MAVLink_mission_count_message(1, 1, 2, 0)), 0.0)
    assert s.tick(0.5) == []
    resent = [s.tick(t) for t in (1.0, 2.0, 3.0)]
    assert all(r and r[0].get_type() == "MISSION_REQUEST_INT" and r[0].seq == 0 for r in resent)
    final = s.tick(4.0)
    assert final[0].get_type() == "MISSION_ACK"
    assert final[0].type == M.MAV_MISSION_OPERATION_CANCELLED and not s.busy


def test_duplicate_items_ask_again_for_the_expected_one():
    s = MissionServer(1, 1)
    s.handle(from_gcs(M.MAVLink_mission_count_message(1, 1, 2, 0)), 0.0)
    s.handle(item(0), 0.0)
    again = s.handle(item(0), 0.0)
    assert again[0].get_type() == "MISSION_REQUEST_INT" and again[0].seq == 1
    assert s.handle(item(1), 0.0)[0].type == M.MAV_MISSION_ACCEPTED


def test_a_second_uploader_is_denied_while_busy():
    s = MissionServer(1, 1)
    s.handle(from_gcs(M.MAVLink_mission_count_message(1, 1, 2, 0)), 0.0)
    other = M.MAVLink(None, srcSystem=254, srcComponent=1)
    msg = M.MAVLink(None).parse_buffer(M.MAVLink_mission_count_message(1, 1, 1, 0).pack(other))[0]
    assert s.handle(msg, 0.0)[0].type == M.MAV_MISSION_DENIED


def test_clear_set_current_and_other_types():
    s = MissionServer(1, 1)
    upload(s, [item(0), item(1), item(2)])
    cur = s.handle(from_gcs(M.MAVLink_mission_set_current_message(1, 1, 2)), 0.0)[0]
    assert cur.get_type() == "MISSION_CURRENT" and cur.seq == 2 and s.current == 2
    assert s.handle(from_gcs(M.MAVLink_mission_set_current_message(1, 1, 9)), 0.0)[0].seq == 2
    fence = s.handle(from_gcs(M.MAVLink_mission_count_message(1, 1, 3,
                                                             M.MAV_MISSION_TYPE_FENCE)), 0.0)
    assert fence[0].type == M.MAV_MISSION_UNSUPPORTED
    listed = s.handle(from_gcs(M.MAVLink_mission_request_list_message(
        1, 1, M.MAV_MISSION_TYPE_RALLY)), 0.0)
    assert listed[0].count == 0
    ack = s.handle(from_gcs(M.MAVLink_mission_clear_all_message(1, 1, 0)), 0.0)[0]
    assert ack.type == M.MAV_MISSION_ACCEPTED and s.items == ()
    bad = s.handle(from_gcs(M.MAVLink_mission_request_int_message(1, 1, 0, 0)), 0.0)[0]
    assert bad.get_type() == "MISSION_ACK" and bad.type == M.MAV_MISSION_INVALID_SEQUENCE


def test_messages_for_another_vehicle_are_ignored():
    s = MissionServer(1, 1)
    assert s.handle(from_gcs(M.MAVLink_mission_count_message(7, 1, 2, 0)), 0.0) == []
    assert not s.busy


def test_zero_count_clears_and_validate_accepts_rtl_without_position():
    s = MissionServer(1, 1)
    upload(s, [item(0)])
    assert s.handle(from_gcs(M.MAVLink_mission_count_message(1, 1, 0, 0)), 0.0)[0].type == \
        M.MAV_MISSION_ACCEPTED and s.items == ()
    from autopilot.mission import item_from_message
    rtl = item_from_message(item(0, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, frame=M.MAV_FRAME_MISSION,
                                 x=0, y=0, z=0))
    assert validate_item(rtl) == M.MAV_MISSION_ACCEPTED
