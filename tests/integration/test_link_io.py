"""The daemon's link on real file descriptors: a serial port (a pseudo-terminal) and UDP sockets on 127.0.0.1.
(The link's pure parts are in tests/unit/test_daemon_link.py.)"""

import os
import socket
import time

import pytest

from companion.daemon.link import ADDRESS_HOLD_S, open_link
from companion.protocol import Heartbeat, MavlinkCodec, StatusText


def test_serial_link_over_a_pseudo_terminal(wait_for):
    master, slave = os.openpty()
    link = open_link(f"{os.ttyname(slave)},115200", 1, 191)
    try:
        link.send([Heartbeat(type=18, autopilot=8)])
        codec = MavlinkCodec(1, 1)
        got = codec.feed(os.read(master, 1024))
        assert [(i.system_id, i.component_id, i.record.type) for i in got] == [(1, 191, 18)]
        os.write(master, codec.encode(StatusText(severity=6, text="hi")) + codec.encode(Heartbeat(type=1, autopilot=3)))
        records = []

        def both_arrived():
            if link.wait(0.05):
                records.extend(link.receive())
            return len(records) >= 2

        wait_for(both_arrived, 5.0, "two records through the pseudo-terminal")
        assert [type(i.record).__name__ for i in records] == ["StatusText", "Heartbeat"]
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_udp_link_keeps_to_the_autopilots_address_until_it_falls_silent():
    link = open_link("udpin:127.0.0.1:0")
    autopilot, stranger = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (autopilot, stranger):
        s.bind(("127.0.0.1", 0))
        s.settimeout(5.0)
    heartbeat = MavlinkCodec(1, 1).encode(Heartbeat(type=2, autopilot=3, base_mode=0, custom_mode=3, system_status=4))
    here = ("127.0.0.1", link.local_port)

    def receive(wall_s, timeout_s=5.0):
        """What the link decodes (with the wall time given: the hold is judged on it), once anything is decoded or
        dropped, or [] after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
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
            stranger.recvfrom(1024)  # our commands did not follow the stranger (a quiet spell is the point)
        # the autopilot restarted on a new port: followed once its old address has been silent for the hold
        stranger.sendto(heartbeat, here)
        assert len(receive(101.0 + ADDRESS_HOLD_S + 0.1)) == 1
    finally:
        link.close()
        autopilot.close()
        stranger.close()
