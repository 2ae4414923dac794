"""Make the shipped pretrained folder (swarm_env/pretrained, see swarm_env.agents.evaluation.pretrained)
from a finished train.py run of ``--algo all``, and measure the figures it ships with.

    python -m swarm_env.agents.evaluation.make_pretrained --run runs/all_long_seed0 \\
        --trained-by "python train.py --preset long" [--out swarm_env/pretrained] [--replace]

The run's files are copied (PPO's model.zip without its optimiser state: the shipped policies are
for acting, not for resuming; the policy's weights are the same bytes), eval.py's held-out
evaluation (all controllers, EvalConfig's default held-out set) runs on the copies, and
pretrained.json records the files' sizes and hashes, the command that trained them and the
figures. The folder is written beside ``out`` and moved into place at the end; an existing
``out`` is replaced only with ``replace``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

from swarm_env.agents.evaluation.evaluate import EvalConfig, evaluate_run
from swarm_env.agents.evaluation.pretrained import (FORMAT, MANIFEST, SHIPPED_FILES, pretrained_dir, sha256,
                                                   verify_pretrained)
from swarm_env.agents.evaluation.runs import load_run

__all__ = ["make_pretrained", "run"]

RECORDED = ("mean_iou", "per_class", "success_rate", "final_iou", "trained_from", "learned_via")
"""What the manifest keeps of each controller's summary in report.json."""


def copy_ppo_for_acting(src: Path, dst: Path) -> None:
    """PPO's model.zip re-saved with a fresh optimiser (Adam's moments dropped: two thirds of the
    file), its policy weights untouched."""
    from swarm_env.agents.controllers.policy import load_ppo_model

    model = load_ppo_model(src)
    policy = model.policy
    policy.optimizer = policy.optimizer_class(policy.parameters(), lr=model.lr_schedule(1.0),
                                              **policy.optimizer_kwargs)
    model.save(dst)


def make_pretrained(run, out, trained_by: str, replace: bool = False, episodes: int | None = None) -> dict:
    """Write the pretrained folder ``out`` from the run folder ``run`` (read-only) and return its
    manifest. ``trained_by`` is the command that trained the run (recorded as the policies'
    provenance); ``episodes`` per class of the held-out set (default EvalConfig's)."""
    source = load_run(run)
    out = Path(out)
    if out.exists() and not replace:
        raise FileExistsError(f"{out} exists; give replace=True (--replace) to replace it")
    if source.config["train"].get("algo") != "all":
        raise ValueError(f"{source.path} is a run of --algo {source.config['train'].get('algo')!r}; the pretrained "
                         "folder ships the MLP, APG and PPO of one --algo all run")
    missing = [name for name in SHIPPED_FILES if not (source.path / name).is_file()]
    if missing:
        raise ValueError(f"{source.path} lacks {missing}: not a finished --algo all run")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    staging.chmod(0o755)  # mkdtemp's 0700 would stay on the package's folder
    try:
        for name in SHIPPED_FILES:
            (staging / name).parent.mkdir(parents=True, exist_ok=True)
            if name == "ppo/model.zip":
                copy_ppo_for_acting(source.path / name, staging / name)
            else:
                shutil.copyfile(source.path / name, staging / name)
        held_out = {} if episodes is None else {"episodes": episodes}
        cfg = EvalConfig(run=str(staging), video=False, out=str(staging / "report"), **held_out)
        report = evaluate_run(cfg)
        shutil.rmtree(staging / "report")
        eval_config = {k: v for k, v in report["eval_config"].items() if k not in ("run", "out", "video")}
        manifest = {
            "format": FORMAT,
            "trained_by": trained_by,
            "source_run": str(source.path),
            "made_by": "python -m swarm_env.agents.evaluation.make_pretrained",
            "files": {name: {"bytes": (staging / name).stat().st_size, "sha256": sha256(staging / name)}
                      for name in SHIPPED_FILES},
            "eval_config": eval_config,
            "held_out": report["held_out"],
            "figures": {name: {k: summary[k] for k in RECORDED} for name, summary in report["controllers"].items()},
        }
        (staging / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
        manifest = verify_pretrained(staging)  # as read back: JSON's lists where the report had tuples
        if out.exists():
            old = out.with_name(f".{out.name}-old")
            out.rename(old)
            staging.rename(out)
            shutil.rmtree(old)
        else:
            staging.rename(out)
    finally:
        if staging.exists():
            shutil.rmtree(staging)
    return manifest


def run(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True, help="a finished train.py --algo all run folder")
    parser.add_argument("--trained-by", required=True, help="the command that trained the run (recorded)")
    parser.add_argument("--out", default=str(pretrained_dir()),
                        help="the pretrained folder to write (default: the package's, swarm_env/pretrained "
                             "of the checkout in an editable install)")
    parser.add_argument("--replace", action="store_true", help="replace an existing pretrained folder")
    parser.add_argument("--episodes", type=int, default=None, help="held-out episodes per class (default eval.py's)")
    args = parser.parse_args(argv)
    try:
        manifest = make_pretrained(args.run, args.out, args.trained_by, args.replace, args.episodes)
    except (FileExistsError, ValueError) as err:
        sys.exit(f"error: {err}")
    print(json.dumps({name: round(f["mean_iou"], 3) for name, f in manifest["figures"].items()}))


if __name__ == "__main__":
    run()
