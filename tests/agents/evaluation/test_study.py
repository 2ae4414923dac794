"""The study summary: IQM, the stratified bootstrap (against hand-computed distributions), and
run folders grouped by arm with bad input named."""

import json

import numpy as np
import pytest

from swarm_env.agents.evaluation import study

KINDS = ("line", "u")
HELD_OUT = {"kinds": list(KINDS), "n_episodes": 4, "episodes": []}


def test_iqm_drops_the_outer_quartiles():
    assert study.iqm([0.4, 0.1, 0.3, 0.2]) == pytest.approx(0.25)  # mean of 0.2, 0.3
    assert study.iqm([[1.0, 2.0, 3.0], [4.0, 5.0, 100.0]]) == pytest.approx(3.5)  # cut 1 of 6 each end
    assert study.iqm([0.0, 1.0]) == pytest.approx(0.5)  # int(0.5) = 0: nothing cut
    with pytest.raises(ValueError, match="no scores"):
        study.iqm([])


def test_bootstrap_of_two_runs_spans_both():
    # One task, runs 0 and 1: resamples {0,0}, {0,1}, {1,0}, {1,1} -> IQM 0, 0.5, 0.5, 1.
    value, (low, high), samples = study.stratified_bootstrap_iqm(np.array([[0.0], [1.0]]), reps=4000)
    assert value == 0.5 and (low, high) == (0.0, 1.0)
    assert np.mean(samples == 0.5) == pytest.approx(0.5, abs=0.04)


def test_bootstrap_resamples_each_class_on_its_own():
    # Runs (0.2, 0.6) and (0.4, 0.8) over classes (A, B). Resampling within each class, the IQM
    # of the 4 scores is (max of A's pair + min of B's pair) / 2: 0.4 w.p. 3/16, 0.5 w.p.
    # 10/16, 0.6 w.p. 3/16. Resampling whole runs would give 0.5 w.p. 1/2 only.
    scores = np.array([[0.2, 0.6], [0.4, 0.8]])
    value, (low, high), samples = study.stratified_bootstrap_iqm(scores, reps=4000, seed=1)
    assert value == pytest.approx(0.5)
    assert (low, high) == pytest.approx((0.4, 0.6))
    for level, p in ((0.4, 3 / 16), (0.5, 10 / 16), (0.6, 3 / 16)):
        assert np.mean(np.isclose(samples, level)) == pytest.approx(p, abs=0.04)
    again = study.stratified_bootstrap_iqm(scores, reps=4000, seed=1)
    assert again[1] == (low, high) and np.array_equal(again[2], samples)  # seeded


def test_identical_runs_have_a_point_interval():
    scores = np.array([[0.3, 0.7, 0.5]] * 3)
    value, interval, _ = study.stratified_bootstrap_iqm(scores, reps=200)
    assert value == pytest.approx(0.5) and interval == pytest.approx((0.5, 0.5))


@pytest.mark.parametrize("scores, reps, match", [
    (np.zeros(3), 10, "matrix"), (np.zeros((0, 2)), 10, "matrix"), (np.array([[np.nan]]), 10, "finite"),
    (np.zeros((2, 2)), 0, "reps"),
])
def test_bad_bootstrap_input(scores, reps, match):
    with pytest.raises(ValueError, match=match):
        study.stratified_bootstrap_iqm(scores, reps=reps)


def fake_run(root, name, per_class, wall=60.0, repeat=1, held_out=HELD_OUT):
    run = root / name
    (run / "report").mkdir(parents=True)
    scores = {"mean_iou": float(np.mean(list(per_class.values()))), "per_class": per_class}
    (run / "report" / "report.json").write_text(json.dumps({"held_out": held_out, "controllers": {"ppo": scores}}))
    history = [{"timesteps": 0, "wall_s": 0.0, "mean_final_iou": 0.1},
               {"timesteps": 1000, "wall_s": wall, "mean_final_iou": scores["mean_iou"]}]
    (run / "metrics.json").write_text(json.dumps({"ppo": {"timesteps": 1000, "eval_history": history,
                                                          "sessions": [{"wall_s": wall}]}}))
    (run / "config.json").write_text(json.dumps({"train": {"action_repeat": repeat}, "env": {}}))
    return run


def test_study_groups_seeds_into_arms(tmp_path, capsys):
    runs = [fake_run(tmp_path, "base_seed0", {"line": 0.8, "u": 0.4}),
            fake_run(tmp_path, "base_seed1", {"line": 0.6, "u": 0.2}),
            fake_run(tmp_path, "repeat4_seed0", {"line": 0.9, "u": 0.7}, wall=30.0, repeat=4)]
    result = study.main([str(r) for r in runs] + ["--json", "--reps", "500", "--curves", str(tmp_path / "c.png")])
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(result))
    base, repeat = result["arms"]["base"], result["arms"]["repeat4"]
    assert base["seeds"] == 2 and repeat["seeds"] == 1
    assert base["iqm"] == pytest.approx(0.5)  # sorted 0.2 0.4 0.6 0.8 -> mean of 0.4, 0.6
    assert base["mean"] == pytest.approx(0.5) and base["per_run_mean"] == pytest.approx([0.6, 0.4])
    assert base["per_class"] == pytest.approx({"line": 0.7, "u": 0.3})
    assert base["iqm_ci95"][0] <= 0.5 <= base["iqm_ci95"][1]
    assert repeat["iqm"] == pytest.approx(0.8) and repeat["iqm_ci95"] == pytest.approx([0.8, 0.8])
    assert repeat["env_steps"] == [4000] and repeat["decisions"] == [1000] and repeat["wall_s"] == [30.0]
    assert base["curves"] == [str(runs[0] / "metrics.json"), str(runs[1] / "metrics.json")]
    assert (tmp_path / "c.png").is_file()
    study.main([str(r) for r in runs])
    table = capsys.readouterr().out
    assert "base" in table and "0.500 [" in table and "4000 env steps in 30 s" in table


def test_study_refuses_mixed_held_out_sets_and_missing_reports(tmp_path, capsys):
    one = fake_run(tmp_path, "a_seed0", {"line": 0.8, "u": 0.4})
    other = fake_run(tmp_path, "b_seed0", {"line": 0.8, "u": 0.4}, held_out={**HELD_OUT, "n_episodes": 8})
    with pytest.raises(ValueError, match="different held-out sets"):
        study.study([one, other])
    (one / "report" / "report.json").unlink()
    with pytest.raises(SystemExit, match="no eval.py report.*eval.py --run"):
        study.main([str(one)])


def test_a_record_from_before_the_targets_field_compares_equal_to_a_new_one(tmp_path):
    episodes = [{"kind": "line", "aperture": 0.5, "seed": 10000}]
    old = fake_run(tmp_path, "a_seed0", {"line": 0.8, "u": 0.4}, held_out={**HELD_OUT, "episodes": episodes})
    new = fake_run(tmp_path, "b_seed0", {"line": 0.6, "u": 0.4},
                   held_out={**HELD_OUT, "targets": "preshapes", "episodes": [{**episodes[0], "hand_seed": None}]})
    assert set(study.study([old, new])["arms"]) == {"a", "b"}
    hands = fake_run(tmp_path, "c_seed0", {"line": 0.6, "u": 0.4},
                     held_out={**HELD_OUT, "targets": "hands", "episodes": [{**episodes[0], "hand_seed": 100}]})
    with pytest.raises(ValueError, match="different held-out sets"):
        study.study([old, hands])


def test_a_file_that_is_not_a_record_is_named(tmp_path):
    bad = tmp_path / "x_seed0.json"
    bad.write_text(json.dumps({"run": "x_seed0", "held_out": HELD_OUT}))
    with pytest.raises(ValueError, match=r"x_seed0.json is not a study record.*'learners', 'controllers'"):
        study.study([bad])
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="x_seed0.json is not a study record"):
        study.study([bad])
