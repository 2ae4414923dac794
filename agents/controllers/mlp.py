"""The paper's supervised MLP as a controller: the 6-5-1 network, its class force patterns.

Tilki, Erkmen & Erkmen map six image features to a body-force class with a 6-5-1 network
(one hidden layer of 5 tanh units, linear output; classes line 1, u 5, v 10, two_curves 15,
line_curve 20); the swarm then gets that class's body-force distribution. ``PaperMLP`` is the
trained network with its normalisation and config (saved as ``mlp.pt`` in a run folder),
``PaperMLPController`` acts with it in SwarmHand-v0. Fitting it on the paper's 13 preshapes
(Levenberg-Marquardt), by default together with noisy copies of their features
(``MLPConfig.input_noise``), is ``swarm_env.agents.training.paper_mlp``.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch import nn

BODY_FORCE_CLASS: dict[str, float] = {
    "line": 1.0,
    "u": 5.0,
    "v": 10.0,
    "two_curves": 15.0,
    "line_curve": 20.0,
}
"""Body-force class of each preshape kind (the network's regression target)."""

N_FEATURES = 6
KINDS: tuple[str, ...] = tuple(BODY_FORCE_CLASS)
"""The preshape kinds in ``BODY_FORCE_CLASS`` order (the order of MLPConfig's aperture rows)."""
_CLASS_VALUES = np.array([BODY_FORCE_CLASS[k] for k in KINDS], dtype=np.float64)
# The saved file's format tag predates the agents/ rooms and the name swarm_env.agents; a tag, not an
# import path: kept so earlier mlp.pt files load.
_SAVE_FORMAT = "agents.mlp.PaperMLP/1"


@dataclass(frozen=True)
class MLPConfig:
    """Everything that determines a trained paper MLP.

    Attributes:
        seed: seeds the Nguyen-Widrow weight initialisation and the noisy copies (the only
            randomness).
        hidden: tanh units in the single hidden layer (paper: 5).
        train_apertures: per kind, in ``BODY_FORCE_CLASS`` order, the apertures in
            [0, 1] of the canonical training preshapes. Default: the paper's
            1 line + 3 of each other class = 13 preshapes.
        test_apertures: one aperture per kind (same order) for the paper's test
            table; each must not be among that kind's training apertures, except
            for ``line``, whose only shape is aperture 0.
        image_size: side in pixels of the rendered training/test images.
        style: ``render_preshape`` style of the training and test images.
        max_iterations: Levenberg-Marquardt iteration cap (trainlm ``epochs``).
        tolerance: stop once the training mean squared error, in normalised target
            units ([-1, 1] spans classes 1..20), is at or below this (trainlm ``goal``).
        min_grad: stop once the gradient norm of the squared error falls below this.
        mu: initial Levenberg-Marquardt damping (trainlm ``mu``).
        mu_dec: damping factor after an accepted step (trainlm ``mu_dec``), in (0, 1).
        mu_inc: damping factor after a rejected step (trainlm ``mu_inc``), > 1.
        mu_max: stop when the damping exceeds this (trainlm ``mu_max``).
        input_noise: amplitude of the noisy copies of the training features, in [0, 0.5): in
            each copy every indicator entry (features 0-4) above 0.5 moves down and every
            other one up by U(0, input_noise), towards the patterns' boundary at 0.5, and the
            aperture by U(-input_noise, input_noise), clipped to [0, 1].
            The 13 preshapes' features are 0 or 1 to within 0.02, and a network fitted to
            these 13 points alone reads a hand whose entries are a few tenths off anywhere
            the initial weights happen to put it (93.7-96.2 % right over six seeds on the
            independent renderer's dev images, against 95.4-96.4 % with these copies:
            ``docs/vision/mlp_ceiling.py``); the copies keep each class's code around its
            pattern (training with input noise, Bishop 1995). 0 with ``noise_copies`` 0: the
            paper's fit on the 13 preshapes alone.
        noise_copies: noisy copies of each training preshape (0: none).
    """

    seed: int = 0
    hidden: int = 5
    train_apertures: tuple[tuple[float, ...], ...] = (
        (0.0,),
        (0.2, 0.5, 0.8),
        (0.2, 0.5, 0.8),
        (0.2, 0.5, 0.8),
        (0.2, 0.5, 0.8),
    )
    test_apertures: tuple[float, ...] = (0.0, 0.35, 0.65, 0.35, 0.65)
    image_size: int = 256
    style: str = "mask"
    max_iterations: int = 1000
    tolerance: float = 1e-10
    min_grad: float = 1e-9
    mu: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    input_noise: float = 0.1
    noise_copies: int = 40

    def __post_init__(self) -> None:
        # Saved configs come back as lists; store tuples so the config stays hashable.
        try:
            train = tuple(tuple(float(a) for a in row) for row in self.train_apertures)
        except (TypeError, ValueError):
            raise ValueError(
                f"train_apertures must be a tuple of tuples of numbers, got {self.train_apertures!r}"
            ) from None
        try:
            test = tuple(float(a) for a in self.test_apertures)
        except (TypeError, ValueError):
            raise ValueError(f"test_apertures must be a tuple of numbers, got {self.test_apertures!r}") from None
        object.__setattr__(self, "train_apertures", train)
        object.__setattr__(self, "test_apertures", test)
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if not isinstance(self.hidden, (int, np.integer)) or self.hidden < 1:
            raise ValueError(f"hidden must be a positive integer, got {self.hidden!r}")
        if len(self.train_apertures) != len(KINDS) or any(len(r) == 0 for r in self.train_apertures):
            raise ValueError(f"train_apertures needs a non-empty tuple for each of {KINDS}")
        if len(self.test_apertures) != len(KINDS):
            raise ValueError(f"test_apertures needs one aperture for each of {KINDS}")
        for kind, train, test in zip(KINDS, self.train_apertures, self.test_apertures):
            if not all(0.0 <= a <= 1.0 for a in (*train, test)):
                raise ValueError(f"train_apertures/test_apertures for {kind!r} must lie in [0, 1]")
            if kind != "line" and any(math.isclose(test, a, abs_tol=1e-9) for a in train):
                raise ValueError(f"test_apertures for {kind!r} ({test}) is in its training set")
        if not isinstance(self.image_size, (int, np.integer)) or self.image_size < 32:
            raise ValueError(f"image_size must be an integer >= 32, got {self.image_size!r}")
        if self.style not in ("mask", "photo"):
            raise ValueError(f"style must be 'mask' or 'photo', got {self.style!r}")
        if not isinstance(self.max_iterations, (int, np.integer)) or self.max_iterations < 1:
            raise ValueError(f"max_iterations must be a positive integer, got {self.max_iterations!r}")
        if not self.tolerance >= 0.0:
            raise ValueError(f"tolerance must be >= 0, got {self.tolerance!r}")
        if not self.min_grad >= 0.0:
            raise ValueError(f"min_grad must be >= 0, got {self.min_grad!r}")
        if not self.mu > 0.0:
            raise ValueError(f"mu must be > 0, got {self.mu!r}")
        if not 0.0 < self.mu_dec < 1.0:
            raise ValueError(f"mu_dec must be in (0, 1), got {self.mu_dec!r}")
        if not self.mu_inc > 1.0:
            raise ValueError(f"mu_inc must be > 1, got {self.mu_inc!r}")
        if not self.mu_max > self.mu:
            raise ValueError(f"mu_max must exceed mu, got {self.mu_max!r}")
        if not 0.0 <= self.input_noise < 0.5:
            raise ValueError(f"input_noise must be in [0, 0.5), got {self.input_noise!r}")
        if (isinstance(self.noise_copies, bool) or not isinstance(self.noise_copies, (int, np.integer))
                or self.noise_copies < 0):
            raise ValueError(f"noise_copies must be a non-negative integer, got {self.noise_copies!r}")


def build_network(hidden: int) -> nn.Sequential:
    """The paper's 6-hidden-1 network: Linear -> tanh -> Linear, float64."""
    return nn.Sequential(nn.Linear(N_FEATURES, hidden), nn.Tanh(), nn.Linear(hidden, 1)).to(torch.float64)

def check_features(features) -> np.ndarray:
    """Validate a (6,) or (n, 6) feature array; return it as float64 (n, 6)."""
    try:
        array = np.asarray(features, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"features must be a numeric array of shape (n, {N_FEATURES}): {exc}") from exc
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != N_FEATURES or array.shape[0] == 0:
        raise ValueError(f"features must have shape ({N_FEATURES},) or (n, {N_FEATURES}) with n >= 1, "
                         f"got {np.shape(features)}")
    if not np.all(np.isfinite(array)):
        raise ValueError("features contain NaN or infinite values")
    return array


class PaperMLP:
    """A trained 6-5-1 network with its input/target normalisation and config.

    Inputs are mapped to [-1, 1] per feature by the training set's min/max (MATLAB
    mapminmax; a feature constant over training keeps a half-range of 0.5, the
    natural scale of a [0, 1] feature) and the output is mapped back from [-1, 1]
    to the class range 1..20. Both maps are part of the saved model.
    """

    def __init__(
        self,
        network: nn.Sequential,
        input_center: np.ndarray,
        input_half_range: np.ndarray,
        config: MLPConfig,
        training: dict,
    ) -> None:
        self.network = network
        self.input_center = np.asarray(input_center, dtype=np.float64)
        self.input_half_range = np.asarray(input_half_range, dtype=np.float64)
        self.config = config
        self.training = dict(training)

    def predict(self, features) -> np.ndarray:
        """Body-force class values (n,) float64 for features (n, 6) or (6,)."""
        x = check_features(features)
        x_normalised = torch.from_numpy((x - self.input_center) / self.input_half_range)
        with torch.no_grad():
            y = self.network(x_normalised).squeeze(-1).numpy()
        return _denormalise_target(y)

    def classify(self, features) -> list[str]:
        """Nearest body-force class's kind for each feature row."""
        y = self.predict(features)
        nearest = np.argmin(np.abs(y[:, None] - _CLASS_VALUES[None, :]), axis=1)
        return [KINDS[i] for i in nearest]

    def save(self, path) -> Path:
        """Write weights, normalisation, config and training summary to ``path`` (atomically)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "format": _SAVE_FORMAT,
            "state_dict": self.network.state_dict(),
            "input_center": torch.from_numpy(self.input_center),
            "input_half_range": torch.from_numpy(self.input_half_range),
            "config": asdict(self.config),
            "training": self.training,
        }
        tmp = path.with_name(path.name + ".tmp")
        torch.save(payload, tmp)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path) -> "PaperMLP":
        """Load a model written by ``save``; a missing or invalid file raises naming ``path``."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no saved PaperMLP at {path}")
        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
            if not isinstance(payload, dict) or payload.get("format") != _SAVE_FORMAT:
                raise ValueError(f"not a {_SAVE_FORMAT} file")
            known = {f.name for f in fields(MLPConfig)}
            # a file from before the noisy copies was fitted on the 13 preshapes alone
            saved = {"input_noise": 0.0, "noise_copies": 0, **payload["config"]}
            config = MLPConfig(**{k: v for k, v in saved.items() if k in known})
            network = build_network(config.hidden)
            network.load_state_dict(payload["state_dict"])
            center = payload["input_center"].numpy()
            half_range = payload["input_half_range"].numpy()
            if center.shape != (N_FEATURES,) or half_range.shape != (N_FEATURES,):
                raise ValueError("normalisation vectors have the wrong shape")
            return cls(network, center, half_range, config, payload["training"])
        except Exception as exc:
            raise ValueError(f"{path} is not a valid saved PaperMLP: {exc}") from exc


def normalise_target(t: np.ndarray) -> np.ndarray:
    lo, hi = _CLASS_VALUES[0], _CLASS_VALUES[-1]
    return (t - 0.5 * (lo + hi)) / (0.5 * (hi - lo))


def _denormalise_target(y: np.ndarray) -> np.ndarray:
    lo, hi = _CLASS_VALUES[0], _CLASS_VALUES[-1]
    return y * (0.5 * (hi - lo)) + 0.5 * (lo + hi)


PATTERN_APERTURE = 0.5
"""Aperture of the canonical preshape each class's force pattern is built for."""


def class_force_pattern(kind: str, env_config) -> np.ndarray:
    """The paper's body-force distribution of one class: a static action (action_dim,) float32.

    The class's canonical preshape (aperture ``PATTERN_APERTURE``) is placed in the box as the
    env places its targets; every IoU-raster cell outside it is pushed towards its nearest
    target cell (full force from one region's width away, proportionally less closer in),
    cells inside are left alone, and each region's force is the mean over its cells. The
    pattern depends only on the class, as in the paper (Fig. 4/5): it is open-loop in the
    particles and blind to the target's actual aperture.
    """
    from scipy.ndimage import distance_transform_edt

    from swarm_env.task import draw_target

    target = draw_target(env_config, np.random.default_rng(0),
                         {"preshape": kind, "aperture": PATTERN_APERTURE})
    mask = target.mask
    distance, (near_rows, near_cols) = distance_transform_edt(~mask, return_indices=True)
    rows_idx, cols_idx = np.indices(mask.shape)
    toward = np.stack([near_cols - cols_idx, near_rows - rows_idx], axis=-1).astype(np.float64)
    length = np.maximum(distance, 1e-12)[..., None]
    region_cells = mask.shape[0] / max(env_config.region_grid)
    push = toward / length * np.minimum(distance / region_cells, 1.0)[..., None]
    push[mask] = 0.0
    rows, cols = env_config.region_grid
    # Region (j, i) averages the raster cells whose centres fall inside it.
    region_row = (rows_idx + 0.5) * rows // mask.shape[0]
    region_col = (cols_idx + 0.5) * cols // mask.shape[1]
    field = np.zeros((rows, cols, 2))
    counts = np.zeros((rows, cols))
    np.add.at(field, (region_row.astype(int), region_col.astype(int)), push)
    np.add.at(counts, (region_row.astype(int), region_col.astype(int)), 1.0)
    field /= np.maximum(counts, 1.0)[..., None]
    return np.clip(field, -1.0, 1.0).astype(np.float32).ravel()


class PaperMLPController:
    """The paper's controller in SwarmHand-v0: features -> MLP class -> that class's pattern.

    ``act(env)`` reads the episode's six features (the first six observation entries, also
    ``env.unwrapped.target.features``), classifies them once per target with the MLP and
    returns the class's static force pattern (``class_force_pattern``) at every step.
    """

    name = "mlp"
    trained_from = "paper"
    learned_via = "supervised fit"

    def __init__(self, model: PaperMLP):
        self.model = model
        self._patterns: dict[str, np.ndarray] = {}
        self._target = None
        self._action: np.ndarray | None = None
        self.predicted_kind: str | None = None

    def act(self, env) -> np.ndarray:
        base = env.unwrapped
        if base.target is not self._target:
            self._target = base.target
            self.predicted_kind = self.model.classify(base.target.features)[0]
            if self.predicted_kind not in self._patterns:
                self._patterns[self.predicted_kind] = class_force_pattern(self.predicted_kind, base.config)
            self._action = self._patterns[self.predicted_kind]
        return self._action.copy()
