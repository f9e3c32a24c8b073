"""Sockets for pymavlink-style connection strings: the I/O shell's transport.

Theory of operation
-------------------
Connection strings are parsed by :func:`companion.protocol.endpoints.parse_connection` (the
daemon's parser; serial devices are not taken here).
``udpout:HOST:PORT`` sends to a fixed address from an ephemeral port and
listens for the replies there; ``udpin:HOST:PORT`` (also ``udp:``) binds and
talks to every address it has heard from; ``tcpin:HOST:PORT`` accepts any
number of TCP clients; ``tcp:HOST:PORT`` connects out (and reconnects). Each
remote end is a *peer* with its own :class:`MavlinkCodec`, so byte streams
never mix and every peer sees its own sequence numbers. Links are non-blocking
and driven by one ``selectors`` loop in :mod:`sim_bridge.shell`. With
``--signing-*`` every peer's codec shares one
:class:`~companion.protocol.signing.Signing`, as ArduPilot shares one key and one
set of signing streams across its ports.
"""

from __future__ import annotations

import errno
import socket
from dataclasses import dataclass, field

from companion.protocol import MavlinkCodec
from companion.protocol.endpoints import Endpoint
from companion.protocol.signing import Signing

SYSTEM_ID, COMPONENT_ID = 1, 1


@dataclass(eq=False)
class Peer:
    """One remote end: where to send, and the codec for its byte stream."""

    link: "SimLink"
    address: tuple
    sock: socket.socket | None = None  # TCP only
    codec: MavlinkCodec | None = None  # None: a new one, with the link's signing
    out_buffer: bytearray = field(default_factory=bytearray)
    last_heard: int = 0  # the link's receive counter when this peer last sent something

    def __post_init__(self):
        if self.codec is None:
            self.codec = MavlinkCodec(SYSTEM_ID, COMPONENT_ID, self.link.signing)

    def __repr__(self) -> str:
        return f"Peer({self.link.endpoint}, {self.address})"


class SimLink:
    """Base of the simulator's transports (the daemon's is :class:`companion.daemon.link.Link`): a transport
    with peers. ``fileobjs()`` are registered for reading."""

    MAX_TCP_BUFFER = 1 << 20

    def __init__(self, endpoint: Endpoint, signing: Signing | None = None):
        self.endpoint = endpoint
        self.signing = signing
        self.peers: list[Peer] = []
        self.send_errors = 0

    def close(self) -> None:
        raise NotImplementedError


class UdpLink(SimLink):
    #: A udpin link keeps this many peers; a new one replaces the one silent longest.
    MAX_PEERS = 16

    def __init__(self, endpoint: Endpoint, signing: Signing | None = None):
        super().__init__(endpoint, signing)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        if endpoint.scheme == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((endpoint.host, endpoint.port))
        else:
            self.sock.bind(("127.0.0.1" if endpoint.host in ("127.0.0.1", "localhost") else "0.0.0.0", 0))
            self.peers.append(Peer(self, (socket.gethostbyname(endpoint.host), endpoint.port)))
        self._by_address = {p.address: p for p in self.peers}
        self._received = 0

    @property
    def local_port(self) -> int:
        return self.sock.getsockname()[1]

    def fileobjs(self):
        return [self.sock]

    def readable(self, sock) -> list[tuple[Peer, bytes]]:
        out = []
        for _ in range(256):
            try:
                data, address = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable surfacing as ECONNREFUSED
                break
            peer = self._by_address.get(address)
            if peer is None:
                if self.endpoint.scheme == "udpout":
                    peer = self.peers[0]  # replies may come from anywhere; treat as the one peer
                else:
                    if len(self.peers) >= self.MAX_PEERS:
                        oldest = min(self.peers, key=lambda p: p.last_heard)
                        self.peers.remove(oldest)
                        del self._by_address[oldest.address]
                    peer = Peer(self, address)
                    self.peers.append(peer)
                    self._by_address[address] = peer
            self._received += 1
            peer.last_heard = self._received
            out.append((peer, data))
        return out

    def send(self, peer: Peer, data: bytes) -> None:
        try:
            self.sock.sendto(data, peer.address)
        except OSError:
            self.send_errors += 1

    def close(self) -> None:
        self.sock.close()


class TcpServerLink(SimLink):
    def __init__(self, endpoint: Endpoint, signing: Signing | None = None):
        super().__init__(endpoint, signing)
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind((endpoint.host, endpoint.port))
        self.server.listen(8)
        self.server.setblocking(False)
        self.on_new_socket = None  # set by the shell to register accepted sockets

    @property
    def local_port(self) -> int:
        return self.server.getsockname()[1]

    def fileobjs(self):
        return [self.server]

    def readable(self, sock) -> list[tuple[Peer, bytes]]:
        if sock is self.server:
            try:
                conn, address = self.server.accept()
            except OSError:
                return []
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            peer = Peer(self, address, conn)
            self.peers.append(peer)
            if self.on_new_socket:
                self.on_new_socket(self, conn)
            return []
        peer = next((p for p in self.peers if p.sock is sock), None)
        if peer is None:
            return []
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data = b""
        if not data:
            self.drop(peer)
            return []
        return [(peer, data)]

    def drop(self, peer: Peer) -> None:
        if peer in self.peers:
            self.peers.remove(peer)
        if self.on_drop:
            self.on_drop(peer.sock)
        try:
            peer.sock.close()
        except OSError:
            pass

    on_drop = None

    def send(self, peer: Peer, data: bytes) -> None:
        peer.out_buffer += data
        self.flush(peer)

    def flush(self, peer: Peer) -> None:
        while peer.out_buffer:
            try:
                sent = peer.sock.send(peer.out_buffer)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.drop(peer)
                return
            del peer.out_buffer[:sent]
        if len(peer.out_buffer) > self.MAX_TCP_BUFFER:  # a stalled client: keep the newest data only
            del peer.out_buffer[:len(peer.out_buffer) - self.MAX_TCP_BUFFER]
            self.send_errors += 1

    def close(self) -> None:
        for peer in list(self.peers):
            try:
                peer.sock.close()
            except OSError:
                pass
        self.server.close()


class TcpClientLink(SimLink):
    """``tcp:HOST:PORT``: connect out, reconnect when the server goes away."""

    def __init__(self, endpoint: Endpoint, signing: Signing | None = None):
        super().__init__(endpoint, signing)
        self.sock: socket.socket | None = None
        self.on_drop = None
        self.on_new_socket = None

    def connect(self) -> socket.socket | None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        err = sock.connect_ex((self.endpoint.host, self.endpoint.port))
        if err not in (0, errno.EINPROGRESS):
            sock.close()
            return None
        self.sock = sock
        self.peers = [Peer(self, (self.endpoint.host, self.endpoint.port), sock)]
        return sock

    def fileobjs(self):
        return [self.sock] if self.sock else []

    def readable(self, sock) -> list[tuple[Peer, bytes]]:
        try:
            data = sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return []
        except OSError:
            data = b""
        if not data:
            self.drop(self.peers[0] if self.peers else None)
            return []
        return [(self.peers[0], data)]

    def drop(self, peer) -> None:
        if self.sock is not None:
            if self.on_drop:
                self.on_drop(self.sock)
            self.sock.close()
        self.sock = None
        self.peers = []

    send = TcpServerLink.send
    flush = TcpServerLink.flush
    MAX_TCP_BUFFER = TcpServerLink.MAX_TCP_BUFFER

    def close(self) -> None:
        if self.sock:
            self.sock.close()


def open_link(endpoint: Endpoint, signing: Signing | None = None) -> SimLink:
    if endpoint.scheme in ("udpin", "udpout"):
        return UdpLink(endpoint, signing)
    if endpoint.scheme == "tcpin":
        return TcpServerLink(endpoint, signing)
    return TcpClientLink(endpoint, signing)
