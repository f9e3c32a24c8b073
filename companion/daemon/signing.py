"""The daemon's end of MAVLink signing: its :class:`Signing` from the config, and the state file.

Theory of operation
-------------------
The state file holds the newest signing timestamp the daemon sent or accepted, as JSON
``{"signing_timestamp_10us": N}``. :class:`SigningState` writes it every ``STATE_PERIOD_S``
of wall time and on exit, into a temporary file beside it that is then renamed over it, so a
crash leaves the old file or the new one, never half of one. On start the daemon accepts no
timestamp at or below the stored one, and sends from ``STATE_PERIOD_S`` above it: what it sent
between the last write and a crash is never sent again, even with a clock that went back.
A missing file is a first run; a file that cannot be read or is not a state file stops start-up
(:class:`~companion.config.schema.ConfigError`, naming the config, ``signing.state_file`` and the path).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from companion.config.schema import ConfigError
from companion.daemon.config import SigningConfig
from companion.protocol import AdsbVehicle, message_id
from companion.protocol.signing import TIMESTAMP_UNITS_PER_S, Signing

STATE_PERIOD_S = 10.0
STATE_KEY = "signing_timestamp_10us"
DEFAULT_STATE_NAME = "signing-state.json"


def read_state(path: Path) -> int:
    """The stored timestamp; 0 if there is no file. ValueError (the reason) if it is not a state file."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return 0
    except OSError as exc:
        raise ValueError(f"cannot read it: {exc.strerror or exc}") from None
    try:
        value = json.loads(text)[STATE_KEY]
    except (ValueError, TypeError, KeyError):
        raise ValueError(f'not a signing state file (expected {{"{STATE_KEY}": N}})') from None
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < 2**48:
        raise ValueError(f"{STATE_KEY} must be an integer within [0, 2**48), got {value!r}")
    return value


def write_state(path: Path, timestamp: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w") as f:
        f.write(json.dumps({STATE_KEY: timestamp}) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class SigningState:
    """The daemon's signing state and its file (see the module docstring)."""

    def __init__(self, config: SigningConfig, log_dir: Path, source: str):
        self.path = config.state_file if config.state_file is not None else log_dir / DEFAULT_STATE_NAME
        try:
            floor = read_state(self.path)
        except ValueError as exc:
            raise ConfigError(source, "signing.state_file", f"{exc}, got {str(self.path)!r}") from None
        allow = {message_id(AdsbVehicle)} if config.accept_unsigned_adsb else set()
        self.signing = Signing(config.key, floor=floor, allow_unsigned=allow)
        if floor:
            self.signing.timestamp = floor + int(STATE_PERIOD_S * TIMESTAMP_UNITS_PER_S)
        self.key_source = config.key_source
        self.accept_unsigned_adsb = config.accept_unsigned_adsb
        self.write_errors = 0
        self._next_write_wall = 0.0

    def due(self, wall_s: float) -> bool:
        """Whether a periodic write is due (and, if so, the next one is scheduled)."""
        if wall_s < self._next_write_wall:
            return False
        self._next_write_wall = wall_s + STATE_PERIOD_S
        return True

    def save(self) -> bool:
        """Write the state file; False (counted) if it cannot be written: the daemon keeps flying."""
        try:
            write_state(self.path, self.signing.timestamp)
        except OSError:
            self.write_errors += 1
            return False
        return True
