"""Bench sections of the SPH engine: "sph", "scale" and "step_split".

Section "sph" (bench_sph):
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

Section "scale": the native vector env at 144, 576 and 2,304 particles (64, 16 and 4 envs)
  with derived substeps, ns per particle-step (bench_scale).

Section "step_split": where a default single-env step's CPU time goes (bench_step_split).
"""

import math

import numba
import numpy as np
from numba import njit, prange

from swarm_env.bench.timing import seconds_per_call, threads
from swarm_env.physics import PhysicsConfig, lattice_block, solver, sph, step_swarms
from swarm_env.physics.validate import dam_break_start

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


def _from_start(pos, vel, step):
    """A call that puts (pos, vel) back into its own copies and returns step(pos_copy, vel_copy):
    every timed call runs from the same state."""
    state = (pos.copy(), vel.copy())

    def run():
        state[0][:] = pos
        state[1][:] = vel
        return step(*state)

    return run


def _case(pos, vel, field, cfg, n_substeps, min_seconds):
    args = solver.kernel_args(cfg, n_substeps)
    run_fast = _from_start(pos, vel, lambda p, v: step_swarms(p, v, field, cfg, n_substeps))
    pairs = run_fast()
    fast, fast_cpu = seconds_per_call(run_fast, min_seconds)
    if pos.shape[0] == 1:
        run_ref = _from_start(pos, vel, lambda p, v: reference_step(p[0], v[0], field[0], *args))
    else:
        run_ref = _from_start(pos, vel, lambda p, v: reference_step_parallel(p, v, field, *args))
    ref, ref_cpu = seconds_per_call(run_ref, min_seconds)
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
    all_cores = numba.get_num_threads()
    # (a) the validation's dam break, after its first collapse (T ~ 0.7) so the pairs are mixed
    cfg_a, pos, vel, gravity, _ = dam_break_start(0.03)
    step_swarms(pos, vel, gravity, cfg_a, 1000)
    with threads(numba_threads=1):
        case_a = _case(pos, vel, gravity, cfg_a, 50, min_seconds)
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
    case_b["threads"] = all_cores
    return {"dam_break_1_thread": case_a, "batch_64x400_all_cores": case_b,
            "threading_layer": numba.threading_layer()}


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
        seconds, cpu = seconds_per_call(lambda: env.step(actions), min_seconds)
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
    workspace = sph.new_workspace(n)
    # as in the env: the Verlet list kept in the workspace, rebuilt only when particles
    # have moved far enough
    kernel = _from_start(pos0, vel0, lambda p, v: sph.step_swarm_in(p, v, field, *args, workspace))

    summary = task.Summary(cfg, 1)
    mask = env.target.mask[None]
    action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
    state = (env._pos.copy(), env._vel.copy())

    def env_step():
        env._pos[:] = state[0]
        env._vel[:] = state[1]
        env.step(action)

    cpu = {name: seconds_per_call(fn, min_seconds)[1] for name, fn in {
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
