"""The companion daemon: the I/O shell around the pure core, and its own pure state machines.

Pure (time passed in, no sockets): :mod:`traffic` (the traffic table), :mod:`guidance`
(MONITOR -> AVOID -> REJOIN -> MONITOR) with :mod:`guidance_route` (the leg flown),
:mod:`guidance_commands` (the records it sends) and :mod:`pending` (modes asked, refusals,
hand-overs), :mod:`session` (the MAVLink session with one autopilot: streams and parameters in
:mod:`requests`, the mission in :mod:`mission`, the ADS-B feed checks in :mod:`adsb_feed`, wired to
traffic and guidance), :mod:`config` (VEHICLE.toml), :mod:`fuzzing` (a session for the frame
fuzzer). Shell: :mod:`link` (sockets, serial, tlog), :mod:`mavsdk_link` (PX4 through MAVSDK),
:mod:`signing` (the key and its state file), :mod:`run` (``companion run``). The SITL harness that
flies it is :mod:`companion.sitl`.
"""
