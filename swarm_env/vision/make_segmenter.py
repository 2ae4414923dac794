"""Make the photo segmenter's weights (``swarm_env/vision/segmenter.npz``) from the dev split.

    python -m swarm_env.vision.make_segmenter [--images 16000] [--epochs 26] [--seed 0] [--out PATH]

Photos of the independent renderer's ``dev`` split (``handgen.render_hand`` in style "photo",
seeded ``[handgen.SPLITS["dev"], SegmenterConfig.data_seed, i]``, a ``hard_share`` of them with
hard clutter; the ``test`` split is never drawn) and, a ``project_share`` of them, of the
project's renderer (``preshapes``), at half the working size, with their exact silhouettes
(forearm included) averaged down to the same grid as soft targets, train
``segmenter.network()`` by Adam on binary cross-entropy plus the soft Dice loss, each batch
turned by one of the square's eight symmetries. A further ``val_images`` photos of another seed
measure the IoU of the thresholded mask at the working size. The weights file records the
config, the figures and the time it took. The same config on the same machine gives the same
weights (torch seeded, one data order).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from swarm_env.vision import handgen, segmenter
from swarm_env.vision.preshapes import PRESHAPES, render_preshape

PROJECT_KEY = 0x5E6
"""Key of the project renderer's training photos' seeds ([key, seed, index, 1]): no other
sequence of the project uses it (vision_sweep's are keyed 0x9E0)."""


@dataclass(frozen=True)
class SegmenterConfig:
    """How the segmenter is trained."""

    images: int = 16000
    """training photos drawn from the dev split"""
    val_images: int = 300
    """validation photos (another dev seed) measured after training"""
    epochs: int = 26
    """passes over the training photos"""
    batch: int = 32
    """photos per Adam step"""
    lr: float = 3e-3
    """Adam's learning rate at the start; cosine decay to 2 % of it at the end"""
    dice_weight: float = 1.0
    """weight of the soft Dice loss beside the cross-entropy"""
    seed: int = 0
    """torch's seed (initial weights, batch order, symmetries)"""
    data_seed: int = 1000
    """seed of the training photos; validation uses data_seed + 1"""
    project_share: float = 0.08
    """share of the training and validation photos drawn by the project's renderer
    (``preshapes``: uniform skin over a textured background, thinner strokes), the rest by the
    independent renderer's dev split (``handgen``: shaded fingers, clutter, shadows). Measured on
    the dev split's photos (seeds 2 and 4, the network alone; independent / project right): 0
    (10,000 photos, 16 epochs) 0.905 / 0.555, the network missing parts of the project's thin
    strokes; 0.15 (12,000, 18) 0.871 / 0.99; 0.08 (12,000, 20) 0.916 / 0.995. Then, at 0.08 and
    with the analysis of 2026-12-18 (the 12,000 x 20 weights re-measured: 0.912 / 0.99; with the
    hand-made cues' second opinion, the pipeline, 0.91 / 1.0): 14,000 photos and 22 epochs 0.932 /
    0.96 (pipeline 0.934 / 1.0); these defaults, 16,000 and 26, 0.938 / 1.0 (pipeline 0.936 / 1.0)"""
    hard_share: float = 0.25
    """share of the independent renderer's training photos drawn with hard clutter
    (``handgen.render_hand(hard_clutter=True)``: most objects in the hand's own skin tone,
    touching it), where the network trained without them lost whole fingers over clutter of
    their colour; validation photos never are. Measured on the dev split (16,000 photos, 26
    epochs, 0 -> 0.25; the pipeline's photos read right, seeds 21 and 22 of 1,500 photos, 23 and
    24 of 750): 0.959 -> 0.966, 0.961 -> 0.962, 0.949 -> 0.969, 0.955 -> 0.965; validation IoU
    mean 0.936 -> 0.937"""
    threads: int = 2
    """torch CPU threads while training"""

    def __post_init__(self):
        for name in ("images", "val_images", "epochs", "batch", "threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"SegmenterConfig.{name} must be a positive integer, got {value!r}")
        if not self.lr > 0.0:
            raise ValueError(f"SegmenterConfig.lr must be positive, got {self.lr!r}")
        for name in ("project_share", "hard_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"SegmenterConfig.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if not self.dice_weight >= 0.0:
            raise ValueError(f"SegmenterConfig.dice_weight must be >= 0, got {self.dice_weight!r}")


def _handgen_photo(i: int, seed: int, size: int, hard: bool = False):
    """Photo i of the independent renderer's dev split at this seed (with hard clutter if hard),
    and its silhouette."""
    rng = np.random.default_rng([handgen.SPLITS["dev"], seed, i])
    hand = handgen.render_hand(handgen.KINDS[i % len(handgen.KINDS)], float(rng.uniform(0.0, 1.0)), rng,
                               size=size, style="photo", hard_clutter=hard)
    return hand.image, hand.silhouette


def _project_photo(i: int, seed: int, size: int):
    """Photo i of the project's renderer (``preshapes.render_preshape``, seeded
    ``[PROJECT_KEY, seed, i]``), and its silhouette: the mask style drawn from the same seed
    has the photo's geometry (both draw it before anything else), its specks removed by a
    3 x 3 median."""
    kind = PRESHAPES[i % len(PRESHAPES)]
    aperture = float(np.random.default_rng([PROJECT_KEY, seed, i]).uniform(0.0, 1.0))
    photo = render_preshape(kind, aperture, size=size, style="photo", rng=np.random.default_rng([PROJECT_KEY, seed, i, 1]))
    mask = render_preshape(kind, aperture, size=size, style="mask", rng=np.random.default_rng([PROJECT_KEY, seed, i, 1]))
    return photo, cv2.medianBlur(mask, 3)


def labelled_photos(n: int, seed: int, project_share: float = 0.0, size: int = 256, hard_share: float = 0.0):
    """n photos, the first round(n project_share) of the project's renderer and the rest of the
    independent renderer's dev split (the first hard_share of those with hard clutter), as
    (images uint8 (n, size/2, size/2, 3) half size, soft targets float32 (n, size/2, size/2),
    silhouettes uint8 (n, size, size) {0, 255})."""
    n_project = round(n * project_share)
    n_hard = round((n - n_project) * hard_share)
    images, targets, silhouettes = [], [], []
    for i in range(n):
        image, silhouette = (_project_photo(i, seed, size) if i < n_project
                             else _handgen_photo(i - n_project, seed, size, i - n_project < n_hard))
        images.append(segmenter.half_size(image))
        targets.append(cv2.resize(silhouette.astype(np.float32) / 255.0, (size // 2, size // 2),
                                  interpolation=cv2.INTER_AREA))
        silhouettes.append(silhouette)
    return np.stack(images), np.stack(targets), np.stack(silhouettes)


def _symmetry(x, k):
    """The k-th of the square's eight symmetries on the last two axes of x."""
    import torch
    if k & 4:
        x = x.transpose(-1, -2)
    if k & 1:
        x = torch.flip(x, (-1,))
    if k & 2:
        x = torch.flip(x, (-2,))
    return x


def train(cfg: SegmenterConfig, log=print):
    """Train a segmenter; returns (net in eval mode, record dict)."""
    import torch
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    start = time.perf_counter()
    images, targets, _ = labelled_photos(cfg.images, cfg.data_seed, cfg.project_share, hard_share=cfg.hard_share)
    log(f"{cfg.images} training photos drawn in {time.perf_counter() - start:.0f} s")
    y_all = torch.from_numpy(targets)
    net = segmenter.network()
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    steps = cfg.epochs * (cfg.images // cfg.batch)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: 0.02 + 0.98 * 0.5 * (1.0 + np.cos(np.pi * min(s, steps) / steps)))
    gen = torch.Generator().manual_seed(cfg.seed)
    net.train()
    step = 0
    for epoch in range(cfg.epochs):
        order = torch.randperm(cfg.images, generator=gen)
        total = 0.0
        for b in range(cfg.images // cfg.batch):
            pick = order[b * cfg.batch:(b + 1) * cfg.batch]
            k = int(torch.randint(8, (1,), generator=gen))
            x = _symmetry(segmenter.input_tensor(images[pick.numpy()]), k)
            y = _symmetry(y_all[pick], k)
            logit = net(x)
            bce = torch.nn.functional.binary_cross_entropy_with_logits(logit, y)
            p = torch.sigmoid(logit)
            dice = 1.0 - (2.0 * (p * y).sum((1, 2)) + 1.0) / (p.sum((1, 2)) + y.sum((1, 2)) + 1.0)
            loss = bce + cfg.dice_weight * dice.mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            total += float(loss.detach())
        log(f"epoch {epoch + 1}/{cfg.epochs}: loss {total / (cfg.images // cfg.batch):.4f} "
            f"({time.perf_counter() - start:.0f} s)")
    net.eval()
    train_s = time.perf_counter() - start
    val_iou = validate(net, cfg)
    log(f"validation IoU (seed {cfg.data_seed + 1}, {cfg.val_images} photos): {val_iou}")
    record = {"config": dataclasses.asdict(cfg), "train_s": round(train_s, 1), "steps": step,
              "validation_iou": val_iou, "torch": torch.__version__,
              "made_by": "python -m swarm_env.vision.make_segmenter"}
    return net, record


def validate(net, cfg: SegmenterConfig) -> dict:
    """IoU of the thresholded working-size mask against the true silhouette on val_images photos
    of seed data_seed + 1 (project_share of them the project renderer's): median, mean and the
    share above 0.9, over all and per renderer."""
    images, _, silhouettes = labelled_photos(cfg.val_images, cfg.data_seed + 1, cfg.project_share)
    n_project = round(cfg.val_images * cfg.project_share)
    ious = []
    for grid, truth in zip(images, silhouettes):
        mask, true = segmenter.grid_probability(net, grid, truth.shape) > 0.5, truth > 0
        ious.append(np.count_nonzero(mask & true) / max(1, np.count_nonzero(mask | true)))
    ious = np.array(ious)

    def figures(values):
        return ({"median": round(float(np.median(values)), 4), "mean": round(float(values.mean()), 4),
                 "above_0.9": round(float(np.mean(values > 0.9)), 4)} if values.size else None)

    return {**figures(ious), "handgen": figures(ious[n_project:]), "project": figures(ious[:n_project])}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    defaults = SegmenterConfig()
    for field in dataclasses.fields(SegmenterConfig):
        parser.add_argument(f"--{field.name.replace('_', '-')}", type=type(getattr(defaults, field.name)),
                            default=getattr(defaults, field.name))
    parser.add_argument("--out", type=Path, default=segmenter.WEIGHTS, help="weights file to write")
    args = vars(parser.parse_args(argv))
    out = args.pop("out")
    try:
        cfg = SegmenterConfig(**args)
    except ValueError as err:
        parser.error(str(err))
    net, record = train(cfg)
    segmenter.save(net, record, out)
    print(json.dumps({"weights": str(out), **record}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
