"""Connection strings, pymavlink's style, for the daemon's link and the simulator's: text in, :class:`Endpoint` out.

Theory of operation
-------------------
Pure string parsing: nothing is opened here (the daemon's :mod:`companion.daemon.link` and the
simulator's :mod:`sim_bridge.links` open what an :class:`Endpoint` names).

==========================  =====================================================================
``udpin:HOST:PORT``         bind HOST:PORT and listen (``udp:`` too); PORT 0: any free port
``udpout:HOST:PORT``        send to HOST:PORT from an ephemeral port, read replies there
``tcpin:HOST:PORT``         accept TCP clients on HOST:PORT; PORT 0: any free port
``tcp:HOST:PORT``           connect to a TCP server
``DEVICE[,BAUD]``           a serial port (``/dev/...`` or ``COM...``; default 57600 baud), e.g.
                            ``/dev/ttyAMA0,921600``; only where serial ports are taken
==========================  =====================================================================

An empty HOST is ``127.0.0.1``. A malformed string is a :class:`ConnectionStringError` whose
message quotes the string and says what is wrong with it.
"""

from __future__ import annotations

import termios
from dataclasses import dataclass

SCHEMES = ("udpout", "udpin", "udp", "tcpin", "tcp")
DEFAULT_HOST = "127.0.0.1"
DEFAULT_BAUD = 57600


class ConnectionStringError(ValueError):
    pass


@dataclass(frozen=True)
class Endpoint:
    scheme: str  # udpin, udpout, tcpin, tcp, serial
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.scheme}:{self.host}:{self.port}"


def parse_connection(text: str, serial: bool = True) -> Endpoint:
    """A connection string as :class:`Endpoint`; :class:`ConnectionStringError` says what is wrong.
    With ``serial=False`` a serial device is not a connection string (a link that has no serial ports)."""
    text = text.strip()
    if serial and (text.startswith("/") or text.upper().startswith("COM")):
        return _serial(text)
    parts = text.split(":")
    if len(parts) != 3 or parts[0] not in SCHEMES:
        raise ConnectionStringError(f"{text!r}: expected SCHEME:HOST:PORT with SCHEME one of {', '.join(SCHEMES)}"
                                    + (", or DEVICE[,BAUD]" if serial else ""))
    scheme, host, port_text = parts
    try:
        port = int(port_text)
    except ValueError:
        raise ConnectionStringError(f"{text!r}: port must be an integer, got {port_text!r}") from None
    lowest = 1 if scheme in ("udpout", "tcp") else 0
    if not lowest <= port <= 65535:
        raise ConnectionStringError(f"{text!r}: port out of range: must be within [{lowest}, 65535]")
    return Endpoint("udpin" if scheme == "udp" else scheme, host or DEFAULT_HOST, port)


def _serial(text: str) -> Endpoint:
    device, _, baud_text = text.partition(",")
    baud = DEFAULT_BAUD
    if baud_text:
        try:
            baud = int(baud_text)
        except ValueError:
            raise ConnectionStringError(f"{text!r}: baud {baud_text!r} is not a number") from None
    if not hasattr(termios, f"B{baud}"):
        raise ConnectionStringError(f"{text!r}: unsupported baud rate {baud}")
    return Endpoint("serial", device=device, baud=baud)
