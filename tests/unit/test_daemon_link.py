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


def test_serial_link_over_a_pseudo_terminal():
    import os
    import time

    from companion.daemon.link import open_link

    master, slave = os.openpty()
    link = open_link(f"{os.ttyname(slave)},115200", 1, 191)
    try:
        link.send([Heartbeat(type=18, autopilot=8)])
        codec = MavlinkCodec(1, 1)
        got = codec.feed(os.read(master, 1024))
        assert [(i.system_id, i.component_id, i.record.type) for i in got] == [(1, 191, 18)]
        os.write(master, codec.encode(StatusText(severity=6, text="hi")) + codec.encode(Heartbeat(type=1, autopilot=3)))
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


def test_udp_link_keeps_to_the_autopilots_address_until_it_falls_silent():
    import socket
    import time

    from companion.daemon.link import ADDRESS_HOLD_S, open_link

    link = open_link("udpin:127.0.0.1:0")
    autopilot, stranger = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (autopilot, stranger):
        s.bind(("127.0.0.1", 0))
        s.settimeout(1.0)
    heartbeat = MavlinkCodec(1, 1).encode(Heartbeat(type=2, autopilot=3, base_mode=0, custom_mode=3, system_status=4))
    here = ("127.0.0.1", link.local_port)

    def receive(wall_s):
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            link.wait(0.05)
            got = link.receive(wall_s)
            if got or link.other_address:
                return got
        return []

    try:
        autopilot.sendto(heartbeat, here)
        assert len(receive(100.0)) == 1
        link.set_target(1)
        stranger.sendto(heartbeat, here)  # claims to be system 1 from elsewhere
        assert receive(101.0) == [] and link.decode_stats["other_address"] == 1
        link.send([StatusText(severity=6, text="to the autopilot")])
        assert autopilot.recvfrom(1024)[0] and link.other_address == 1
        stranger.settimeout(0.2)
        with pytest.raises(socket.timeout):
            stranger.recvfrom(1024)  # our commands did not follow the stranger
        # the autopilot restarted on a new port: followed once its old address has been silent for the hold
        stranger.sendto(heartbeat, here)
        assert len(receive(101.0 + ADDRESS_HOLD_S + 0.1)) == 1
    finally:
        link.close()
        autopilot.close()
        stranger.close()
