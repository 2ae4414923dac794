"""How far the paper's 6-5-1 MLP gets on the independent renderer's dev split, by what it is trained on.

    python docs/vision/mlp_ceiling.py [--n 1000] [--seeds 6]

Features of ``--n`` images of ``handgen.sample_set("dev", n, 0)`` are extracted once; the
network (``swarm_env.agents.training.paper_mlp.fit_mlp``, Levenberg-Marquardt as trainlm) is then
fitted on
- "paper_exact": the paper's 13 canonical preshapes (``paper_training_set``) alone
  (``input_noise`` 0), seeds 0 .. seeds - 1;
- "paper": the same with MLPConfig's noisy copies of their features (the default), the same seeds;
- "augmented_k": the 13 preshapes alone plus each drawn k = 4, 10, 20 more times by the project
  renderer at a random pose (mask or photo, half each; one fixed draw), seeds 0-4;
- "dev_half": the 13 preshapes alone plus the first half of the dev images themselves, scored on
  the second half, seeds 0-3;
and scored as the share of images whose rounded output is the right class. "pattern" is the
indicator pattern's read (``features.pattern_class``) of the same features, for reference. One
JSON object. The dev split only: the test split is for reporting.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np

from swarm_env.agents.controllers.mlp import BODY_FORCE_CLASS, MLPConfig
from swarm_env.agents.training.paper_mlp import fit_mlp, paper_training_set
from swarm_env.vision import handgen
from swarm_env.vision.features import extract_features, pattern_class
from swarm_env.vision.preshapes import render_preshape

AUGMENT_KS = (4, 10, 20)


def dev_features(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Features (n, 6) and kinds (n,) of the dev split's first n images (an unreadable one: NaN)."""
    rows, kinds = [], []
    for hand in handgen.sample_set("dev", n, 0, size=256):
        try:
            rows.append(extract_features(hand.image))
        except ValueError:
            rows.append(np.full(6, np.nan))
        kinds.append(hand.kind)
    return np.asarray(rows, dtype=np.float64), np.asarray(kinds)


def right_share(model, x: np.ndarray, kinds: np.ndarray) -> float:
    readable = ~np.isnan(x).any(axis=1)
    predicted = np.full(len(kinds), None, dtype=object)
    predicted[readable] = model.classify(x[readable])
    return float(np.mean(predicted == kinds))


def augmented_set(x0, t0, pairs, k: int, seed: int = 1):
    """The 13 preshapes' features with each preshape drawn k more times at a random pose."""
    rng = np.random.default_rng(seed)
    rows, targets = [], []
    for kind, aperture in pairs:
        for _ in range(k):
            style = "photo" if rng.random() < 0.5 else "mask"
            rows.append(extract_features(render_preshape(kind, aperture, size=256, style=style, rng=rng,
                                                         canonical=False)))
            targets.append(BODY_FORCE_CLASS[kind])
    return np.vstack([x0, rows]), np.concatenate([t0, targets])


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="dev images")
    parser.add_argument("--seeds", type=int, default=6, help="initialisation seeds of the paper fit")
    args = parser.parse_args(argv)
    x, kinds = dev_features(args.n)
    config = MLPConfig()
    exact = replace(config, input_noise=0.0, noise_copies=0)
    x0, t0, pairs = paper_training_set(config)
    result = {"n_images": args.n, "split": "dev",
              "pattern": float(np.mean([pattern_class(f) == k for f, k in zip(x, kinds)]))}
    for name, base in (("paper_exact", exact), ("paper", config)):
        result[name] = [right_share(fit_mlp(x0, t0, replace(base, seed=s)), x, kinds) for s in range(args.seeds)]
    for k in AUGMENT_KS:
        xa, ta = augmented_set(x0, t0, pairs, k)
        result[f"augmented_{k}"] = [right_share(fit_mlp(xa, ta, replace(exact, seed=s)), x, kinds) for s in range(5)]
    half = args.n // 2
    readable = ~np.isnan(x[:half]).any(axis=1)
    xd = np.vstack([x0, x[:half][readable]])
    td = np.concatenate([t0, [BODY_FORCE_CLASS[k] for k in kinds[:half][readable]]])
    result["dev_half"] = [right_share(fit_mlp(xd, td, replace(exact, seed=s)), x[half:], kinds[half:])
                          for s in range(4)]
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
