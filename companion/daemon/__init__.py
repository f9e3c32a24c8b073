"""The companion daemon: the I/O shell around the pure core, and its own pure state machines.

Pure (time passed in, no sockets): :mod:`traffic` (the traffic table), :mod:`guidance`
(MONITOR -> AVOID -> REJOIN -> MONITOR), :mod:`session` (the MAVLink session with one
autopilot: streams, mission, parameters, link health, wired to traffic and guidance),
:mod:`config` (VEHICLE.toml). Shell: :mod:`link` (sockets, serial, tlog), :mod:`run`
(``companion run``). The SITL harness that flies it is :mod:`companion.sitl`.
"""
