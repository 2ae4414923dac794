"""The gradient learner's study at equal wall time (issue 22): each arm trained for about
--minutes on this machine, scored by eval.py's held-out set, kept as
docs/study/<arm>_<minutes>min_seed<k>.json.

    python docs/study/screen.py --arms apg_base,apg_shac,ppo_default --minutes 5 --seeds 0
    python -m swarm_env.agents.evaluation.study docs/study/*.json        # the table (IQM, 95 % CI)

Equal wall time, reproducible runs: each arm's budget is fixed in env steps (APG) or decisions
(PPO) from its own measured speed, a short calibration run of the arm's config just before
(APG: the median of three batch episodes; PPO: two rollouts), so the run itself is an ordinary seeded train.py
run. An arm whose record exists is skipped: a study spread over several sessions keeps what it
measured, and what did not work stays in the table with its figure.
"""

from __future__ import annotations

import argparse
import math
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

from swarm_env import diff
from swarm_env.agents.evaluation.evaluate import EvalConfig, evaluate
from swarm_env.agents.evaluation.study import study
from swarm_env.agents.training import apg
from swarm_env.agents.training.config import APGConfig, TrainConfig
from swarm_env.agents.training.pipeline import main as train

HERE = Path(__file__).resolve().parent
APG_ARMS = {
    "apg_base": {},
    "apg_shac": {"critic": True},
    "apg_window8": {"window": 8},
    "apg_window32": {"window": 32},
    "apg_window64": {"window": 64},
    "apg_dist0": {"distance_weight": 0.0},
    "apg_dist3": {"distance_weight": 3.0},
    "apg_envs8": {"num_envs": 8},
    "apg_envs16": {"num_envs": 16},
    "apg_envs64": {"num_envs": 64},
    "apg_lrconst": {"lr_schedule": "constant"},
    "apg_repeat1": {"action_repeat": 1},
    "apg_repeat2": {"action_repeat": 2},
    "apg_targetmap": {"env": {"target_in_obs": True}},
}
"""APG arms: APGConfig fields changed from the defaults ("env": options added to the run's env)."""
PPO_ARMS = {"ppo_default": {}}


def run_name(arm: str, minutes: float, seed: int) -> str:
    return f"{arm}_{minutes:g}min_seed{seed}"


def apg_config(arm: str, name: str, seed: int, out: Path, env_steps: int) -> TrainConfig:
    changes = dict(APG_ARMS[arm])
    env = {**TrainConfig().env, **changes.pop("env", {})}
    options = replace(APGConfig(), env_steps=env_steps, checkpoint_every=0, **changes)
    options = replace(options, eval_every=max(env_steps // 4, 1))
    return TrainConfig(algo="apg", name=name, out=str(out), seed=seed, env=env, apg=options,
                       progress_bar=False)


def calibrate_apg(arm: str, seed: int, episodes: int = 3) -> float:
    """Seconds of one batch episode (forward, backward, critic) of the arm's config: the median of
    ``episodes`` timed after a warm-up one (the machine's load moves single timings by 2x)."""
    cfg = apg_config(arm, "calibrate", seed, Path("unused"), 1)
    torch.set_num_threads(cfg.torch_threads)
    learner = apg.Learner(cfg)
    env = diff.make(cfg.apg.num_envs, config=cfg.env_config, sharpness=cfg.apg.sharpness)
    seconds = {"forward": 0.0, "backward": 0.0, "critic": 0.0}
    apg.run_episode(learner, env, cfg, seconds, torch.Generator())  # warm-up (numba, allocator)
    times = []
    for _ in range(episodes):
        start = time.perf_counter()
        apg.run_episode(learner, env, cfg, seconds, torch.Generator())
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def calibrate_ppo(seed: int) -> float:
    """PPO's decisions per second at the defaults, from a two-rollout run."""
    base = TrainConfig(algo="ppo", seed=seed, progress_bar=False, checkpoint_every=0, eval_every=0, eval_episodes=1)
    decisions = 2 * base.num_envs * base.n_steps
    with tempfile.TemporaryDirectory() as tmp:
        metrics = train(replace(base, out=tmp, name="calibrate", total_timesteps=decisions))
    return metrics["ppo"]["sessions"][0]["steps_per_s"]


def run_arm(arm: str, seed: int, minutes: float, out: Path, record: Path) -> None:
    name = run_name(arm, minutes, seed)
    if (record / f"{name}.json").is_file():
        print(f"{name}: kept in {record}, skipped")
        return
    budget = 60.0 * minutes
    if arm in APG_ARMS:
        per_episode = apg_config(arm, name, seed, out, 1).apg.num_envs * TrainConfig().env_config.max_episode_steps
        episodes = max(1, math.floor(budget / calibrate_apg(arm, seed)))
        cfg = apg_config(arm, name, seed, out, episodes * per_episode)
    else:
        decisions = int(budget * calibrate_ppo(seed))
        cfg = TrainConfig(algo="ppo", name=name, out=str(out), seed=seed, total_timesteps=decisions,
                          checkpoint_every=0, eval_every=max(decisions // 4, 1), progress_bar=False)
    train(cfg)
    controller = "apg" if arm in APG_ARMS else "ppo"
    evaluate(EvalConfig(run=str(cfg.run_dir), controllers=(controller,), video=False))
    result = study([cfg.run_dir], record=str(record))
    print(f"{name}: {result['arms'][name.rsplit('_seed', 1)[0]]['mean']:.3f} held-out mean final IoU", flush=True)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arms", default=",".join(APG_ARMS) + ",ppo_default",
                        help=f"comma-separated, from {list(APG_ARMS) + list(PPO_ARMS)}")
    parser.add_argument("--seeds", default="0", help="comma-separated seeds")
    parser.add_argument("--minutes", type=float, default=5.0, help="wall-time budget of each run")
    parser.add_argument("--out", default="runs/study", help="folder of the run folders")
    parser.add_argument("--record", default=str(HERE), help="folder of the kept records")
    args = parser.parse_args(argv)
    arms = [a.strip() for a in args.arms.split(",")]
    unknown = [a for a in arms if a not in APG_ARMS and a not in PPO_ARMS]
    if unknown:
        parser.error(f"unknown arm(s) {unknown}; choose from {list(APG_ARMS) + list(PPO_ARMS)}")
    for seed in (int(s) for s in args.seeds.split(",")):
        for arm in arms:
            run_arm(arm, seed, args.minutes, Path(args.out), Path(args.record))


if __name__ == "__main__":
    main()
