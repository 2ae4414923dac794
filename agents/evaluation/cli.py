"""Evaluate SwarmHand controllers on a seeded held-out set, or run the paper's pipeline on a photo.

    python eval.py --run runs/<name> [runs/<other> ...] [--controllers zero,random,mlp,ppo,apg,dagger,oracle]
                   [--episodes N] [--seed S] [--out DIR] [--no-video]
    python eval.py --image hand.jpg [--controller mlp|oracle|ppo|apg|dagger] [--run runs/<name>] [--out DIR]
    python eval.py --pretrained [--episodes N] [--image hand.jpg --controller apg]
    python eval.py --run runs/<name> --targets hands      # on hands no learner trained on

``--pretrained`` takes the policies shipped inside the package (swarm_env/pretrained: the paper MLP,
APG and PPO of one train.py run, verified against their manifest) in place of a run folder, and
writes into ./report-pretrained (./report-pretrained-image) unless --out; nothing is trained.

The first writes report.json, report.md, formations.png, iou_curves.png and a video per class
for the best controller into DIR (default <first run>/report; an existing folder gets a "-2",
"-3", ... sibling instead). With several run folders (same env options), each learned controller
(mlp, ppo, apg, dagger) comes from the first run that has it: ``--run runs/all_seed0 runs/dagger_seed0``
reports the paper MLP, the reward-trained APG and PPO and the DAgger imitation side by side. With
``--targets hands`` the held-out targets are silhouettes of the independent hand renderer
(rotated, proportioned and placed at random) instead of the canonical preshapes, into
<run>/report-hands: how far each controller generalises beyond what it trained on. Every
controller's entry says what it learned from (``trained_from``: reward, oracle, paper or none)
and how (``learned_via``: simulator gradients, model-free RL, supervised imitation, supervised
fit or nothing). The second
makes the photo's own segmented hand the swarm's target and runs the chosen controller on it
(mlp, the default, is the paper's path: the MLP's class of the photo's features -> that class's
force pattern; ppo, apg and dagger need --run, the run folder that holds that policy); it writes
side_by_side.png (photo | vision stages | target | final formation), the feature debug picture,
the final formation, the video and image_report.json with the final IoU against the photo's
silhouette. The run folder itself is only read. This module is the ``swarm-eval`` command of an
install (``run``) and, in a checkout, ``python eval.py`` (the same flags). See agents/evaluation/evaluate.py
(the two modes), agents/evaluation/episodes.py (running and summarising) and agents/evaluation/reporting.py (the files).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from swarm_env.agents.evaluation.evaluate import CONTROLLERS, IMAGE_CONTROLLERS, TARGETS, EvalConfig, evaluate

__all__ = ["main", "parse_args", "run"]


def parse_args(argv: list[str] | None = None) -> EvalConfig:
    defaults = {f.name: f.default for f in dataclasses.fields(EvalConfig)}
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", nargs="+", help="run folder(s) written by train.py; a learned "
                        "controller comes from the first that has it")
    parser.add_argument("--controllers",
                        help=f"comma-separated, from {','.join(CONTROLLERS)} (default: all the run has)")
    parser.add_argument("--episodes", type=int, default=defaults["episodes"], help="held-out episodes per class")
    parser.add_argument("--apertures", type=lambda s: tuple(float(a) for a in s.split(",")),
                        default=defaults["apertures"], help="comma-separated apertures of the held-out set")
    parser.add_argument("--seed", type=int, default=defaults["seed"], help="reset seed of held-out episode 0")
    parser.add_argument("--out", help="output folder (default <run>/report)")
    parser.add_argument("--no-video", dest="video", action="store_false", help="skip the videos")
    parser.add_argument("--targets", choices=TARGETS, default=defaults["targets"],
                        help="held-out targets: the canonical preshapes (default), or hands of the independent "
                             "renderer, which no learner trains on (reports into <run>/report-hands)")
    parser.add_argument("--pretrained", action="store_true",
                        help="the policies shipped in the package (paper MLP, APG, PPO) in place of --run; "
                             "reports into ./report-pretrained unless --out")
    parser.add_argument("--image", help="a hand photo: the swarm forms its segmented hand")
    parser.add_argument("--controller", choices=IMAGE_CONTROLLERS, default=defaults["controller"],
                        help="controller of the --image episode (default mlp: the paper's path, "
                             "MLP class -> force pattern; ppo, apg and dagger need --run)")
    args = parser.parse_args(argv)
    try:
        return EvalConfig(run=tuple(args.run) if args.run else None, controllers=args.controllers,
                          episodes=args.episodes, apertures=args.apertures, seed=args.seed, out=args.out, video=args.video,
                          image=args.image, controller=args.controller, pretrained=args.pretrained,
                          targets=args.targets)
    except ValueError as err:
        parser.error(str(err))


def main(cfg: EvalConfig) -> dict:
    """Run the evaluation cfg describes; returns the report (with "out", the folder written)."""
    return evaluate(cfg)


def run(argv: list[str] | None = None) -> None:
    """The command line: flags (argv, default sys.argv[1:]) -> EvalConfig -> ``main``; a bad run
    folder, image or option exits 2 with the message."""
    config = parse_args(argv)
    try:
        main(config)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    run()
