"""The pure core: geometry, resolvers, vehicle models. numpy (and Numba for detection's inner loops, kernels.py); no I/O, no clocks, no MAVLink."""
