"""``companion sitl``: the daemon flown as a process beside an autopilot and a world (:mod:`.cli`).
:mod:`.bundled` runs it beside sim-bridge; :mod:`.real` and :mod:`.real_px4` beside a real ArduPilot or PX4 SITL binary."""
