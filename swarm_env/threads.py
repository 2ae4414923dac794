"""The engine's threading layer for a process that owns its start (the command lines).

numba's workqueue layer, which ``swarm_env.physics.solver`` picks unless told otherwise, costs
38-58 us per parallel region on a 2-core machine; GNU OpenMP with a short spin costs about 3 us,
and the env steps about 1.4x faster inside PPO with the same bits (README, "Physics validation and
speed"). It is not the default for every process: numba kills a child forked from a process that
has used GNU OpenMP as soon as the child runs a parallel kernel, and libgomp reads its spin once,
when it loads (torch loads it too). The command lines own their process and fork nothing that runs
a kernel, so they ask for it first thing, before numba and torch load.
"""

from __future__ import annotations

import os
import sys

SHORT_SPIN = "1000"
"""GOMP_SPINCOUNT: the spins of an idle OpenMP worker before it sleeps (libgomp's default spins
about 300 times as long, which held a core after every region on a loaded machine)."""


def _libgomp_loaded() -> bool:
    """Whether GNU OpenMP is loaded in this process already (Linux's /proc; else assumed so)."""
    try:
        with open("/proc/self/maps") as maps:
            return any("libgomp" in line for line in maps)
    except OSError:
        return True


def prefer_openmp(environ=os.environ) -> bool:
    """Ask numba for its OpenMP layer (falling back to workqueue where libgomp is missing) with
    GOMP_SPINCOUNT = SHORT_SPIN, for this process and the ones it starts; returns whether it did.
    Nothing changes off Linux (numba's OpenMP there is LLVM's, which spins 200 ms), where the user
    chose a layer (NUMBA_THREADING_LAYER or NUMBA_THREADING_LAYER_PRIORITY), or where numba or
    libgomp is loaded already (too late for either setting). A GOMP_SPINCOUNT or OMP_WAIT_POLICY
    the user set is kept."""
    if (not sys.platform.startswith("linux") or "NUMBA_THREADING_LAYER" in environ
            or "NUMBA_THREADING_LAYER_PRIORITY" in environ or "numba" in sys.modules or _libgomp_loaded()):
        return False
    environ["NUMBA_THREADING_LAYER"] = "default"  # numba's own choice, in the order below
    environ["NUMBA_THREADING_LAYER_PRIORITY"] = "omp workqueue tbb"
    if "OMP_WAIT_POLICY" not in environ:
        environ.setdefault("GOMP_SPINCOUNT", SHORT_SPIN)
    return True


def threading_layer() -> str:
    """numba's threading layer in this process ("omp", "workqueue" or "tbb"), its threads launched
    first if no parallel kernel has run yet (numba names the layer only once they are)."""
    import numba

    numba.get_num_threads()  # launches the threads
    return numba.threading_layer()
