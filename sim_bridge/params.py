"""The simulator's parameter tables. No I/O.

Theory of operation
-------------------
A :class:`ParamTable` is an ordered list of :class:`Param` (name, value,
MAVLink type, range, read-only flag). PARAM_SET of a value outside the range
or of a read-only parameter leaves it unchanged; the PARAM_VALUE reply then
carries the old value, which is how ArduPilot tells a client "no". Values are
floats as MAVLink carries them (``MAV_PARAM_TYPE`` says how a client shows
them). The parameter sets themselves (names, units, defaults) are the
flavours': :func:`sim_bridge.flavours.ardupilot.ardupilot_params` and
:func:`sim_bridge.flavours.px4.px4_params`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.protocol import constants as C


@dataclass
class Param:
    name: str
    value: float
    type: int = C.MAV_PARAM_TYPE_REAL32
    minimum: float = -math.inf
    maximum: float = math.inf
    read_only: bool = False
    doc: str = ""


class ParamTable:
    """Ordered parameters; :meth:`set` returns whether the value was taken."""

    def __init__(self, params: list[Param]):
        self._params = list(params)
        self._by_name = {p.name: p for p in self._params}

    def __len__(self) -> int:
        return len(self._params)

    def __iter__(self):
        return iter(self._params)

    def index(self, name: str) -> int:
        return self._params.index(self._by_name[name])

    def get(self, name: str) -> Param | None:
        return self._by_name.get(name)

    def at(self, index: int) -> Param | None:
        return self._params[index] if 0 <= index < len(self._params) else None

    def value(self, name: str) -> float:
        return self._by_name[name].value

    def set(self, name: str, value: float) -> bool:
        param = self._by_name.get(name)
        if param is None or param.read_only or not math.isfinite(value):
            return False
        if not param.minimum <= value <= param.maximum:
            return False
        if param.type != C.MAV_PARAM_TYPE_REAL32:
            value = float(round(value))
        param.value = float(value)
        return True
