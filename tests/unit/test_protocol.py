"""The MAVLink codec: records round-trip through bytes, bad input is counted, never raised."""

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.protocol import (
    RECORD_TYPES,
    AdsbVehicle,
    CommandAck,
    CommandInt,
    GlobalPositionInt,
    MavlinkCodec,
    MissionItemInt,
    ParamValue,
    message_id,
)
from companion.protocol.fields import CDEG_U16, DEG_E7, FIELD_TABLE
from companion.protocol.fuzzing import build_frame


def round_trip(record, src=(1, 1)):
    sender, receiver = MavlinkCodec(*src), MavlinkCodec()
    inbound = receiver.feed(sender.encode(record))
    assert len(inbound) == 1
    assert (inbound[0].system_id, inbound[0].component_id) == src
    return inbound[0].record


@pytest.mark.parametrize("name", sorted(RECORD_TYPES))
def test_every_record_type_round_trips_with_defaults(name):
    record = RECORD_TYPES[name]()
    assert round_trip(record) == record


def test_table_names_only_real_fields():
    for name, table in FIELD_TABLE.items():
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
        for record_field, (mav_field, _) in table.items():
            assert mav_field in cls.fieldnames, (name, mav_field)


def test_scaled_integers_on_the_wire():
    record = GlobalPositionInt(time_boot_ms=1000, lat_deg=52.0705123, lon_deg=4.3007456, alt_m=12.345, relative_alt_m=2.0, velocity_north_m_s=10.0, velocity_east_m_s=-3.25, velocity_down_m_s=0.5, heading_deg=271.3)
    packet = MavlinkCodec(1, 1).encode(record)
    msg = mavlink.MAVLink(None).parse_buffer(packet)[0]
    assert (msg.lat, msg.lon, msg.alt, msg.vx, msg.vy, msg.hdg) == (520705123, 43007456, 12345, 1000, -325, 27130)
    back = round_trip(record)
    assert back.lat_deg == pytest.approx(52.0705123, abs=1e-7)
    assert back.heading_deg == pytest.approx(271.3)


def test_unknown_heading_is_none_both_ways():
    assert round_trip(GlobalPositionInt(heading_deg=None)).heading_deg is None
    assert CDEG_U16.decode(65535) is None
    assert CDEG_U16.encode(None) == 65535


def test_out_of_range_values_are_clamped_not_raised():
    back = round_trip(AdsbVehicle(icao_address=1, horizontal_velocity_m_s=1e6, heading_deg=360.0, tslc_s=1e4))
    assert back.horizontal_velocity_m_s == pytest.approx(655.34)
    assert back.tslc_s == 255
    assert DEG_E7.encode(1e9) == 2**31 - 1


def test_adsb_record_fields():
    record = AdsbVehicle(icao_address=0xABC123, lat_deg=52.0, lon_deg=4.0, altitude_type=1, altitude_m=300.0, heading_deg=90.0, horizontal_velocity_m_s=50.0, vertical_velocity_m_s=-1.5, callsign="KLM123", emitter_type=14, tslc_s=1, flags=0x1FF, squawk=0o1200)
    back = round_trip(record)
    assert back == record
    assert isinstance(back.icao_address, int)


@pytest.mark.parametrize("frame,x,raw", [(6, 52.1234567, 521234567), (5, -33.5, -335000000), (1, 12.5, 125000), (2, 7.0, 7)])
def test_command_int_xy_scale_follows_the_frame(frame, x, raw):
    packet = MavlinkCodec(1, 1).encode(CommandInt(frame=frame, command=192, x=x, y=x, z=10.0))
    msg = mavlink.MAVLink(None).parse_buffer(packet)[0]
    assert msg.x == raw
    assert round_trip(MissionItemInt(frame=frame, x=x, y=x)).x == pytest.approx(x)


def test_ack_addressing_fields_survive():
    ack = CommandAck(command=400, result=0, target_system=245, target_component=190)
    assert round_trip(ack) == ack


def test_param_id_text_is_nul_stripped():
    assert round_trip(ParamValue(param_id="SIM_START", param_value=1.0, param_type=9, param_count=5, param_index=2)).param_id == "SIM_START"


def test_garbage_is_counted_as_malformed():
    codec = MavlinkCodec()
    assert codec.feed(b"\xfd\x09\x00\x00\x00\x01\x01\x00\x00\x00garbagegarbage") == []
    assert codec.stats.malformed >= 1
    good = MavlinkCodec(1, 1).encode(CommandAck(command=1))
    corrupted = bytearray(good)
    corrupted[-1] ^= 0xFF  # CRC
    assert codec.feed(bytes(corrupted)) == []
    assert codec.feed(good)[0].record == CommandAck(command=1)


def _reasons(codec):
    return {k: v for k, v in codec.stats.as_dict().items() if v and k not in ("bytes_in", "frame_bytes", "malformed")}


def _ack_frame(payload=mavlink.MAVLink_command_ack_message.unpacker.pack(1, 0, 0, 0, 0, 0),
               msg_id=mavlink.MAVLINK_MSG_ID_COMMAND_ACK, **kw):
    """A COMMAND_ACK frame built byte by byte (the CRC right unless asked otherwise)."""
    return build_frame(msg_id, payload, **kw)


@pytest.mark.parametrize("make, reason", [
    (lambda: b"hello, not mavlink", "garbage_runs"),
    (lambda: _ack_frame()[:-1] + bytes([_ack_frame()[-1] ^ 1]), "bad_crc"),
    (lambda: _ack_frame()[:8], "truncated"),
    (lambda: _ack_frame(payload=bytes(20), version=1), "bad_length"),  # COMMAND_ACK carries at most 10 bytes
    (lambda: _ack_frame(payload=b""), "bad_length"),
    (lambda: _ack_frame(msg_id=4242), "unknown_id"),
    (lambda: _ack_frame(incompat_flags=0x02), "bad_flags"),
], ids=["garbage", "bad_crc", "truncated", "too_long", "empty", "unknown_id", "bad_flags"])
def test_each_kind_of_bad_input_has_its_own_counter(make, reason):
    codec = MavlinkCodec()
    data = make()
    assert codec.feed(data, datagram=True) == []
    expected = {reason: 1, "garbage_bytes": len(data)} if reason == "garbage_runs" else {reason: 1}
    assert _reasons(codec) == expected
    assert codec.stats.garbage_bytes + codec.stats.frame_bytes == codec.stats.bytes_in == len(data)


def test_a_mavlink2_payload_longer_than_ours_is_a_newer_definition_taken_with_its_extensions_ignored():
    """PX4 and newer ArduPilot add extension fields (MISSION_CURRENT's mission_id ..., MISSION_ACK's opaque_id): a
    MAVLink 2 receiver with an older definition must take the fields it knows."""
    ack = mavlink.MAVLink_command_ack_message(command=176, result=4, progress=0, result_param2=0, target_system=1,
                                             target_component=191)
    payload = ack.unpacker.pack(*(getattr(ack, name) for name in ack.ordered_fieldnames)) + bytes([7, 7, 7, 7])
    codec = MavlinkCodec()
    got = codec.feed(_ack_frame(payload=payload), datagram=True)
    assert [(i.record.command, i.record.result) for i in got] == [(176, 4)]
    assert codec.stats.extended == 1 and codec.stats.received == 1 and codec.stats.malformed == 0


def test_garbage_is_counted_in_bytes_and_runs():
    good = MavlinkCodec(1, 1).encode(CommandAck(command=2))
    codec = MavlinkCodec()
    got = codec.feed(b"abc" + good + b"defgh" + good, datagram=True)
    assert [i.record.command for i in got] == [2, 2]
    assert (codec.stats.garbage_runs, codec.stats.garbage_bytes, codec.stats.received) == (2, 8, 2)


def test_mavlink1_and_mavlink2_frames_mixed_in_one_stream_both_decode():
    mav = mavlink.MAVLink(None, 3, 4)
    v1 = mavlink.MAVLink_command_ack_message(11, 0, 0, 0, 0, 0).pack(mav, force_mavlink1=True)
    v2 = mavlink.MAVLink_command_ack_message(22, 0, 0, 0, 0, 0).pack(mav)
    adsb_v1 = mavlink.MAVLink_adsb_vehicle_message(7, 520000000, 0, 0, 0, 0, 0, 0, b"", 0, 0, 0, 0).pack(
        mav, force_mavlink1=True)
    assert v1[0] == 0xFE and v2[0] == 0xFD
    stream = v1 + v2 + v1 + v2
    codec = MavlinkCodec()
    got = []
    for i in range(0, len(stream), 7):  # cut anywhere, as a serial port would
        got += codec.feed(stream[i:i + 7])
    assert [i.record.command for i in got] == [11, 22, 11, 22]
    assert (got[0].system_id, got[0].component_id) == (3, 4)
    assert codec.stats.malformed == 0 and codec.feed(adsb_v1)[0].record.lat_deg == pytest.approx(52.0)


def test_valid_messages_without_a_record_are_counted_as_unknown():
    mav = mavlink.MAVLink(None, 1, 1)
    packet = mavlink.MAVLink_vibration_message(0, 1.0, 2.0, 3.0, 0, 0, 0).pack(mav)
    codec = MavlinkCodec()
    assert codec.feed(packet) == []
    assert codec.stats.unknown == 1 and codec.stats.unknown_by_name["VIBRATION"] == 1


def test_split_packets_are_reassembled():
    packet = MavlinkCodec(1, 1).encode(GlobalPositionInt(lat_deg=1.0))
    codec = MavlinkCodec()
    assert codec.feed(packet[:7]) == []
    assert codec.feed(packet[7:])[0].record.lat_deg == pytest.approx(1.0)


def test_sequence_numbers_advance():
    codec = MavlinkCodec(1, 1)
    seqs = [mavlink.MAVLink(None).parse_buffer(codec.encode(CommandAck()))[0].get_seq() for _ in range(3)]
    assert seqs == [0, 1, 2]


def test_encode_rejects_non_records():
    with pytest.raises(TypeError, match="no MAVLink message"):
        MavlinkCodec().encode(object())


def test_message_ids():
    assert message_id(GlobalPositionInt) == 33 and message_id(AdsbVehicle()) == 246


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_feed_never_raises(data):
    codec = MavlinkCodec()
    codec.feed(data)
    # still decodes a good packet afterwards
    good = MavlinkCodec(1, 1).encode(CommandAck(command=7))
    assert any(i.record == CommandAck(command=7) for i in codec.feed(b"\x00" * 300 + good + good))


@settings(max_examples=100, deadline=None)
@given(st.floats(-90, 90), st.floats(-180, 180), st.floats(-1000, 10000), st.floats(-300, 300), st.floats(0, 359.99))
def test_global_position_round_trip_within_resolution(lat, lon, alt, vn, hdg):
    back = round_trip(GlobalPositionInt(lat_deg=lat, lon_deg=lon, alt_m=alt, velocity_north_m_s=vn, heading_deg=hdg))
    assert back.lat_deg == pytest.approx(lat, abs=0.6e-7)
    assert back.alt_m == pytest.approx(alt, abs=0.6e-3)
    assert back.velocity_north_m_s == pytest.approx(vn, abs=0.006)
    assert back.heading_deg == pytest.approx(round(hdg * 100) / 100 if hdg < 359.995 else 359.99, abs=0.006)


def test_records_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        GlobalPositionInt().lat_deg = 1.0


def test_a_truncated_datagram_does_not_swallow_the_next():
    good = MavlinkCodec(1, 1).encode(CommandAck(command=5))
    codec = MavlinkCodec()
    assert codec.feed(good[:9], datagram=True) == []
    assert codec.stats.malformed == 1
    assert codec.feed(good, datagram=True)[0].record == CommandAck(command=5)
    # a stream (TCP) keeps the partial packet instead
    stream = MavlinkCodec()
    assert stream.feed(good[:9]) == [] and stream.feed(good[9:])[0].record == CommandAck(command=5)


def test_collision_record():
    from companion.protocol import Collision
    from companion.protocol import constants as C
    record = Collision(src=C.MAV_COLLISION_SRC_ADSB, id=0xABC123, action=C.MAV_COLLISION_ACTION_MOVE_HORIZONTALLY,
                       threat_level=C.MAV_COLLISION_THREAT_LEVEL_HIGH, time_to_minimum_delta_s=12.5, altitude_minimum_delta_m=-30.0, horizontal_minimum_delta_m=85.0)
    assert round_trip(record) == record
    msg = mavlink.MAVLink(None).parse_buffer(MavlinkCodec(1, 191).encode(record))[0]
    assert (msg.id, msg.time_to_minimum_delta, msg.horizontal_minimum_delta) == (0xABC123, 12.5, 85.0)
