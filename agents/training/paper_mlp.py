"""Fitting the paper's MLP: its training and test preshapes, Levenberg-Marquardt, its table.

Tilki, Erkmen & Erkmen train the 6-5-1 network (``swarm_env.agents.controllers.mlp.PaperMLP``) on 13
hand preshapes (1 line, 3 u, 3 v, 3 two_curves, 3 line_curve) and test it on one preshape
per class at an unseen aperture; their printed test outputs are ``PAPER_Y``.

Here the same network is trained on features extracted by
``swarm_env.vision.features.extract_features`` from images drawn by
``swarm_env.vision.preshapes.render_preshape`` (not on hand-typed vectors), with
Levenberg-Marquardt as in MATLAB's ``trainlm`` (the toolbox default the paper
most likely used), in float64, deterministically under a seed. By default each preshape's
features also enter as ``MLPConfig.noise_copies`` noisy copies (``noisy_copies``), so that a hand
whose features lie a little off the 13 points is read by its nearest pattern rather than by
wherever the initial weights put it; ``MLPConfig(input_noise=0.0, noise_copies=0)`` is the
paper's fit on the 13 points alone.

``python -m swarm_env.agents.training.paper_mlp`` trains the model and prints the paper's test table and
the rounding accuracy over generated images as JSON.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from swarm_env.agents.controllers.mlp import (BODY_FORCE_CLASS, KINDS, N_FEATURES, MLPConfig, PaperMLP, build_network,
                                    check_features, normalise_target)

PAPER_Y: tuple[float, ...] = (1.0958, 4.8286, 9.9974, 15.0178, 20.2348)
"""The paper's test outputs, one per class in ``BODY_FORCE_CLASS`` order."""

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
    pairs = [(kind, a) for kind, row in zip(KINDS, config.train_apertures) for a in row]
    x = _features_of(pairs, size=config.image_size, style=config.style, canonical=True)
    t = np.array([BODY_FORCE_CLASS[k] for k, _ in pairs], dtype=np.float64)
    return x, t, pairs


def paper_test_set(config: MLPConfig) -> tuple[np.ndarray, np.ndarray, list[tuple[str, float]]]:
    """The 5 canonical test preshapes (one per class, unseen apertures): features, classes, pairs."""
    pairs = list(zip(KINDS, config.test_apertures))
    x = _features_of(pairs, size=config.image_size, style=config.style, canonical=True)
    t = np.array([BODY_FORCE_CLASS[k] for k, _ in pairs], dtype=np.float64)
    return x, t, pairs


# the noisy copies' own stream, apart from the Nguyen-Widrow draw that config.seed also seeds
_NOISE_STREAM = 1


def noisy_copies(features: np.ndarray, targets: np.ndarray, config: MLPConfig) -> tuple[np.ndarray, np.ndarray]:
    """The training set with ``config.noise_copies`` noisy copies of every row after it (see
    ``MLPConfig.input_noise``): features (n (1 + copies), 6), targets repeated. Drawn from
    ``np.random.default_rng((config.seed, 1))``; no copies when either setting is 0."""
    x = check_features(features)
    t = np.asarray(targets, dtype=np.float64)
    if config.input_noise == 0.0 or config.noise_copies == 0:
        return x, t
    rng = np.random.default_rng((config.seed, _NOISE_STREAM))
    copies = [x]
    for _ in range(config.noise_copies):
        shift = rng.uniform(0.0, config.input_noise, size=x.shape)
        copy = np.where(x > 0.5, x - shift, x + shift)
        copy[:, 5] = np.clip(x[:, 5] + rng.uniform(-config.input_noise, config.input_noise, size=len(x)), 0.0, 1.0)
        copies.append(copy)
    return np.vstack(copies), np.tile(t, config.noise_copies + 1)


def fit_mlp(features: np.ndarray, targets: np.ndarray, config: MLPConfig) -> PaperMLP:
    """Train the network on given features (n, 6) and class targets (n,), with their noisy copies
    (``noisy_copies``), by Levenberg-Marquardt."""
    x = check_features(features)
    t = np.asarray(targets, dtype=np.float64)
    if t.shape != (x.shape[0],) or not np.all(np.isfinite(t)):
        raise ValueError(f"targets must be finite with shape ({x.shape[0]},), got {np.shape(targets)}")
    x, t = noisy_copies(x, t, config)
    lo, hi = x.min(axis=0), x.max(axis=0)
    center = 0.5 * (lo + hi)
    half_range = np.where(hi - lo > 1e-9, 0.5 * (hi - lo), 0.5)

    network = build_network(config.hidden)
    _nguyen_widrow(network, np.random.default_rng(config.seed))
    names = [name for name, _ in network.named_parameters()]
    shapes = [p.shape for p in network.parameters()]
    sizes = [p.numel() for p in network.parameters()]
    x_normalised = torch.from_numpy((x - center) / half_range)
    t_normalised = torch.from_numpy(normalise_target(t))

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
    """Train the paper's MLP on the 13 canonical preshapes' extracted features (and their noisy
    copies, ``MLPConfig.noise_copies``).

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
        kind = KINDS[i % len(KINDS)]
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
        "per_class": {k: accuracy(kinds_arr == k) for k in KINDS},
        "per_style": {s: accuracy(styles_arr == s) for s in ("mask", "photo")},
        "extraction_failures": int(sum(p is None for p in predicted)),
        "confusion": {k: {p: int(np.sum((kinds_arr == k) & (predicted_arr == p))) for p in KINDS}
                      for k in KINDS},
    }


def rounding_accuracy(
    model: PaperMLP, n_images: int = 300, seed: int = 0, *, photo_fraction: float = 0.5
) -> float:
    """Fraction of generated images whose rounded output is the right class (see ``rounding_report``)."""
    return rounding_report(model, n_images, seed, photo_fraction=photo_fraction)["accuracy"]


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
