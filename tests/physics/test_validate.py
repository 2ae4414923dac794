"""Dam-break validation (coarse, to stay quick) and the validate CLI."""

import json
from pathlib import Path

import numpy as np
import pytest

from swarm_env.physics import validate

EXPERIMENT_CSV = Path(__file__).resolve().parent / "data" / "dam_break_koshizuka_oka.csv"
"""The project's Koshizuka & Oka data (shared/data/), shipped with the tests."""


@pytest.fixture(scope="module")
def coarse():
    return validate.dam_break(dx=0.06)


def test_coarse_dam_break_follows_the_experiment(coarse):
    assert coarse["finite"]
    assert coarse["particles"] == 17 * 33
    assert coarse["T"][0] == 0.0 and coarse["T"][-1] >= validate.T_MAX
    assert len(coarse["T"]) == len(coarse["front"])
    assert coarse["front"][0] == pytest.approx(1.0)
    # the surge only advances, and stays in the tank
    assert np.all(np.diff(coarse["front"]) > -0.02) and max(coarse["front"]) < 4.0 / coarse["column_width"]
    assert len(coarse["rel_error"]) == 6
    assert coarse["mean_rel_error"] <= 0.089  # PySPH 1.0b2's own dam_break_2d: 8.9 %
    assert coarse["mean_rel_error"] == pytest.approx(np.mean(coarse["rel_error"]), abs=1e-6)


def test_error_measure_is_relative_to_the_experiment():
    t = np.array([0.0, 1.0, 2.0])
    z = np.array([1.0, 1.5, 2.0])
    # an experiment far from any dam break: the error must be large
    result = validate.dam_break(dx=0.12, t_max=2.0, experiment=(t, 3.0 * z))
    assert result["mean_rel_error"] > 0.4


def test_embedded_experiment_matches_the_csv():
    """The table validate embeds (so an installed package can validate) is the data file, exactly."""
    t, z = validate.load_experiment(EXPERIMENT_CSV)
    t0, z0 = validate.load_experiment()
    assert len(t) == 9 and t[0] == 0.0 and np.all(np.diff(t) > 0)
    np.testing.assert_array_equal(t, t0)
    np.testing.assert_array_equal(z, z0)


def test_cli_prints_one_json_object_and_saves_png(tmp_path, capsys):
    png = tmp_path / "front.png"
    validate.main(["dam_break", "--json", "--dx", "0.12", "--png", str(png)])
    out = capsys.readouterr().out.strip()
    result = json.loads(out)
    for key in ("T", "front", "particles", "steps", "seconds", "mean_rel_error"):
        assert key in result
    assert isinstance(result["T"], list) and isinstance(result["front"], list)
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"


def test_convergence_recovers_a_known_order_and_limit(monkeypatch):
    # fronts Z_dx(T) = Z*(T) + 0.5 dx^1.5 T: order 1.5, limit Z*
    t = np.linspace(0.0, 2.5, 51)
    t_exp, z_exp = validate.load_experiment()
    keep = (t_exp > 0) & (t_exp <= validate.T_MAX)

    def fake(dx, t_max, samples_per_unit_t):
        front = 1.0 + 0.4 * t + 0.5 * dx ** 1.5 * t
        return {"T": t.tolist(), "front": front.tolist(), "particles": 1, "steps": 1, "seconds": 0.0,
                "mean_rel_error": 0.0, "max_rel_error": 0.0, "T_experiment": t_exp[keep].tolist(),
                "front_experiment": z_exp[keep].tolist(),
                "front_at_experiment": np.interp(t_exp[keep], t, front).tolist()}

    monkeypatch.setattr(validate, "dam_break", fake)
    result = validate.convergence((0.4, 0.2, 0.1))
    assert result["observed_order"][0] == pytest.approx(1.5, rel=1e-9)
    limit = 1.0 + 0.4 * t_exp[keep]
    assert np.allclose(result["extrapolated_front_at_experiment"], limit, atol=1e-6)
    assert result["extrapolated_mean_rel_error"] == pytest.approx(np.mean(np.abs(limit - z_exp[keep]) / z_exp[keep]),
                                                                  abs=1e-6)
    with pytest.raises(ValueError, match="ratio"):
        validate.convergence((0.4, 0.2, 0.05))
    with pytest.raises(ValueError, match="decreasing"):
        validate.convergence((0.1, 0.2))
