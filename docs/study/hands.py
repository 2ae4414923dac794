"""How far a learned controller generalises beyond the canonical preshapes it trained on: the final
IoU of eval.py --image on the silhouettes of five hands of the independent renderer, one per class
(swarm_env.vision.handgen.render_hand(kind, 0.5, default_rng(100 + i), size=320, style="mask"),
rotated and placed at random; never used for tuning), as one line of JSON, the last printed.

    python docs/study/hands.py --run runs/default4_seed0 --controllers apg,ppo,oracle
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import cv2
import numpy as np

from swarm_env.agents.evaluation.evaluate import EvalConfig, evaluate
from swarm_env.vision import handgen


def hand_images(folder: Path) -> dict[str, Path]:
    """The five silhouettes as PNG files in folder, by class."""
    paths = {}
    for i, kind in enumerate(handgen.KINDS):
        hand = handgen.render_hand(kind, 0.5, np.random.default_rng(100 + i), size=320, style="mask")
        paths[kind] = folder / f"{kind}.png"
        cv2.imwrite(str(paths[kind]), hand.image)
    return paths


def hand_scores(run: str, controllers: list[str]) -> dict:
    """{controller: {"mean": ..., kind: final IoU}} of the run's controllers on the five hands."""
    scores = {}
    with tempfile.TemporaryDirectory() as tmp:
        images = hand_images(Path(tmp))
        for controller in controllers:
            per_kind = {}
            for kind, image in images.items():
                report = evaluate(EvalConfig(run=run, image=str(image), controller=controller, video=False,
                                             out=str(Path(tmp) / f"{controller}_{kind}")))
                per_kind[kind] = round(float(report["final_iou"]), 4)
            scores[controller] = {"mean": round(float(np.mean(list(per_kind.values()))), 4), **per_kind}
    return scores


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", required=True, help="a train.py run folder")
    parser.add_argument("--controllers", default="apg", help="comma-separated: apg, ppo, dagger, mlp, oracle")
    args = parser.parse_args(argv)
    scores = hand_scores(args.run, args.controllers.split(","))
    print(json.dumps({"run": args.run, "hands": scores}))  # the last line: eval.py's progress comes before


if __name__ == "__main__":
    main()
