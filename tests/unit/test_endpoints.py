"""Connection strings: the one parser both links use (the daemon's, with serial ports; the simulator's, without)."""

import pytest

from companion.protocol.endpoints import ConnectionStringError, Endpoint, parse_connection


@pytest.mark.parametrize("text, endpoint", [
    ("udpin:0.0.0.0:14550", Endpoint("udpin", "0.0.0.0", 14550)),
    ("udp:127.0.0.1:14551", Endpoint("udpin", "127.0.0.1", 14551)),
    ("udp:127.0.0.1:0", Endpoint("udpin", "127.0.0.1", 0)),
    ("udpout:10.0.0.2:14550", Endpoint("udpout", "10.0.0.2", 14550)),
    ("tcp:127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
    ("tcpin:127.0.0.1:5760", Endpoint("tcpin", "127.0.0.1", 5760)),
    ("udpin::14550", Endpoint("udpin", "127.0.0.1", 14550)),  # an empty host is loopback
    ("  udpout:localhost:14550\n", Endpoint("udpout", "localhost", 14550)),
    ("/dev/ttyAMA0,921600", Endpoint("serial", device="/dev/ttyAMA0", baud=921600)),
    ("/dev/ttyUSB0", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
    ("COM3,115200", Endpoint("serial", device="COM3", baud=115200)),
])
def test_connection_strings(text, endpoint):
    assert parse_connection(text) == endpoint
    if endpoint.scheme != "serial":
        assert parse_connection(text, serial=False) == endpoint


@pytest.mark.parametrize("text, match", [
    ("serial:/dev/ttyS0:57600", "SCHEME"), ("udpin:14550", "SCHEME"), ("serial", "SCHEME"), ("udpin:1:2:3", "SCHEME"),
    ("udpin:127.0.0.1:x", "integer"), ("udpout:host:x", "integer"),
    ("udpout:127.0.0.1:0", "range"), ("tcp:host:0", "range"), ("tcpin:127.0.0.1:70000", "range"),
    ("udpout:h:70000", "range"), ("udpin:h:-1", "range"),
    ("/dev/ttyS0,12345", "unsupported baud rate 12345"), ("/dev/ttyS0,fast", "baud 'fast' is not a number"),
])
def test_bad_connection_strings(text, match):
    with pytest.raises(ConnectionStringError, match=match) as err:
        parse_connection(text)
    assert str(err.value).startswith(repr(text.strip()))


def test_serial_devices_only_where_serial_ports_are_taken():
    with pytest.raises(ConnectionStringError, match="SCHEME") as err:
        parse_connection("/dev/ttyUSB0,57600", serial=False)
    assert "DEVICE" not in str(err.value)
    with pytest.raises(ConnectionStringError, match=r"DEVICE\[,BAUD\]"):
        parse_connection("ftp:host:1")


def test_endpoints_print_as_connection_strings():
    for text in ("udpin:0.0.0.0:14550", "udpout:10.0.0.2:14550", "tcp:127.0.0.1:5760", "/dev/ttyAMA0,921600"):
        assert str(parse_connection(text)) == text
        assert parse_connection(str(parse_connection(text))) == parse_connection(text)
