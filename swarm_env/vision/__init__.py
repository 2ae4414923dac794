"""The paper's vision side: the five hand preshapes as images (``preshapes``), the feature
extractor and its debug CLI (``features``; ``python -m swarm_env.vision.features IMAGE``),
and its numba kernels (``kernels``: thinning, skeleton paths).

It knows nothing of the RL task: ``swarm_env.task`` builds on it. The public entry points
are re-exported here (``from swarm_env.vision import extract_features, render_preshape``).
"""

from swarm_env.vision.preshapes import PRESHAPES, render_preshape
from swarm_env.vision.features import FEATURE_NAMES, analyse, debug_picture, extract_features

__all__ = ["FEATURE_NAMES", "PRESHAPES", "analyse", "debug_picture", "extract_features",
           "render_preshape"]
