"""Train the paper's MLP, the gradient learner (APG), PPO, or DAgger imitation of the oracle on SwarmHand-v0.

``--algo all`` (the default) trains the paper's MLP, then APG (the default learned controller:
a policy trained from the reward through the simulator's exact gradients, agents/training/apg.py),
then PPO from the reward alone, model-free (the baseline); neither sees the oracle or
demonstrations (TrainConfig's defaults are the tuned hyperparameters, agents/training/config.py).
``--algo dagger`` trains the imitation baseline: a policy fitted by DAgger to the privileged
oracle's actions, reported as ``dagger`` (trained from the oracle), never as ``ppo``. The
pipeline is swarm_env.agents.training.pipeline.main; this module parses the flags into a TrainConfig
and calls it. It is the ``swarm-train`` command of an install (``run``) and, in a checkout,
``python train.py`` (the same flags).

    python train.py                      # the default job: MLP, APG, then PPO with the default budgets
    python train.py --preset long        # the long budgets, a 64-channel APG, into runs/all_long_seed0
    python train.py --algo apg --apg-env-steps 400000 --name grad1   # the gradient learner alone
    python train.py --algo apg --apg-policy mlp --env target_in_obs=false   # APG's MLP on the features
    python train.py --algo apg --no-apg-velocity   # APG without the velocity map (the default before)
    python train.py --algo apg --apg-conv-channels 64   # a wider conv policy (the long preset's)
    python train.py --algo mlp --mlp-input-noise 0   # the paper's MLP fitted on its 13 preshapes alone
    python train.py --algo dagger        # the DAgger baseline into runs/dagger_seed0
    python train.py --algo ppo --timesteps 200000 --num-envs 16 --seed 1 --name try1
    python train.py --name try1 --resume --timesteps 400000   # continue try1 up to 400k steps
    python eval.py --run runs/all_seed0 runs/dagger_seed0      # both in one report
    python train.py --algo ppo --backend rllib --num-env-runners 2 --envs-per-runner 8   # Ray RLlib
    python train.py --algo ppo --backend rllib --ray-address HEAD_IP:6379 --num-env-runners 8

``--backend rllib`` (``pip install -e ".[ray]"``) trains PPO from reward only (env, reward,
observation, network, hyperparameters as sb3's, but on the raw region entries: no force modes)
on Ray RLlib env runners, on a local cluster started in this process or the cluster at
``--ray-address``: see agents/training/rllib.py. Its run folder has ``rllib/`` (the final RLlib
Algorithm checkpoint) instead of ``ppo/``, checkpoints/ holds ``rllib_<steps>_steps/`` folders,
and tb/ has ``rllib_1``.

Run folder ``<out>/<name>/`` (default ``runs/<algo>_seed<seed>``):
    config.json         {"train": TrainConfig fields, "env": EnvConfig fields}
    mlp.pt, mlp_table.json   the paper's MLP and its test table (algo mlp / all)
    apg/policy.pt       the APG policy (algo apg / all; swarm_env.agents.controllers.apg)
    ppo/model.zip, ppo/vecnormalize.pkl   the final PPO policy and its observation statistics
    dagger/model.zip, dagger/vecnormalize.pkl   the DAgger policy (algo dagger)
    checkpoints/        apg_<env steps>_steps.pt (APG: policy, optimiser, critic, episodes done, eval history),
                        ppo_<steps>_steps.zip + ppo_vecnormalize_<steps>_steps.pkl (+ ppo_resume_<steps>_steps.pkl
                        at a rollout boundary: what --resume needs to go on bit-identically)
    eval/evaluations.npz   EvalCallback's returns per evaluation
    tb/                 TensorBoard logs: apg_1 (train/loss, train/final_iou, eval/mean_final_iou, ...), ppo_1
                        (eval/mean_final_iou, rollout/ep_final_iou_mean, ...)
    metrics.json        per learner: steps done, wall time, speed, where the time went, final eval IoU
                        (overall and per class), eval_history (held-out IoU against env steps and wall time)

An existing run folder is never overwritten: a fresh run into one raises FileExistsError.
Ctrl-C during APG saves its state at the last whole batch episode and stops the job; Ctrl-C
during PPO saves a checkpoint (model + VecNormalize) and returns; ``--resume`` continues
from the latest checkpoint with the step count going on (Ctrl-C before PPO's first step, in
the MLP or DAgger stage, leaves no checkpoint: start a new run). Same seed, config and machine:
the same bits (README, "Reproducibility"), resumed from a periodic or end-of-budget checkpoint
too; resumed from a Ctrl-C checkpoint, not (it drops the unfinished rollout, fresh episodes).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from swarm_env.agents.training.config import ALGOS, BACKENDS, POLICY_KINDS, PRESETS, TrainConfig
from swarm_env.agents.training.pipeline import main

__all__ = ["main", "parse_args", "run"]


def parse_args(argv: list[str] | None = None) -> TrainConfig:
    defaults = TrainConfig()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=ALGOS, default=defaults.algo,
                        help="mlp, apg (from reward, through the simulator's gradients), ppo (from reward "
                             "alone, model-free), dagger (imitation of the oracle), all (mlp, apg, then ppo)")
    parser.add_argument("--preset", choices=tuple(PRESETS), default="default",
                        help="the budgets of APG and PPO and APG's width (default: the 11-18 minute job; long: "
                             "the budgets and width that made the shipped policies, about 80 minutes here); "
                             "--apg-env-steps, --timesteps, --apg-conv-channels and --apg-train-preshapes override")
    parser.add_argument("--timesteps", type=int, default=None,
                        help=f"PPO budget in policy decisions, each held for --action-repeat env steps "
                             f"(default: the preset's, {defaults.total_timesteps} in the default one; with --resume: the new total)")
    parser.add_argument("--apg-env-steps", type=int, default=None,
                        help=f"APG budget in env steps over all its envs (default: the preset's, {defaults.apg.env_steps} "
                             "in the default one; with --resume: the new total)")
    parser.add_argument("--action-repeat", type=int, default=None,
                        help="env steps each PPO decision is held for (default 4 on sb3, 1 on rllib and "
                             "for dagger); with --algo apg, each APG decision (default 4)")
    parser.add_argument("--num-envs", type=int, default=None,
                        help=f"PPO's parallel training envs, all runners together (default {defaults.num_envs}, "
                             f"or runners x --envs-per-runner); with --algo apg, APG's swarms per batch "
                             f"(default {defaults.apg.num_envs})")
    parser.add_argument("--apg-policy", choices=POLICY_KINDS, default=defaults.apg.policy,
                        help="APG's network: conv (the default) on the occupancy and target maps (the "
                             "env must observe the target: target_in_obs, on by default, or randomize_pose), "
                             "or mlp on the flat observation")
    parser.add_argument("--apg-conv-channels", type=int, default=None,
                        help=f"channels of APG's conv policy (default: the preset's, {defaults.apg.conv_channels} "
                             "in the default one)")
    parser.add_argument("--apg-train-preshapes", default=None, metavar="KIND,KIND,...",
                        help="the kinds APG's training resets draw from, uniformly (a kind named twice is "
                             "drawn twice as often), or 'env' for the env's preshapes (default: the preset's; "
                             "the env's in the default one)")
    parser.add_argument("--apg-velocity", action=argparse.BooleanOptionalAction, default=defaults.apg.observe_velocity,
                        help="APG observes the velocity map (APGConfig.observe_velocity; on by default, "
                             "--no-apg-velocity for the observation before)")
    parser.add_argument("--mlp-input-noise", type=float, default=None, metavar="A",
                        help="amplitude of the noisy copies of the paper MLP's 13 training preshapes' features "
                             f"(default {defaults.mlp_input_noise}; 0: the fit on the 13 points alone, as the paper)")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="a SwarmHand-v0 option (an EnvConfig field) for every learner of the run, its "
                             "value as JSON (true, 0.5, [8, 8], \"photo\"; a bare word is a string); repeat "
                             "for several")
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--out", default=defaults.out, help="folder of the run folders")
    parser.add_argument("--name", default=None, help="run folder name (default <algo>_seed<seed>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run folder's PPO from its latest checkpoint")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    ray = parser.add_argument_group("Ray RLlib backend (pip install -e \".[ray]\")")
    ray.add_argument("--backend", choices=BACKENDS, default=defaults.backend,
                     help="PPO on stable-baselines3 in this process, or on Ray RLlib env runners "
                          "(from reward only: no DAgger warm start)")
    ray.add_argument("--ray-address", default=None,
                     help="Ray cluster to join: auto, HOST:PORT of `ray start --head`, or ray://HOST:PORT "
                          "(default: start a local cluster in this process)")
    ray.add_argument("--num-env-runners", type=int, default=defaults.num_env_runners,
                     help="env runner actors (0: sample in the driver)")
    ray.add_argument("--envs-per-runner", type=int, default=None,
                     help="envs in each runner's vector env (default: --num-envs split over the "
                          "runners; given alone, --num-envs becomes runners x this)")
    args = parser.parse_args(argv)
    num_envs = args.num_envs
    if num_envs is None:
        num_envs = (defaults.num_envs if args.envs_per_runner is None
                    else max(args.num_env_runners, 1) * args.envs_per_runner)
    if args.algo == "apg" and args.timesteps is not None:
        parser.error("--timesteps is PPO's budget; give the APG budget with --apg-env-steps")
    if args.algo in ("ppo", "dagger", "mlp"):
        for flag, value, what in (("--apg-env-steps", args.apg_env_steps, "the APG budget"),
                                  ("--apg-conv-channels", args.apg_conv_channels, "an APG option"),
                                  ("--apg-train-preshapes", args.apg_train_preshapes, "an APG option")):
            if value is not None:
                parser.error(f"{flag} is {what}; --algo {args.algo} trains no APG")
    if args.mlp_input_noise is not None and args.algo not in ("mlp", "all"):
        parser.error(f"--mlp-input-noise is the paper MLP's; --algo {args.algo} trains no MLP")
    if args.apg_conv_channels is not None and args.apg_policy != "conv":
        parser.error(f"--apg-conv-channels is the width of APG's conv policy; --apg-policy {args.apg_policy} "
                     "has no conv layers")
    preset = PRESETS[args.preset]
    env = dict(defaults.env)
    for item in args.env:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            parser.error(f"--env takes KEY=VALUE (an EnvConfig field and its value), got {item!r}")
        try:
            env[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            env[key.strip()] = value
    name = args.name
    if name is None and args.preset != "default":
        name = f"{args.algo}_{args.preset}_seed{args.seed}"
    try:
        apg = replace(defaults.apg, env_steps=preset.apg_env_steps if args.apg_env_steps is None else args.apg_env_steps,
                      policy=args.apg_policy, observe_velocity=args.apg_velocity,
                      conv_channels=preset.apg_conv_channels if args.apg_conv_channels is None else args.apg_conv_channels,
                      train_preshapes=_train_preshapes(args.apg_train_preshapes, preset.apg_train_preshapes))
        if args.algo == "apg":  # --num-envs and --action-repeat are the learner's being trained
            apg = replace(apg, num_envs=defaults.apg.num_envs if args.num_envs is None else num_envs,
                          action_repeat=args.action_repeat or apg.action_repeat)
            num_envs, args.action_repeat = defaults.num_envs, None
        timesteps = preset.total_timesteps if args.timesteps is None else args.timesteps
        return TrainConfig(algo=args.algo, total_timesteps=timesteps, num_envs=num_envs, apg=apg, env=env,
                           action_repeat=args.action_repeat,
                           mlp_input_noise=defaults.mlp_input_noise if args.mlp_input_noise is None else args.mlp_input_noise,
                           seed=args.seed, out=args.out, name=name, resume=args.resume,
                           progress_bar=not args.no_progress, backend=args.backend,
                           ray_address=args.ray_address, num_env_runners=args.num_env_runners,
                           envs_per_runner=args.envs_per_runner)
    except ValueError as err:
        parser.error(str(err))


def _train_preshapes(flag: str | None, preset_value):
    """--apg-train-preshapes: None keeps the preset's, "env" the env's kinds, else the listed kinds."""
    if flag is None:
        return preset_value
    return None if flag.strip() == "env" else tuple(kind.strip() for kind in flag.split(","))


def run(argv: list[str] | None = None) -> None:
    """The command line: flags (argv, default sys.argv[1:]) -> TrainConfig -> ``main``; a run that
    cannot start, or a Ctrl-C outside PPO's loop, exits with the message (named after the command:
    ``swarm-train`` or ``train.py``)."""
    prog = Path(sys.argv[0]).name
    try:
        main(parse_args(argv))
    except (FileExistsError, FileNotFoundError, ValueError) as err:
        sys.exit(f"{prog}: error: {err}")
    except KeyboardInterrupt:  # outside PPO's loop (config, MLP): nothing worth saving yet
        sys.exit(f"{prog}: interrupted")


if __name__ == "__main__":
    run()
