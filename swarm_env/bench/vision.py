"""Bench section "features": swarm_env.vision's feature extraction per 256 x 256 image, on
canonical masks, the project renderer's photos and handgen's test split (bench_features)."""

import numpy as np

from swarm_env.bench.timing import call_seconds, threads


def bench_features(repeats=20):
    """Section "features": swarm_env.vision.features.extract_features per 256 x 256 image, median and
    90th percentile of single calls in ms, on the 15 canonical masks (5 kinds x apertures 0,
    0.5, 1: what the env extracts at reset), 15 seeded photos of the project's renderer, and
    the first 20 masks and 20 photos (cluttered scenes) of handgen's test split; targets: median
    <= 5 ms per mask and <= 15 ms per photo, on one thread (numba's and torch's: the photo
    segmenter is a torch network). Each group's median is also given over the canonical masks'
    median of the same run (the machine's load cancels)."""
    from swarm_env.vision import handgen
    from swarm_env.vision.features import extract_features
    from swarm_env.vision.preshapes import PRESHAPES, render_preshape

    hands = list(handgen.sample_set("test", 80))
    groups = {
        "canonical_mask": [render_preshape(k, a, canonical=True)
                           for k in PRESHAPES for a in (0.0, 0.5, 1.0)],
        "photo": [render_preshape(k, a, style="photo", rng=np.random.default_rng(i))
                  for i, (k, a) in enumerate((k, a) for k in PRESHAPES for a in (0.0, 0.5, 1.0))],
        "handgen_mask": [h.image for h in hands if h.style == "mask"][:20],
        "handgen_photo": [h.image for h in hands if h.style == "photo"][:20],
    }
    result = {"image_size": 256, "target_median_ms": {"mask": 5.0, "photo": 15.0}, "threads": 1}
    with threads(numba_threads=1, torch_threads=1):
        for name, images in groups.items():
            # the untimed first call of each image loads the numba cache and warms OpenCV
            times = call_seconds(extract_features, images, repeats)
            result[name] = {"images": len(images) * repeats,
                            "median_ms": 1e3 * float(np.median(times)),
                            "p90_ms": 1e3 * float(np.percentile(times, 90))}
    for name in groups:
        result[name]["over_canonical_mask"] = (result[name]["median_ms"]
                                               / result["canonical_mask"]["median_ms"])
    return result
