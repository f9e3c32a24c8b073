"""The config schema's machinery: field tables, their checks, and the one error for a bad config file.

Theory of operation
-------------------
A config file (a scenario, an encounter set, a vehicle config) is a set of tables. Each table is
checked against a *field table*, a dict of key -> :class:`Field` (its kind, its default or
:data:`REQUIRED`, and a check returning the reason a value is wrong). :func:`read_section` rejects
unknown keys, missing keys, wrong types and impossible values with a :class:`ConfigError`, whose
message is one line naming the file, the key, the value and the reason. A bad command-line flag is
a :class:`FlagError`: the same one line, with ``<command line>`` and the flag where the file and
the key would be.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

COMMAND_LINE = "<command line>"


class ConfigError(ValueError):
    """A config file that cannot be used; ``str()`` is the one line to show the user."""

    def __init__(self, source: str, key: str, reason: str):
        self.source, self.key, self.reason = source, key, reason
        super().__init__(f"{source}: {key}: {reason}")


class FlagError(ValueError):
    """A command-line flag that cannot be used; ``str()`` is the one line to show the user."""

    def __init__(self, flag: str, reason: str):
        self.flag, self.reason = flag, reason
        super().__init__(f"{COMMAND_LINE}: {flag}: {reason}")


REQUIRED = object()


@dataclass(frozen=True, kw_only=True)
class Field:
    kind: str  # "number", "string", "bool", "table", "array"
    default: Any = REQUIRED
    check: Callable[[Any], str | None] | None = None  # returns the reason it is wrong, or None


def positive(v):
    return None if v > 0 else "must be > 0"


def non_negative(v):
    return None if v >= 0 else "must be >= 0"


def one_of(options):
    return lambda v: None if v in options else f"must be one of {', '.join(map(repr, options))}"


def time_step(v):
    return None if 0 < v <= 1.0 else "must be > 0 and <= 1 s"


def latitude(v):
    return None if -90 <= v <= 90 else "must be within [-90, 90]"


def longitude(v):
    return None if -180 <= v <= 180 else "must be within [-180, 180]"


def icao_address(v):
    if not re.fullmatch(r"[0-9A-Fa-f]{1,6}", v):
        return "must be 1 to 6 hex digits"
    return None if int(v, 16) != 0 else "must not be 0"


def system_id(v):
    return None if float(v).is_integer() and 1 <= v <= 255 else "must be an integer within [1, 255]"


def system_id_or_zero(v):
    return None if float(v).is_integer() and 0 <= v <= 255 else "must be an integer within [0, 255] (0: any)"


def count(v):
    return None if float(v).is_integer() and v >= 1 else "must be an integer >= 1"


def rate_hz(v):
    return None if 0 < v <= 50 else "must be > 0 and <= 50 Hz"


def at_least_2_hz(v):
    return None if 0 < v <= 0.5 else "must be > 0 and <= 0.5 s (commands at >= 2 Hz)"


def non_empty(v):
    return None if v else "must not be empty"


def _type_ok(kind: str, value: Any) -> bool:
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    return isinstance(value, {"string": str, "bool": bool, "table": dict, "array": (list, tuple)}[kind])


def defaults(spec: dict[str, Field]) -> dict[str, Any]:
    """A field table's defaults: what a table that is left out reads as (a required key reads as REQUIRED)."""
    return {k: f.default for k, f in spec.items()}


def read_section(data: Any, spec: dict[str, Field], source: str, where: str) -> dict[str, Any]:
    """Check one table against its field table; returns the values with defaults filled in."""
    if not isinstance(data, dict):
        raise ConfigError(source, where or "<top>", f"must be a table, got {data!r}")
    prefix = f"{where}." if where else ""
    unknown = sorted(set(data) - set(spec))
    if unknown:
        raise ConfigError(source, prefix + unknown[0], f"unknown key (known: {', '.join(spec)})")
    values = {}
    for key, fld in spec.items():
        if key not in data:
            if fld.default is REQUIRED:
                raise ConfigError(source, prefix + key, "missing")
            values[key] = fld.default
            continue
        value = data[key]
        if not _type_ok(fld.kind, value):
            wanted = "a finite number" if fld.kind == "number" else f"a {fld.kind}"
            raise ConfigError(source, prefix + key, f"must be {wanted}, got {value!r}")
        reason = fld.check(value) if fld.check else None
        if reason:
            raise ConfigError(source, prefix + key, f"{reason}, got {value!r}")
        values[key] = float(value) if fld.kind == "number" else value
    return values


def read_text(path: str | Path) -> str:
    """A config file's text; an unreadable file is a :class:`ConfigError`."""
    try:
        return Path(path).read_text()
    except OSError as exc:
        raise ConfigError(str(path), "<file>", exc.strerror or str(exc)) from None


def read_toml(path: str | Path) -> dict:
    """A TOML file's contents; an unreadable or malformed file is a :class:`ConfigError`."""
    text = read_text(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "<toml>", str(exc)) from None
