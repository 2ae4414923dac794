"""The paper's supervised MLP: six image features -> the body-force class.

Tilki, Erkmen & Erkmen train a 6-5-1 network (one hidden layer of 5 tanh units,
linear output) on 13 hand preshapes (1 line, 3 u, 3 v, 3 two_curves,
3 line_curve) and test it on one preshape per class at an unseen aperture; its
output is the body-force class (line 1, u 5, v 10, two_curves 15, line_curve 20)
and their printed test outputs are ``PAPER_Y``.

Here the same network is trained on features extracted by
``swarm_env.vision.features.extract_features`` from images drawn by
``swarm_env.vision.preshapes.render_preshape`` (not on hand-typed vectors), with
Levenberg-Marquardt as in MATLAB's ``trainlm`` (the toolbox default the paper
most likely used), in float64, deterministically under a seed.

``python -m agents.mlp`` trains the model and prints the paper's test table and
the rounding accuracy over generated images as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import asdict, dataclass, fields, replace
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

PAPER_Y: tuple[float, ...] = (1.0958, 4.8286, 9.9974, 15.0178, 20.2348)
"""The paper's test outputs, one per class in ``BODY_FORCE_CLASS`` order."""

N_FEATURES = 6
_KINDS: tuple[str, ...] = tuple(BODY_FORCE_CLASS)
_CLASS_VALUES = np.array([BODY_FORCE_CLASS[k] for k in _KINDS], dtype=np.float64)
_SAVE_FORMAT = "agents.mlp.PaperMLP/1"


@dataclass(frozen=True)
class MLPConfig:
    """Everything that determines a trained paper MLP.

    Attributes:
        seed: seeds the Nguyen-Widrow weight initialisation (the only randomness).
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
        if len(self.train_apertures) != len(_KINDS) or any(len(r) == 0 for r in self.train_apertures):
            raise ValueError(f"train_apertures needs a non-empty tuple for each of {_KINDS}")
        if len(self.test_apertures) != len(_KINDS):
            raise ValueError(f"test_apertures needs one aperture for each of {_KINDS}")
        for kind, train, test in zip(_KINDS, self.train_apertures, self.test_apertures):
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


@dataclass(frozen=True)
class LMResult:
    """Outcome of ``levenberg_marquardt``.

    Attributes:
        theta: final parameters, float64 tensor (p,).
        sse: final sum of squared residuals.
        iterations: accepted-or-final iterations run.
        stop_reason: ``"tolerance"``, ``"min_grad"``, ``"mu_max"`` or ``"max_iterations"``.
    """

    theta: torch.Tensor
    sse: float
    iterations: int
    stop_reason: str


def levenberg_marquardt(
    residual_fn,
    theta0: torch.Tensor,
    *,
    max_iterations: int = 1000,
    tolerance: float = 0.0,
    min_grad: float = 1e-7,
    mu: float = 1e-3,
    mu_dec: float = 0.1,
    mu_inc: float = 10.0,
    mu_max: float = 1e10,
) -> LMResult:
    """Minimise ``sum(residual_fn(theta)**2)`` by Levenberg-Marquardt (MATLAB trainlm's rule).

    Each iteration solves the damped normal equations
    ``(J^T J + mu I) dx = -J^T e`` with ``J = d e / d theta`` (by ``torch.func.jacrev``);
    the step is accepted when it lowers the squared error, and then ``mu *= mu_dec``;
    otherwise ``mu *= mu_inc`` and the step is re-solved, until ``mu > mu_max``.

    Args:
        residual_fn: maps a float64 tensor (p,) to residuals (n,).
        theta0: initial parameters (p,), float64.
        max_iterations: iteration cap.
        tolerance: stop when the mean squared residual is at or below this.
        min_grad: stop when ``||J^T e||`` falls below this.
        mu, mu_dec, mu_inc, mu_max: damping schedule as in trainlm.

    Returns:
        An ``LMResult``; the same inputs give the same bits.
    """
    theta = theta0.detach().to(torch.float64).clone()
    jacobian = torch.func.jacrev(residual_fn)
    eye = torch.eye(theta.numel(), dtype=torch.float64)
    e = residual_fn(theta)
    sse = float(e @ e)
    n = e.numel()
    for iteration in range(max_iterations):
        if sse / n <= tolerance:
            return LMResult(theta, sse, iteration, "tolerance")
        jac = jacobian(theta)
        grad = jac.T @ e
        if float(torch.linalg.vector_norm(grad)) < min_grad:
            return LMResult(theta, sse, iteration, "min_grad")
        jtj = jac.T @ jac
        while mu <= mu_max:
            candidate = theta + torch.linalg.solve(jtj + mu * eye, -grad)
            e_candidate = residual_fn(candidate)
            sse_candidate = float(e_candidate @ e_candidate)
            if sse_candidate < sse:
                theta, e, sse = candidate, e_candidate, sse_candidate
                mu *= mu_dec
                break
            mu *= mu_inc
        else:
            return LMResult(theta, sse, iteration, "mu_max")
    stop = "tolerance" if sse / n <= tolerance else "max_iterations"
    return LMResult(theta, sse, max_iterations, stop)


def _build_network(hidden: int) -> nn.Sequential:
    """The paper's 6-hidden-1 network: Linear -> tanh -> Linear, float64."""
    return nn.Sequential(nn.Linear(N_FEATURES, hidden), nn.Tanh(), nn.Linear(hidden, 1)).to(torch.float64)


def _nguyen_widrow(network: nn.Sequential, rng: np.random.Generator) -> None:
    """Nguyen-Widrow initialisation (MATLAB initnw) for inputs normalised to [-1, 1].

    Hidden weight rows are random directions of norm ``beta = 0.7 * H**(1/N)``,
    biases uniform in [-beta, beta], so the H tanh units tile the input cube;
    output weights and bias are uniform in [-0.5, 0.5].
    """
    first, last = network[0], network[2]
    hidden = first.out_features
    beta = 0.7 * hidden ** (1.0 / N_FEATURES)
    weights = rng.uniform(-1.0, 1.0, size=(hidden, N_FEATURES))
    weights *= beta / np.linalg.norm(weights, axis=1, keepdims=True)
    with torch.no_grad():
        first.weight.copy_(torch.from_numpy(weights))
        first.bias.copy_(torch.from_numpy(rng.uniform(-beta, beta, size=hidden)))
        last.weight.copy_(torch.from_numpy(rng.uniform(-0.5, 0.5, size=(1, hidden))))
        last.bias.copy_(torch.from_numpy(rng.uniform(-0.5, 0.5, size=1)))


def _check_features(features) -> np.ndarray:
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
        x = _check_features(features)
        x_normalised = torch.from_numpy((x - self.input_center) / self.input_half_range)
        with torch.no_grad():
            y = self.network(x_normalised).squeeze(-1).numpy()
        return _denormalise_target(y)

    def classify(self, features) -> list[str]:
        """Nearest body-force class's kind for each feature row."""
        y = self.predict(features)
        nearest = np.argmin(np.abs(y[:, None] - _CLASS_VALUES[None, :]), axis=1)
        return [_KINDS[i] for i in nearest]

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
            config = MLPConfig(**{k: v for k, v in payload["config"].items() if k in known})
            network = _build_network(config.hidden)
            network.load_state_dict(payload["state_dict"])
            center = payload["input_center"].numpy()
            half_range = payload["input_half_range"].numpy()
            if center.shape != (N_FEATURES,) or half_range.shape != (N_FEATURES,):
                raise ValueError("normalisation vectors have the wrong shape")
            return cls(network, center, half_range, config, payload["training"])
        except Exception as exc:
            raise ValueError(f"{path} is not a valid saved PaperMLP: {exc}") from exc


def _normalise_target(t: np.ndarray) -> np.ndarray:
    lo, hi = _CLASS_VALUES[0], _CLASS_VALUES[-1]
    return (t - 0.5 * (lo + hi)) / (0.5 * (hi - lo))


def _denormalise_target(y: np.ndarray) -> np.ndarray:
    lo, hi = _CLASS_VALUES[0], _CLASS_VALUES[-1]
    return y * (0.5 * (hi - lo)) + 0.5 * (lo + hi)


def _features_of(kinds_apertures, *, size: int, style: str, canonical: bool, rng=None) -> np.ndarray:
    """Render each (kind, aperture) and extract its features: float64 (n, 6)."""
    from swarm_env.vision.features import extract_features
    from swarm_env.vision.preshapes import render_preshape

    rows = [
        extract_features(
            render_preshape(kind, aperture, size=size, style=style, rng=rng, canonical=canonical)
        )
        for kind, aperture in kinds_apertures
    ]
    return np.asarray(rows, dtype=np.float64)


def paper_training_set(config: MLPConfig) -> tuple[np.ndarray, np.ndarray, list[tuple[str, float]]]:
    """The 13 canonical training preshapes: features (13, 6), classes (13,), (kind, aperture) list."""
    pairs = [(kind, a) for kind, row in zip(_KINDS, config.train_apertures) for a in row]
    x = _features_of(pairs, size=config.image_size, style=config.style, canonical=True)
    t = np.array([BODY_FORCE_CLASS[k] for k, _ in pairs], dtype=np.float64)
    return x, t, pairs


def paper_test_set(config: MLPConfig) -> tuple[np.ndarray, np.ndarray, list[tuple[str, float]]]:
    """The 5 canonical test preshapes (one per class, unseen apertures): features, classes, pairs."""
    pairs = list(zip(_KINDS, config.test_apertures))
    x = _features_of(pairs, size=config.image_size, style=config.style, canonical=True)
    t = np.array([BODY_FORCE_CLASS[k] for k, _ in pairs], dtype=np.float64)
    return x, t, pairs


def fit_mlp(features: np.ndarray, targets: np.ndarray, config: MLPConfig) -> PaperMLP:
    """Train the network on given features (n, 6) and class targets (n,) by Levenberg-Marquardt."""
    x = _check_features(features)
    t = np.asarray(targets, dtype=np.float64)
    if t.shape != (x.shape[0],) or not np.all(np.isfinite(t)):
        raise ValueError(f"targets must be finite with shape ({x.shape[0]},), got {np.shape(targets)}")
    lo, hi = x.min(axis=0), x.max(axis=0)
    center = 0.5 * (lo + hi)
    half_range = np.where(hi - lo > 1e-9, 0.5 * (hi - lo), 0.5)

    network = _build_network(config.hidden)
    _nguyen_widrow(network, np.random.default_rng(config.seed))
    names = [name for name, _ in network.named_parameters()]
    shapes = [p.shape for p in network.parameters()]
    sizes = [p.numel() for p in network.parameters()]
    x_normalised = torch.from_numpy((x - center) / half_range)
    t_normalised = torch.from_numpy(_normalise_target(t))

    def residual(theta: torch.Tensor) -> torch.Tensor:
        params = {n: p.view(s) for n, p, s in zip(names, torch.split(theta, sizes), shapes)}
        return torch.func.functional_call(network, params, (x_normalised,)).squeeze(-1) - t_normalised

    theta0 = torch.cat([p.detach().reshape(-1) for p in network.parameters()])
    result = levenberg_marquardt(
        residual,
        theta0,
        max_iterations=config.max_iterations,
        tolerance=config.tolerance,
        min_grad=config.min_grad,
        mu=config.mu,
        mu_dec=config.mu_dec,
        mu_inc=config.mu_inc,
        mu_max=config.mu_max,
    )
    torch.nn.utils.vector_to_parameters(result.theta, network.parameters())
    network.requires_grad_(False)
    training = {
        "n_samples": int(x.shape[0]),
        "iterations": result.iterations,
        "stop_reason": result.stop_reason,
        "train_mse_normalised": result.sse / x.shape[0],
    }
    return PaperMLP(network, center, half_range, config, training)


def train_paper_mlp(seed: int | None = None, config: MLPConfig | None = None) -> PaperMLP:
    """Train the paper's MLP on the 13 canonical preshapes' extracted features.

    Args:
        seed: initialisation seed; overrides ``config.seed`` when given.
        config: an ``MLPConfig`` (default ``MLPConfig()``).
    """
    config = config or MLPConfig()
    if seed is not None:
        config = replace(config, seed=seed)
    x, t, _ = paper_training_set(config)
    return fit_mlp(x, t, config)


def paper_table(model: PaperMLP) -> dict:
    """The paper's test: outputs for the 5 test preshapes beside ``PAPER_Y``.

    Returns a dict with, per class in ``BODY_FORCE_CLASS`` order: ``kinds``,
    ``apertures``, ``features`` (5 x 6), ``target``, ``output`` (this model),
    ``paper_y``, ``abs_error``; and ``max_abs_error`` and ``all_within_0.25``.
    ``render_preshape`` ignores the aperture of ``line``, so the line test image is
    its training image; the other four are unseen apertures.
    """
    x, t, pairs = paper_test_set(model.config)
    y = model.predict(x)
    error = np.abs(y - t)
    return {
        "kinds": [k for k, _ in pairs],
        "apertures": [a for _, a in pairs],
        "features": x.round(4).tolist(),
        "target": t.tolist(),
        "output": y.round(4).tolist(),
        "paper_y": list(PAPER_Y),
        "abs_error": error.round(4).tolist(),
        "max_abs_error": float(error.max()),
        "all_within_0.25": bool(np.all(error <= 0.25)),
    }


def rounding_report(
    model: PaperMLP, n_images: int = 300, seed: int = 0, *, photo_fraction: float = 0.5
) -> dict:
    """Accuracy of rounding the output to the nearest class over generated images.

    Image i shows kind ``i mod 5`` (so classes are balanced) at an aperture drawn
    uniformly from [0, 1], rendered with ``canonical=False`` (random thickness,
    proportions, rotation, translation, scale) in style ``photo`` with
    probability ``photo_fraction``, else ``mask``; all draws come from
    ``np.random.default_rng(seed)``.

    An image on which the extractor raises ``ValueError`` (no hand found) counts
    as misclassified. Returns ``accuracy``, ``per_class`` and ``per_style``
    accuracies, ``extraction_failures``, the ``confusion`` counts (true kind ->
    predicted kind -> count) and the settings.
    """
    if not isinstance(n_images, (int, np.integer)) or n_images < 1:
        raise ValueError(f"n_images must be a positive integer, got {n_images!r}")
    if not 0.0 <= photo_fraction <= 1.0:
        raise ValueError(f"photo_fraction must be in [0, 1], got {photo_fraction!r}")
    from swarm_env.vision.features import extract_features
    from swarm_env.vision.preshapes import render_preshape

    rng = np.random.default_rng(seed)
    kinds, styles, predicted = [], [], []
    for i in range(n_images):
        kind = _KINDS[i % len(_KINDS)]
        aperture = float(rng.uniform(0.0, 1.0))
        style = "photo" if rng.random() < photo_fraction else "mask"
        image = render_preshape(
            kind, aperture, size=model.config.image_size, style=style, rng=rng, canonical=False
        )
        try:
            predicted.append(model.classify(extract_features(image))[0])
        except ValueError:
            # The extractor found no hand: the pipeline failed on this image, so it counts as wrong.
            predicted.append(None)
        kinds.append(kind)
        styles.append(style)
    correct = np.array([p == k for p, k in zip(predicted, kinds)])
    kinds_arr, styles_arr = np.array(kinds), np.array(styles)
    predicted_arr = np.array(predicted, dtype=object)

    def accuracy(mask: np.ndarray) -> float | None:
        return float(correct[mask].mean()) if mask.any() else None

    return {
        "n_images": n_images,
        "seed": seed,
        "photo_fraction": photo_fraction,
        "accuracy": float(correct.mean()),
        "per_class": {k: accuracy(kinds_arr == k) for k in _KINDS},
        "per_style": {s: accuracy(styles_arr == s) for s in ("mask", "photo")},
        "extraction_failures": int(sum(p is None for p in predicted)),
        "confusion": {k: {p: int(np.sum((kinds_arr == k) & (predicted_arr == p))) for p in _KINDS}
                      for k in _KINDS},
    }


def rounding_accuracy(
    model: PaperMLP, n_images: int = 300, seed: int = 0, *, photo_fraction: float = 0.5
) -> float:
    """Fraction of generated images whose rounded output is the right class (see ``rounding_report``)."""
    return rounding_report(model, n_images, seed, photo_fraction=photo_fraction)["accuracy"]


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


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description="Train the paper's MLP and print its test table as JSON.")
    parser.add_argument("--seed", type=int, default=0, help="weight-initialisation seed")
    parser.add_argument("--images", type=int, default=300, help="generated images for the rounding accuracy")
    parser.add_argument("--image-seed", type=int, default=0, help="seed of the generated images")
    parser.add_argument("--photo-fraction", type=float, default=0.5, help="share of photo-style images")
    parser.add_argument("--save", type=Path, default=None, help="also save the trained model here")
    args = parser.parse_args(argv)
    model = train_paper_mlp(seed=args.seed)
    result = {
        "config": asdict(model.config),
        "training": model.training,
        "table": paper_table(model),
        "rounding": rounding_report(model, args.images, args.image_seed, photo_fraction=args.photo_fraction),
    }
    if args.save is not None:
        result["saved"] = str(model.save(args.save))
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
