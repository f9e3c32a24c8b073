"""MAVLink 2 signing: keys, signed codecs, the three reasons for a drop, the persisted timestamp, the config.

In memory only (no sockets): frames are encoded by one codec and fed to another."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion import cli
from companion.config.schema import ConfigError
from companion.daemon.config import config_from_dict, load_config
from companion.daemon.signing import STATE_PERIOD_S, SigningState, read_state, write_state
from companion.protocol import AdsbVehicle, Heartbeat, MavlinkCodec, message_id
from companion.protocol.signing import (
    SIGNING_EPOCH_UNIX_S,
    TIMESTAMP_UNITS_PER_S,
    Signing,
    key_from_file_bytes,
    key_from_passphrase,
    load_key_file,
    timestamp_from_unix,
)
from sim_bridge import cli as sim_cli

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
KEY = key_from_passphrase("correct horse battery staple")
OTHER_KEY = key_from_passphrase("wrong horse")
HEARTBEAT = Heartbeat(type=2, autopilot=3, base_mode=0, custom_mode=4, system_status=4, mavlink_version=3)
T0 = 1.8e9  # a fixed Unix time: every clock below is this plus a step


class Clock:
    def __init__(self, t: float = T0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def codec(key=KEY, ids=(1, 1), clock=None, **kw) -> MavlinkCodec:
    return MavlinkCodec(*ids, Signing(key, clock=clock or Clock(), **kw))


def frame_timestamp(frame: bytes) -> int:
    return int.from_bytes(frame[-12:-6], "little")


# --- keys -----------------------------------------------------------------------------


def test_passphrase_key_is_sha256_of_the_passphrase_as_mavproxy_signing_setup():
    # FIPS 180-2's test vector for "abc": the key MAVProxy's `signing setup abc` installs
    assert key_from_passphrase("abc").hex() == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    assert key_from_passphrase("pässwörd") == hashlib.sha256("pässwörd".encode("utf-8")).digest()
    with pytest.raises(ValueError):
        key_from_passphrase("")


def test_key_file_raw_or_hex(tmp_path):
    raw = bytes(range(32))
    assert key_from_file_bytes(raw) == raw
    assert key_from_file_bytes(raw.hex().encode() + b"\n") == raw
    assert key_from_file_bytes(b"  " + raw.hex().upper().encode() + b"\r\n") == raw
    for bad in (b"", raw[:31], raw + b"x", b"zz" * 32, raw.hex().encode()[:63]):
        with pytest.raises(ValueError, match="32 raw bytes or 64 hex digits") as err:
            key_from_file_bytes(bad)
        assert raw.hex() not in str(err.value)
    (tmp_path / "k").write_bytes(raw)
    assert load_key_file(tmp_path / "k") == raw
    with pytest.raises(ValueError, match="cannot read the key file"):
        load_key_file(tmp_path / "missing")


def test_timestamps_are_10_us_since_2015():
    assert timestamp_from_unix(SIGNING_EPOCH_UNIX_S) == 0
    assert timestamp_from_unix(SIGNING_EPOCH_UNIX_S + 1.5) == 150_000
    assert timestamp_from_unix(0) == 0


def test_the_key_is_never_shown(tmp_path):
    signing = Signing(KEY)
    assert KEY.hex() not in repr(signing) and repr(KEY) not in repr(signing) and "<hidden>" in repr(signing)
    config = config_from_dict({"vehicle": {"speed_m_s": 20.0}, "signing": {"passphrase": "sesame"}}, "v.toml")
    assert "sesame" not in repr(config) and repr(key_from_passphrase("sesame")) not in repr(config)


# --- signing and checking -------------------------------------------------------------


def test_sign_verify_round_trip_and_pymavlink_agrees():
    clock = Clock()
    a, b = codec(clock=clock), codec(ids=(255, 190), clock=clock)
    frame = a.encode(HEARTBEAT)
    assert frame[2] & 0x01 and frame[-13] == 0  # SIGNED flag, link id 0
    assert frame_timestamp(frame) == timestamp_from_unix(T0)
    assert [i.record for i in b.feed(frame)] == [HEARTBEAT] and b.stats.received == 1
    # pymavlink with the key checks our signature ...
    mav = mavlink.MAVLink(None, 255, 190)
    mav.signing.secret_key = KEY
    mav.signing.timestamp = timestamp_from_unix(T0)
    msg = mav.parse_char(frame)
    assert msg.get_type() == "HEARTBEAT" and msg._signed
    # ... and we check pymavlink's (signed as `mavutil.setup_signing` does)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 3
    packed = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
    assert [i.record.type for i in b.feed(packed)] == [6]
    assert b.stats.received == 2 and b.stats.bad_signature == b.stats.replayed == 0


def test_timestamps_sent_rise_with_the_clock_and_never_repeat():
    clock = Clock()
    a = codec(clock=clock)
    stamps = [frame_timestamp(a.encode(HEARTBEAT)) for _ in range(3)]
    assert stamps == [stamps[0], stamps[0] + 1, stamps[0] + 2]  # faster than the clock: one apart
    clock.t += 2.0
    assert frame_timestamp(a.encode(HEARTBEAT)) == timestamp_from_unix(T0 + 2.0)


def test_wrong_key_is_bad_signature():
    b = codec(ids=(255, 190))
    assert b.feed(codec(OTHER_KEY).encode(HEARTBEAT)) == []
    frame = bytearray(codec().encode(HEARTBEAT))
    frame[-1] ^= 0x01  # one bit of the signature
    assert b.feed(bytes(frame)) == []
    assert b.stats.bad_signature == 2 and b.stats.received == 0 and b.stats.malformed == 0


def test_unsigned_is_dropped_and_counted_on_a_signed_link():
    b = codec(ids=(255, 190))
    assert b.feed(MavlinkCodec(1, 1).encode(HEARTBEAT)) == []
    mav1 = mavlink.MAVLink(None, 1, 1)
    assert b.feed(mavlink.MAVLink_heartbeat_message(2, 3, 0, 4, 4, 3).pack(mav1, force_mavlink1=True)) == []
    assert b.stats.unsigned == 2 and b.stats.received == 0


def test_only_the_allowed_ids_pass_unsigned():
    adsb = AdsbVehicle(icao_address=0xABCDEF, lat_deg=52.0, lon_deg=4.3, altitude_m=100.0)
    b = MavlinkCodec(255, 190, Signing(KEY, clock=Clock(), allow_unsigned={message_id(AdsbVehicle)}))
    plain = MavlinkCodec(9, 1)
    assert [i.record for i in b.feed(plain.encode(adsb))] == [adsb]
    assert b.feed(plain.encode(HEARTBEAT)) == []
    assert b.stats.unsigned_accepted == 1 and b.stats.unsigned == 1


def test_replay_of_a_captured_frame_is_replayed():
    clock = Clock()
    a, b = codec(clock=clock), codec(ids=(255, 190), clock=clock)
    first = a.encode(HEARTBEAT)
    second = a.encode(HEARTBEAT)
    assert len(b.feed(first)) == 1 and len(b.feed(second)) == 1
    assert b.feed(first) == [] and b.feed(second) == []  # the same frames again
    assert b.stats.replayed == 2 and b.stats.received == 2


def test_a_new_stream_far_behind_is_replayed_a_near_one_accepted():
    clock = Clock()
    b = codec(ids=(255, 190), clock=clock)
    b.encode(HEARTBEAT)  # our own timestamp: now
    old = codec(ids=(7, 1), clock=Clock(T0 - 61.0)).encode(HEARTBEAT)
    recent = codec(ids=(8, 1), clock=Clock(T0 - 30.0)).encode(HEARTBEAT)
    assert b.feed(old) == [] and b.stats.replayed == 1
    assert len(b.feed(recent)) == 1


def test_a_forged_far_future_timestamp_does_not_silence_the_stream():
    # pymavlink's own check records a stream's timestamp before the signature: not ours
    clock = Clock()
    b = codec(ids=(255, 190), clock=clock)
    forged = codec(OTHER_KEY, clock=Clock(T0 + 3600.0)).encode(HEARTBEAT)
    assert b.feed(forged) == [] and b.stats.bad_signature == 1
    assert len(b.feed(codec(clock=clock).encode(HEARTBEAT))) == 1


# --- the persisted timestamp ------------------------------------------------------------


def signing_config(tmp_path, **signing):
    data = {"vehicle": {"speed_m_s": 20.0}, "signing": {"passphrase": "sesame", **signing}}
    return config_from_dict(data, "v.toml").signing


def test_persisted_timestamp_survives_a_restart(tmp_path):
    config = signing_config(tmp_path)
    clock = Clock()
    first = SigningState(config, tmp_path, "v.toml")
    first.signing.clock = clock
    assert first.signing.floor == 0 and first.path == tmp_path / "signing-state.json"
    autopilot = MavlinkCodec(1, 1, Signing(config.key, clock=clock))
    daemon = MavlinkCodec(1, 191, first.signing)
    captured = autopilot.encode(HEARTBEAT)
    assert len(daemon.feed(captured)) == 1
    sent = frame_timestamp(daemon.encode(HEARTBEAT))
    assert first.save()
    stored = read_state(first.path)
    assert stored == first.signing.timestamp >= max(sent, frame_timestamp(captured))
    assert list(tmp_path.iterdir()) == [first.path]  # the temporary file was renamed over it
    # the restarted daemon: a new codec, its signing state loaded from the file
    second = SigningState(config, tmp_path, "v.toml")
    second.signing.clock = clock
    restarted = MavlinkCodec(1, 191, second.signing)
    assert restarted.feed(captured) == [] and restarted.stats.replayed == 1  # a new stream to it, yet refused
    old = MavlinkCodec(1, 1, Signing(config.key, floor=stored - 5, clock=Clock(0.0)))  # just below the stored one
    assert restarted.feed(old.encode(HEARTBEAT)) == [] and restarted.stats.replayed == 2
    clock.t += 1.0
    assert len(restarted.feed(autopilot.encode(HEARTBEAT))) == 1  # newer than the file: fine
    after = frame_timestamp(restarted.encode(HEARTBEAT))
    assert after > stored + STATE_PERIOD_S * TIMESTAMP_UNITS_PER_S - 1  # what it may have sent before a crash


def test_state_file_format_and_errors(tmp_path):
    path = tmp_path / "sub" / "state.json"
    assert read_state(path) == 0
    write_state(path, 123)
    assert json.loads(path.read_text()) == {"signing_timestamp_10us": 123} and read_state(path) == 123
    config = signing_config(tmp_path, state_file=str(path))
    assert SigningState(config, tmp_path / "logs", "v.toml").signing.floor == 123
    for text in ("{", "[]", '{"signing_timestamp_10us": -1}', '{"signing_timestamp_10us": "7"}', ""):
        path.write_text(text)
        with pytest.raises(ConfigError, match=r"^v\.toml: signing\.state_file: ") as err:
            SigningState(config, tmp_path, "v.toml")
        assert "\n" not in str(err.value) and str(path) in str(err.value)


def test_state_file_that_cannot_be_written_is_counted(tmp_path):
    state = SigningState(signing_config(tmp_path), tmp_path, "v.toml")
    state.path = tmp_path / "missing-parent-is-a-file"
    state.path.write_text("x")
    state.path = state.path / "state.json"
    assert not state.save() and state.write_errors == 1


# --- the config -------------------------------------------------------------------------


def test_signing_config_from_a_key_file(tmp_path):
    raw = bytes(range(32, 64))
    (tmp_path / "key.hex").write_text(raw.hex() + "\n")
    data = {"vehicle": {"speed_m_s": 20.0},
            "signing": {"key_file": str(tmp_path / "key.hex"), "state_file": str(tmp_path / "s.json"),
                        "accept_unsigned_adsb": True}}
    signing = config_from_dict(data, "v.toml").signing
    assert signing.key == raw and signing.accept_unsigned_adsb and signing.state_file == tmp_path / "s.json"
    assert config_from_dict({"vehicle": {"speed_m_s": 20.0}}, "v.toml").signing is None
    assert config_from_dict({"vehicle": {"speed_m_s": 20.0}, "signing": {}}, "v.toml").signing is None
    state = SigningState(signing, tmp_path, "v.toml")
    assert state.signing.allow_unsigned == {message_id(AdsbVehicle)}


@pytest.mark.parametrize("signing, key, words", [
    ({"key_file": "K", "passphrase": "sesame"}, "signing.passphrase", "not both, got <hidden>"),
    ({"passphrase": ""}, "signing.passphrase", "must be a non-empty string, got <hidden>"),
    ({"passphrase": 12345}, "signing.passphrase", "must be a non-empty string, got <hidden>"),
    ({"key_file": "MISSING"}, "signing.key_file", "cannot read the key file"),
    ({"key_file": "SHORT"}, "signing.key_file", "must hold 32 raw bytes or 64 hex digits, holds 31 bytes, got"),
    ({"state_file": "s.json"}, "signing", "key_file or passphrase missing"),
    ({"accept_unsigned_adsb": True}, "signing", "key_file or passphrase missing"),
    ({"passphrase": "sesame", "accept_unsigned_adsb": "yes"}, "signing.accept_unsigned_adsb", "must be a bool"),
    ({"passphrase": "sesame", "state_file": ""}, "signing.state_file", "must not be empty"),
    ({"passphrase": "sesame", "key": "x"}, "signing.key", "unknown key"),
])
def test_bad_signing_config_stops_with_one_line_never_showing_the_secret(tmp_path, signing, key, words):
    (tmp_path / "short.key").write_bytes(b"s" * 31)
    paths = {"K": str(tmp_path / "short.key"), "MISSING": str(tmp_path / "missing.key"),
             "SHORT": str(tmp_path / "short.key")}
    signing = {k: paths.get(v, v) if isinstance(v, str) else v for k, v in signing.items()}
    with pytest.raises(ConfigError, match=r"^v\.toml: ") as err:
        config_from_dict({"vehicle": {"speed_m_s": 20.0}, "signing": signing}, "v.toml")
    message = str(err.value)
    assert "\n" not in message and err.value.key == key and words in message
    assert "sesame" not in message and "12345" not in message and "sss" not in message
    if key == "signing.key_file":
        assert signing["key_file"] in message  # the file is named, its bytes are not


def test_companion_run_bad_signing_key_file_exits_2(tmp_path, capsys):
    config = tmp_path / "v.toml"
    config.write_text("[vehicle]\nspeed_m_s = 20.0\n")
    assert load_config(config).signing is None
    status = cli.main(["run", "--config", str(config), "--connect", "udpin:127.0.0.1:0", "--log-dir",
                       str(tmp_path / "logs"), "--signing-key-file", str(tmp_path / "none.key"), "--duration", "0"])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1 and "--signing-key-file: cannot read the key file" in err


def test_sim_bridge_bad_signing_flags_exit_2(tmp_path, capsys):
    (tmp_path / "long.key").write_bytes(b"k" * 40)
    for flags, words in ((["--signing-passphrase", ""], "--signing-passphrase: must not be empty, got <hidden>"),
                         (["--signing-key-file", str(tmp_path / "long.key")], "holds 40 bytes")):
        status = sim_cli.main([str(CONFIGS / "paper_case1_crossing.toml"), "--out", "udpin:127.0.0.1:0", "--quiet",
                               *flags])
        err = capsys.readouterr().err
        assert status == 2 and words in err and err.count("\n") == 1 and "kkkk" not in err


def test_companion_sitl_bad_signing_flags_exit_2_before_starting_anything(tmp_path, capsys):
    scenario = str(CONFIGS / "paper_case1_crossing.toml")
    (tmp_path / "short.key").write_bytes(b"k" * 31)
    for flags, words in ((["--signing-passphrase", ""], "--signing-passphrase: must not be empty, got <hidden>"),
                         (["--signing-key-file", str(tmp_path / "short.key")], "holds 31 bytes")):
        assert cli.main(["sitl", scenario, "--log-dir", str(tmp_path / "logs"), *flags]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1 and "kkkk" not in err
    assert not (tmp_path / "logs").exists()
