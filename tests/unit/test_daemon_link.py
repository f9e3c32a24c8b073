"""The link's pure parts: connection strings, packet framing for the tlog, the tlog read back by pymavlink."""

import pytest
from pymavlink import mavutil

from companion.daemon.link import ConnectionStringError, Endpoint, Tlog, parse_connection, split_packets
from companion.protocol import Collision, Heartbeat, MavlinkCodec, StatusText


@pytest.mark.parametrize("text, endpoint", [
    ("udpin:0.0.0.0:14550", Endpoint("udpin", "0.0.0.0", 14550)),
    ("udp:127.0.0.1:14551", Endpoint("udpin", "127.0.0.1", 14551)),
    ("udpout:10.0.0.2:14550", Endpoint("udpout", "10.0.0.2", 14550)),
    ("tcp:127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
    ("/dev/ttyAMA0,921600", Endpoint("serial", device="/dev/ttyAMA0", baud=921600)),
    ("/dev/ttyUSB0", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
])
def test_connection_strings(text, endpoint):
    assert parse_connection(text) == endpoint


@pytest.mark.parametrize("text", ["udpin:14550", "udpout:host:x", "tcp:host:0", "serial", "/dev/ttyS0,12345",
                                  "udpout:h:70000"])
def test_bad_connection_strings(text):
    with pytest.raises(ConnectionStringError):
        parse_connection(text)


def test_split_packets_keeps_whole_packets_and_the_tail():
    codec = MavlinkCodec(1, 191)
    a, b = codec.encode(Heartbeat()), codec.encode(StatusText(6, "hello"))
    packets, rest = split_packets(b"\x00garbage" + a + b + b[:5])
    assert packets == [a, b] and rest == b[:5]


def test_tlog_is_readable_by_pymavlink(tmp_path):
    codec = MavlinkCodec(1, 191)
    path = tmp_path / "x.tlog"
    log = Tlog(path)
    log.write_packet(codec.encode(Heartbeat(18, 8)), 1000.0)
    log.write_received(codec.encode(StatusText(6, "a")) + codec.encode(StatusText(6, "b")), 1001.0)
    log.write_packet(codec.encode(Collision(id=0xA1B2C3, threat_level=2)), 1002.0)
    log.close()
    reader = mavutil.mavlink_connection(str(path))
    seen = []
    while (msg := reader.recv_match()) is not None:
        seen.append((msg.get_type(), round(msg._timestamp)))
    assert seen == [("HEARTBEAT", 1000), ("STATUSTEXT", 1001), ("STATUSTEXT", 1001), ("COLLISION", 1002)]


def test_serial_link_over_a_pseudo_terminal():
    import os
    import time

    from companion.daemon.link import open_link

    master, slave = os.openpty()
    link = open_link(f"{os.ttyname(slave)},115200", 1, 191)
    try:
        link.send([Heartbeat(18, 8)])
        codec = MavlinkCodec(1, 1)
        got = codec.feed(os.read(master, 1024))
        assert [(i.system_id, i.component_id, i.record.type) for i in got] == [(1, 191, 18)]
        os.write(master, codec.encode(StatusText(6, "hi")) + codec.encode(Heartbeat(1, 3)))
        records = []
        for _ in range(50):
            if link.wait(0.05):
                records += link.receive()
            if len(records) >= 2:
                break
            time.sleep(0.01)
        assert [type(i.record).__name__ for i in records] == ["StatusText", "Heartbeat"]
    finally:
        link.close()
        os.close(master)
        os.close(slave)
