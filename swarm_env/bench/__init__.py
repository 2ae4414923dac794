"""Speed benchmark: `python -m swarm_env.bench --json [--only sph,...]` prints one JSON object,
{"cpu_threads": ..., "<section>": {...}, ...}.

Sections are named functions in SECTIONS, each returning a dict of measured figures; add a
section by writing `def bench_x() -> dict` in the module of its concern and registering it
with SECTIONS["x"] = bench_x below. Each module's docstring describes its sections:

- engine: "sph" (the optimised kernels against `reference_step`, a plain numba version of the
  same equations), "scale", "step_split";
- env: "env" (single env, native vector env, gymnasium's SyncVectorEnv, SB3's SubprocVecEnv),
  "distance_map";
- vision: "features";
- twin: "twin", "twin_gpu", "twin_scale";
- timing: what every section times with (wall and process CPU seconds per call, single-call
  times, thread counts).

The config fuzz is not a speed figure and has its own command, `python -m swarm_env.bench.fuzz
--steps 1000000 --json` (swarm_env.bench.fuzz). So has the engine's A/B against another tree, in
one process (`python -m swarm_env.bench.ab --base DIR --json`, swarm_env.bench.ab).
"""

from swarm_env.bench.engine import bench_scale, bench_sph, bench_step_split
from swarm_env.bench.env import bench_distance_map, bench_env
from swarm_env.bench.twin import bench_twin, bench_twin_gpu, bench_twin_scale
from swarm_env.bench.vision import bench_features

SECTIONS = {"sph": bench_sph}
SECTIONS["env"] = bench_env
SECTIONS["scale"] = bench_scale
SECTIONS["step_split"] = bench_step_split
SECTIONS["features"] = bench_features
SECTIONS["twin"] = bench_twin
SECTIONS["twin_gpu"] = bench_twin_gpu
SECTIONS["twin_scale"] = bench_twin_scale
SECTIONS["distance_map"] = bench_distance_map
