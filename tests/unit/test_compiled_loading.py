"""Where Numba is loaded: only in processes that compute threats or entry times (it costs a process ~110 MB)."""

import subprocess
import sys

PROBE = """
import sys
{imports}
print("numba" in sys.modules)
"""


def loads_numba(imports: str) -> bool:
    out = subprocess.run([sys.executable, "-c", PROBE.format(imports=imports)], capture_output=True, text=True,
                         timeout=120, check=True)
    return out.stdout.strip() == "True"


def test_the_command_line_and_the_evaluator_shell_do_not_load_numba():
    # A Dask client that only merges summaries, or the simulator, stays small.
    assert not loads_numba("import companion.cli, companion.evaluation.scale, sim_bridge.cli")


def test_the_first_threat_test_loads_the_compiled_loops():
    assert loads_numba("""
import numpy as np
from companion.core.geometry import closest_reachable_m
assert closest_reachable_m(np.array([100.0, 0.0]), np.array([0.0, 0.0]), 10.0, 5.0) == 50.0
""")
