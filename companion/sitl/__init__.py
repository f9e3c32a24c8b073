"""``companion sitl``: the daemon flown as a process beside an autopilot and a world.
:mod:`bundled` runs it beside sim-bridge; :mod:`real` beside a real ArduPilot or PX4 SITL binary."""
