"""The paper's supervised MLP: Levenberg-Marquardt, training, the paper's test table, save/load."""

import numpy as np
import pytest
import torch

from swarm_env.agents.controllers.mlp import BODY_FORCE_CLASS, MLPConfig, PaperMLP
from swarm_env.agents.training.paper_mlp import (PAPER_Y, fit_mlp, levenberg_marquardt, noisy_copies, paper_table,
                                                 paper_training_set, rounding_report, train_paper_mlp)

KINDS = tuple(BODY_FORCE_CLASS)


def _paper_pattern(kind: str, aperture: float) -> list[float]:
    """The paper's matrix P column for a kind (NOTES.md)."""
    return {
        "line": [1, 0, 0, 0, 0, 0],
        "u": [0, 1, 0, 0, 0, aperture],
        "v": [0, 0, 1, 0, 0, aperture],
        "two_curves": [0, 0, 0, 1, 1, aperture],
        "line_curve": [1, 0, 0, 0, 1, aperture],
    }[kind]


@pytest.fixture(scope="module")
def model() -> PaperMLP:
    return train_paper_mlp(seed=0)


def test_lm_solves_linear_least_squares():
    rng = np.random.default_rng(3)
    a = torch.from_numpy(rng.normal(size=(20, 4)))
    b = torch.from_numpy(rng.normal(size=20))
    result = levenberg_marquardt(lambda th: a @ th - b, torch.zeros(4, dtype=torch.float64), min_grad=1e-12)
    expected = torch.linalg.lstsq(a, b).solution
    assert torch.allclose(result.theta, expected, atol=1e-9)
    # At the exact minimiser no step lowers the error any more: either stop is convergence.
    assert result.stop_reason in ("min_grad", "mu_max")


def test_lm_solves_rosenbrock():
    def residual(th):
        return torch.stack([10.0 * (th[1] - th[0] ** 2), 1.0 - th[0]])

    result = levenberg_marquardt(residual, torch.tensor([-1.2, 1.0], dtype=torch.float64), tolerance=1e-24)
    assert result.stop_reason in ("tolerance", "min_grad")
    assert torch.allclose(result.theta, torch.tensor([1.0, 1.0], dtype=torch.float64), atol=1e-10)
    assert result.iterations < 100


def test_lm_fits_a_known_tanh_network():
    # Data from a 1-2-1 tanh network; LM from a nearby start must recover a zero-error fit.
    x = torch.linspace(-2.0, 2.0, 25, dtype=torch.float64)
    truth = torch.tensor([1.5, -0.7, 0.4, 0.3, 2.0, -1.0, 0.2], dtype=torch.float64)

    def net(th):
        hidden = torch.tanh(th[0:2, None] * x[None, :] + th[2:4, None])
        return th[4:6] @ hidden + th[6]

    y = net(truth)
    result = levenberg_marquardt(lambda th: net(th) - y, truth + 0.3, tolerance=1e-20)
    assert result.stop_reason == "tolerance"
    assert result.sse / x.numel() <= 1e-20


def test_fit_on_paper_pattern_vectors_separates_classes():
    config = MLPConfig()
    pairs = [(k, a) for k, row in zip(KINDS, config.train_apertures) for a in row]
    x = np.array([_paper_pattern(k, a) for k, a in pairs], dtype=np.float64)
    t = np.array([BODY_FORCE_CLASS[k] for k, _ in pairs])
    fitted = fit_mlp(x, t, config)
    assert len(pairs) == 13
    assert fitted.training["stop_reason"] == "tolerance"
    np.testing.assert_allclose(fitted.predict(x), t, atol=1e-3)
    x_test = np.array([_paper_pattern(k, a) for k, a in zip(KINDS, config.test_apertures)])
    assert fitted.classify(x_test) == list(KINDS)


def test_paper_class_pattern_reproduced(model):
    table = paper_table(model)
    assert table["kinds"] == list(KINDS)
    assert table["paper_y"] == list(PAPER_Y)
    errors = np.abs(np.array(table["output"]) - np.array(table["target"]))
    assert np.all(errors <= 0.25), table
    assert table["all_within_0.25"]
    assert model.training["n_samples"] == 13 * (1 + MLPConfig().noise_copies)


def test_noisy_copies_move_each_entry_towards_its_pattern_boundary_within_the_amplitude():
    config = MLPConfig(input_noise=0.2, noise_copies=5, seed=3)
    x = np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0, 1.0, 0.95], [0.3, 0.7, 0.5, 0.0, 1.0, 0.5]])
    t = np.array([1.0, 15.0, 5.0])
    xa, ta = noisy_copies(x, t, config)
    assert xa.shape == (18, 6) and np.array_equal(ta, np.tile(t, 6))
    assert np.array_equal(xa[:3], x)
    copies = xa[3:].reshape(5, 3, 6)
    shift = copies[..., :5] - x[None, :, :5]
    inward = np.where(x[None, :, :5] > 0.5, -shift, shift)  # towards 0.5
    assert np.all(inward >= 0.0) and np.all(inward <= 0.2) and inward.max() > 0.1
    aperture = copies[..., 5] - x[None, :, 5]
    assert np.all(np.abs(aperture) <= 0.2 + 1e-12) and aperture.min() < 0.0 < aperture.max()
    assert np.all(copies[..., 5] >= 0.0) and np.all(copies[..., 5] <= 1.0)
    assert (copies[:, 1, 5] == 1.0).any()  # aperture 0.95 + U(-0.2, 0.2), clipped
    again, _ = noisy_copies(x, t, config)
    assert np.array_equal(again, xa)
    other, _ = noisy_copies(x, t, MLPConfig(input_noise=0.2, noise_copies=5, seed=4))
    assert not np.array_equal(other, xa)
    for none in (MLPConfig(input_noise=0.0), MLPConfig(noise_copies=0)):
        plain, plain_t = noisy_copies(x, t, none)
        assert np.array_equal(plain, x) and np.array_equal(plain_t, t)


def test_the_paper_fit_alone_and_with_noisy_copies():
    """input_noise 0 is the paper's fit on the 13 points; the copies keep the paper's table and
    read features 0.15 off their pattern as its class (a mixed reading, as the independent
    renderer's hands give), which the 13 points alone leave to the weights' start (seed 0 misreads
    6 % of them; seeds 1-3 6-8 %)."""
    x0, t0, _ = paper_training_set(MLPConfig())
    exact = train_paper_mlp(seed=0, config=MLPConfig(input_noise=0.0, noise_copies=0))
    assert exact.training["n_samples"] == 13 and exact.training["stop_reason"] == "tolerance"
    noisy = train_paper_mlp(seed=0)
    assert noisy.training["stop_reason"] == "tolerance"
    np.testing.assert_allclose(noisy.predict(x0), t0, atol=1e-3)
    assert paper_table(noisy)["all_within_0.25"]
    rng = np.random.default_rng(0)
    off = np.repeat(x0, 20, axis=0)
    off[:, :5] = np.where(off[:, :5] > 0.5, off[:, :5] - 0.15, off[:, :5] + 0.15) + rng.uniform(-0.02, 0.02, (len(off), 5))
    kinds = [KINDS[[BODY_FORCE_CLASS[k] for k in KINDS].index(c)] for c in np.repeat(t0, 20)]
    assert noisy.classify(off) == kinds
    assert exact.classify(off) != kinds


def test_training_is_deterministic_under_seed(model):
    x = np.random.default_rng(0).uniform(0.0, 1.0, size=(50, 6))
    again = train_paper_mlp(seed=0)
    assert np.array_equal(model.predict(x), again.predict(x))
    other = train_paper_mlp(seed=1)
    assert not np.array_equal(model.predict(x), other.predict(x))
    assert other.config.seed == 1


def test_save_load_round_trip(model, tmp_path):
    path = model.save(tmp_path / "sub" / "mlp.pt")
    loaded = PaperMLP.load(path)
    x = np.random.default_rng(1).uniform(0.0, 1.0, size=(20, 6))
    assert np.array_equal(loaded.predict(x), model.predict(x))
    assert loaded.config == model.config
    assert loaded.training == model.training
    assert loaded.classify(x) == model.classify(x)


def test_a_file_from_before_the_noisy_copies_loads_as_the_fit_it_was(model, tmp_path):
    path = model.save(tmp_path / "mlp.pt")
    payload = torch.load(path, weights_only=True)
    for name in ("input_noise", "noise_copies"):
        del payload["config"][name]
    torch.save(payload, path)
    loaded = PaperMLP.load(path)
    assert (loaded.config.input_noise, loaded.config.noise_copies) == (0.0, 0)
    x = np.random.default_rng(1).uniform(0.0, 1.0, size=(20, 6))
    assert np.array_equal(loaded.predict(x), model.predict(x))


def test_load_errors_name_the_path(tmp_path):
    missing = tmp_path / "missing.pt"
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        PaperMLP.load(missing)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="corrupt.pt"):
        PaperMLP.load(corrupt)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(ValueError, match="foreign.pt"):
        PaperMLP.load(foreign)


def test_predict_shapes_and_bad_input(model):
    row = np.full(6, 0.5)
    assert model.predict(row).shape == (1,)
    assert model.predict(np.tile(row, (4, 1))).shape == (4,)
    for bad in (np.zeros(5), np.zeros((2, 7)), np.zeros((0, 6)), np.zeros((2, 3, 6)), [["a"] * 6]):
        with pytest.raises(ValueError, match="shape|numeric"):
            model.predict(bad)
    with pytest.raises(ValueError, match="NaN"):
        model.predict(np.array([0.0, 0.0, np.nan, 0.0, 0.0, 0.0]))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"hidden": 0}, "hidden"),
        ({"seed": -1}, "seed"),
        ({"style": "sketch"}, "style"),
        ({"test_apertures": (0.0, 0.5, 0.35, 0.35, 0.65)}, "test_apertures"),
        ({"train_apertures": ((0.0,),) * 4}, "train_apertures"),
        ({"mu_dec": 1.5}, "mu_dec"),
        ({"test_apertures": 0.5}, "test_apertures"),
        ({"tolerance": float("nan")}, "tolerance"),
        ({"input_noise": 0.5}, "input_noise"),
        ({"input_noise": -0.1}, "input_noise"),
        ({"noise_copies": -1}, "noise_copies"),
        ({"noise_copies": 2.0}, "noise_copies"),
    ],
)
def test_config_validation(kwargs, field):
    with pytest.raises(ValueError, match=field):
        MLPConfig(**kwargs)


def test_rounding_report_is_consistent(model):
    report = rounding_report(model, n_images=10, seed=5)
    total = sum(sum(row.values()) for row in report["confusion"].values()) + report["extraction_failures"]
    correct = sum(report["confusion"][k][k] for k in KINDS)
    assert total == 10
    assert report["accuracy"] == correct / 10
    assert rounding_report(model, n_images=10, seed=5) == report
