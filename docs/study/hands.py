"""How far a learned controller generalises beyond the canonical preshapes it trained on: eval.py's
held-out set with hands as targets (--targets hands), one hand per class (the renderer's hands of
seeds 100-104, aperture 0.5: swarm_env.agents.evaluation.episodes.held_out_hands; never used for
tuning), mean final IoU and per class, as one line of JSON, the last printed.

    python docs/study/hands.py --run runs/default5_seed0 --controllers apg,ppo,oracle
    python eval.py --run runs/default5_seed0 --targets hands --episodes 1 --apertures 0.5   # the same, as a report
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from swarm_env.agents.evaluation.evaluate import EvalConfig, evaluate


def hand_scores(run: str, controllers: list[str]) -> dict:
    """{controller: {"mean": ..., kind: final IoU}} of the run's controllers on the five hands."""
    with tempfile.TemporaryDirectory() as tmp:
        report = evaluate(EvalConfig(run=run, controllers=tuple(controllers), targets="hands", episodes=1,
                                     apertures=(0.5,), video=False, out=str(Path(tmp) / "report")))
    return {name: {"mean": round(row["mean_iou"], 4), **{k: round(v, 4) for k, v in row["per_class"].items()}}
            for name, row in report["controllers"].items()}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True, help="a train.py run folder")
    parser.add_argument("--controllers", default="apg", help="comma-separated: apg, ppo, dagger, mlp, oracle, ...")
    args = parser.parse_args(argv)
    scores = hand_scores(args.run, args.controllers.split(","))
    print(json.dumps({"run": args.run, "hands": scores}))  # the last line: eval.py's progress comes before


if __name__ == "__main__":
    main()
