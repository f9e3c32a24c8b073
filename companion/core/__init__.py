"""The pure core: geometry, resolvers, vehicle models. numpy only; no I/O, no clocks, no MAVLink."""
