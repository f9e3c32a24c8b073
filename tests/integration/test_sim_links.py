"""The UDP link's peer bookkeeping (loopback sockets, no simulator; connection strings: test_endpoints.py)."""

import socket

from companion.protocol.endpoints import parse_connection
from sim_bridge.links import UdpLink


def test_udpin_keeps_a_bounded_set_of_peers(wait_for):
    link = UdpLink(parse_connection("udpin:127.0.0.1:0"))
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(UdpLink.MAX_PEERS + 4)]
    try:
        for s in senders:
            s.sendto(b"x", ("127.0.0.1", link.local_port))
        got = []

        def all_read():
            got.extend(link.readable(link.sock))
            return len(got) >= len(senders)

        wait_for(all_read, 5.0, f"{len(senders)} datagrams")
        assert len(got) == len(senders)
        assert len(link.peers) == UdpLink.MAX_PEERS
        kept = {p.address[1] for p in link.peers}
        assert kept == {s.getsockname()[1] for s in senders[4:]}  # the longest silent ones went
    finally:
        for s in senders:
            s.close()
        link.close()
