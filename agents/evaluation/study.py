"""A study's summary over seeds: the held-out scores of train.py runs grouped by arm.

    python -m swarm_env.agents.evaluation.study runs/study/ppo_seed0 runs/study/ppo_seed1 ... [--json]
        [--report report] [--reps 2000] [--seed 0] [--curves study_curves.png] [--record docs/study]
    python -m swarm_env.agents.evaluation.study docs/study/*.json      # the same from the kept records

Runs whose folder names differ only by a ``_seed<k>`` suffix are seeds of one arm (as
``swarm_env.agents.training.curves`` groups them). Each run's score is its eval.py report
(``<run>/<report>/report.json``, controller ``apg`` or ``ppo``, whichever the run trained; a
run that trained both, train.py's "all", gives the arms ``<arm>:apg`` and ``<arm>:ppo``): the
per-class means of the final IoU over the held-out episodes. ``--record DIR`` keeps each run's
scores, budget and learning curve as DIR/<run>.json (``run_record``), and such files can be
given instead of run folders, so a study spread over several sessions keeps what it measured. Per arm this prints, rliable-style (Agarwal et al. 2021, "Deep RL
at the edge of the statistical precipice"): the interquartile mean (IQM) of the (runs x
classes) score matrix with a 95 % stratified-bootstrap confidence interval (each class's
column resampled over runs with replacement, the IQM of each resample, percentile interval),
the mean over runs of the mean final IoU, the per-class means, each run's env steps and
training wall time (metrics.json), and where the learning curves are (each run's
metrics.json ``<learner>.eval_history``, or its record; ``--curves`` draws PPO runs' curves).

Every run must have been evaluated on the same held-out set (report.json's ``held_out``): a
comparison across different targets raises ValueError.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from swarm_env.agents.training.curves import group_runs, learning_curves

LEARNERS = ("apg", "ppo")
"""The report.json controllers a study scores: each run's learners (a run of train.py's "all"
trained both: its arm splits into "<arm>:apg" and "<arm>:ppo")."""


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


def run_record(run: Path, report: str) -> dict:
    """What a study keeps of a run folder: its eval.py scores (``<run>/<report>/report.json``:
    the held-out set and each learner's mean and per-class final IoU) and each learner's budget
    and learning curve (metrics.json, config.json). Small enough to keep in the repository
    (``--record DIR``), so that a study spread over several sessions keeps what it measured."""
    path = run / report / "report.json"
    if not path.is_file():
        raise ValueError(f"no eval.py report at {path} (run `python eval.py --run {run} --controllers "
                         f"{','.join(LEARNERS)} --no-video` first)")
    try:
        data = json.loads(path.read_text())
        controllers = {name: {"mean_iou": float(s["mean_iou"]), "per_class": {k: float(v) for k, v in s["per_class"].items()}}
                       for name, s in data["controllers"].items() if name in LEARNERS}
        held_out = data["held_out"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise ValueError(f"{path} is not an eval.py report: {err}") from None
    metrics_path, config_path = run / "metrics.json", run / "config.json"
    try:
        metrics = json.loads(metrics_path.read_text())
        train = json.loads(config_path.read_text())["train"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{run} lacks train.py's metrics.json / config.json: {err}") from None
    learners = {}
    for name in LEARNERS:
        if name not in metrics or name not in controllers:
            continue
        entry = metrics[name]
        if name == "apg":
            repeat = int(train["apg"]["action_repeat"])
            env_steps = int(entry["env_steps"])
        else:
            repeat = int(train.get("action_repeat", 1))
            env_steps = int(entry["timesteps"]) * repeat
        learners[name] = {"env_steps": env_steps, "decisions": env_steps // repeat, "action_repeat": repeat,
                          "wall_s": float(sum(s["wall_s"] for s in entry["sessions"])),
                          "eval_history": entry.get("eval_history", [])}
    if not learners:
        raise ValueError(f"{run} has no learner ({', '.join(LEARNERS)}) both in metrics.json and in {path}")
    return {"run": run.name, "source": str(run), "curve": str(metrics_path), "train": train, "held_out": held_out,
            "controllers": controllers, "learners": learners}


def read_record(path: Path, report: str) -> dict:
    """A run's record: run_record of a run folder, or a record file written by ``--record``."""
    if path.suffix != ".json":
        return run_record(path, report)
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{path} is not a study record (written by --record): {err}") from None
    missing = [k for k in ("held_out", "learners", "controllers") if not isinstance(record, dict) or k not in record]
    if missing:
        raise ValueError(f"{path} is not a study record (written by --record): no {missing}")
    return {**record, "source": str(path), "curve": str(path)}


def comparable_held_out(held_out: dict) -> dict:
    """report.json's held_out with the fields reports written before ``eval.py --targets`` lack
    filled in as they were then (the canonical preshapes, no hand seeds), so that a record kept
    from an earlier release compares equal to a new one on the same set."""
    episodes = [{"hand_seed": None, **e} for e in held_out.get("episodes", [])]
    return {"targets": "preshapes", **held_out, "episodes": episodes}


def read_runs(record: dict) -> list[tuple[str, dict]]:
    """(learner, scores and budget) of each learner of a record, as summarise_arm reads them."""
    return [(name, {"run": record["source"], "held_out": record["held_out"],
                    "mean_iou": record["controllers"][name]["mean_iou"],
                    "per_class": record["controllers"][name]["per_class"],
                    "timesteps": learner["decisions"], "action_repeat": learner["action_repeat"],
                    "env_steps": learner["env_steps"], "wall_s": learner["wall_s"], "curve": record["curve"]})
            for name, learner in record["learners"].items()]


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


def study(runs, report: str = "report", reps: int = 2000, seed: int = 0, curves: str | None = None,
          record: str | None = None) -> dict:
    """{"arms": {arm: summarise_arm}, ...} of run folders or record files, grouped by name without
    the _seed<k> suffix (swarm_env.agents.training.curves.group_runs); record: also write each run's
    record to DIR/<run name>.json."""
    records = {}
    for paths in group_runs(runs).values():
        for path in paths:
            data = read_record(Path(path), report)
            records[str(path)] = data
            if record is not None:
                Path(record).mkdir(parents=True, exist_ok=True)
                kept = {k: v for k, v in data.items() if k not in ("source", "curve")}
                (Path(record) / f"{data['run']}.json").write_text(json.dumps(kept, indent=1))
    read: dict[str, list[dict]] = {}
    for arm, paths in group_runs(runs).items():
        for path in paths:
            scored = read_runs(records[str(path)])
            for learner, entry in scored:
                read.setdefault(arm if len(scored) == 1 else f"{arm}:{learner}", []).append(entry)
    held_out = [comparable_held_out(r["held_out"]) for arm_runs in read.values() for r in arm_runs]
    if any(h != held_out[0] for h in held_out):
        raise ValueError("the runs were evaluated on different held-out sets (report.json's held_out); "
                         "evaluate them all with the same eval.py --episodes/--apertures/--seed")
    result = {"controllers": list(LEARNERS), "held_out_episodes": held_out[0].get("n_episodes"),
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
    parser.add_argument("runs", nargs="+", help="train.py run folders evaluated by eval.py (<arm>_seed<k>), "
                                                "or their records (<arm>_seed<k>.json)")
    parser.add_argument("--report", default="report", help="the eval.py output folder inside each run")
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    parser.add_argument("--curves", help="also draw the arms' learning curves into this figure")
    parser.add_argument("--record", help="also keep each run's record as RECORD/<run>.json")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = parser.parse_args(argv)
    try:
        result = study(args.runs, args.report, args.reps, args.seed, args.curves, args.record)
    except ValueError as err:
        sys.exit(f"swarm_env.agents.evaluation.study: error: {err}")
    print(json.dumps(result, indent=2) if args.json else format_study(result))
    return result


if __name__ == "__main__":
    main()
