"""Bench sections of the differentiable env: "twin", "twin_gpu" and "twin_scale".

Section "twin": the differentiable env (numba engine + adjoint, and the PyTorch twin), forward
  and forward+backward on the CPU at 16 and 64 envs against the numba vector env (bench_twin).
Section "twin_gpu": its forward on CUDA at 1,024-4,096 envs against the numba env on all cores
  (bench_twin_gpu; without a GPU it reports {"cuda": false}).
Section "twin_scale": the twin's dense neighbour rows and substep at 144, 576 and 2,304
  particles (bench_twin_scale).
"""

import numba
import numpy as np

from swarm_env.bench.timing import interleaved_seconds_per_call, seconds_per_call, threads


WARM_STEPS = 30
"""Env steps under the bench's action batch from the reset (seed 0) to the state every timed
window starts from, in the reference and in the differentiable env alike (_warmed): a swarm
pressed by the forces, as in an episode, not the resting block of the reset."""


def _numba_reference(n, rng, window):
    """A random action batch for n envs, and a window of the numba vector env under it (the
    reference of the twin sections): `window` steps from the state WARM_STEPS after its reset,
    as _twin_window steps the differentiable env, so both step the same states (the engine
    backend bit for bit)."""
    from swarm_env.vector import SwarmHandVectorEnv

    numba_env = SwarmHandVectorEnv(n)
    numba_env.reset(seed=0)
    batch = rng.uniform(-1.0, 1.0, (n, numba_env.single_action_space.shape[0]))
    for _ in range(WARM_STEPS):
        numba_env.step(batch)
    start = (numba_env._pos.copy(), numba_env._vel.copy())

    def run():
        numba_env._pos[:], numba_env._vel[:] = start
        numba_env._steps[:] = WARM_STEPS  # no autoreset within the timing
        for _ in range(window):
            numba_env.step(batch)

    return batch, run


def _warmed(env, actions):
    """The differentiable env reset (seed 0) and stepped WARM_STEPS under actions: the
    reference's starting state (_numba_reference)."""
    import torch

    env.reset(seed=0)
    with torch.no_grad():
        for _ in range(WARM_STEPS):
            env.step(actions)
    env.detach()
    return env


def _twin_window(env, actions, window, backward):
    """A window of `window` steps of the differentiable env: forward under no_grad, or forward
    then the backward of the window's summed smooth reward to the actions (the graph cut after
    it, as a short-horizon learner does). Every window starts from the state the env is in at
    the call (_warmed in the sections), so every mode and env steps the same states as the
    reference. Run on from window to window, a faster env would reach other states, whose
    pairs cost differently: the engine's forward + backward read 2.5-3.4x the reference so."""
    import torch

    sync = torch.cuda.synchronize if env.device.type == "cuda" else (lambda: None)
    start = (env.pos.detach().clone(), env.vel.detach().clone())

    def run():
        env.pos, env.vel = start[0].clone(), start[1].clone()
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

    return run


def _rates(reference, run, batch, min_seconds):
    """The reference's and run's env-steps/s and CPU seconds per env step (batch env steps a
    call), timed in turn (interleaved_seconds_per_call), and run's time over the reference's."""
    (ref_s, ref_cpu), (run_s, run_cpu) = interleaved_seconds_per_call([reference, run], min_seconds)
    figures = {"env_steps_per_s": batch / run_s, "cpu_seconds_per_env_step": run_cpu / batch,
               "time_over_numba_forward": run_s / ref_s}
    return {"env_steps_per_s": batch / ref_s, "cpu_seconds_per_env_step": ref_cpu / batch}, figures


def bench_twin(min_seconds=3.0, counts=(16, 64), window=4, device="cpu"):
    """Section "twin": the differentiable env (swarm_env.diff, default config, float64) on the
    CPU with each backend, "engine" (the numba engine and its adjoint kernels) and "twin" (the
    PyTorch twin): forward and forward+backward env-steps/s at each batch, over
    windows of `window` env steps (backward of the summed smooth reward to the actions), with
    the numba vector env's forward in the same run as the reference, both on one thread (on
    a shared 2-core machine torch's two OpenMP threads ran 10x slower than one under load).
    time_over_numba_forward is each figure's time per env step over the numba env's, the two
    timed in turn (_rates), both from the same state (_warmed); numba_forward is the mean of
    the reference's figures over those pairings (the issue's target for the twin's
    forward+backward at batch 64: at most 4); engine_learner_* is the engine
    as the gradient learner runs it, without the benchmark IoU in each step's info
    (diff.make(..., iou_in_info=False); issue 24's target for its forward+backward: at most 2)."""
    import torch

    from swarm_env import diff

    rng = np.random.default_rng(0)
    result = {"threads": 1, "window": window, "device": device}
    with threads(numba_threads=1, torch_threads=1):
        for n in counts:
            batch, reference = _numba_reference(n, rng, window)
            actions = torch.tensor(batch, device=device)
            figures, references = {}, []
            for label, backend, options in (("engine", "engine", {}),
                                            ("engine_learner", "engine", {"iou_in_info": False}),
                                            ("twin", "twin", {})):
                env = diff.make(n, device=device, backend=backend, **options)
                for mode, backward in (("forward", False), ("forward_backward", True)):
                    run = _twin_window(_warmed(env, actions), actions, window, backward)
                    ref, figures[f"{label}_{mode}"] = _rates(reference, run, n * window, min_seconds)
                    references.append(ref)
            mean = {key: float(np.mean([ref[key] for ref in references])) for key in references[0]}
            result[f"{n}_envs"] = {"numba_forward": mean, **figures}
    return result


def bench_twin_scale(cases=((144, 16), (576, 4), (2304, 1)), substeps=4, min_seconds=1.0):
    """Section "twin_scale": where the PyTorch twin's dense neighbour rows stop being sensible: per
    swarm, the ms of one neighbour-list build (one N x N distance pass) and of one forward substep
    (list build amortised over `substeps`), at N particles x B swarms with derived physics, no
    force, one thread."""
    import torch

    from swarm_env import task
    from swarm_env.physics.twin import Twin, neighbour_list

    result = {"threads": 1, "substeps": substeps}
    with threads(torch_threads=1):
        for n, batch in cases:
            cfg = task.EnvConfig(n_particles=n)
            rng = np.random.default_rng(0)
            pos = torch.tensor(np.stack([task.start_positions(cfg, rng) for _ in range(batch)]))
            vel = torch.zeros_like(pos)
            field = torch.zeros(batch, 1, 1, 2, dtype=torch.float64)
            twin = Twin(cfg.physics)
            build, _ = seconds_per_call(lambda: neighbour_list(pos[..., 0], pos[..., 1], twin.support + twin.skin),
                                        min_seconds)
            with torch.no_grad():
                step, _ = seconds_per_call(lambda: twin.step(pos, vel, field, substeps), min_seconds)
            result[f"{n}_particles"] = {"swarms": batch, "list_build_ms_per_swarm": 1e3 * build / batch,
                                        "substep_ms_per_swarm": 1e3 * step / (batch * substeps)}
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
        batch, reference = _numba_reference(n, rng, window)
        actions = torch.tensor(batch, device="cuda")
        env = _warmed(diff.make(n, device="cuda", backend="twin"), actions)
        numba_cpu, twin = _rates(reference, _twin_window(env, actions, window, False), n * window, min_seconds)
        result[f"{n}_envs"] = {"numba_forward_cpu": numba_cpu, "twin_forward_cuda": twin,
                               "twin_over_numba": twin["env_steps_per_s"] / numba_cpu["env_steps_per_s"],
                               "max_memory_gib": torch.cuda.max_memory_allocated() / 2 ** 30}
    return result
