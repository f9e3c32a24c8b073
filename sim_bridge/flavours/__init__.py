"""Autopilot flavours: what differs between ArduPilot and PX4 at the MAVLink edge. No I/O.

:mod:`sim_bridge.flavours.base` holds what they share and the narrow interface
to their host (:class:`FlavourHost`); :mod:`sim_bridge.flavours.ardupilot` and
:mod:`sim_bridge.flavours.px4` are the two families. :func:`make_flavour` is
the one place that picks a flavour by its name.
"""

from __future__ import annotations

from companion.protocol import autopilots
from sim_bridge.flavours.ardupilot import ArduPilotFlavour
from sim_bridge.flavours.base import Flavour, FlavourHost, Setup, Target
from sim_bridge.flavours.px4 import Px4Flavour

#: The flavours by family name (companion.protocol.autopilots.AUTOPILOTS).
FLAVOURS: dict[str, type[Flavour]] = {cls.family_type.name: cls for cls in (ArduPilotFlavour, Px4Flavour)}
assert set(FLAVOURS) == set(autopilots.AUTOPILOTS)


def make_flavour(name: str, setup: Setup) -> Flavour:
    """The flavour of autopilot family ``name`` ("ardupilot", "px4"), configured from ``setup``."""
    if name not in FLAVOURS:
        raise ValueError(f"unknown autopilot {name!r}")
    return FLAVOURS[name](setup)


__all__ = ["Flavour", "FlavourHost", "Setup", "Target", "ArduPilotFlavour", "Px4Flavour", "FLAVOURS", "make_flavour"]
