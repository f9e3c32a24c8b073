"""sim_bridge: a MAVLink autopilot (ArduPilot or PX4 semantics) and ADS-B traffic simulator.

Layers: :mod:`sim_bridge.autopilot` (modes, mission, guided; on the core's
vehicle models), :mod:`sim_bridge.traffic` (intruder tracks, sensor model),
:mod:`sim_bridge.mission` and :mod:`sim_bridge.params` (protocol state),
:mod:`sim_bridge.flavours` (what ArduPilot / PX4 show a client),
:mod:`sim_bridge.commands` (MAV_CMDs and guided targets), :mod:`sim_bridge.telemetry`
(the streams), :mod:`sim_bridge.vehicle` (all of it as a MAVLink system, I/O-free), and the
shell: :mod:`sim_bridge.links` (sockets), :mod:`sim_bridge.shell` (loop, trace
file), :mod:`sim_bridge.cli`.
"""
