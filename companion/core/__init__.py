"""The pure core: geometry, resolvers, vehicle models. numpy (and Numba for detection's inner loops, kernels.py); no I/O, no clocks, no MAVLink."""


def compiled():
    """The compiled loops (:mod:`companion.core.kernels`), imported at their first use: Numba costs a process
    about 110 MB and half a second (ten the first time, compiling), which a process that never computes a
    threat or an entry time (a Dask client merging summaries, the simulator) should not pay. The daemon
    loads them at start-up (``companion.daemon.run``), never at its first conflict."""
    from companion.core import kernels

    return kernels
