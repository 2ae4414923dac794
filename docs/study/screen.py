"""The gradient learner's study at equal wall time (issue 22): each arm trained for about
--minutes on this machine, scored by eval.py's held-out set, kept as
docs/study/<arm>_<minutes>min_seed<k>.json.

    python docs/study/screen.py --arms apg_base,apg_shac,ppo_default --minutes 5 --seeds 0
    python -m swarm_env.agents.evaluation.study docs/study/*.json        # the table (IQM, 95 % CI)

Equal wall time on the idle machine, whatever the load when the study runs: each arm's budget is
fixed in env steps (APG) or decisions (PPO) before its run, so the run itself is an ordinary seeded
train.py run, the same bits on a busy machine as on an idle one. The budget is the arm's idle
speed times --minutes: PPO's and REFERENCE_ARM's idle speeds were measured once on the idle
machine (IDLE_PPO_DECISIONS_PER_S, IDLE_APG_REFERENCE_EPISODE_S); another APG arm's is the
reference's scaled by the two configs' cost ratio, timed back to back just before the run (batch episodes of each,
alternating, the medians), which the machine's load moves far less than either timing. So the
study can run beside other work (at low priority: nice -n 19), and its records say what each run
would have been on the idle machine. An arm whose record exists is skipped: a study spread over
several sessions keeps what it measured, and what did not work stays in the table with its figure.
Each run's controller is also scored on the five independent hand silhouettes (hands.py): how far
it generalises beyond the canonical preshapes, kept as docs/study/hands/<run>.json.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from dataclasses import replace
from pathlib import Path

import torch

from swarm_env.agents.evaluation.evaluate import EvalConfig, evaluate
from swarm_env.agents.evaluation.study import study
from swarm_env.agents.training import apg
from swarm_env.agents.training.config import APGConfig, TrainConfig
from swarm_env.agents.training.pipeline import main as train

from hands import hand_scores  # docs/study/hands.py, beside this script

HERE = Path(__file__).resolve().parent
STUDY_BASE = {"policy": "mlp", "action_modes": 6, "observe_velocity": False}
"""The APGConfig fields the screens started from where today's defaults differ: the transport
default, an MLP on 6 x 6 force modes (the conv policy, apg_conv, is the default since the
20-minute confirmation), no velocity map (observed by default since the long preset's run with
it). Every arm is a change from it, so a record keeps its meaning."""
STUDY_ENV = {"reward_shaping": 2.0}
"""The run's env the screens started from (today's default also observes the target map)."""
CONV = {"policy": "conv", "action_modes": 0, "env": {"target_in_obs": True}}
"""The conv policy's change from STUDY_BASE (today's default policy and its target map): every
conv arm is it plus its own change."""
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
    "apg_transport0": {"transport_weight": 0.0},
    "apg_transport3": {"transport_weight": 3.0},
    "apg_modes8": {"action_modes": 8},
    "apg_obs32": {"env": {"obs_grid": 32}},
    "apg_repeat2_envs16_map": {"action_repeat": 2, "num_envs": 16, "env": {"target_in_obs": True}},
    "apg_repeat2_modes8": {"action_repeat": 2, "action_modes": 8},
    "apg_window64_repeat2": {"window": 64, "action_repeat": 2},
    "apg_occgrad": {"occupancy_gradient": True},
    "apg_conv": CONV,
    "apg_conv_occgrad": {**CONV, "occupancy_gradient": True},
    "apg_conv_repeat2": {**CONV, "action_repeat": 2},
    "apg_conv_pose": {**CONV, "env": {"randomize_pose": True}},
    # from the conv default (the long preset levels off at 0.85): more capacity, a stronger
    # transport term (fewer stray particles?), a sharper soft IoU (nearer the benchmark's IoU)
    "apg_conv_ch64": {**CONV, "conv_channels": 64},
    "apg_conv_transport2": {**CONV, "transport_weight": 2.0},
    "apg_conv_sharp40": {**CONV, "sharpness": 40.0},
    # the swarm still flows at the episode's end (docs/study/settling.py): the velocity map observed
    "apg_conv_vel": {**CONV, "observe_velocity": True},
}
"""APG arms: APGConfig fields changed from STUDY_BASE ("env": options added to STUDY_ENV).
apg_transport0 is the default before the transport term (docs/study/before_transport/ holds the
first 5-minute screen, all of whose arms were changes from it). apg_repeat2_envs16_map joins the
three changes that each gained most there. apg_conv_pose trains on random poses, and its held-out
set is its env's, random poses too: compare it on the hands (docs/study/hands/), not the table."""
REFERENCE_ARM = "apg_transport0"
"""The arm whose idle speed was measured (IDLE_APG_REFERENCE_EPISODE_S); another APG arm's idle
speed is its cost relative to this one times that."""
PPO_ARMS = {"ppo_default": {}}
IDLE_APG_REFERENCE_EPISODE_S = (303.446 + 211.435) / 140
"""Seconds of one batch episode of REFERENCE_ARM (32 swarms x 200 env steps, forward and
backward) on the idle machine: python train.py --name default3_seed0's APG stage (the default
then), metrics.json "apg" sessions[0] seconds, forward 303.4 s + backward 211.4 s over its 140
batch episodes (3.68 s)."""
IDLE_PPO_DECISIONS_PER_S = 301_056 / (387.807 - 33.495)
"""PPO's decisions per second at the defaults on the idle machine, its evaluations left out (the
study's runs evaluate 4 times, the default job 24): the same run's "ppo" session, 301,056
decisions in 387.8 s of which 33.5 s evaluation (850 decisions/s)."""


def run_name(arm: str, minutes: float, seed: int) -> str:
    return f"{arm}_{minutes:g}min_seed{seed}"


def apg_config(arm: str, name: str, seed: int, out: Path, env_steps: int) -> TrainConfig:
    changes = {**STUDY_BASE, **APG_ARMS[arm]}
    env = {**STUDY_ENV, **changes.pop("env", {})}
    options = replace(APGConfig(), env_steps=env_steps, checkpoint_every=0, **changes)
    options = replace(options, eval_every=max(env_steps // 4, 1))
    return TrainConfig(algo="apg", name=name, out=str(out), seed=seed, env=env, apg=options,
                       progress_bar=False)


def idle_apg_episode_seconds(arm: str, seed: int, episodes: int = 3) -> float:
    """Seconds one batch episode (forward, backward, critic) of the arm's config would take on the
    idle machine: IDLE_APG_REFERENCE_EPISODE_S times the arm's cost relative to REFERENCE_ARM, from
    ``episodes`` batch episodes of each timed alternately after a warm-up one of each (medians)."""
    if arm == REFERENCE_ARM:
        return IDLE_APG_REFERENCE_EPISODE_S
    runners = []
    for name in (REFERENCE_ARM, arm):
        cfg = apg_config(name, "calibrate", seed, Path("unused"), 1)
        torch.set_num_threads(cfg.torch_threads)
        learner = apg.Learner(cfg)
        env = apg.make_env(cfg)
        runners.append((learner, env, cfg))
    seconds = {"forward": 0.0, "backward": 0.0, "critic": 0.0}
    times = ([], [])
    for k in range(episodes + 1):
        for (learner, env, cfg), timed in zip(runners, times):
            start = time.perf_counter()
            apg.run_episode(learner, env, cfg, seconds, torch.Generator())
            if k:  # the first of each is the warm-up (numba, allocator)
                timed.append(time.perf_counter() - start)
    ratio = statistics.median(times[1]) / statistics.median(times[0])
    print(f"{arm}: {ratio:.3f} x {REFERENCE_ARM}'s batch episode", flush=True)
    return IDLE_APG_REFERENCE_EPISODE_S * ratio


def run_arm(arm: str, seed: int, minutes: float, out: Path, record: Path) -> None:
    name = run_name(arm, minutes, seed)
    if (record / f"{name}.json").is_file():
        print(f"{name}: kept in {record}, skipped")
        return
    budget = 60.0 * minutes
    if arm in APG_ARMS:
        probe = apg_config(arm, name, seed, out, 1)
        per_episode = probe.apg.num_envs * probe.env_config.max_episode_steps
        episodes = max(1, math.floor(budget / idle_apg_episode_seconds(arm, seed)))
        cfg = apg_config(arm, name, seed, out, episodes * per_episode)
    else:
        decisions = int(budget * IDLE_PPO_DECISIONS_PER_S)
        cfg = TrainConfig(algo="ppo", name=name, out=str(out), seed=seed, total_timesteps=decisions, env=STUDY_ENV,
                          checkpoint_every=0, eval_every=max(decisions // 4, 1), progress_bar=False)
    train(cfg)
    controller = "apg" if arm in APG_ARMS else "ppo"
    evaluate(EvalConfig(run=str(cfg.run_dir), controllers=(controller,), video=False))
    result = study([cfg.run_dir], record=str(record))
    print(f"{name}: {result['arms'][name.rsplit('_seed', 1)[0]]['mean']:.3f} held-out mean final IoU", flush=True)
    hands = hand_scores(str(cfg.run_dir), [controller])[controller]
    (record / "hands").mkdir(parents=True, exist_ok=True)
    (record / "hands" / f"{name}.json").write_text(json.dumps({"run": name, controller: hands}, indent=1) + "\n")
    print(f"{name}: {hands['mean']:.3f} mean final IoU on the five hand silhouettes (hands.py)", flush=True)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arms", default=",".join(APG_ARMS) + ",ppo_default",
                        help=f"comma-separated, from {list(APG_ARMS) + list(PPO_ARMS)}")
    parser.add_argument("--seeds", default="0", help="comma-separated seeds")
    parser.add_argument("--minutes", type=float, default=5.0,
                        help="budget of each run: its wall time on the idle machine")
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
