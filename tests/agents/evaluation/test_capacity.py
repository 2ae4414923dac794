"""swarm_env.agents.evaluation.capacity (the oracle restricted to m x m force modes) on a tiny swarm: its
unrestricted column is the oracle's own figure, the restriction costs what it should, the CLI."""

import json
import re

import numpy as np
import pytest

from swarm_env.agents.controllers.oracle import OracleController
from swarm_env.agents.evaluation import capacity
from swarm_env.agents.evaluation.episodes import evaluate_controller, held_out_set, summarise
from swarm_env.env import SwarmHandEnv
from swarm_env.task import EnvConfig

TINY = {"n_particles": 36, "max_episode_steps": 64}  # long enough for the basis to matter (~0.1 s an episode)


@pytest.fixture(scope="module")
def table():
    return capacity.capacity(EnvConfig(**TINY), (0, 1, 4), episodes=1)


def test_unrestricted_column_is_the_oracles_own_figure(table):
    cfg = EnvConfig(**TINY)
    specs = held_out_set(cfg.preshapes, 1, capacity.APERTURES, capacity.HELD_OUT_SEED)
    env = SwarmHandEnv(config=cfg, render_mode="rgb_array")
    own = summarise(evaluate_controller(env, OracleController(), specs), cfg.preshapes, success_iou=0.5)
    assert table[0] == {"all": own["mean_iou"], **own["per_class"]}  # the same episodes, exactly


def test_the_restriction_costs_what_it_should(table):
    assert list(table) == [0, 1, 4]
    for row in table.values():
        assert set(row) == {"all", *EnvConfig().preshapes}
        assert all(0.0 <= v <= 1.0 for v in row.values())
        assert row["all"] == pytest.approx(np.mean([v for k, v in row.items() if k != "all"]))  # 1 episode a class
    # 1 x 1 modes is one uniform force: the swarm can only drift, not form a shape
    # (measured: 0.17 against 0.35 with 4 x 4 modes and 0.44 unrestricted)
    assert table[4]["all"] > table[1]["all"] + 0.1
    assert table[0]["all"] > table[1]["all"] + 0.1


def test_cli_runs_prints_and_returns_the_table(capsys):
    tiny = {"n_particles": 36, "max_episode_steps": 4, "preshapes": ["line", "v"]}
    result = capacity.main(["--modes", "0,2", "--episodes", "2", "--env", json.dumps(tiny)])
    assert list(result) == [0, 2] and all(set(row) == {"all", "line", "v"} for row in result.values())
    lines = capsys.readouterr().out.splitlines()
    assert lines == [f"modes {m}: " + " ".join(f"{k} {v:.3f}" for k, v in row.items()) for m, row in result.items()]


@pytest.mark.parametrize("argv, message", [
    (["--modes", "3,x"], r"--modes: .*'x'"),
    (["--modes", ""], "--modes"),
    (["--modes", "-1"], r"--modes: .*-1"),
    (["--modes", "9"], r"--modes: .*<= 8"),
    (["--modes", "3,3"], r"--modes: .*twice"),
    (["--modes", "5", "--env", '{"region_grid": [4, 4]}'], r"--modes: .*<= 4"),
    (["--episodes", "0"], "--episodes: .*>= 1"),
    (["--env", "{n_particles: 36}"], "--env: not a JSON object"),
    (["--env", "[36]"], "--env: not a JSON object"),
    (["--env", '{"bogus": 1}'], "--env: .*bogus"),
    (["--env", '{"n_particles": 2}'], "--env: .*n_particles"),
])
def test_bad_arguments_are_a_clear_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        capacity.main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "usage:" in err
    assert re.search(message, err), err
