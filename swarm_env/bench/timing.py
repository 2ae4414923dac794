"""The bench's shared timing: every section times through these.

- seconds_per_call: a call repeated until `min_seconds` of wall time, (wall, process CPU)
  seconds per call, after one untimed call (compile, warm caches);
- env_steps_per_s: the same for a call that steps `batch` envs, as the sections report it;
- interleaved_seconds_per_call: several calls in turn, for ratios under the same load;
- call_seconds: each call timed on its own, for a distribution (median, percentiles) or a
  mean over a fixed set of inputs;
- threads: numba's and/or torch's thread count set for a block and restored after.

Wall time is perf_counter; CPU time is the process's over all threads (time.process_time),
so on a shared machine the two together show what the load took away.
"""

import contextlib
import time

import numba
import numpy as np


def seconds_per_call(fn, min_seconds):
    """(wall, process CPU) seconds per call; CPU time shows what a shared machine took away."""
    return interleaved_seconds_per_call([fn], min_seconds)[0]


def interleaved_seconds_per_call(fns, min_seconds):
    """(wall, process CPU) seconds per call of each of fns, called in turn (a, b, a, b, ...) until
    each has had min_seconds, after one untimed call each (compile, warm caches): a ratio of two
    of them then compares them under the same load, which a shared machine changes from one
    minute to the next."""
    for fn in fns:
        fn()
    wall = [0.0] * len(fns)
    cpu = [0.0] * len(fns)
    calls = 0
    while min(wall) < min_seconds or calls == 0:
        for k, fn in enumerate(fns):
            start, start_cpu = time.perf_counter(), time.process_time()
            fn()
            wall[k] += time.perf_counter() - start
            cpu[k] += time.process_time() - start_cpu
        calls += 1
    return [(w / calls, c / calls) for w, c in zip(wall, cpu)]


def env_steps_per_s(step, batch, min_seconds):
    """Env-steps per second of step() (batch env-steps per call), and its CPU seconds per env step."""
    seconds, cpu = seconds_per_call(step, min_seconds)
    return {"env_steps_per_s": batch / seconds, "cpu_seconds_per_env_step": cpu / batch}


def call_seconds(fn, inputs, repeats=1, warm=True):
    """Wall seconds of each call fn(x), x over `inputs`, `repeats` times over (an array of
    len(inputs) x repeats); with `warm`, one untimed call per input first (numba caches, OpenCV)."""
    inputs = list(inputs)
    if warm:
        for x in inputs:
            fn(x)
    times = []
    for _ in range(repeats):
        for x in inputs:
            start = time.perf_counter()
            fn(x)
            times.append(time.perf_counter() - start)
    return np.array(times)


@contextlib.contextmanager
def threads(numba_threads=None, torch_threads=None):
    """Run the block with numba's and/or torch's thread count set (None: left as it is), both
    restored after. torch is imported only when its count is given."""
    saved_numba = numba.get_num_threads()
    if torch_threads is not None:
        import torch

        saved_torch = torch.get_num_threads()
    try:
        if numba_threads is not None:
            numba.set_num_threads(numba_threads)
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
        yield
    finally:
        numba.set_num_threads(saved_numba)
        if torch_threads is not None:
            torch.set_num_threads(saved_torch)
