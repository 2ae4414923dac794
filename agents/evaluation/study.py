"""A study's summary over seeds: the held-out scores of train.py runs grouped by arm.

    python -m agents.evaluation.study runs/study/ppo_seed0 runs/study/ppo_seed1 ... [--json]
        [--report report] [--reps 2000] [--seed 0] [--curves study_curves.png]

Runs whose folder names differ only by a ``_seed<k>`` suffix are seeds of one arm (as
``agents.training.curves`` groups them). Each run's score is its eval.py report
(``<run>/<report>/report.json``, controller ``ppo``): the per-class means of the final IoU
over the held-out episodes. Per arm this prints, rliable-style (Agarwal et al. 2021, "Deep RL
at the edge of the statistical precipice"): the interquartile mean (IQM) of the (runs x
classes) score matrix with a 95 % stratified-bootstrap confidence interval (each class's
column resampled over runs with replacement, the IQM of each resample, percentile interval),
the mean over runs of the mean final IoU, the per-class means, each run's env steps and
training wall time (metrics.json), and where the learning curves are (each run's
metrics.json ``ppo.eval_history``; ``--curves`` draws them).

Every run must have been evaluated on the same held-out set (report.json's ``held_out``): a
comparison across different targets raises ValueError.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from agents.training.curves import group_runs, learning_curves

CONTROLLER = "ppo"
"""The report.json controller a study scores."""


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of all entries: the mean of the sorted scores without the lowest and
    the highest int(n / 4) (scipy.stats.trim_mean(scores, 0.25, axis=None), as rliable's IQM)."""
    flat = np.asarray(scores, dtype=float).ravel()
    if flat.size == 0:
        raise ValueError("IQM of no scores")
    return float(_row_iqms(flat[None])[0])


def _row_iqms(rows: np.ndarray) -> np.ndarray:
    """The IQM of each row of a (m, n) array."""
    n = rows.shape[1]
    cut = int(0.25 * n)
    return np.sort(rows, axis=1)[:, cut:n - cut].mean(axis=1)


def stratified_bootstrap_iqm(scores: np.ndarray, reps: int = 2000, seed: int = 0,
                             confidence: float = 0.95) -> tuple[float, tuple[float, float], np.ndarray]:
    """(IQM, (low, high), the bootstrap IQMs) of a (runs, tasks) score matrix.

    Each bootstrap sample draws, for every task (column) independently, as many runs as there
    are with replacement from that task's column, and takes the IQM of the resampled matrix;
    the interval is the percentile interval of the reps samples (numpy's linear percentile).
    Seeded: the same call gives the same interval.
    """
    scores = np.asarray(scores, dtype=float)
    if scores.ndim != 2 or 0 in scores.shape:
        raise ValueError(f"scores must be a non-empty (runs, tasks) matrix, got shape {scores.shape}")
    if not np.isfinite(scores).all():
        raise ValueError("scores must be finite")
    if isinstance(reps, bool) or not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps must be an integer >= 1, got {reps!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    runs, tasks = scores.shape
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, runs, size=(reps, runs, tasks))
    resampled = np.take_along_axis(np.broadcast_to(scores, (reps, runs, tasks)), picks, axis=1)
    samples = _row_iqms(resampled.reshape(reps, -1))
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(samples, [tail, 100 - tail])
    return iqm(scores), (float(low), float(high)), samples


def read_run(run: Path, report: str) -> dict:
    """A run's held-out scores (report.json) and its budget (metrics.json, config.json)."""
    path = run / report / "report.json"
    if not path.is_file():
        raise ValueError(f"no eval.py report at {path} (run `python eval.py --run {run} --controllers "
                         f"{CONTROLLER} --no-video` first)")
    try:
        data = json.loads(path.read_text())
        scores = data["controllers"][CONTROLLER]
        per_class = {k: float(v) for k, v in scores["per_class"].items()}
        held_out = data["held_out"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise ValueError(f"{path} is not an eval.py report with a {CONTROLLER!r} controller: {err}") from None
    metrics_path, config_path = run / "metrics.json", run / "config.json"
    try:
        ppo = json.loads(metrics_path.read_text())["ppo"]
        train = json.loads(config_path.read_text())["train"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{run} lacks train.py's metrics.json / config.json with PPO: {err}") from None
    repeat = int(train.get("action_repeat", 1))
    return {"run": str(run), "held_out": held_out, "mean_iou": float(scores["mean_iou"]), "per_class": per_class,
            "timesteps": int(ppo["timesteps"]), "action_repeat": repeat, "env_steps": int(ppo["timesteps"]) * repeat,
            "wall_s": float(sum(s["wall_s"] for s in ppo["sessions"])), "curve": str(metrics_path)}


def summarise_arm(runs: list[dict], reps: int, seed: int) -> dict:
    """One arm's IQM with its stratified-bootstrap CI, means, per-class means and budgets."""
    kinds = list(runs[0]["per_class"])
    if any(list(r["per_class"]) != kinds for r in runs):
        raise ValueError(f"the runs {[r['run'] for r in runs]} were scored on different classes")
    scores = np.array([[r["per_class"][k] for k in kinds] for r in runs])
    value, (low, high), _ = stratified_bootstrap_iqm(scores, reps=reps, seed=seed)
    return {"runs": [r["run"] for r in runs], "seeds": len(runs),
            "iqm": value, "iqm_ci95": [low, high],
            "mean": float(np.mean([r["mean_iou"] for r in runs])),
            "per_run_mean": [r["mean_iou"] for r in runs],
            "per_class": dict(zip(kinds, scores.mean(axis=0).tolist())),
            "env_steps": [r["env_steps"] for r in runs], "decisions": [r["timesteps"] for r in runs],
            "action_repeat": sorted({r["action_repeat"] for r in runs}),
            "wall_s": [r["wall_s"] for r in runs], "curves": [r["curve"] for r in runs]}


def study(runs, report: str = "report", reps: int = 2000, seed: int = 0, curves: str | None = None) -> dict:
    """{"arms": {arm: summarise_arm}, ...} of the run folders (grouped by agents.training.curves.group_runs)."""
    groups = group_runs(runs)
    read = {arm: [read_run(Path(p), report) for p in paths] for arm, paths in groups.items()}
    held_out = [r["held_out"] for arm_runs in read.values() for r in arm_runs]
    if any(h != held_out[0] for h in held_out):
        raise ValueError("the runs were evaluated on different held-out sets (report.json's held_out); "
                         "evaluate them all with the same eval.py --episodes/--apertures/--seed")
    result = {"controller": CONTROLLER, "held_out_episodes": held_out[0].get("n_episodes"),
              "bootstrap": {"reps": reps, "seed": seed, "confidence": 0.95, "stratified_by": "class"},
              "arms": {arm: summarise_arm(arm_runs, reps, seed) for arm, arm_runs in read.items()}}
    if curves is not None:
        result["curves_figure"] = str(learning_curves(runs, curves))
    return result


def format_study(result: dict) -> str:
    lines = [f"{'arm':<28s} seeds  IQM [95% CI]           mean   per class"]
    for arm, s in result["arms"].items():
        classes = " ".join(f"{k} {v:.3f}" for k, v in s["per_class"].items())
        lines.append(f"{arm:<28s} {s['seeds']:>5d}  {s['iqm']:.3f} [{s['iqm_ci95'][0]:.3f}, "
                     f"{s['iqm_ci95'][1]:.3f}]  {s['mean']:.3f}  {classes}")
        budget = ", ".join(f"{e} env steps in {w:.0f} s" for e, w in zip(s["env_steps"], s["wall_s"]))
        lines.append(f"{'':<28s} runs: {budget}; curves: {', '.join(s['curves'])}")
    if "curves_figure" in result:
        lines.append(f"learning curves: {result['curves_figure']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="train.py run folders evaluated by eval.py (<arm>_seed<k>)")
    parser.add_argument("--report", default="report", help="the eval.py output folder inside each run")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    parser.add_argument("--curves", help="also draw the arms' learning curves into this figure")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args(argv)
    try:
        result = study(args.runs, args.report, args.reps, args.seed, args.curves)
    except ValueError as err:
        sys.exit(f"agents.evaluation.study: error: {err}")
    print(json.dumps(result, indent=2) if args.json else format_study(result))
    return result


if __name__ == "__main__":
    main()
