"""Speed benchmark: `python -m swarm_env.bench --json [--only sph,...]` prints one JSON object.

Sections are named functions in SECTIONS, each returning a dict of measured figures; add a
section by writing `def bench_x() -> dict` and registering it with SECTIONS["x"] = bench_x.

Section "sph":
  (a) the dam break of swarm_env.physics.validate (2211 particles, 4 x 4 m tank) on one thread;
  (b) 64 swarms x 400 particles in a 1 x 1 m box under a random region force field, on all
      cores (prange over swarms);
  each timed for the optimised kernels and for `reference_step`, a plain numba version of
  the same equations (linked-list cell list, every particle visits all 9 cells, pairs
  found twice, images tried for every candidate, kernel re-evaluated in the force pass).
  particle_steps_per_s = particles x substeps / s; pair_evals_per_s counts each real pair
  within 2h once per substep (the reference visits each twice, same count reported).
  seconds are wall-clock, cpu_seconds the process CPU time over all threads.
  PySPH 1.0b2 dam_break_2d anchor on this kind of machine: 1.7e6 particle-steps/s serially
  (3938 particles counting its 4 layers of wall particles; ours has none).

Section "env": SwarmHand-v0 env-steps/s as a single env, as the native vector env and
  gymnasium's SyncVectorEnv at 16 and 64 envs, against SB3's SubprocVecEnv over 16 single
  envs (bench_env). Section "scale": the native vector env at 144, 576 and 2,304 particles
  (64, 16 and 4 envs) with derived substeps, ns per particle-step (bench_scale). Section
  "step_split": where a default single-env step's CPU time goes (bench_step_split). Section
  "distance_map": the shaping potential's distance transform per reset (bench_distance_map).

Section "fuzz" (not a speed figure; `--only fuzz --steps 1000000`): random valid EnvConfigs
  (16-576 particles, region grids 1-12 per side, forces, drags, step durations, obs grids, both
  target styles, both poses, target map on or off) in the native vector env under extreme
  actions; counts env steps, configs, non-finite values, particles outside the box and
  exceptions (bench_fuzz). The target is a million env steps with zero of each.

Section "twin": the differentiable env (numba engine + adjoint, and the PyTorch twin), forward
  and forward+backward on the CPU at 16 and 64 envs against the numba vector env (bench_twin).
  Section "twin_gpu": its forward on CUDA at 1,024-4,096 envs against the numba env on all cores (bench_twin_gpu;
  without a GPU it reports {"cuda": false}). Section "twin_scale": the twin's dense neighbour
  rows and substep at 144, 576 and 2,304 particles (bench_twin_scale).
"""

import argparse
import inspect
import json
import math
import time
import traceback

import numba
import numpy as np
from numba import njit, prange

from swarm_env.physics import PhysicsConfig, lattice_block, solver, sph, step_swarms

PYSPH_DAM_BREAK_PARTICLE_STEPS_PER_S = 1.7e6


@njit(cache=True)
def reference_step(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
                   c0, drag, dt, n_substeps, clip_negative, no_slip, gap):
    """Straightforward numba implementation of sph.step_swarm's equations, for comparison.

    Same arguments and result (up to summation order) as sph.step_swarm.
    """
    n = pos.shape[0]
    support = sph.SUPPORT_RADIUS * h
    ncx = max(1, int(width / support))
    ncy = max(1, int(height / support))
    head = np.empty(ncx * ncy, dtype=np.int64)
    nxt = np.empty(n, dtype=np.int64)
    rho = np.empty(n)
    acc = np.empty((n, 2))
    half = 0.5 * dt
    eps = 0.01 * h * h
    w0 = 1.0 / (np.pi * h * h)
    for _ in range(n_substeps):
        for i in range(n):
            pos[i, 0], vel[i, 0] = sph.reflect_into_box(pos[i, 0] + half * vel[i, 0], vel[i, 0], width)
            pos[i, 1], vel[i, 1] = sph.reflect_into_box(pos[i, 1] + half * vel[i, 1], vel[i, 1], height)
        head[:] = -1
        for i in range(n):
            c = min(int(pos[i, 1] / height * ncy), ncy - 1) * ncx + min(int(pos[i, 0] / width * ncx), ncx - 1)
            nxt[i] = head[c]
            head[c] = i
        for sweep in range(2):
            for i in range(n):
                cx = min(int(pos[i, 0] / width * ncx), ncx - 1)
                cy = min(int(pos[i, 1] / height * ncy), ncy - 1)
                rho_i = 0.0
                ax = 0.0
                ay = 0.0
                for ny in range(max(cy - 1, 0), min(cy + 2, ncy)):
                    for nx in range(max(cx - 1, 0), min(cx + 2, ncx)):
                        j = head[ny * ncx + nx]
                        while j >= 0:
                            for mx in range(3):
                                xj = pos[j, 0] if mx == 0 else (-pos[j, 0] if mx == 1 else 2.0 * width - pos[j, 0])
                                for my in range(3):
                                    yj = pos[j, 1] if my == 0 else (-pos[j, 1] if my == 1 else 2.0 * height - pos[j, 1])
                                    rx = pos[i, 0] - xj
                                    ry = pos[i, 1] - yj
                                    r2 = rx * rx + ry * ry
                                    if r2 >= support * support:
                                        continue
                                    if sweep == 0:
                                        rho_i += mass * w0 * (np.exp(-r2 / (h * h)) - sph.CUT)
                                        continue
                                    if no_slip:
                                        sx = -1.0 if (mx != 0) != (my != 0) else 1.0
                                        sy = sx
                                    else:
                                        sx = -1.0 if mx != 0 else 1.0
                                        sy = -1.0 if my != 0 else 1.0
                                    vr = (vel[i, 0] - sx * vel[j, 0]) * rx + (vel[i, 1] - sy * vel[j, 1]) * ry
                                    p_i = sph.tait_pressure(rho[i], rho0, b_const, gamma, clip_negative)
                                    p_j = sph.tait_pressure(rho[j], rho0, b_const, gamma, clip_negative)
                                    s = p_i / rho[i] ** 2 + p_j / rho[j] ** 2
                                    if vr < 0.0:
                                        mu = h * vr / (r2 + eps)
                                        s += (-alpha * c0 * mu + beta * mu * mu) / (0.5 * (rho[i] + rho[j]))
                                    # -m s grad_a W, grad_a W = -(2/h^2) W r
                                    g = mass * s * 2.0 / (h * h) * w0 * np.exp(-r2 / (h * h))
                                    ax += g * rx
                                    ay += g * ry
                            j = nxt[j]
                if sweep == 0:
                    rho[i] = rho_i
                else:
                    acc[i, 0] = ax
                    acc[i, 1] = ay
        for i in range(n):
            fx, fy = sph.sample_body_accel(field, pos[i, 0], pos[i, 1], width, height)
            fx += sph.wall_accel(pos[i, 0], width, gap, c0)
            fy += sph.wall_accel(pos[i, 1], height, gap, c0)
            vx = vel[i, 0] + dt * (acc[i, 0] + fx - drag * vel[i, 0])
            vy = vel[i, 1] + dt * (acc[i, 1] + fy - drag * vel[i, 1])
            pos[i, 0], vel[i, 0] = sph.reflect_into_box(pos[i, 0] + half * vx, vx, width)
            pos[i, 1], vel[i, 1] = sph.reflect_into_box(pos[i, 1] + half * vy, vy, height)


@njit(cache=True, parallel=True)
def reference_step_parallel(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha,
                            beta, c0, drag, dt, n_substeps, clip_negative, no_slip, gap):
    """reference_step over a batch (B, N, 2), prange over swarms."""
    for b in prange(pos.shape[0]):
        reference_step(pos[b], vel[b], field[b], width, height, h, mass, rho0, b_const, gamma, alpha,
                       beta, c0, drag, dt, n_substeps, clip_negative, no_slip, gap)


def _time(fn, min_seconds):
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


def _case(pos, vel, field, cfg, n_substeps, min_seconds):
    state = [pos.copy(), vel.copy()]

    def run_fast():
        state[0][:] = pos
        state[1][:] = vel
        return step_swarms(state[0], state[1], field, cfg, n_substeps)

    pairs = run_fast()
    fast, fast_cpu = _time(run_fast, min_seconds)
    ref_state = [pos.copy(), vel.copy()]

    def run_ref():
        ref_state[0][:] = pos
        ref_state[1][:] = vel
        if pos.shape[0] == 1:
            reference_step(ref_state[0][0], ref_state[1][0], field[0], *solver.kernel_args(cfg, n_substeps))
        else:
            reference_step_parallel(ref_state[0], ref_state[1], field, *solver.kernel_args(cfg, n_substeps))

    ref, ref_cpu = _time(run_ref, min_seconds)
    particle_steps = pos.shape[0] * pos.shape[1] * n_substeps
    return {
        "swarms": int(pos.shape[0]),
        "particles_per_swarm": int(pos.shape[1]),
        "substeps_per_call": int(n_substeps),
        "seconds_per_call": fast,
        "cpu_seconds_per_call": fast_cpu,
        "particle_steps_per_s": particle_steps / fast,
        "pair_evals_per_s": pairs / fast,
        "pairs_per_particle_step": pairs / particle_steps,
        "reference_seconds_per_call": ref,
        "reference_cpu_seconds_per_call": ref_cpu,
        "reference_particle_steps_per_s": particle_steps / ref,
        "speedup_vs_reference": ref / fast,
    }


def bench_sph(min_seconds=2.0):
    """Section "sph": cases (a) dam break, one thread, and (b) 64 x 400 on all cores."""
    threads = numba.get_num_threads()
    # (a) the validation's dam break, after its first collapse (T ~ 0.7) so the pairs are mixed
    dx = 0.03
    width = round(1.0 / dx) * dx
    cfg_a = PhysicsConfig(box_width=4.0, box_height=4.0, dx=dx, c0=10.0 * math.sqrt(2.0 * 9.81 * 2.0 * width),
                          drag=0.0, max_body_accel=9.81)
    pos = lattice_block(round(1.0 / dx), round(2.0 / dx), dx)[None].copy()
    vel = np.zeros_like(pos)
    gravity = np.zeros((1, 1, 1, 2))
    gravity[..., 1] = -9.81
    step_swarms(pos, vel, gravity, cfg_a, 1000)
    numba.set_num_threads(1)
    try:
        case_a = _case(pos, vel, gravity, cfg_a, 50, min_seconds)
    finally:
        numba.set_num_threads(threads)
    case_a["threads"] = 1
    case_a["vs_pysph_1.0b2_serial"] = case_a["particle_steps_per_s"] / PYSPH_DAM_BREAK_PARTICLE_STEPS_PER_S

    # (b) the environment's shape: 64 swarms of 20 x 20 particles, random smooth forces
    rng = np.random.default_rng(0)
    cfg_b = PhysicsConfig(dx=0.04)
    nb = 64
    pos = np.stack([lattice_block(20, 20, cfg_b.dx, origin=rng.uniform(0.0, 0.2, 2)) for _ in range(nb)])
    vel = np.zeros_like(pos)
    field = rng.normal(0.0, 1.0, (nb, 4, 4, 2))
    field *= cfg_b.max_body_accel / np.linalg.norm(field, axis=-1, keepdims=True).max()
    step_swarms(pos, vel, field, cfg_b, 500)
    case_b = _case(pos, vel, field, cfg_b, 10, min_seconds)
    case_b["threads"] = threads
    return {"dam_break_1_thread": case_a, "batch_64x400_all_cores": case_b,
            "threading_layer": numba.threading_layer()}


def _env_steps_per_s(step, batch, min_seconds):
    """Env-steps per second of step() on random actions (batch env-steps per call)."""
    seconds, cpu = _time(step, min_seconds)
    return {"env_steps_per_s": batch / seconds, "cpu_seconds_per_env_step": cpu / batch}


def bench_env(min_seconds=3.0, counts=(16, 64), subproc_envs=16):
    """Section "env": env-steps/s of SwarmHand-v0 at its default config, as a single env, as
    the native vector env and gymnasium's SyncVectorEnv over the single env at each count,
    and SB3's SubprocVecEnv over subproc_envs single envs (fork start method, one process
    per env, as SB3 users run it; more processes than that only slow a 2-core machine
    down). native_over_sb3_subproc is each native figure over that one SB3 figure."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import SubprocVecEnv

    import swarm_env
    from swarm_env.vector import SwarmHandVectorEnv

    rng = np.random.default_rng(0)
    single = gym.make(swarm_env.ENV_ID)
    single.reset(seed=0)
    width = max(max(counts), subproc_envs)
    actions = rng.uniform(-1.0, 1.0, (width, single.action_space.shape[0])).astype(np.float32)

    def step_single():
        single.step(actions[0])

    result = {"config": single.unwrapped.config.to_dict(), "single": _env_steps_per_s(step_single, 1, min_seconds)}
    subproc = SubprocVecEnv([lambda: gym.make(swarm_env.ENV_ID) for _ in range(subproc_envs)], start_method="fork")
    subproc.seed(0)
    subproc.reset()
    batch = actions[:subproc_envs]
    reference = _env_steps_per_s(lambda: subproc.step(batch), subproc_envs, min_seconds)
    subproc.close()
    result[f"sb3_subproc_{subproc_envs}_envs"] = reference
    for n in counts:
        batch = actions[:n]
        native = SwarmHandVectorEnv(n)
        native.reset(seed=0)
        sync = gym.vector.SyncVectorEnv([lambda: gym.make(swarm_env.ENV_ID) for _ in range(n)])
        sync.reset(seed=0)
        figures = {
            "native": _env_steps_per_s(lambda: native.step(batch), n, min_seconds),
            "gymnasium_sync": _env_steps_per_s(lambda: sync.step(batch), n, min_seconds),
        }
        figures["native_over_sb3_subproc"] = figures["native"]["env_steps_per_s"] / reference["env_steps_per_s"]
        figures["native_over_gymnasium_sync"] = (figures["native"]["env_steps_per_s"]
                                                 / figures["gymnasium_sync"]["env_steps_per_s"])
        result[f"{n}_envs"] = figures
    return result


def bench_scale(min_seconds=3.0, cases=((144, 64), (576, 16), (2304, 4))):
    """Section "scale": the native vector env at larger swarms, (n_particles, envs) per case,
    random actions, substeps derived so every env step lasts the same physical time.
    ns_per_particle_step = wall seconds / (envs x particles x substeps), over all threads
    together; cpu_ns_per_particle_step the same in process CPU time."""
    from swarm_env.vector import SwarmHandVectorEnv

    rng = np.random.default_rng(0)
    rows = []
    for particles, envs in cases:
        env = SwarmHandVectorEnv(envs, n_particles=particles)
        env.reset(seed=0)
        cfg = env.config
        actions = rng.uniform(-1.0, 1.0, (envs, cfg.action_dim)).astype(np.float32)
        seconds, cpu = _time(lambda: env.step(actions), min_seconds)
        work = envs * particles * cfg.substeps
        rows.append({"n_particles": particles, "envs": envs, "substeps": cfg.substeps,
                     "step_seconds": cfg.step_seconds, "env_steps_per_s": envs / seconds,
                     "ns_per_particle_step": 1e9 * seconds / work, "cpu_ns_per_particle_step": 1e9 * cpu / work})
    return {"cases": rows, "cost_growth_largest_over_smallest":
            rows[-1]["ns_per_particle_step"] / rows[0]["ns_per_particle_step"]}


@njit(cache=True)
def _density_passes(repeats, xs, ys, h, nbr_start, nbr, rho, pair_f):
    # the passes of one env step in one call, as in the kernel: no Python dispatch per pass
    for _ in range(repeats):
        sph.density_pass(xs, ys, h, nbr_start, nbr, rho, pair_f)


@njit(cache=True)
def _image_passes(repeats, xs, ys, flags, width, height, h, no_slip, wall_i, wall_j, nwall, rho,
                  ghost_ts, ghost_f):
    for _ in range(repeats):
        sph.image_pass(xs, ys, flags, width, height, h, no_slip, wall_i, wall_j, nwall, rho,
                       ghost_ts, ghost_f)


@njit(cache=True)
def _force_passes(repeats, vxs, vys, rho, pterm, h, mass, alpha, beta, c0, nbr_start, nbr, pair_f,
                  nghost, ghost_ts, ghost_f, axs, ays):
    for _ in range(repeats):
        sph.force_pass(vxs, vys, rho, pterm, h, mass, alpha, beta, c0, nbr_start, nbr, pair_f,
                       nghost, ghost_ts, ghost_f, axs, ays)


def bench_step_split(min_seconds=1.0, warm_steps=60):
    """Section "step_split": where one default single-env step goes, in process CPU
    microseconds: the SPH kernel (sph.step_swarm_in with the env's kept workspace: substeps x
    (density, wall images, force) plus the integration and any Verlet list rebuild, the
    rest; one_list_build is the cost of a build, for reference), the observation/IoU raster
    (raster.summarise_batch) and the Python of SwarmHandEnv.step around them. The state is
    the one after warm_steps random steps; each part is timed alone on it."""
    import gymnasium as gym

    import swarm_env
    from swarm_env import raster, task

    env = gym.make(swarm_env.ENV_ID).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(warm_steps):
        env.step(rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32))
    cfg = env.config
    phys = cfg.physics
    pos0, vel0 = env.particles
    n = pos0.shape[0]
    h = phys.h
    xs = pos0[:, 0].copy()
    ys = pos0[:, 1].copy()
    support = sph.SUPPORT_RADIUS * h
    cap = 32 * n + 64
    nbr_start = np.empty(n + 1, dtype=np.int64)
    nbr = np.empty(cap, dtype=np.int32)
    wall_i = np.empty(cap, dtype=np.int32)
    wall_j = np.empty(cap, dtype=np.int32)
    pair_f = np.empty((sph.PAIR_ROWS, cap))
    rho = np.empty(n)
    flags = np.array([sph.wall_flags(x, y, phys.box_width, phys.box_height, support) for x, y in pos0])
    ghost_f = np.empty((3 * n + 6 * cap, 5))
    ghost_ts = np.empty(2 * ghost_f.shape[0], dtype=np.int32)

    def build():
        return sph.build_neighbour_list(xs, ys, phys.box_width, phys.box_height, support + sph.SKIN * h,
                                        support + 0.5 * sph.SKIN * h, nbr_start, nbr, wall_i, wall_j)

    candidates, nwall = build()
    pairs = sph.density_pass(xs, ys, h, nbr_start, nbr, rho, pair_f)

    rho_scratch = rho.copy()

    def images():
        _image_passes(cfg.substeps, xs, ys, flags, phys.box_width, phys.box_height, h, phys.no_slip,
                      wall_i, wall_j, nwall, rho_scratch, ghost_ts, ghost_f)

    nghost = sph.image_pass(xs, ys, flags, phys.box_width, phys.box_height, h, phys.no_slip, wall_i,
                            wall_j, nwall, rho.copy(), ghost_ts, ghost_f)
    rho_full = rho.copy()
    sph.image_pass(xs, ys, flags, phys.box_width, phys.box_height, h, phys.no_slip, wall_i, wall_j,
                   nwall, rho_full, ghost_ts, ghost_f)
    rho_full *= phys.mass / (math.pi * h * h)
    pterm = np.array([sph.tait_pressure(r, phys.rho0, phys.pressure_constant, phys.gamma, True) / (r * r)
                      for r in rho_full])
    vxs = vel0[:, 0].copy()
    vys = vel0[:, 1].copy()
    axs = np.empty(n)
    ays = np.empty(n)
    field = np.ascontiguousarray(rng.uniform(-1.0, 1.0, (cfg.region_rows, cfg.region_cols, 2)) * cfg.max_force)
    args = solver.kernel_args(phys, cfg.substeps)
    work = [pos0.copy(), vel0.copy()]
    workspace = sph.new_workspace(n)

    def kernel():
        # as in the env: the Verlet list kept in the workspace, rebuilt only when particles
        # have moved far enough
        work[0][:] = pos0
        work[1][:] = vel0
        sph.step_swarm_in(work[0], work[1], field, *args, workspace)

    summary = task.Summary(cfg, 1)
    mask = env.target.mask[None]
    action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
    state = (env._pos.copy(), env._vel.copy())

    def env_step():
        env._pos[:] = state[0]
        env._vel[:] = state[1]
        env.step(action)

    cpu = {name: _time(fn, min_seconds)[1] for name, fn in {
        "build": build,
        "density": lambda: _density_passes(cfg.substeps, xs, ys, h, nbr_start, nbr, rho, pair_f),
        "images": images,
        "force": lambda: _force_passes(cfg.substeps, vxs, vys, rho_full, pterm, h, phys.mass, phys.alpha,
                                       phys.beta, phys.c0, nbr_start, nbr, pair_f, nghost, ghost_ts, ghost_f,
                                       axs, ays),
        "kernel": kernel,
        "observation": lambda: raster.summarise_batch(pos0[None], vel0[None], phys.dx, h, phys.box_width,
                                                      phys.box_height, cfg.max_speed, mask, summary.density,
                                                      summary.swarm, summary.iou),
        "env_step": env_step,
    }.items()}
    us = {k: 1e6 * v for k, v in cpu.items()}
    per_step = {
        "density_pass": us["density"],
        "wall_images": us["images"],
        "force_pass": us["force"],
        "one_list_build": us["build"],
    }
    per_step["integration_and_list_builds"] = us["kernel"] - sum(v for k, v in per_step.items()
                                                                  if k != "one_list_build")
    return {"particles": n, "substeps": cfg.substeps, "pairs": int(pairs), "candidates": int(candidates),
            "cpu_us_per_env_step": {"total": us["env_step"], "sph_kernel": us["kernel"], **per_step,
                                     "observation_iou": us["observation"],
                                     "python": us["env_step"] - us["kernel"] - us["observation"]}}


def bench_features(repeats=20):
    """Section "features": swarm_env.vision.features.extract_features per 256 x 256 image, median and
    90th percentile of single calls in ms, on the 15 canonical masks (5 kinds x apertures 0,
    0.5, 1: what the env extracts at reset), 15 seeded photos of the project's renderer, and
    the first 20 masks and 20 photos (cluttered scenes) of handgen's test split; targets: median
    <= 5 ms per mask and <= 15 ms per photo. Each group's median is also given over the
    canonical masks' median of the same run (the machine's load cancels)."""
    from swarm_env.vision import handgen
    from swarm_env.vision.features import extract_features
    from swarm_env.vision.preshapes import PRESHAPES, render_preshape

    hands = list(handgen.sample_set("test", 80))
    groups = {
        "canonical_mask": [render_preshape(k, a, canonical=True)
                           for k in PRESHAPES for a in (0.0, 0.5, 1.0)],
        "photo": [render_preshape(k, a, style="photo", rng=np.random.default_rng(i))
                  for i, (k, a) in enumerate((k, a) for k in PRESHAPES for a in (0.0, 0.5, 1.0))],
        "handgen_mask": [h.image for h in hands if h.style == "mask"][:20],
        "handgen_photo": [h.image for h in hands if h.style == "photo"][:20],
    }
    result = {"image_size": 256, "target_median_ms": {"mask": 5.0, "photo": 15.0}}
    for name, images in groups.items():
        for image in images:
            extract_features(image)  # load the numba cache, warm OpenCV
        times = []
        for _ in range(repeats):
            for image in images:
                start = time.perf_counter()
                extract_features(image)
                times.append(time.perf_counter() - start)
        result[name] = {"images": len(images) * repeats,
                        "median_ms": 1e3 * float(np.median(times)),
                        "p90_ms": 1e3 * float(np.percentile(times, 90))}
    for name in groups:
        result[name]["over_canonical_mask"] = (result[name]["median_ms"]
                                               / result["canonical_mask"]["median_ms"])
    return result


FUZZ_ACTIONS = ("uniform", "saturated", "huge", "all_one_way", "shaking", "zero")
"""Action patterns of the fuzz: uniform in [-1, 1]; every entry +-1; entries of magnitude up to
1e6 (clipped by the env); one direction everywhere; the sign flipped every step; no force."""


def _fuzz_config(rng: np.random.Generator):
    """A random valid EnvConfig and the vector env's size for it."""
    from swarm_env.task import PRESHAPES, EnvConfig

    kinds = tuple(k for k in PRESHAPES if rng.random() < 0.6) or (PRESHAPES[rng.integers(len(PRESHAPES))],)
    low = float(rng.uniform(0.0, 1.0))
    cfg = EnvConfig(
        n_particles=int(np.exp(rng.uniform(np.log(16), np.log(576)))),
        region_grid=(int(rng.integers(1, 13)), int(rng.integers(1, 13))),
        max_force=float(np.exp(rng.uniform(np.log(0.1), np.log(50.0)))),
        drag=float(rng.uniform(0.0, 20.0)),
        step_duration=float(rng.uniform(0.002, 0.03)),
        max_episode_steps=int(rng.integers(20, 201)),
        obs_grid=int(rng.integers(4, 33)),
        preshapes=kinds,
        aperture_range=(low, float(rng.uniform(low, 1.0))),
        target_style=str(rng.choice(["mask", "photo"])),
        randomize_pose=bool(rng.random() < 0.5),
        target_in_obs=bool(rng.random() < 0.5),
    )
    return cfg, int(rng.integers(1, 33))


def _fuzz_actions(pattern: str, t: int, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    if pattern == "uniform":
        return rng.uniform(-1.0, 1.0, shape)
    if pattern == "saturated":
        return rng.choice([-1.0, 1.0], shape)
    if pattern == "huge":
        return rng.uniform(-1.0, 1.0, shape) * 10.0 ** rng.uniform(0.0, 6.0, shape)
    if pattern == "all_one_way":
        angle = rng.uniform(0.0, 2.0 * np.pi)
        return np.tile([np.cos(angle), np.sin(angle)], (shape[0], shape[1] // 2))
    if pattern == "shaking":
        return np.where(np.arange(shape[1]) % 2, 1.0, -1.0)[None, :].repeat(shape[0], 0) * (1 if t % 2 else -1)
    return np.zeros(shape)


def bench_fuzz(steps: int = 20_000, seed: int = 0) -> dict:
    """Random valid configs and extreme actions in the native vector env until ``steps`` env
    steps (sub-env steps, autoresets included) have run. Each config runs 1-3 episodes' worth
    of vector steps under one action pattern; the swarm, observations, rewards and every
    reward term are checked after every step. An exception ends its config and is recorded
    (type, message, config); the run goes on with the next config."""
    from swarm_env.vector import SwarmHandVectorEnv

    rng = np.random.default_rng(seed)
    counts = {"env_steps": 0, "configs": 0, "resets": 0, "non_finite": 0, "outside_box": 0,
              "outside_observation_space": 0, "exceptions": 0}
    per_pattern = {p: 0 for p in FUZZ_ACTIONS}
    failures = []
    start = time.perf_counter()
    while counts["env_steps"] < steps:
        cfg, num_envs = _fuzz_config(rng)
        pattern = FUZZ_ACTIONS[rng.integers(len(FUZZ_ACTIONS))]
        vector_steps = int(min(rng.integers(1, 4) * cfg.max_episode_steps,
                               -(-(steps - counts["env_steps"]) // num_envs)))
        counts["configs"] += 1
        per_pattern[pattern] += 1
        try:
            venv = SwarmHandVectorEnv(num_envs, config=cfg)
            obs, _ = venv.reset(seed=int(rng.integers(2 ** 31)))
            counts["resets"] += num_envs
            for t in range(vector_steps):
                obs, rewards, terminated, truncated, infos = venv.step(
                    _fuzz_actions(pattern, t, venv.action_space.shape, rng))
                counts["env_steps"] += num_envs
                counts["resets"] += int(np.sum(terminated | truncated))
                terms = [np.asarray(v, dtype=np.float64) for k, v in infos.items()
                         if k.startswith("reward_") or k == "iou"]
                finite = (np.isfinite(obs).all() and np.isfinite(rewards).all()
                          and np.isfinite(venv._pos).all() and np.isfinite(venv._vel).all()
                          and all(np.isfinite(v).all() for v in terms))
                counts["non_finite"] += int(not finite)
                counts["outside_box"] += int(np.sum((venv._pos < 0.0) | (venv._pos > cfg.box_size)))
                counts["outside_observation_space"] += int(obs not in venv.observation_space)
            venv.close()
        except Exception as err:  # the fuzz records every failure and goes on
            counts["exceptions"] += 1
            if len(failures) < 20:
                failures.append({"error": f"{type(err).__name__}: {err}", "config": cfg.to_dict(),
                                 "num_envs": num_envs, "pattern": pattern,
                                 "where": traceback.format_exc(limit=-3)})
    return {**counts, "seed": seed, "seconds": time.perf_counter() - start,
            "env_steps_per_s": counts["env_steps"] / (time.perf_counter() - start),
            "configs_per_action_pattern": per_pattern, "failures": failures}


def _numba_reference(n, rng, min_seconds):
    """A random action batch for n envs, and the numba vector env's env-steps/s under it (the
    reference of the twin sections)."""
    from swarm_env.vector import SwarmHandVectorEnv

    numba_env = SwarmHandVectorEnv(n)
    numba_env.reset(seed=0)
    batch = rng.uniform(-1.0, 1.0, (n, numba_env.single_action_space.shape[0]))
    numba_env.step(batch)
    return batch, _env_steps_per_s(lambda: numba_env.step(batch), n, min_seconds)


def _twin_rates(env, actions, window, min_seconds, backward):
    """Env-steps/s of the differentiable env over windows of `window` steps: forward under
    no_grad, or forward then the backward of the windows' summed smooth reward to the actions
    (the graph cut after each window, as a short-horizon learner does)."""
    import torch

    sync = torch.cuda.synchronize if env.device.type == "cuda" else (lambda: None)

    def run():
        if backward:
            a = actions.clone().requires_grad_(True)
            total = sum(env.step(a)[1].sum() for _ in range(window))
            total.backward()
            env.detach()
        else:
            with torch.no_grad():
                for _ in range(window):
                    env.step(actions)
        sync()

    seconds, cpu = _time(run, min_seconds)
    return {"env_steps_per_s": env.num_envs * window / seconds,
            "cpu_seconds_per_env_step": cpu / (env.num_envs * window)}


def bench_twin(min_seconds=3.0, counts=(16, 64), window=4, device="cpu"):
    """Section "twin": the differentiable env (swarm_env.diff, default config, float64) on the
    CPU with each backend, "engine" (the numba engine and its adjoint kernels) and "twin" (the
    PyTorch twin): forward and forward+backward env-steps/s at each batch, over
    windows of `window` env steps (backward of the summed smooth reward to the actions), with
    the numba vector env's forward in the same run as the reference, both on one thread (on
    a shared 2-core machine torch's two OpenMP threads ran 10x slower than one under load).
    time_over_numba_forward is the twin's time per env step over the numba env's (the
    issue's target for forward+backward at batch 64: at most 4)."""
    import torch

    threads = (numba.get_num_threads(), torch.get_num_threads())
    numba.set_num_threads(1)
    torch.set_num_threads(1)
    try:
        return _bench_twin_cpu(min_seconds, counts, window, device)
    finally:
        numba.set_num_threads(threads[0])
        torch.set_num_threads(threads[1])


def _bench_twin_cpu(min_seconds, counts, window, device):
    import torch

    from swarm_env import diff

    rng = np.random.default_rng(0)
    result = {"threads": 1, "window": window, "device": device}
    for n in counts:
        batch, reference = _numba_reference(n, rng, min_seconds)
        actions = torch.tensor(batch, device=device)
        figures = {"numba_forward": reference}
        for backend in ("engine", "twin"):
            env = diff.make(n, device=device, backend=backend)
            env.reset(seed=0)
            for mode, backward in (("forward", False), ("forward_backward", True)):
                name = f"{backend}_{mode}"
                figures[name] = _twin_rates(env, actions, window, min_seconds, backward)
                figures[name]["time_over_numba_forward"] = (reference["env_steps_per_s"]
                                                            / figures[name]["env_steps_per_s"])
        result[f"{n}_envs"] = figures
    return result


def bench_twin_scale(cases=((144, 16), (576, 4), (2304, 1)), substeps=4):
    """Section "twin_scale": where the PyTorch twin's dense neighbour rows stop being sensible: per
    swarm, the ms of one neighbour-list build (one N x N distance pass) and of one forward substep
    (list build amortised over `substeps`), at N particles x B swarms with derived physics, no
    force, one thread."""
    import torch

    from swarm_env import task
    from swarm_env.physics.twin import Twin, neighbour_list

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    result = {"threads": 1, "substeps": substeps}
    try:
        for n, batch in cases:
            cfg = task.EnvConfig(n_particles=n)
            rng = np.random.default_rng(0)
            pos = torch.tensor(np.stack([task.start_positions(cfg, rng) for _ in range(batch)]))
            vel = torch.zeros_like(pos)
            field = torch.zeros(batch, 1, 1, 2, dtype=torch.float64)
            twin = Twin(cfg.physics)
            build, _ = _time(lambda: neighbour_list(pos[..., 0], pos[..., 1], twin.support + twin.skin), 1.0)
            with torch.no_grad():
                step, _ = _time(lambda: twin.step(pos, vel, field, substeps), 1.0)
            result[f"{n}_particles"] = {"swarms": batch, "list_build_ms_per_swarm": 1e3 * build / batch,
                                        "substep_ms_per_swarm": 1e3 * step / (batch * substeps)}
    finally:
        torch.set_num_threads(threads)
    return result


def bench_twin_gpu(counts=(1024, 2048, 4096), window=2, min_seconds=5.0):
    """Section "twin_gpu": the twin's forward env-steps/s on CUDA at large batches, against the
    numba vector env on all CPU cores at the same batch (same run). For a machine with a GPU:
    `python -m swarm_env.bench --json --only twin_gpu`; without one it returns {"cuda": false}."""
    import torch

    from swarm_env import diff

    if not torch.cuda.is_available():
        return {"cuda": False}
    rng = np.random.default_rng(0)
    result = {"cuda": True, "gpu": torch.cuda.get_device_name(0), "cpu_threads": numba.get_num_threads(),
              "window": window}
    for n in counts:
        batch, reference = _numba_reference(n, rng, min_seconds)
        env = diff.make(n, device="cuda", backend="twin")
        env.reset(seed=0)
        twin = _twin_rates(env, torch.tensor(batch, device="cuda"), window, min_seconds, backward=False)
        result[f"{n}_envs"] = {"numba_forward_cpu": reference, "twin_forward_cuda": twin,
                               "twin_over_numba": twin["env_steps_per_s"] / reference["env_steps_per_s"],
                               "max_memory_gib": torch.cuda.max_memory_allocated() / 2 ** 30}
    return result


def bench_distance_map(repeats=200):
    """Section "distance_map": task.distance_to_mask (scipy's exact transform, reproducible) per
    call in microseconds against cv2's precise transform (the reference it replaced, whose bits
    depended on the output's address: issue 19) on 8 drawn targets' masks, and both beside a
    whole task.draw_target (what an episode reset spends); per_env_step_us spreads the added
    cost over a default-length episode."""
    import cv2

    from swarm_env import task

    cfg = task.EnvConfig()
    masks = [task.draw_target(cfg, np.random.default_rng(seed)).mask for seed in range(8)]

    def per_call(fn):
        start = time.perf_counter()
        for _ in range(repeats):
            for mask in masks:
                fn(mask)
        return 1e6 * (time.perf_counter() - start) / (repeats * len(masks))

    scipy_us = per_call(lambda mask: task.distance_to_mask(mask, cfg))
    cv2_us = per_call(lambda mask: cv2.distanceTransform(np.ascontiguousarray(~mask, dtype=np.uint8),
                                                         cv2.DIST_L2, cv2.DIST_MASK_PRECISE))
    start = time.perf_counter()
    for seed in range(20):
        task.draw_target(cfg, np.random.default_rng(seed))
    draw_us = 1e6 * (time.perf_counter() - start) / 20
    return {"cells": list(masks[0].shape), "distance_to_mask_us": scipy_us, "cv2_precise_us": cv2_us,
            "ratio_to_cv2": scipy_us / cv2_us, "draw_target_us": draw_us,
            "per_env_step_us": (scipy_us - cv2_us) / cfg.max_episode_steps}


SECTIONS = {"sph": bench_sph}
SECTIONS["env"] = bench_env
SECTIONS["scale"] = bench_scale
SECTIONS["step_split"] = bench_step_split
SECTIONS["features"] = bench_features
SECTIONS["fuzz"] = bench_fuzz
SECTIONS["twin"] = bench_twin
SECTIONS["twin_gpu"] = bench_twin_gpu
SECTIONS["twin_scale"] = bench_twin_scale
SECTIONS["distance_map"] = bench_distance_map


def main(argv=None):
    parser = argparse.ArgumentParser(description="swarm_env speed benchmark")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--only", help="comma-separated section names: " + ",".join(SECTIONS))
    parser.add_argument("--steps", type=int, default=None, help="env steps of the fuzz section")
    parser.add_argument("--seed", type=int, default=None, help="seed of the fuzz section")
    args = parser.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    names = list(SECTIONS) if not args.only else [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = [s for s in names if s not in SECTIONS]
    if unknown:
        parser.error(f"unknown section(s) {unknown}; known: {sorted(SECTIONS)}")
    result = {"cpu_threads": numba.get_num_threads()}
    given = {"steps": args.steps, "seed": args.seed}
    for name in names:
        accepted = inspect.signature(SECTIONS[name]).parameters
        result[name] = SECTIONS[name](**{k: v for k, v in given.items() if v is not None and k in accepted})
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
