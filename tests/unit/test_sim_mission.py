"""The vehicle half of the mission protocol: sequence, retries, timeouts, download, clear."""

import pytest

from companion.protocol import MissionAck, MissionCount, MissionItem, MissionItemInt, MissionRequest, MissionRequestInt
from companion.protocol import constants as C
from sim_bridge.mission import MAX_RETRIES, RETRY_S, MissionServer

HOME = MissionItemInt(seq=0, frame=C.MAV_FRAME_GLOBAL, x=52.0, y=4.0, z=1.0)


def server(result=C.MAV_MISSION_ACCEPTED):
    accepted = []

    def on_mission(items):
        accepted.append(items)
        return result
    return MissionServer(lambda: HOME, on_mission), accepted


def item(seq, lat=52.001, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    return MissionItemInt(target_system=1, target_component=1, seq=seq, frame=frame, command=C.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1, param1=0, param2=0, param3=0, param4=0, x=lat, y=4.0, z=30.0)


def records(replies):
    return [r for r, _ in replies]


def test_upload_in_sequence_then_ack():
    s, accepted = server()
    assert records(s.handle_count(MissionCount(target_system=1, target_component=1, count=3), "gcs", 255, 190, 0.0)) == [MissionRequestInt(target_system=255, target_component=190, seq=0)]
    assert records(s.handle_item(item(0), "gcs", 255, 190, 0.1)) == [MissionRequestInt(target_system=255, target_component=190, seq=1)]
    assert records(s.handle_item(item(1), "gcs", 255, 190, 0.2)) == [MissionRequestInt(target_system=255, target_component=190, seq=2)]
    assert records(s.handle_item(item(2, 52.002), "gcs", 255, 190, 0.3)) == [MissionAck(target_system=255, target_component=190, type=0)]
    assert len(accepted[-1]) == 3 and accepted[-1][0] == HOME  # item 0 is home, whatever was sent
    assert s.items[2].x == pytest.approx(52.002)


def test_out_of_sequence_item_is_re_requested():
    s, _ = server()
    s.handle_count(MissionCount(target_system=1, target_component=1, count=2), "gcs", 255, 190, 0.0)
    assert records(s.handle_item(item(1), "gcs", 255, 190, 0.1)) == [MissionRequestInt(target_system=255, target_component=190, seq=0)]


def test_silent_client_gets_retries_then_cancel():
    s, accepted = server()
    s.handle_count(MissionCount(target_system=1, target_component=1, count=2), "gcs", 255, 190, 0.0)
    assert s.tick(RETRY_S * 0.5) == []
    t, sent = 0.0, []
    for _ in range(MAX_RETRIES + 1):
        t += RETRY_S
        sent += records(s.tick(t))
    assert sent[:MAX_RETRIES] == [MissionRequestInt(target_system=255, target_component=190, seq=0)] * MAX_RETRIES
    assert sent[MAX_RETRIES] == MissionAck(target_system=255, target_component=190, type=C.MAV_MISSION_OPERATION_CANCELLED)
    assert s.upload is None and accepted == [] and len(s.items) == 1


def test_second_uploader_is_denied_while_one_is_active():
    s, _ = server()
    s.handle_count(MissionCount(target_system=1, target_component=1, count=2), "gcs", 255, 190, 0.0)
    reply, = records(s.handle_count(MissionCount(target_system=1, target_component=1, count=2), "companion", 1, 191, 0.5))
    assert reply == MissionAck(target_system=1, target_component=191, type=C.MAV_MISSION_DENIED)


def test_bad_items_end_the_transfer_with_the_reason():
    s, _ = server()
    s.handle_count(MissionCount(target_system=1, target_component=1, count=2), "gcs", 255, 190, 0.0)
    s.handle_item(item(0), "gcs", 255, 190, 0.0)
    reply, = records(s.handle_item(item(1, lat=95.0), "gcs", 255, 190, 0.1))
    assert reply.type == C.MAV_MISSION_INVALID_PARAM5_X
    s.handle_count(MissionCount(target_system=1, target_component=1, count=2), "gcs", 255, 190, 0.0)
    s.handle_item(item(0), "gcs", 255, 190, 0.0)
    reply, = records(s.handle_item(item(1, frame=C.MAV_FRAME_BODY_FRD), "gcs", 255, 190, 0.1))
    assert reply.type == C.MAV_MISSION_UNSUPPORTED_FRAME


def test_legacy_mission_item_and_request_are_understood():
    s, _ = server()
    s.handle_count(MissionCount(target_system=1, target_component=1, count=2), "gcs", 255, 190, 0.0)
    s.handle_item(MissionItem(target_system=1, target_component=1, seq=0, frame=3, command=16, current=0, autocontinue=1, param1=0, param2=0, param3=0, param4=0, x=52.0, y=4.0, z=10.0), "gcs", 255, 190, 0.0)
    ack, = records(s.handle_item(MissionItem(target_system=1, target_component=1, seq=1, frame=3, command=16, current=0, autocontinue=1, param1=0, param2=0, param3=0, param4=0, x=52.1, y=4.1, z=10.0), "gcs", 255, 190, 0.0))
    assert ack.type == C.MAV_MISSION_ACCEPTED
    reply, = records(s.handle_request(MissionRequest(target_system=1, target_component=1, seq=1), "gcs", 255, 190))
    assert isinstance(reply, MissionItem) and reply.x == pytest.approx(52.1)


def test_download_count_items_and_bad_seq():
    s, _ = server()
    assert records(s.handle_request_list(0, "gcs", 255, 190)) == [MissionCount(target_system=255, target_component=190, count=1, mission_type=0)]
    assert records(s.handle_request_list(C.MAV_MISSION_TYPE_FENCE, "gcs", 255, 190))[0].count == 0
    home, = records(s.handle_request(MissionRequestInt(target_system=1, target_component=1, seq=0), "gcs", 255, 190))
    assert (home.target_system, home.target_component, home.frame) == (255, 190, C.MAV_FRAME_GLOBAL)
    bad, = records(s.handle_request(MissionRequestInt(target_system=1, target_component=1, seq=5), "gcs", 255, 190))
    assert bad.type == C.MAV_MISSION_INVALID_SEQUENCE


def test_clear_all_and_empty_upload():
    s, accepted = server()
    s.items = [HOME, item(1)]
    assert records(s.handle_clear(0, "gcs", 255, 190))[0].type == C.MAV_MISSION_ACCEPTED
    assert s.items == [HOME]
    assert records(s.handle_count(MissionCount(target_system=1, target_component=1, count=0), "gcs", 255, 190, 0.0))[0].type == C.MAV_MISSION_ACCEPTED


def test_fence_uploads_are_unsupported():
    s, _ = server()
    reply, = records(s.handle_count(MissionCount(target_system=1, target_component=1, count=3, mission_type=C.MAV_MISSION_TYPE_FENCE), "gcs", 255, 190, 0.0))
    assert reply.type == C.MAV_MISSION_UNSUPPORTED


def test_items_without_an_upload_are_ignored():
    s, _ = server()
    assert s.handle_item(item(0), "gcs", 255, 190, 0.0) == []
    assert s.ignored == 1
