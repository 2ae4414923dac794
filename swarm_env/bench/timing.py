"""The bench's shared timing: every section times through these.

- seconds_per_call: a call repeated until `min_seconds` of wall time, (wall, process CPU)
  seconds per call, after one untimed call (compile, warm caches);
- env_steps_per_s: the same for a call that steps `batch` envs, as the sections report it.

Wall time is perf_counter; CPU time is the process's over all threads (time.process_time),
so on a shared machine the two together show what the load took away.
"""

import time


def seconds_per_call(fn, min_seconds):
    """(wall, process CPU) seconds per call; CPU time shows what a shared machine took away."""
    fn()  # compile / warm caches
    calls = 0
    start = time.perf_counter()
    cpu = time.process_time()
    while True:
        fn()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return elapsed / calls, (time.process_time() - cpu) / calls


def env_steps_per_s(step, batch, min_seconds):
    """Env-steps per second of step() on random actions (batch env-steps per call)."""
    seconds, cpu = seconds_per_call(step, min_seconds)
    return {"env_steps_per_s": batch / seconds, "cpu_seconds_per_env_step": cpu / batch}
