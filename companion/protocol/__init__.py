"""MAVLink <-> typed records, shared by the daemon and sim_bridge. Opens no sockets."""
