"""The force-mode action basis, its VecEnv wrapper, the action-repeat wrapper, and the oracle
restricted to the basis."""

import numpy as np
import pytest

from swarm_env.agents.controllers.actions import (ActionRepeatVecEnv, ModeActionVecEnv, force_modes, mode_fields,
                                                 region_forces)
from swarm_env.agents.controllers.oracle import OracleConfig, OracleController
from swarm_env.env import SwarmHandEnv
from swarm_env.sb3 import SwarmHandSB3VecEnv

SMALL = {"n_particles": 36, "max_episode_steps": 8}


def test_modes_are_the_smooth_cosine_fields():
    basis = force_modes(8, 8, 4)
    assert basis.shape == (128, 32) and basis.dtype == np.float32
    # Mode 0 of the x component is a uniform push in x, force 1 in every region, no y.
    np.testing.assert_allclose(basis[0::2, 0], 1.0)
    np.testing.assert_allclose(basis[1::2, 0], 0.0)
    # The modes are orthogonal (a DCT-II basis) and the first-order one is monotone across columns.
    gram = basis.T.astype(np.float64) @ basis
    np.testing.assert_allclose(gram - np.diag(np.diag(gram)), 0.0, atol=1e-5)
    first = basis[0::2, 2].reshape(8, 8)  # mode (u=0, v=1), x component
    assert np.all(np.diff(first, axis=1) < 0) and np.allclose(first, first[0])
    np.testing.assert_array_equal(mode_fields(8, 8, 4), basis[0::2, 0::2])
    assert np.abs(region_forces(np.full(32, 1.0), basis)).max() == 1.0  # clipped to the env's range


@pytest.mark.parametrize("modes", [0, 9, 2.5, True])
def test_bad_mode_counts_are_named(modes):
    with pytest.raises(ValueError, match="modes"):
        force_modes(8, 8, modes)


def test_wrapper_steps_the_env_with_the_mapped_forces():
    inner = SwarmHandSB3VecEnv(num_envs=2, **SMALL)
    venv = ModeActionVecEnv(inner, 8, 8, 2)
    assert venv.action_space.shape == (8,)
    venv.seed(3)
    venv.reset()
    coefficients = np.array([[0.5, -0.2, 0, 0, 0, 0, 0.3, 0], [0, 0, 0, 0, 0, 0, 0, 0]], np.float32)
    venv.step(coefficients)
    np.testing.assert_allclose(inner.venv._actions, region_forces(coefficients, venv.basis), atol=1e-7)


def test_oracle_restricted_to_modes_acts_within_their_span():
    env = SwarmHandEnv(**SMALL)
    env.reset(seed=1)
    fields = mode_fields(8, 8, 2).astype(np.float64)
    gentle = OracleConfig(gain=5.0)  # small forces: nothing is clipped
    action = OracleController(gentle, fields=fields).act(env).reshape(64, 2).astype(np.float64)
    assert 0.0 < np.abs(action).max() < 1.0
    coefficients, *_ = np.linalg.lstsq(fields, action, rcond=None)
    np.testing.assert_allclose(fields @ coefficients, action, atol=1e-5)
    free = OracleController(gentle).act(env).reshape(64, 2)
    coefficients, *_ = np.linalg.lstsq(fields, free, rcond=None)
    assert np.abs(fields @ coefficients - free).max() > 1e-2  # the unrestricted oracle is not smooth


def test_action_repeat_matches_a_hand_rolled_loop():
    """Every wrapped step = the same action held on an identical raw env until `repeat` steps
    or an episode end, rewards summed; 10-step episodes with repeat 4: holds of 4, 4, 2."""
    options = {"n_particles": 36, "max_episode_steps": 10}
    raw, wrapped = (SwarmHandSB3VecEnv(num_envs=2, **options) for _ in range(2))
    for venv in (raw, wrapped):
        venv.seed(5)
    repeated = ActionRepeatVecEnv(wrapped, 4)
    np.testing.assert_array_equal(repeated.reset(), raw.reset())
    rng = np.random.default_rng(0)
    holds = []
    for _ in range(6):  # two episodes
        action = rng.uniform(-1, 1, (2, raw.action_space.shape[0])).astype(np.float32)
        total, held = np.zeros(2, np.float32), 0
        while held < 4:
            obs, rewards, dones, infos = raw.step(action)
            total += rewards
            held += 1
            if dones.any():
                break
        holds.append(held)
        got_obs, got_rewards, got_dones, got_infos = repeated.step(action)
        np.testing.assert_array_equal(got_obs, obs)
        np.testing.assert_array_equal(got_rewards, total)
        np.testing.assert_array_equal(got_dones, dones)
        for got, want in zip(got_infos, infos):
            assert set(got) == set(want) and got["iou"] == want["iou"]
            if "terminal_observation" in want:
                np.testing.assert_array_equal(got["terminal_observation"], want["terminal_observation"])
                assert got["TimeLimit.truncated"] is want["TimeLimit.truncated"] is True
    assert holds == [4, 4, 2, 4, 4, 2]
    assert got_dones.all() and all("terminal_observation" in info for info in got_infos)
    raw.close()
    repeated.close()


@pytest.mark.parametrize("repeat", [0, -2, 1.5, True])
def test_bad_repeats_are_named(repeat):
    venv = SwarmHandSB3VecEnv(num_envs=1, **SMALL)
    with pytest.raises(ValueError, match="repeat"):
        ActionRepeatVecEnv(venv, repeat)
    venv.close()
