"""The I/O shell: sockets, the wall clock, the trace file. Everything else is in SimVehicle.

Theory of operation
-------------------
One thread, one ``selectors`` loop. The simulated boot clock is the wall
clock since start times ``speedup``. Each turn the loop lets the vehicle run
every physics step that is due (:meth:`SimVehicle.advance`), sends what it
returns, then waits for input until the next step is due. Each received chunk
goes through its peer's codec and every record to :meth:`SimVehicle.handle`.
Records addressed to no peer go to every peer of every link, so a ground
station and a companion both get the streams. Nothing a client sends can stop
the loop: an unexpected exception while handling one message is counted and
the message dropped.
"""

from __future__ import annotations

import selectors
import signal
import sys
import time
from pathlib import Path

from companion.config.traces import trace_header
from companion.protocol.signing import REFUSED
from sim_bridge.links import SimLink, TcpClientLink, TcpServerLink, UdpLink, open_link
from sim_bridge.vehicle import Outbound, SimVehicle


class TraceWriter:
    """Ground truth as CSV in the core's trace format (:mod:`companion.config.traces`), written as it comes:
    ``t_s,own_north_m,own_east_m,own_alt_m,int0_north_m,...``, three decimals."""

    def __init__(self, path: Path, n_intruders: int):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.file = path.open("w", newline="")
        self.file.write(",".join(trace_header(n_intruders)) + "\n")

    def write(self, rows) -> None:
        for row in rows:
            self.file.write(",".join(f"{v:.3f}" for v in row) + "\n")

    def close(self) -> None:
        self.file.close()


class Shell:
    def __init__(self, vehicle: SimVehicle, links: list[SimLink], speedup: float = 1.0,
                 trace: TraceWriter | None = None, duration_s: float | None = None, log=sys.stderr,
                 verbose: bool = False):
        self.verbose = verbose
        self.vehicle = vehicle
        self.links = links
        self.speedup = speedup
        self.trace = trace
        self.duration_s = duration_s
        self.log = log
        self.stop = False
        self.handler_errors = 0
        self.selector = selectors.DefaultSelector()
        for link in links:
            for obj in link.fileobjs():
                self.selector.register(obj, selectors.EVENT_READ, link)
            if isinstance(link, (TcpServerLink, TcpClientLink)):
                link.on_new_socket = self._register
                link.on_drop = self._unregister
        self._next_reconnect = 0.0

    def _register(self, link, sock) -> None:
        self.selector.register(sock, selectors.EVENT_READ, link)

    def _unregister(self, sock) -> None:
        try:
            self.selector.unregister(sock)
        except (KeyError, ValueError):
            pass

    def send(self, outbound: list[Outbound]) -> None:
        for out in outbound:
            if out.peer is not None:
                targets = [out.peer]
            else:
                targets = [p for link in self.links for p in link.peers if p not in out.exclude]
            for peer in targets:
                peer.link.send(peer, peer.codec.encode(out.record))

    def _reconnect(self, wall: float) -> None:
        if wall < self._next_reconnect:
            return
        self._next_reconnect = wall + 1.0
        for link in self.links:
            if isinstance(link, TcpClientLink) and link.sock is None:
                sock = link.connect()
                if sock is not None:
                    self._register(link, sock)

    def run(self) -> int:
        signal.signal(signal.SIGTERM, lambda *_: setattr(self, "stop", True))
        start = time.monotonic()
        try:
            while not self.stop:
                wall = time.monotonic()
                self._reconnect(wall)
                self.send(self.vehicle.advance((wall - start) * self.speedup, wall, self.duration_s))
                if self.trace is not None and self.vehicle.trace_rows:
                    self.trace.write(self.vehicle.trace_rows)
                    self.vehicle.trace_rows.clear()
                if self.duration_s is not None and self.vehicle.t_s >= self.duration_s - 1e-9:
                    break
                due_wall = start + self.vehicle.next_step_boot_s() / self.speedup
                timeout = min(max(0.0, due_wall - time.monotonic()), 0.25)
                for key, _ in self.selector.select(timeout):
                    self._read(key.data, key.fileobj)
        except KeyboardInterrupt:
            pass
        finally:
            if self.trace is not None:
                self.trace.write(self.vehicle.trace_rows)
                self.vehicle.trace_rows.clear()
                self.trace.close()
            for link in self.links:
                link.close()
            self._report()
        return 0

    def _read(self, link, fileobj) -> None:
        try:
            chunks = link.readable(fileobj)
        except OSError:
            return
        for peer, data in chunks:
            wall = time.monotonic()
            for inbound in peer.codec.feed(data, datagram=isinstance(link, UdpLink)):
                if self.verbose and type(inbound.record).__name__ != "Heartbeat":
                    print(f"sim-bridge: <- {inbound.system_id}/{inbound.component_id} {inbound.record}", file=self.log)
                try:
                    out = self.vehicle.handle(inbound, peer, wall)
                except Exception as exc:  # never let a client's message stop the simulator
                    self.handler_errors += 1
                    if self.handler_errors <= 5:
                        print(f"sim-bridge: dropped {type(inbound.record).__name__}: {exc!r}", file=self.log)
                    continue
                self.send(out)

    def _report(self) -> None:
        peers = [p for link in self.links for p in link.peers]
        malformed = sum(p.codec.stats.malformed for p in peers)
        unknown = sum(p.codec.stats.unknown for p in peers)
        received = sum(p.codec.stats.received for p in peers)
        signing = ""
        if any(link.signing is not None for link in self.links):
            signing = "".join(f", {sum(getattr(p.codec.stats, name) for p in peers)} {name.replace('_', ' ')}"
                              for name in REFUSED)
        print(f"sim-bridge: stopped at t = {self.vehicle.t_s:.1f} s; received {received} messages, "
              f"dropped {malformed} malformed, {unknown} unknown{signing}, {self.handler_errors} failed",
              file=self.log)


def local_address(link: SimLink) -> str:
    """What a link is bound to, for the start-up line (useful with port 0)."""
    if isinstance(link, UdpLink):
        return f"{link.endpoint.scheme}:{link.endpoint.host}:{link.endpoint.port} (local port {link.local_port})"
    if isinstance(link, TcpServerLink):
        return f"tcpin:{link.endpoint.host}:{link.local_port}"
    return str(link.endpoint)


__all__ = ["Shell", "TraceWriter", "open_link", "local_address"]
