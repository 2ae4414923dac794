"""Learning curves of APG and PPO runs: held-out mean final IoU against env steps and wall time.

    python -m swarm_env.agents.training.curves runs/ppo_seed0 runs/ppo_seed1 runs/ppo_seed2 --out learning_curve.png \
        --reference runs/all_seed0/report/report.json [--ref oracle=0.93 ...]

Each run folder's ``metrics.json`` holds ``<learner>.eval_history`` for ``apg`` and/or ``ppo``
(train.py evaluates the deterministic policy on its held-out eval env every ``eval_every`` steps
and at 0 steps); a run that trained both (train.py's "all") gives a curve for each.
Runs whose folder names differ only by a ``_seed<k>`` suffix are seeds of one variant: drawn as
their mean with a band of +-1 std across seeds (on the evaluation steps they share). Reference
lines (dashed) are the mean final IoU of the paper MLP, dagger and oracle from a report.json
written by eval.py (``--reference``) and/or given values (``--ref name=iou``, which win). The
two sets of numbers come from different held-out sets (train.py's eval env and eval.py's
fixed per-class set); the figure says so.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

REFERENCE_CONTROLLERS = ("mlp", "dagger", "oracle")
"""Controllers of a report.json drawn as reference lines."""
_SEED_SUFFIX = re.compile(r"_seed\d+$")


LEARNERS = ("apg", "ppo")
"""The learners whose eval_history a run folder's metrics.json may hold."""


def _metrics(run) -> dict:
    path = Path(run) / "metrics.json"
    if not path.is_file():
        raise ValueError(f"no metrics.json in {run} (is it a train.py run folder?)")
    try:
        metrics = json.loads(path.read_text())
        if not isinstance(metrics, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as err:
        raise ValueError(f"{path} is not readable train.py metrics: {err}") from None
    return metrics


def learners_of(run) -> list[str]:
    """The LEARNERS with an eval_history in the run's metrics.json."""
    metrics = _metrics(run)
    return [name for name in LEARNERS if isinstance(metrics.get(name), dict) and metrics[name].get("eval_history")]


def read_history(run, learner: str = "ppo") -> list[dict]:
    """metrics.json's <learner>.eval_history of a run folder; ValueError naming what is missing."""
    entry = _metrics(run).get(learner)
    history = entry.get("eval_history") if isinstance(entry, dict) else None
    if not history:
        raise ValueError(f"{Path(run) / 'metrics.json'} has no {learner} eval_history (did the run train {learner}?)")
    return history


def group_runs(runs) -> dict[str, list[Path]]:
    """{variant label: its run folders}: the folder name (a study record's file name without
    .json) without a trailing _seed<k>."""
    groups: dict[str, list[Path]] = {}
    for run in runs:
        path = Path(run)
        name = path.stem if path.suffix == ".json" else path.name
        groups.setdefault(_SEED_SUFFIX.sub("", name), []).append(path)
    return groups


def group_curve(histories: list[list[dict]], key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, mean IoU, std IoU) over seeds at the evaluations all of them have (by index), x =
    the mean of ``key`` ("env_steps", "timesteps" or "wall_s") there."""
    length = min(len(h) for h in histories)
    x = np.array([[_x(h[i], key) for i in range(length)] for h in histories], dtype=float)
    iou = np.array([[h[i]["mean_final_iou"] for i in range(length)] for h in histories])
    return x.mean(axis=0), iou.mean(axis=0), iou.std(axis=0)


def _x(entry: dict, key: str) -> float:
    """An evaluation's ``key``; "env_steps" falls back to "timesteps", which counts env steps in
    runs without an action repeat (and in the entry at 0 steps)."""
    if key == "env_steps":
        return entry.get("env_steps", entry.get("timesteps", np.nan))
    return entry.get(key, np.nan)


def read_references(report: str | None, given: dict[str, float]) -> dict[str, float]:
    """Reference IoUs: REFERENCE_CONTROLLERS' mean_iou in report (a report.json), then given."""
    refs: dict[str, float] = {}
    if report is not None:
        path = Path(report)
        try:
            controllers = json.loads(path.read_text())["controllers"]
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{path} is not an eval.py report.json: {err}") from None
        refs.update({n: float(controllers[n]["mean_iou"]) for n in REFERENCE_CONTROLLERS if n in controllers})
    refs.update(given)
    return refs


def learning_curves(runs, out, references: dict[str, float] | None = None) -> Path:
    """Draw learning_curve.png-style figure of the runs (grouped by group_runs) into out:
    IoU against env steps (left) and against training wall time (right)."""
    histories = {}
    for label, paths in group_runs(runs).items():
        names = learners_of(paths[0])
        if not names:
            raise ValueError(f"{Path(paths[0]) / 'metrics.json'} has no eval_history of {' or '.join(LEARNERS)}")
        for learner in names:
            histories[label if len(names) == 1 else f"{label} ({learner})"] = [read_history(p, learner) for p in paths]
    fig = Figure(figsize=(11, 4.2), dpi=110)
    axes = fig.subplots(1, 2)
    for ax, key, xlabel, scale in ((axes[0], "env_steps", "env steps", 1.0),
                                   (axes[1], "wall_s", "training wall time [min]", 1 / 60)):
        for label, hist in histories.items():
            x, mean, std = group_curve(hist, key)
            if np.isnan(x).all():
                continue
            seeds = f" ({len(hist)} seeds)" if len(hist) > 1 else ""
            line, = ax.plot(x * scale, mean, marker="o", ms=3, lw=1.5, label=label + seeds)
            if len(hist) > 1:
                ax.fill_between(x * scale, mean - std, mean + std, color=line.get_color(), alpha=0.2, lw=0)
        for k, (name, value) in enumerate(sorted((references or {}).items(), key=lambda kv: kv[1])):
            ax.axhline(value, color=f"C{7 + k % 3}", ls="--", lw=1)
            ax.annotate(f"{name} {value:.2f}", (0.01, value), xycoords=("axes fraction", "data"),
                        va="bottom", fontsize=8, color=f"C{7 + k % 3}")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("held-out mean final IoU")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle("Learned from reward on SwarmHand-v0 (curves: train.py's held-out eval env, mean ± std "
                 "over seeds; dashed: eval.py's held-out set)", fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    return out


def _reference(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        if not sep or not name:
            raise ValueError
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--ref must be name=iou, got {text!r}") from None


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="train.py run folders (seeds of a variant: <name>_seed<k>)")
    parser.add_argument("--out", default="learning_curve.png", help="figure to write")
    parser.add_argument("--reference", help="an eval.py report.json: its mlp, dagger, oracle as lines")
    parser.add_argument("--ref", type=_reference, action="append", default=[],
                        help="a reference line name=iou (repeatable; wins over --reference)")
    args = parser.parse_args(argv)
    try:
        path = learning_curves(args.runs, args.out, read_references(args.reference, dict(args.ref)))
    except ValueError as err:
        sys.exit(f"swarm_env.agents.training.curves: error: {err}")
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    main()
