"""The training pipeline behind ``train.py``: ``main(cfg)`` trains the paper's MLP, the gradient
learner (APG through the simulator's adjoint, swarm_env.agents.training.apg), PPO from reward alone, or
the DAgger imitation of the oracle into a run folder (layout in
swarm_env.agents.training.cli's docstring), with checkpoints, resume, TensorBoard and held-out evaluation against env steps
and wall time (metrics.json's ``eval_history``, drawn by ``python -m swarm_env.agents.training.curves``). PPO runs
on stable-baselines3 here, or, with ``cfg.backend == "rllib"``, on Ray RLlib (swarm_env.agents.training.rllib,
imported only then).

An existing run folder is never overwritten: a fresh run into one raises FileExistsError.
Ctrl-C during APG saves its state at the last whole batch episode and stops the job (PPO does
not start); ``resume`` goes on from there, bit-identically. Ctrl-C during PPO saves a checkpoint (model + VecNormalize) and returns; ``resume`` continues
from the latest checkpoint with the step count going on (Ctrl-C before PPO's first step, in
the MLP or DAgger stage, leaves no checkpoint: start a new run). Same seed, config and machine
(CPU): the same run gives the same bits (torch on CPU, one thread, seeded by SB3). Checkpoints
taken at a rollout boundary (the periodic ones and the one at the end of a budget) also keep
the resume state (swarm_env.agents.training.ppo.resume_state): resumed from one, a run goes on bit-identically to
an uninterrupted run. A Ctrl-C checkpoint lands mid-rollout or mid-update and has none: resumed
from it, a run drops the unfinished rollout and starts fresh episodes (seed + steps done).
"""

from __future__ import annotations

import json
import time
from dataclasses import fields, replace
from pathlib import Path

import numba
import numpy as np
import torch

from swarm_env.agents.controllers.policy import load_ppo_model, load_vecnormalize
from swarm_env.agents.training.apg import train_apg
from swarm_env.agents.training.callbacks import IoUEvalCallback, IoULogCallback, RolloutCheckpoints, final_evaluation
from swarm_env.agents.training.config import EVAL_SEED_OFFSET, TrainConfig, read_run_config
from swarm_env.agents.training.dagger import dagger_imitation
from swarm_env.agents.training.ppo import (latest_checkpoint, load_resume_state, make_ppo, make_vec_env, resume_state,
                                 resume_state_path, save_checkpoint, save_policy)
from swarm_env.agents.training.throughput import ThroughputCallback, find_env_timer


def train_mlp(cfg: TrainConfig, run_dir: Path) -> dict:
    """Train the paper's MLP (seeded by cfg.seed, its noisy copies' amplitude cfg.mlp_input_noise) into
    mlp.pt and its test table into mlp_table.json."""
    from swarm_env.agents.controllers.mlp import MLPConfig
    from swarm_env.agents.training.paper_mlp import paper_table, train_paper_mlp

    start = time.perf_counter()
    copies = MLPConfig.noise_copies if cfg.mlp_input_noise else 0  # the saved config then says "none"
    model = train_paper_mlp(config=MLPConfig(seed=cfg.seed, input_noise=cfg.mlp_input_noise, noise_copies=copies))
    model.save(run_dir / "mlp.pt")
    table = paper_table(model)
    (run_dir / "mlp_table.json").write_text(json.dumps(table, indent=2))
    wall = time.perf_counter() - start
    print(f"MLP: trained in {wall:.1f} s; paper test outputs {np.round(table['output'], 4).tolist()} "
          f"(paper {list(table['paper_y'])})")
    return {"wall_s": wall, "output": table["output"], "max_abs_error": table["max_abs_error"],
            "all_within_0.25": table["all_within_0.25"]}


def train_dagger(cfg: TrainConfig, run_dir: Path) -> dict:
    """DAgger imitation of the oracle (cfg.dagger_*) into run_dir/dagger/; returns its metrics
    entry (rounds, wall time, the held-out final evaluation)."""
    cfg = cfg.policy_config("dagger")
    venv = make_vec_env(cfg)
    eval_env = make_vec_env(cfg, num_envs=cfg.eval_episodes, seed=cfg.seed + EVAL_SEED_OFFSET, training=False)
    model = make_ppo(cfg, venv)
    start = time.perf_counter()
    result = dagger_imitation(model, venv, cfg)
    result["wall_s"] = time.perf_counter() - start
    save_policy(model, venv, run_dir, "dagger")
    result["final_eval"] = final_evaluation(model, venv, eval_env, cfg)
    venv.close()
    eval_env.close()
    print(f"DAgger: {cfg.dagger_rounds} rounds in {result['wall_s']:.0f} s; final eval mean IoU "
          f"{result['final_eval']['mean_final_iou']:.3f} over {cfg.eval_episodes} episodes")
    return result


def train_ppo(cfg: TrainConfig, run_dir: Path, previous: dict | None) -> dict:
    """Train (or, with cfg.resume, continue) PPO from reward alone; returns its metrics entry.

    A fresh run evaluates the initial policy first (eval_history's entry at 0 steps)."""
    checkpoint_dir = run_dir / "checkpoints"
    start_steps = 0
    result = dict(previous or {})
    sessions = list(result.get("sessions", []))
    history = list(result.get("eval_history", []))
    eval_env = make_vec_env(cfg, num_envs=cfg.eval_episodes, seed=cfg.seed + EVAL_SEED_OFFSET,
                            training=False)
    start = time.perf_counter()
    if cfg.resume:
        latest = latest_checkpoint(checkpoint_dir)
        if latest is None:
            raise FileNotFoundError(f"--resume: no checkpoint (ppo_<steps>_steps.zip with its "
                                    f"vecnormalize .pkl) in {checkpoint_dir}")
        start_steps, model_path, stats_path = latest
        restore = load_resume_state(resume_state_path(checkpoint_dir, start_steps))
        # Without a resume state: fresh episodes, not a replay of the first run's draws.
        venv = make_vec_env(cfg, seed=cfg.seed + start_steps, stats=load_vecnormalize(stats_path))
        model = load_ppo_model(model_path, env=venv)
        model.tensorboard_log = str(run_dir / "tb")
        print(f"resuming from {model_path} at {model.num_timesteps} steps")
    else:
        restore = None
        venv = make_vec_env(cfg)
        model = make_ppo(cfg, venv, tensorboard_log=str(run_dir / "tb"))
        history.append({"timesteps": 0, "wall_s": 0.0, **final_evaluation(model, venv, eval_env, cfg)})
    throughput = ThroughputCallback(find_env_timer(venv))
    callbacks = [RolloutCheckpoints(venv, checkpoint_dir, cfg.checkpoint_every, restore), throughput,
                 IoULogCallback()]
    wall_before = sum(s["wall_s"] for s in sessions)
    evaluator = IoUEvalCallback(eval_env, cfg.seed + EVAL_SEED_OFFSET, start, wall_before, cfg.action_repeat,
                                n_eval_episodes=cfg.eval_episodes,
                                eval_freq=max(cfg.eval_every // cfg.num_envs, 1) if cfg.eval_every else 0,
                                log_path=str(run_dir / "eval"), deterministic=True, verbose=0)
    evaluator.n_calls = start_steps // cfg.num_envs  # evaluations at the uninterrupted run's steps
    callbacks.append(evaluator)
    remaining = cfg.total_timesteps - model.num_timesteps
    interrupted = False
    if remaining > 0:
        try:
            model.learn(remaining, callback=callbacks, tb_log_name="ppo",
                        reset_num_timesteps=not cfg.resume, progress_bar=cfg.progress_bar)
        except KeyboardInterrupt:
            interrupted = True
    wall = time.perf_counter() - start
    # A finished learn() stops at a rollout boundary, before the next rollout draws anything.
    path = save_checkpoint(model, venv, checkpoint_dir,
                           None if interrupted else resume_state(model, venv, noise_drawn=False))
    done = model.num_timesteps - start_steps
    session = {"from_timesteps": start_steps, "to_timesteps": int(model.num_timesteps),
               "wall_s": wall, "steps_per_s": done / wall if wall > 0 else None,
               "interrupted": interrupted}
    if remaining > 0 and throughput.wall_s > 0:
        session["throughput"] = throughput.summary(evaluation_s=evaluator.seconds)
        print(throughput_line(session["throughput"]))
    result.update(sessions=sessions + [session], timesteps=int(model.num_timesteps),
                  eval_history=history + evaluator.history, interrupted=interrupted)
    if interrupted:
        print(f"\ninterrupted at {model.num_timesteps} steps: checkpoint saved to {path}; "
              f"continue with --resume")
        venv.close()
        eval_env.close()
        return result
    save_policy(model, venv, run_dir, "ppo")
    result["final_eval"] = final_evaluation(model, venv, eval_env, cfg)
    venv.close()
    eval_env.close()
    print(f"PPO: {model.num_timesteps} steps, {done / wall:.0f} steps/s this session (evaluations "
          f"included); final eval mean IoU {result['final_eval']['mean_final_iou']:.3f} over "
          f"{cfg.eval_episodes} episodes")
    return result


def throughput_line(figures: dict) -> str:
    """One printed line of ThroughputCallback.summary: both speeds and each part's share."""
    share = ", ".join(f"{name} {100 * value:.0f} %" for name, value in figures["share"].items())
    return (f"throughput: PPO as a whole {figures['ppo_env_steps_per_s']:.0f} env-steps/s, the env alone "
            f"{figures['env_alone_env_steps_per_s']:.0f} env-steps/s ({figures['threading_layer']} threads); "
            f"wall time: {share}")


def _prepare_run(cfg: TrainConfig) -> tuple[TrainConfig, dict]:
    """The config to run with (on resume: the saved one with cfg's budget) and earlier metrics."""
    run_dir = cfg.run_dir
    if not cfg.resume:
        if run_dir.exists():
            raise FileExistsError(f"run folder {run_dir} already exists; pass --resume to continue it "
                                  f"or --name to start another run")
        run_dir.mkdir(parents=True)
        return cfg, {}
    if not run_dir.is_dir():
        raise FileNotFoundError(f"--resume: no run folder at {run_dir}")
    saved = read_run_config(run_dir)
    keep = {"total_timesteps", "resume", "out", "name", "progress_bar", "ray_address"}
    apg = replace(saved.apg, env_steps=cfg.apg.env_steps)  # the APG budget is taken from cfg too
    ignored = [f.name for f in fields(TrainConfig)
               if f.name not in keep and f.name != "apg" and getattr(saved, f.name) != getattr(cfg, f.name)]
    ignored += [f"apg.{f.name}" for f in fields(apg) if getattr(apg, f.name) != getattr(cfg.apg, f.name)]
    if ignored:
        print(f"resume uses the run's saved config; ignoring given {ignored}")
    metrics_path = run_dir / "metrics.json"
    previous = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
    return replace(saved, total_timesteps=cfg.total_timesteps, apg=apg, resume=True, out=cfg.out,
                   name=cfg.run_name, progress_bar=cfg.progress_bar, ray_address=cfg.ray_address), previous


def _rllib_trainer(cfg: TrainConfig):
    """swarm_env.agents.training.rllib.train_rllib_ppo once cfg.ray_address answers; ValueError naming the extra
    when ray is not installed, or the address when nobody listens there."""
    try:
        from swarm_env.agents.training.rllib import check_ray_address, train_rllib_ppo
    except ModuleNotFoundError as err:
        raise ValueError(f"backend 'rllib' needs Ray RLlib ({err}): pip install -e \".[ray]\"") from None
    check_ray_address(cfg.ray_address)
    return train_rllib_ppo


def main(cfg: TrainConfig) -> dict:
    """Run the training job described by cfg; returns (and writes) the run's metrics."""
    if cfg.backend == "rllib" and cfg.algo != "mlp":
        _rllib_trainer(cfg)  # fail before a run folder is made
    cfg, metrics = _prepare_run(cfg)
    run_dir = cfg.run_dir
    # numba's threads first: under its OpenMP layer (NUMBA_THREADING_LAYER=omp, README) their
    # launch resets the OpenMP thread count that torch shares, which would undo torch's setting
    numba.get_num_threads()
    torch.set_num_threads(cfg.torch_threads)
    config = {"train": cfg.to_dict(), "env": cfg.env_config.to_dict()}
    print(json.dumps(config, indent=2, default=str))
    (run_dir / "config.json").write_text(json.dumps(config, indent=2))
    start = time.perf_counter()
    metrics["run_dir"] = str(run_dir)
    metrics_path = run_dir / "metrics.json"
    if cfg.algo in ("mlp", "all") and "mlp" not in metrics:
        metrics["mlp"] = train_mlp(cfg, run_dir)
    if cfg.algo in ("apg", "all"):
        metrics["apg"] = train_apg(cfg, run_dir, metrics.get("apg"))
        metrics_path.write_text(json.dumps(metrics, indent=2))  # kept should PPO's stage be killed
    if cfg.algo in ("ppo", "all") and not metrics.get("apg", {}).get("interrupted"):
        trainer = _rllib_trainer(cfg) if cfg.backend == "rllib" else train_ppo
        ppo_cfg = cfg
        began = "ppo" in metrics or (cfg.backend == "sb3" and latest_checkpoint(run_dir / "checkpoints") is not None)
        if cfg.algo == "all" and cfg.resume and not began:
            ppo_cfg = replace(cfg, resume=False)  # the job stopped before PPO began: PPO starts now
        metrics["ppo"] = trainer(ppo_cfg, run_dir, metrics.get("ppo"))
    if cfg.algo == "dagger":
        metrics["dagger"] = train_dagger(cfg, run_dir)
    metrics["wall_s"] = metrics.get("wall_s", 0.0) + time.perf_counter() - start
    metrics_path.write_text(json.dumps(metrics, indent=2))
    return metrics
