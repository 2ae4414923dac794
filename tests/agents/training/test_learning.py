"""Reward-only PPO learns something measurable within a CI budget, and learning curves are drawn.

The sub-task is the easiest the env offers: only ``line`` targets, a small swarm, short
episodes (env options), with the distance shaping term. PPO sees no oracle, no demonstration
and no target map; it must beat the zero controller on eval.py's held-out set by a margin.
"""

import json

import numpy as np
import pytest

import eval as eval_script
import train
from swarm_env.agents.evaluation.evaluate import EvalConfig
from swarm_env.agents.training import curves
from swarm_env.agents.training.config import TrainConfig

# 8 substeps: 10.6 ms per env step, so that 40 steps give the small swarm time to stretch.
LINE_ENV = {"preshapes": ("line",), "n_particles": 36, "max_episode_steps": 40, "substeps": 8,
            "reward_shaping": 2.0}
MARGIN = 0.08
"""How far above the zero controller's held-out mean final IoU (0.213) the trained PPO must be
(measured: 0.375, 0.341, 0.321 at seeds 0, 1, 2 with 30k steps; with the derived 4 substeps
0.25 even after 60k steps)."""


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    cfg = TrainConfig(out=str(tmp_path_factory.mktemp("learn")), name="line_seed0", algo="ppo", seed=0,
                      total_timesteps=30_000, num_envs=8, n_steps=64, batch_size=256, n_epochs=5,
                      net_arch=(64, 64), action_modes=2, action_repeat=1, eval_every=10_000, eval_episodes=8,
                      checkpoint_every=0, progress_bar=False, env=LINE_ENV)
    metrics = train.main(cfg)
    report = eval_script.main(EvalConfig(run=str(cfg.run_dir), controllers="zero,ppo", episodes=8, video=False))
    return cfg, metrics, report


def test_reward_only_ppo_beats_the_zero_controller_on_line_targets(learned):
    cfg, metrics, report = learned
    zero, ppo = report["controllers"]["zero"], report["controllers"]["ppo"]
    assert ppo["trained_from"] == "reward" and zero["trained_from"] == "none"
    assert ppo["mean_iou"] > zero["mean_iou"] + MARGIN, (ppo["mean_iou"], zero["mean_iou"])
    history = metrics["ppo"]["eval_history"]
    assert [h["timesteps"] for h in history] == [0, 10_000, 20_000, 30_000]
    assert history[-1]["mean_final_iou"] > history[0]["mean_final_iou"]


def test_learning_curve_figure(learned, tmp_path):
    cfg, _, report = learned
    seed1 = cfg.run_dir.with_name("line_seed1")
    seed1.mkdir()
    # A second "seed" with a shifted history: the group's band must come from both.
    metrics = json.loads((cfg.run_dir / "metrics.json").read_text())
    for h in metrics["ppo"]["eval_history"]:
        h["mean_final_iou"] += 0.1
    (seed1 / "metrics.json").write_text(json.dumps(metrics))
    assert list(curves.group_runs([cfg.run_dir, seed1])) == ["line"]
    x, mean, std = curves.group_curve([curves.read_history(p) for p in (cfg.run_dir, seed1)], "timesteps")
    assert list(x) == [0, 10_000, 20_000, 30_000]
    np.testing.assert_allclose(std, 0.05, atol=1e-9)
    report_path = tmp_path / "report.json"
    report_path.write_text(json.dumps(report, default=str))
    refs = curves.read_references(str(report_path), {"oracle": 0.93})
    assert refs == {"oracle": 0.93}  # the report has zero and ppo only: no mlp or dagger line
    out = curves.main([str(cfg.run_dir), str(seed1), "--out", str(tmp_path / "curve.png"),
                       "--reference", str(report_path), "--ref", "mlp=0.43", "--ref", "oracle=0.93"])
    assert out.is_file() and out.stat().st_size > 10_000


def test_curves_bad_input_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit, match="no metrics.json"):
        curves.main([str(tmp_path), "--out", str(tmp_path / "x.png")])
    (tmp_path / "metrics.json").write_text(json.dumps({"mlp": {}}))
    with pytest.raises(SystemExit, match="no eval_history of apg or ppo"):
        curves.main([str(tmp_path), "--out", str(tmp_path / "x.png")])
    with pytest.raises(SystemExit):
        curves.main([str(tmp_path), "--ref", "oracle"])
    assert "--ref must be name=iou" in capsys.readouterr().err
