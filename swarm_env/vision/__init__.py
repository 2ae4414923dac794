"""The paper's vision side: the five hand preshapes as images (``preshapes``), the feature
extractor and its debug CLI (``features``; ``python -m swarm_env.vision.features IMAGE``),
its numba kernels (``kernels``: thinning, skeleton paths, the wrist walk), the learned photo
segmenter (``segmenter``; its weights made by ``python -m swarm_env.vision.make_segmenter``), and an independent
hand renderer the pipeline is measured on (``handgen``: articulated fingers, photo conditions,
dev and test splits; ``python -m swarm_env.agents.evaluation.vision_sweep --json`` reports the figures).

It knows nothing of the RL task: ``swarm_env.task`` builds on it. The public entry points
are importable from here (``from swarm_env.vision import extract_features, render_preshape``);
they load on first use, so that running a submodule as a script does not import it twice.
"""

import importlib

_PUBLIC = {
    "PRESHAPES": "swarm_env.vision.preshapes",
    "render_preshape": "swarm_env.vision.preshapes",
    "FEATURE_NAMES": "swarm_env.vision.features",
    "analyse": "swarm_env.vision.features",
    "debug_picture": "swarm_env.vision.features",
    "extract_features": "swarm_env.vision.features",
    "INDICATOR_PATTERN": "swarm_env.vision.features",
    "LOW_CONFIDENCE": "swarm_env.vision.features",
    "pattern_class": "swarm_env.vision.features",
    "render_hand": "swarm_env.vision.handgen",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name):
    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_PUBLIC[name]), name)
