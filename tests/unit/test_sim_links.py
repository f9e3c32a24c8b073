"""Connection strings and the UDP link's peer bookkeeping (loopback sockets, no simulator)."""

import socket

import pytest

from sim_bridge.links import ConnectionStringError, Endpoint, UdpLink, parse_connection


@pytest.mark.parametrize("text,endpoint", [
    ("udpout:127.0.0.1:14550", Endpoint("udpout", "127.0.0.1", 14550)),
    ("udpin:0.0.0.0:14551", Endpoint("udpin", "0.0.0.0", 14551)),
    ("udp:127.0.0.1:0", Endpoint("udpin", "127.0.0.1", 0)),
    ("tcpin:127.0.0.1:5760", Endpoint("tcpin", "127.0.0.1", 5760)),
    ("tcp:127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
])
def test_connection_strings(text, endpoint):
    assert parse_connection(text) == endpoint


@pytest.mark.parametrize("text,match", [("serial:/dev/ttyS0:57600", "SCHEME"), ("udpin:127.0.0.1:x", "integer"),
                                        ("udpout:127.0.0.1:0", "range"), ("udpin:1:2:3", "SCHEME"),
                                        ("tcpin:127.0.0.1:70000", "range")])
def test_bad_connection_strings(text, match):
    with pytest.raises(ConnectionStringError, match=match):
        parse_connection(text)


def test_udpin_keeps_a_bounded_set_of_peers():
    link = UdpLink(parse_connection("udpin:127.0.0.1:0"))
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(UdpLink.MAX_PEERS + 4)]
    try:
        for s in senders:
            s.sendto(b"x", ("127.0.0.1", link.local_port))
        got = []
        for _ in range(100):
            got += link.readable(link.sock)
            if len(got) == len(senders):
                break
        assert len(got) == len(senders)
        assert len(link.peers) == UdpLink.MAX_PEERS
        kept = {p.address[1] for p in link.peers}
        assert kept == {s.getsockname()[1] for s in senders[4:]}  # the longest silent ones went
    finally:
        for s in senders:
            s.close()
        link.close()
