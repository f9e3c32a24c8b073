"""The link's pure parts: packet framing for the tlog, the tlog read back by pymavlink (connection strings:
test_endpoints.py)."""

from pymavlink import mavutil

from companion.daemon.link import Tlog, split_packets
from companion.protocol import Collision, Heartbeat, MavlinkCodec, StatusText


def test_split_packets_keeps_whole_packets_and_the_tail():
    codec = MavlinkCodec(1, 191)
    a, b = codec.encode(Heartbeat()), codec.encode(StatusText(severity=6, text="hello"))
    packets, rest = split_packets(b"\x00garbage" + a + b + b[:5])
    assert packets == [a, b] and rest == b[:5]


def test_tlog_is_readable_by_pymavlink(tmp_path):
    codec = MavlinkCodec(1, 191)
    path = tmp_path / "x.tlog"
    log = Tlog(path)
    log.write_packet(codec.encode(Heartbeat(type=18, autopilot=8)), 1000.0)
    log.write_received(codec.encode(StatusText(severity=6, text="a")) + codec.encode(StatusText(severity=6, text="b")), 1001.0)
    log.write_packet(codec.encode(Collision(id=0xA1B2C3, threat_level=2)), 1002.0)
    log.close()
    reader = mavutil.mavlink_connection(str(path))
    seen = []
    while (msg := reader.recv_match()) is not None:
        seen.append((msg.get_type(), round(msg._timestamp)))
    assert seen == [("HEARTBEAT", 1000), ("STATUSTEXT", 1001), ("STATUSTEXT", 1001), ("COLLISION", 1002)]

