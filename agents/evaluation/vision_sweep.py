"""How well the vision pipeline generalises: one command, figures as JSON.

    python -m swarm_env.agents.evaluation.vision_sweep --json [--set test|dev] [--n 500] [--project-n 500]
                                                [--seed 0] [--out vision-sweep]

runs ``analyse`` on two sources and prints, per source: the share of images whose five
indicator entries follow the paper's pattern (overall, per class, per style), the share the
paper MLP (``swarm_env.agents.training.paper_mlp.train_paper_mlp``, trained on the project renderer's
canonical hands) assigns to the right body-force class, the Spearman rank correlation of the aperture feature
with the true aperture per class (``line`` has no aperture; where the renderer records the drawn
fingers' tip gap over their length and their turning from tip to tip, also each one's correlation
with the true aperture, the ceiling any reading of the gap, or of the turning, meets since the
camera's stretch, the rotation and the finger proportions and flexions move them too; the
feature's and the measured tip gap's (``analyse(...)["gap"]``) correlation with the drawn gap; and
the aperture's correlation when the pipeline reads the image's exact silhouette instead, what a
perfect segmentation would give), the exceptions raised on these
valid images, the median milliseconds per 256 x 256 image (the pipeline only, measured in
this run), and how well ``analyse(...)["confidence"]`` ranks the misread images (the AUROC,
and the misread share below and above ``LOW_CONFIDENCE``). The sources:

- ``independent``: ``swarm_env.vision.handgen`` (a renderer sharing no geometry with the one
  the pipeline was built on), split ``--set`` (``test`` by default; tune on ``dev`` only);
- ``project``: ``swarm_env.vision.preshapes.render_preshape`` with random pose and style.

It writes ``confusion.json`` and ``confusion.png`` (true class vs the class the indicator
pattern reads, or "none"; and vs the MLP's class) and ``failures.jpg`` (each misread image
beside its debug picture) into ``--out`` per source, and prints where they are.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from swarm_env.agents.training.paper_mlp import train_paper_mlp
from swarm_env.vision import handgen
from swarm_env.vision.features import INDICATOR_PATTERN as PATTERN
from swarm_env.vision.features import LOW_CONFIDENCE, analyse, debug_picture, pattern_class
from swarm_env.vision.preshapes import PRESHAPES, STYLES, render_preshape

PROJECT_KEY = 0x9E0
"""Key of the project renderer's image seeds ([key, seed, index])."""
GALLERY_ROWS = 40  # misread images shown in failures.jpg
GALLERY_JPEG_QUALITY = 80  # a gallery of photos: as a JPEG about a quarter of the PNG's size
TILE = 192  # side of one picture in the gallery [px]


def project_samples(n: int, seed: int = 0, size: int = 256):
    """n images of the project's renderer: class i mod 5, style (i // 5) mod 2, aperture and
    pose from ``np.random.default_rng([PROJECT_KEY, seed, i])``; yields (image, kind,
    aperture, style, None): its drawn geometry is not recorded."""
    for i in range(n):
        rng = np.random.default_rng([PROJECT_KEY, seed, i])
        kind, style = PRESHAPES[i % len(PRESHAPES)], STYLES[(i // len(PRESHAPES)) % len(STYLES)]
        aperture = float(rng.uniform(0.0, 1.0))
        yield render_preshape(kind, aperture, size=size, style=style, rng=rng), kind, aperture, style, None


def independent_samples(split: str, n: int, seed: int = 0, size: int = 256):
    """n images of ``handgen.sample_set(split, n, seed)`` as (image, kind, aperture, style, truth):
    truth holds the drawn fingers' tip gap over their stroke length ("drawn_gap") and their turning
    from tip to tip ("drawn_turning_deg"; both None for a line), and the exact silhouette
    ("silhouette", uint8 {0, 255}, forearm included)."""
    for hand in handgen.sample_set(split, n, seed, size=size):
        yield hand.image, hand.kind, hand.aperture, hand.style, {
            "drawn_gap": hand.params["drawn_gap"], "drawn_turning_deg": hand.params["drawn_turning_deg"],
            "silhouette": hand.silhouette}


def _spearman(x, y) -> float | None:
    if len(x) < 3:
        return None
    rx = np.argsort(np.argsort(x)).astype(np.float64)
    ry = np.argsort(np.argsort(y)).astype(np.float64)
    if rx.std() == 0 or ry.std() == 0:
        return 0.0
    return float(np.corrcoef(rx, ry)[0, 1])


def _spearman_of(records, x: str, y: str) -> float | None:
    """_spearman of two fields over the records where both are known (None: fewer than 3)."""
    pairs = [(r[x], r[y]) for r in records if r[x] is not None and r[y] is not None]
    return _spearman(*zip(*pairs)) if pairs else None


def _misread_auroc(records) -> float | None:
    """How well the confidence ranks misreads below right readings: the probability that a
    misread image has the lower confidence of a (misread, right) pair, ties counting half."""
    wrong = np.array([r["confidence"] for r in records if r["read"] != r["kind"]])
    right = np.array([r["confidence"] for r in records if r["read"] == r["kind"]])
    if not wrong.size or not right.size:
        return None
    lower = (wrong[:, None] < right[None]).mean() + 0.5 * (wrong[:, None] == right[None]).mean()
    return float(lower)


def _low_confidence(records) -> dict:
    """The share of images below LOW_CONFIDENCE, and the misread share below and above it."""
    low = [r for r in records if r["confidence"] < LOW_CONFIDENCE]
    high = [r for r in records if r["confidence"] >= LOW_CONFIDENCE]

    def misread(rows):
        return float(np.mean([r["read"] != r["kind"] for r in rows])) if rows else None

    return {"threshold": LOW_CONFIDENCE, "share": len(low) / max(1, len(records)),
            "misread_below": misread(low), "misread_above": misread(high)}


def _exact_aperture(truth) -> float | None:
    """The aperture entry the pipeline reads from a sample's exact silhouette (None where the
    renderer records none, or where it raises: the image itself is what the exceptions count)."""
    if truth is None:
        return None
    try:
        return float(analyse(truth["silhouette"])["features"][5])
    except ValueError:
        return None


def measure(samples, model=None, keep_failures: int = GALLERY_ROWS) -> dict:
    """Run the pipeline on (image, kind, aperture, style, truth or None) samples (truth as
    independent_samples gives it); returns the figures (see the module docstring) and, under
    "failures", up to keep_failures misread samples."""
    records, failures, times = [], [], []
    for image, kind, aperture, style, truth in samples:
        start = time.perf_counter()
        try:
            info = analyse(image)
        except Exception as err:  # a valid image must not raise: count it, by its message
            info, error = None, f"{type(err).__name__}: {err}"
        else:
            error = None
            times.append(time.perf_counter() - start)
        feats = None if info is None else info["features"]
        read = "none" if feats is None else pattern_class(feats)
        mlp = None
        if model is not None and feats is not None:
            mlp = model.classify(feats)[0]
        records.append({"kind": kind, "style": style, "aperture": aperture, "read": read,
                        "ms": None if info is None else 1e3 * times[-1],
                        "mlp": mlp, "aperture_feature": None if feats is None else float(feats[5]),
                        "tip_gap": None if info is None else info["gap"],
                        "drawn_gap": None if truth is None else truth["drawn_gap"],
                        # negated, so that like the gap it rises with the aperture in every class
                        "drawn_unturning": (None if truth is None or truth["drawn_turning_deg"] is None
                                            else -truth["drawn_turning_deg"]),
                        "exact_aperture_feature": _exact_aperture(truth),
                        "confidence": 0.0 if info is None else info["confidence"],
                        "error": error})
        if (read != kind or (model is not None and mlp != kind)) and len(failures) < keep_failures:
            failures.append((image, info, records[-1]))

    def share(rows, key="read"):
        return float(np.mean([r[key] == r["kind"] for r in rows])) if rows else None

    per_class = {k: [r for r in records if r["kind"] == k] for k in PATTERN}
    per_style = {s: [r for r in records if r["style"] == s] for s in STYLES}
    apertured = [kind for kind in PATTERN if kind != "line"]  # line has no aperture
    spearman = {kind: _spearman_of(per_class[kind], "aperture", "aperture_feature") for kind in apertured}
    # Where the renderer records the drawn geometry: how well its gap and its turning rank the true
    # aperture (the ceilings of any reading of either), how faithfully the tip gap and the feature
    # follow the drawn gap, and what the pipeline reads from the exact silhouette.
    drawn_ceiling = {kind: _spearman_of(per_class[kind], "aperture", "drawn_gap") for kind in apertured}
    turning_ceiling = {kind: _spearman_of(per_class[kind], "aperture", "drawn_unturning") for kind in apertured}
    spearman_per_style, feature_vs_drawn, gap_vs_drawn, exact = {}, {}, {}, {}
    for style in STYLES:
        rows = {kind: [r for r in per_class[kind] if r["style"] == style] for kind in apertured}
        spearman_per_style[style] = {kind: _spearman_of(rows[kind], "aperture", "aperture_feature") for kind in apertured}
        feature_vs_drawn[style] = {kind: _spearman_of(rows[kind], "drawn_gap", "aperture_feature") for kind in apertured}
        gap_vs_drawn[style] = {kind: _spearman_of(rows[kind], "drawn_gap", "tip_gap") for kind in apertured}
        exact[style] = {kind: _spearman_of(rows[kind], "aperture", "exact_aperture_feature") for kind in apertured}
    errors = [r["error"] for r in records if r["error"] is not None]
    labels = list(PATTERN) + ["none"]
    confusion = {k: {p: sum(1 for r in per_class[k] if r["read"] == p) for p in labels} for k in PATTERN}
    result = {
        "n_images": len(records),
        "pattern_right": share(records),
        "pattern_right_per_class": {k: share(v) for k, v in per_class.items()},
        "pattern_right_per_style": {s: share(v) for s, v in per_style.items()},
        "pattern_right_per_class_and_style": {f"{k}/{s}": share([r for r in per_class[k] if r["style"] == s])
                                              for k in PATTERN for s in STYLES},
        "aperture_spearman": spearman,
        "aperture_spearman_per_style": spearman_per_style,
        "aperture_spearman_drawn_ceiling": drawn_ceiling,
        "aperture_spearman_drawn_turning_ceiling": turning_ceiling,
        "aperture_spearman_exact_silhouette": exact,
        "aperture_spearman_feature_vs_drawn": feature_vs_drawn,
        "aperture_spearman_tip_gap_vs_drawn": gap_vs_drawn,
        "exceptions": len(errors),
        "exception_messages": sorted(set(errors))[:10],
        "median_ms_per_image": 1e3 * float(np.median(times)) if times else None,
        "median_ms_per_style": {s: (float(np.median([r["ms"] for r in v if r["ms"] is not None]))
                                    if any(r["ms"] is not None for r in v) else None)
                                for s, v in per_style.items()},
        "confusion_pattern": confusion,
        "confidence_auroc": _misread_auroc(records),
        "low_confidence": _low_confidence(records),
    }
    if model is not None:
        result["mlp_class_right"] = share(records, "mlp")
        result["mlp_class_right_per_class"] = {k: share(v, "mlp") for k, v in per_class.items()}
        result["confusion_mlp"] = {k: {p: sum(1 for r in per_class[k] if r["mlp"] == p)
                                       for p in list(PATTERN) + [None]} for k in PATTERN}
        result["confusion_mlp"] = {k: {("none" if p is None else p): v for p, v in row.items()}
                                   for k, row in result["confusion_mlp"].items()}
    result["failures"] = failures
    return result


def _tile(image) -> np.ndarray:
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    return cv2.resize(image, (TILE, TILE), interpolation=cv2.INTER_AREA)


def failure_gallery(failures, path: Path) -> Path | None:
    """JPEG of the misread images, each row: the image | its debug picture, with the labels."""
    if not failures:
        return None
    rows = []
    for image, info, record in failures:
        left = _tile(image)
        if info is None:
            right = np.zeros((TILE, 4 * TILE, 3), np.uint8)
        else:
            right = cv2.resize(debug_picture(info), (4 * TILE, TILE), interpolation=cv2.INTER_AREA)
        row = np.hstack([left, right])
        text = (f"true {record['kind']} a={record['aperture']:.2f} ({record['style']}) | "
                f"pattern {record['read']} | mlp {record['mlp']} | conf {record['confidence']:.2f}")
        if record["error"]:
            text += f" | {record['error'][:60]}"
        cv2.rectangle(row, (0, 0), (row.shape[1], 16), (0, 0, 0), -1)
        cv2.putText(row, text, (4, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        rows.append(row)
    if not cv2.imwrite(str(path), np.vstack(rows), [cv2.IMWRITE_JPEG_QUALITY, GALLERY_JPEG_QUALITY]):
        raise ValueError(f"could not write {path}")
    return path


def confusion_figure(result: dict, title: str, path: Path) -> Path:
    """PNG of the pattern and MLP confusion matrices (rows: true class; counts)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mats = [("indicator pattern", result["confusion_pattern"])]
    if "confusion_mlp" in result:
        mats.append(("paper MLP class", result["confusion_mlp"]))
    fig, axes = plt.subplots(1, len(mats), figsize=(5.2 * len(mats), 4.4), squeeze=False)
    for ax, (name, conf) in zip(axes[0], mats):
        rows = list(conf)
        cols = list(next(iter(conf.values())))
        data = np.array([[conf[r][c] for c in cols] for r in rows])
        ax.imshow(data, cmap="Blues")
        for i in range(len(rows)):
            for j in range(len(cols)):
                ax.text(j, i, str(data[i, j]), ha="center", va="center",
                        color="white" if data[i, j] > 0.5 * data.max() else "black", fontsize=8)
        ax.set_xticks(range(len(cols)), cols, rotation=45, ha="right", fontsize=8)
        ax.set_yticks(range(len(rows)), rows, fontsize=8)
        ax.set_xlabel("read as")
        ax.set_ylabel("true class")
        ax.set_title(f"{title}: {name}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run(split: str = "test", n: int = 500, project_n: int = 500, seed: int = 0,
        out: str | Path | None = "vision-sweep", model=None) -> dict:
    """Measure both sources; write the figures into out (None: write nothing)."""
    if model is None:
        model = train_paper_mlp(seed=0)
    sources = {"independent": (independent_samples(split, n, seed), n),
               "project": (project_samples(project_n, seed), project_n)}
    report = {"settings": {"independent_split": split, "n": n, "project_n": project_n, "seed": seed,
                           "mlp": "swarm_env.agents.training.paper_mlp.train_paper_mlp(seed=0)",
                           # timings are wall clock: a busy machine inflates them
                           "load_average_1min": os.getloadavg()[0], "cpu_count": os.cpu_count()}}
    folder = None if out is None else Path(out)
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
    for name, (samples, count) in sources.items():
        if count < 1:
            continue
        result = measure(samples, model)
        failures = result.pop("failures")
        if folder is not None:
            (folder / f"{name}_confusion.json").write_text(json.dumps(
                {"pattern": result["confusion_pattern"], "mlp": result.get("confusion_mlp")}, indent=2))
            files = {"confusion_json": f"{name}_confusion.json",
                     "confusion_png": confusion_figure(result, name, folder / f"{name}_confusion.png").name}
            gallery = failure_gallery(failures, folder / f"{name}_failures.jpg")
            files["failures_jpg"] = None if gallery is None else gallery.name
            result["files"] = files
        report[name] = result
    if folder is not None:
        report["out"] = str(folder)
        (folder / "sweep.json").write_text(json.dumps(report, indent=2))
    return report


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarm_env.agents.evaluation.vision_sweep",
                                     description="Measure the vision pipeline on an independent hand "
                                                 "renderer and on the project's own; print JSON.")
    parser.add_argument("--json", action="store_true", help="print the full report as JSON")
    parser.add_argument("--set", dest="split", choices=tuple(handgen.SPLITS), default="test",
                        help="split of the independent renderer (tune on dev, report test)")
    parser.add_argument("--n", type=int, default=500, help="independent images")
    parser.add_argument("--project-n", type=int, default=500, help="project-renderer images (0: skip)")
    parser.add_argument("--seed", type=int, default=0, help="seed of both image sets")
    parser.add_argument("--out", default="vision-sweep", help="folder for confusion matrices and galleries")
    args = parser.parse_args(argv)
    if args.n < 1 or args.project_n < 0:
        parser.error("--n must be >= 1 and --project-n >= 0")
    report = run(args.split, args.n, args.project_n, args.seed, args.out)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        for name in ("independent", "project"):
            if name in report:
                r = report[name]
                print(f"{name}: pattern {r['pattern_right']:.3f}, MLP {r['mlp_class_right']:.3f}, "
                      f"spearman {r['aperture_spearman']}, exceptions {r['exceptions']}, "
                      f"median {r['median_ms_per_image']:.2f} ms")
        print(f"wrote {report['out']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
