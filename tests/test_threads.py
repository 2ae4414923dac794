"""swarm_env.threads: the command lines' threading layer (numba's OpenMP with a short spin), taken
only where it can still be set, and never changing a bit."""

import os
import subprocess
import sys

import pytest

from swarm_env.threads import SHORT_SPIN, prefer_openmp

ROLLOUT = """
import hashlib, os, sys
if sys.argv[1] == "torch-first":
    import torch  # loads libgomp before the layer can be set
from swarm_env.threads import prefer_openmp
asked = prefer_openmp()
import numba
import numpy as np
from swarm_env.vector import SwarmHandVectorEnv
env = SwarmHandVectorEnv(4)
obs, _ = env.reset(seed=3)
digest = hashlib.sha256(obs.tobytes())
rng = np.random.default_rng(0)
for _ in range(30):
    obs, reward, _, _, _ = env.step(rng.uniform(-1.0, 1.0, (4,) + env.single_action_space.shape))
    digest.update(obs.tobytes())
    digest.update(reward.tobytes())
print(asked, numba.threading_layer(), os.environ.get("GOMP_SPINCOUNT"), digest.hexdigest())
"""


def test_too_late_or_chosen_changes_nothing():
    import numba  # noqa: F401  (loaded: too late to choose)

    environ = {}
    assert not prefer_openmp(environ) and environ == {}
    for chosen in ({"NUMBA_THREADING_LAYER": "workqueue"}, {"NUMBA_THREADING_LAYER_PRIORITY": "tbb omp workqueue"}):
        environ = dict(chosen)
        assert not prefer_openmp(environ) and environ == chosen


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the OpenMP layer is asked for on Linux only")
def test_a_fresh_process_runs_openmp_with_a_short_spin_and_the_same_bits():
    try:
        import numba.np.ufunc.omppool  # noqa: F401  (the layer needs libgomp)
    except ImportError:
        pytest.skip("numba's OpenMP layer cannot load here (no libgomp)")
    bare = {k: v for k, v in os.environ.items() if k not in (
        "NUMBA_THREADING_LAYER", "NUMBA_THREADING_LAYER_PRIORITY", "GOMP_SPINCOUNT", "OMP_WAIT_POLICY")}

    def run(mode, **extra):
        out = subprocess.run([sys.executable, "-c", ROLLOUT, mode], env={**bare, **extra},
                             capture_output=True, text=True, check=True)
        return out.stdout.split()

    fresh, torch_first = run("plain"), run("torch-first")
    chosen = run("plain", NUMBA_THREADING_LAYER="workqueue")
    assert fresh[:3] == ["True", "omp", SHORT_SPIN]
    assert torch_first[:3] == ["False", "workqueue", "None"]  # libgomp loaded with its long spin
    assert chosen[:2] == ["False", "workqueue"]  # the user's choice is kept
    assert fresh[3] == torch_first[3] == chosen[3]  # the layer changes no bit


def test_threading_layer_is_named_even_before_any_parallel_kernel():
    code = "from swarm_env.threads import threading_layer; print(threading_layer())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() in ("omp", "workqueue", "tbb")
