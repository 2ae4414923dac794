"""SwarmHand-v0 against Gymnasium's and SB3's checkers, determinism, pickling, fuzzing and
the calibration of the task (ideal placement and the oracle)."""

import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import cv2
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import swarm_env
from swarm_env.agents.controllers.oracle import OracleController
from swarm_env.task import goal_sites
from swarm_env import task
from swarm_env.env import SwarmHandEnv
from swarm_env.vision.preshapes import PRESHAPES
from swarm_env.sb3 import SwarmHandSB3VecEnv
from swarm_env.vector import SwarmHandVectorEnv

SMALL = dict(n_particles=64, max_episode_steps=12)


def rollout(env, actions, seed, options=None):
    obs, info = env.reset(seed=seed, options=options)
    trace = [(obs, 0.0, info)]
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        trace.append((obs, reward, info))
    return trace


def assert_same_trace(a, b):
    assert len(a) == len(b)
    for (obs_a, rew_a, info_a), (obs_b, rew_b, info_b) in zip(a, b):
        np.testing.assert_array_equal(obs_a, obs_b)
        assert rew_a == rew_b
        assert info_a == info_b


def test_gymnasium_checker_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # through gym.make, so the checker also rebuilds the env for every render mode
        gym_check_env(gym.make("SwarmHand-v0", render_mode="rgb_array", **SMALL).unwrapped)
        gym_check_env(gym.make("SwarmHand-v0").unwrapped)


def test_sb3_checker_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(SwarmHandEnv(**SMALL))


def test_gym_make_from_a_bare_process():
    code = ("import gymnasium as gym; env = gym.make('swarm_env:SwarmHand-v0'); "
            "obs, _ = env.reset(seed=0); print(obs.shape, env.spec.max_episode_steps)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    cfg = task.EnvConfig()
    assert out.stdout.split("\n")[0] == f"({cfg.observation_dim},) {cfg.max_episode_steps}"


def test_spaces_match_the_documented_layout():
    env = SwarmHandEnv()
    cfg = env.config
    assert env.action_space.shape == (2 * 8 * 8,) and env.action_space.dtype == np.float32
    assert env.observation_space.shape == (6 + 16 * 16 + 6,) == (cfg.observation_dim,)
    obs, info = env.reset(seed=3, options={"preshape": "v", "aperture": 0.7})
    np.testing.assert_array_equal(obs[:6], env.target.features)
    occupancy = obs[6:6 + 256].reshape(16, 16)
    # half the swarm's covered area in cells: 0.5 * fluid_area_fraction * 16^2
    assert occupancy.sum() == pytest.approx(0.5 * cfg.fluid_area_fraction * 256, rel=1e-5)
    assert occupancy[0].sum() == 0 and occupancy[:, 0].sum() == 0  # the block starts inside
    assert obs in env.observation_space
    assert info["preshape"] == "v" and info["aperture"] == 0.7
    with_target = SwarmHandEnv(target_in_obs=True)
    obs, _ = with_target.reset(seed=3, options={"preshape": "v", "aperture": 0.7})
    assert obs.shape == (6 + 256 + 6 + 256,)
    np.testing.assert_array_equal(obs[-256:], with_target.target.target_map)


def test_velocity_map_is_each_cells_mean_velocity_over_a_fifth_of_the_terminal_speed():
    env = SwarmHandEnv(velocity_in_obs=True, target_in_obs=True)
    cfg, g = env.config, env.config.obs_grid
    obs, _ = env.reset(seed=4)
    assert obs.shape == (6 + g * g + 6 + g * g + 2 * g * g,) == (cfg.observation_dim,)
    assert not obs[-2 * g * g:].any()  # the block starts at rest
    assert env.observation_space.low[-2 * g * g:].min() == -1.0
    rng = np.random.default_rng(1)
    for _ in range(6):
        obs, *_ = env.step(rng.uniform(-1, 1, 128))
    pos, vel = env.particles
    cell = np.minimum((pos / (cfg.box_size / g)).astype(int), g - 1)
    flat = cell[:, 1] * g + cell[:, 0]
    count = np.bincount(flat, minlength=g * g)
    expected = np.zeros((2, g * g))
    for c in range(2):
        mean = np.bincount(flat, weights=vel[:, c], minlength=g * g) / np.maximum(count, 1)
        expected[c] = np.clip(mean / (0.2 * cfg.max_speed), -1.0, 1.0)
    np.testing.assert_allclose(obs[-2 * g * g:], expected.ravel(), atol=1e-6)
    assert (obs[-2 * g * g:] != 0).sum() > 10 and obs in env.observation_space
    np.testing.assert_array_equal(obs[6 + g * g + 6:6 + 2 * g * g + 6], env.target.target_map)


def test_same_task_ignores_only_the_observation_options():
    assert task.same_task(task.EnvConfig(), task.EnvConfig(velocity_in_obs=True))
    assert not task.same_task(task.EnvConfig(), task.EnvConfig(target_in_obs=True, velocity_in_obs=True))
    assert not task.same_task(task.EnvConfig(), task.EnvConfig(reward_shaping=2.0))


def test_observation_accessor_repeats_the_last_observation():
    env = SwarmHandEnv(**SMALL)
    obs, _ = env.reset(seed=5)
    np.testing.assert_array_equal(env.observation(), obs)
    obs, *_ = env.step(np.full(128, 0.3, dtype=np.float32))
    np.testing.assert_array_equal(env.observation(), obs)


def test_reward_is_the_sum_of_its_named_terms():
    env = SwarmHandEnv(**SMALL)
    env.reset(seed=0)
    for _ in range(3):
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        terms = [info[f"reward_{name}"] for name in task.REWARD_TERMS]
        assert reward == pytest.approx(sum(terms), abs=1e-12)
        assert info["reward_overlap"] == pytest.approx(info["iou"])
        assert terminated is False and truncated is False


def test_same_seed_and_actions_give_identical_results():
    actions = np.random.default_rng(1).uniform(-1, 1, (20, 128)).astype(np.float32)
    a = rollout(SwarmHandEnv(**SMALL), actions, seed=7)
    b = rollout(SwarmHandEnv(**SMALL), actions, seed=7)
    assert_same_trace(a, b)
    c = rollout(SwarmHandEnv(**SMALL), actions, seed=8)
    assert not np.array_equal(a[-1][0], c[-1][0])


@pytest.mark.parametrize("options", [SMALL, {**SMALL, "reward_shaping": 2.0}, {**SMALL, "velocity_in_obs": True}],
                         ids=["default", "shaping", "velocity"])
def test_vector_env_i_equals_single_env_seeded_s_plus_i_across_autoreset(options):
    n, seed, steps = 3, 11, 30  # 30 steps cross two autoresets at 12 steps per episode
    actions = np.random.default_rng(2).uniform(-1.2, 1.2, (steps, n, 128)).astype(np.float32)
    venv = SwarmHandVectorEnv(n, **options)
    obs, infos = venv.reset(seed=seed)
    singles = [gym.make("SwarmHand-v0", **options) for _ in range(n)]
    single_obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    autoreset = np.zeros(n, bool)
    for t in range(steps):
        for i, env in enumerate(singles):
            np.testing.assert_array_equal(obs[i], single_obs[i])
        obs, rewards, terminated, truncated, infos = venv.step(actions[t])
        for i, env in enumerate(singles):
            if autoreset[i]:
                single_obs[i], _ = env.reset()
                assert rewards[i] == 0.0 and not truncated[i]
                continue
            single_obs[i], reward, term, trunc, info = env.step(actions[t, i])
            assert rewards[i] == reward and truncated[i] == trunc and terminated[i] == term
            assert infos["iou"][i] == info["iou"]
            assert infos["reward_shaping"][i] == info["reward_shaping"]
        autoreset = terminated | truncated
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP


def test_same_step_autoreset_keeps_the_shaping_potential_of_the_new_episode():
    n, seed, steps = 2, 4, 26
    options = {**SMALL, "reward_shaping": 2.0}
    actions = np.random.default_rng(5).uniform(-1, 1, (steps, n, 128)).astype(np.float32)
    venv = SwarmHandVectorEnv(n, autoreset_mode=AutoresetMode.SAME_STEP, **options)
    venv.reset(seed=seed)
    singles = [SwarmHandEnv(**options) for _ in range(n)]
    for i, env in enumerate(singles):
        env.reset(seed=seed + i)
    for t in range(steps):
        _, rewards, _, truncated, infos = venv.step(actions[t])
        for i, env in enumerate(singles):
            _, reward, _, trunc, info = env.step(actions[t, i])
            assert rewards[i] == reward and infos["reward_shaping"][i] == info["reward_shaping"]
            if trunc:
                env.reset()


def test_shaping_term_is_the_difference_of_the_distance_potential():
    env = SwarmHandEnv(**SMALL, reward_shaping=2.0)
    env.reset(seed=0)
    target, cfg = env.target, env.config
    assert target.distance.shape == target.mask.shape
    assert np.all(target.distance[target.mask] == 0) and np.all(target.distance[~target.mask] > 0)
    # A cell just below the target is one cell width away, in rest spacings.
    below = np.zeros_like(target.mask)
    below[:-1] = target.mask[1:]
    edge = below & ~target.mask
    assert edge.any()
    np.testing.assert_allclose(target.distance[edge], cfg.box_size / target.mask.shape[0] / cfg.dx, rtol=1e-3)

    def phi():
        return task.potential(env.particles[0][None], target.distance[None], cfg)[0]

    before = phi()
    assert before < 0  # the starting block is not on the target
    for _ in range(3):
        _, reward, _, _, info = env.step(np.full(128, 0.5, np.float32))
        after = phi()
        assert info["reward_shaping"] == pytest.approx(2.0 * (after - before), abs=1e-12)
        before = after
    # Particles on target cells have potential 0.
    sites = goal_sites(target, cfg)[: cfg.n_particles]
    assert task.potential(sites[None], target.distance[None], cfg)[0] == 0.0
    plain = SwarmHandEnv(**SMALL)
    plain.reset(seed=0)
    assert plain.step(np.full(128, 0.5, np.float32))[4]["reward_shaping"] == 0.0
    # the envs keep Phi only where the term weighs it
    pos = env.particles[0][None]
    assert task.shaping_potential(pos, target.distance[None], cfg).tolist() == [phi()]
    assert task.shaping_potential(pos, target.distance[None], plain.config).tolist() == [0.0]


def test_distance_map_is_exact_whatever_the_heap():
    """Target.distance is the exact Euclidean distance (brute force over the mask's cells), the
    same bits wherever the arrays land in memory (cv2's precise transform was off by up to an
    ulp, differently at each output alignment: issue 19)."""
    cfg = task.EnvConfig()
    for seed in range(3):
        mask = task.draw_target(cfg, np.random.default_rng(seed)).mask
        ys, xs = np.nonzero(mask)
        rows, cols = np.indices(mask.shape)
        exact = np.sqrt(((rows[..., None] - ys) ** 2 + (cols[..., None] - xs) ** 2).min(axis=-1))
        expected = (exact * (cfg.box_size / mask.shape[0] / cfg.dx)).astype(np.float32)
        for size in range(0, 64, 4):
            shift = np.empty(size, np.uint8)  # alive during the call: later arrays land elsewhere
            np.testing.assert_array_equal(task.distance_to_mask(mask, cfg), expected)
            del shift


def test_make_vec_gives_the_native_vector_env():
    venv = gym.make_vec("SwarmHand-v0", num_envs=4, max_episode_steps=5, n_particles=36)
    assert isinstance(venv, SwarmHandVectorEnv) and isinstance(venv, VectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    venv.reset(seed=0)
    for _ in range(5):
        _, _, terminated, truncated, _ = venv.step(venv.action_space.sample())
    assert truncated.all() and not terminated.any()


def test_same_step_autoreset_reports_the_final_observation():
    venv = SwarmHandVectorEnv(2, autoreset_mode=AutoresetMode.SAME_STEP, n_particles=36, max_episode_steps=3)
    venv.reset(seed=0)
    for _ in range(3):
        obs, _, _, truncated, infos = venv.step(np.zeros((2, 128), np.float32))
    assert truncated.all() and infos["_final_obs"].all()
    fresh, _ = SwarmHandVectorEnv(2, n_particles=36, max_episode_steps=3).reset(seed=0)
    assert not np.array_equal(infos["final_obs"][0], obs[0])
    assert obs.shape == fresh.shape


def test_sb3_adapter_reports_terminal_observation_and_truncation():
    venv = SwarmHandSB3VecEnv(2, max_episode_steps=4, n_particles=36)
    venv.seed(5)
    first = venv.reset()
    venv.seed(5)
    np.testing.assert_array_equal(venv.reset(), first)
    for t in range(4):
        obs, rewards, dones, infos = venv.step(np.zeros((2, 128), np.float32))
        assert rewards.dtype == np.float32
    assert dones.all()
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == obs[0].shape
        # each env's info is its own last step's (final_info), not the new episode's
        terms = sum(value for key, value in info.items() if key.startswith("reward_"))
        assert rewards[i] != 0.0 and abs(terms - rewards[i]) < 1e-6, (i, terms, rewards)
        assert 0.0 <= info["iou"] <= 1.0
    # SB3's per-env infos hold Python scalars, each the vector env's entry
    obs, rewards, dones, infos = venv.step(np.zeros((2, 128), np.float32))
    for key in ("iou", "aperture", *(f"reward_{name}" for name in task.REWARD_TERMS)):
        assert [type(info[key]) for info in infos] == [float, float]
    assert [type(info["preshape"]) for info in infos] == [str, str]
    assert [info["preshape"] for info in infos] == [t.kind for t in venv.venv.targets]


def test_pickled_env_continues_identically():
    env = SwarmHandEnv(**SMALL)
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, 128))
    clone = pickle.loads(pickle.dumps(env))
    actions = rng.uniform(-1, 1, (6, 128))
    for action in actions:
        a = env.step(action)
        b = clone.step(action)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:] == b[1:]
    # the next episode draws the same target too: the generator state travelled
    np.testing.assert_array_equal(env.reset()[0], clone.reset()[0])


@pytest.mark.parametrize("pattern", ["random", "all_right", "all_down_left", "alternating"])
def test_fuzz_extreme_actions_keep_the_swarm_finite_and_boxed(pattern):
    venv = SwarmHandVectorEnv(4, max_episode_steps=400)
    venv.reset(seed=100)
    rng = np.random.default_rng(0)
    steps = 800
    for t in range(steps):
        if pattern == "random":
            action = rng.uniform(-3, 3, (4, 128))
        elif pattern == "all_right":
            action = np.tile([1.0, 0.0], (4, 64))
        elif pattern == "all_down_left":
            action = -np.ones((4, 128))
        else:
            action = np.tile([1.0, 1.0], (4, 64)) * (1 if t % 2 else -1) * np.where(np.arange(64) % 2, 1, -1).repeat(2)
        obs, rewards, _, _, infos = venv.step(action)
        assert np.isfinite(obs).all() and np.isfinite(rewards).all()
        assert np.isfinite(venv._pos).all() and np.isfinite(venv._vel).all()
        assert venv._pos.min() >= 0.0 and venv._pos.max() <= venv.config.box_size
        assert obs in venv.observation_space


def test_bad_actions_raise_clear_errors_and_large_ones_are_clipped():
    env = SwarmHandEnv(**SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5))
    bad = np.zeros(128)
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        env.step(bad)
    bad[3] = np.inf
    with pytest.raises(ValueError, match="NaN or infinite"):
        env.step(bad)
    twin = pickle.loads(pickle.dumps(env))
    a = env.step(np.full(128, 50.0))
    b = twin.step(np.ones(128))
    np.testing.assert_array_equal(a[0], b[0])
    with pytest.raises(RuntimeError, match="reset"):
        SwarmHandEnv().step(np.zeros(128))


@pytest.mark.parametrize("kwargs, field", [
    (dict(n_particles=0), "n_particles"), (dict(n_particles=2.5), "n_particles"),
    (dict(max_force=-1.0), "max_force"), (dict(drag=float("nan")), "drag"),
    (dict(region_grid=(0, 4)), "region_grid"), (dict(preshapes=("fist",)), "fist"),
    (dict(aperture_range=(0.8, 0.2)), "aperture_range"), (dict(target_style="sketch"), "target_style"),
    (dict(substeps=0), "substeps"), (dict(fluid_area_fraction=0.9), "fluid_area_fraction"),
    (dict(step_duration=0.0), "step_duration"), (dict(substeps=4, step_duration=0.01), "step_duration"),
    (dict(velocity_in_obs="yes"), "velocity_in_obs"), (dict(target_in_obs=1), "target_in_obs"),
])
def test_bad_config_values_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SwarmHandEnv(**kwargs)


def test_unknown_options_and_preshapes_are_named():
    with pytest.raises(TypeError, match="n_particle"):
        gym.make("SwarmHand-v0", n_particle=10)
    env = SwarmHandEnv(**SMALL)
    with pytest.raises(ValueError, match="unknown preshape 'fist'"):
        env.reset(seed=0, options={"preshape": "fist"})
    with pytest.raises(ValueError, match="aperture"):
        env.reset(seed=0, options={"aperture": 1.5})
    with pytest.raises(ValueError, match="colour"):
        env.reset(seed=0, options={"colour": "red"})


@pytest.mark.parametrize("kind", PRESHAPES)
def test_ideal_placement_scores_at_least_0_9(kind):
    """Calibration (1): particles on the target's cells, at rest spacing, score IoU >= 0.9."""
    env = SwarmHandEnv()
    for aperture in (0.0, 0.5, 1.0):
        env.reset(seed=0, options={"preshape": kind, "aperture": aperture})
        sites = goal_sites(env.target, env.config)
        n = env.config.n_particles
        # the target raster holds about N cells; particles left over double up on cells
        env._pos[0] = sites[np.arange(n) % len(sites)]
        env._vel[:] = 0.0
        _, iou = env._observe()
        assert abs(len(sites) - n) <= 0.1 * n
        assert iou[0] >= 0.9, (kind, aperture, iou[0])


@pytest.mark.parametrize("kind", PRESHAPES)
def test_oracle_forms_every_preshape(kind):
    """Calibration (2): the closed-loop oracle reaches IoU >= 0.85 at the default settings."""
    env = gym.make("SwarmHand-v0")
    oracle = OracleController()
    env.reset(seed=1, options={"preshape": kind, "aperture": 0.5})
    truncated = False
    while not truncated:
        _, _, _, truncated, info = env.step(oracle.act(env))
    assert info["iou"] >= 0.85, (kind, info["iou"])


def test_render_and_record_video(tmp_path):
    env = gym.make("SwarmHand-v0", render_mode="rgb_array", n_particles=36, max_episode_steps=6)
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda e: True,
                                   disable_logger=True)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (384, 384, 3)
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # target, particles, background
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        done = terminated or truncated
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


def test_episode_length_follows_the_config_however_the_env_is_built():
    for env in (SwarmHandEnv(n_particles=36, max_episode_steps=5),
                gym.make("SwarmHand-v0", config=task.EnvConfig(n_particles=36, max_episode_steps=5)),
                gym.make("SwarmHand-v0", n_particles=36, max_episode_steps=5)):
        env.reset(seed=0)
        flags = [env.step(np.zeros(128, np.float32))[3] for _ in range(5)]
        assert flags == [False] * 4 + [True]


def test_registered_defaults_follow_the_config():
    spec = gym.spec(swarm_env.ENV_ID)
    assert spec.max_episode_steps == task.EnvConfig().max_episode_steps
    assert spec.vector_entry_point == "swarm_env.vector:SwarmHandVectorEnv"


def _hand_photo():
    from swarm_env.vision.handgen import render_hand

    return render_hand("v", 0.6, np.random.default_rng(4), style="mask").image


def test_target_image_option_makes_the_image_the_target(tmp_path):
    from swarm_env.vision.features import analyse

    image = _hand_photo()
    env = SwarmHandEnv(**SMALL)
    obs, info = env.reset(seed=5, options={"target_image": image})
    info_vision = analyse(image)
    np.testing.assert_array_equal(obs[:6], info_vision["features"])
    assert info["preshape"] == task.IMAGE_KIND and info["aperture"] == pytest.approx(float(obs[5]))
    np.testing.assert_array_equal(env.target.silhouette, info_vision["mask"] * 255)
    # area-matched like a drawn preshape: the target raster holds about the swarm's cells
    cfg = env.config
    wanted = cfg.n_particles * (cfg.dx * cfg.iou_cells / cfg.box_size) ** 2
    assert abs(int(env.target.mask.sum()) - wanted) <= 0.15 * wanted
    path = tmp_path / "hand.png"
    assert cv2.imwrite(str(path), image)
    from_path, _ = env.reset(seed=5, options={"target_image": str(path)})
    np.testing.assert_array_equal(from_path, obs)


def test_target_image_option_is_deterministic_and_shared_by_the_vector_env():
    image = _hand_photo()
    rng = np.random.default_rng(0)
    actions = [rng.uniform(-1, 1, 128).astype(np.float32) for _ in range(4)]
    a = rollout(SwarmHandEnv(**SMALL), actions, seed=9, options={"target_image": image})
    b = rollout(SwarmHandEnv(**SMALL), actions, seed=9, options={"target_image": image})
    assert_same_trace(a, b)
    venv = SwarmHandVectorEnv(2, **SMALL)
    obs, infos = venv.reset(seed=9, options={"target_image": image})
    np.testing.assert_array_equal(obs[0], a[0][0])
    assert list(infos["preshape"]) == [task.IMAGE_KIND] * 2
    single = SwarmHandEnv(**SMALL)
    first, _ = single.reset(seed=10, options={"target_image": image})
    np.testing.assert_array_equal(obs[1], first)
    for action in actions:
        obs, _, _, _, _ = venv.step(np.stack([action, action]))
    np.testing.assert_array_equal(obs[0], a[-1][0])


@pytest.mark.parametrize("image, match", [
    (np.zeros((64, 64), np.uint8), "no hand"),
    (np.zeros((64, 64), np.int32), "dtype"),
    ("/no/such/hand.png", "does not exist"),
    (None, "None"),
])
def test_bad_target_images_raise_clear_errors(image, match):
    env = SwarmHandEnv(**SMALL)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"target_image": image})
    with pytest.raises(ValueError, match="do not also pass"):
        env.reset(seed=0, options={"target_image": _hand_photo(), "preshape": "v"})


def test_substeps_keep_the_physical_step_time_at_every_swarm_size():
    default = task.EnvConfig()
    assert default.substeps == 8 and default.step_duration is None
    for n, substeps in ((144, 8), (576, 16), (2304, 32)):
        cfg = task.EnvConfig(n_particles=n)
        assert cfg.substeps == substeps
        assert cfg.step_seconds == pytest.approx(default.step_seconds, rel=1e-9)
        assert abs(cfg.step_seconds - task.DEFAULT_STEP_DURATION) <= 0.5 * cfg.physics.dt
        assert task.EnvConfig(**cfg.to_dict()) == cfg
    assert task.EnvConfig(substeps=3).substeps == 3
    slow = task.EnvConfig(step_duration=2 * task.DEFAULT_STEP_DURATION)
    assert slow.substeps == 16 and slow.step_seconds == pytest.approx(2 * default.step_seconds)


def test_larger_swarm_is_a_config_of_the_registered_env():
    env = gym.make("SwarmHand-v0", n_particles=576, max_episode_steps=3)
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.particles[0].shape == (576, 2) and obs.shape == env.observation_space.shape
    for _ in range(3):
        obs, reward, _, truncated, info = env.step(env.action_space.sample())
    assert truncated and np.isfinite(obs).all() and 0.0 <= info["iou"] <= 1.0


def test_oracle_reassigns_goals_at_its_configured_interval(monkeypatch):
    from swarm_env.agents.controllers import oracle as oracle_module

    with pytest.raises(ValueError, match="reassign_every"):
        oracle_module.OracleConfig(reassign_every=0)
    calls = []
    real = oracle_module.assign_goals
    monkeypatch.setattr(oracle_module, "assign_goals", lambda pos, sites: calls.append(1) or real(pos, sites))
    env = SwarmHandEnv(**SMALL)
    controller = oracle_module.OracleController(oracle_module.OracleConfig(reassign_every=3))
    env.reset(seed=0)
    for _ in range(7):
        env.step(controller.act(env))
    assert len(calls) == 3  # steps 0, 3 and 6
    env.reset(seed=1)  # a new target: assigned afresh
    controller.act(env)
    assert len(calls) == 4


@pytest.mark.parametrize("n_particles", [16, 36])
def test_randomized_pose_resets_where_the_target_fills_its_cap(n_particles):
    """At the 90 % size cap the placement's bounds meet and rounding once made numpy refuse
    the draw ("high - low < 0") on these seeds; the target must still lie inside the box."""
    env = SwarmHandEnv(config=task.EnvConfig(n_particles=n_particles, randomize_pose=True))
    for seed in (409, 1223, 1357):
        env.reset(seed=seed)
        rows, cols = np.nonzero(env.target.mask)
        cells = env.target.mask.shape[0]
        assert rows.size > 0 and rows.min() >= 0 and rows.max() < cells and cols.max() < cells
        _, _, _, x0, y0 = env.target.transform
        assert 0.0 < x0 < env.config.box_size and 0.0 < y0 < env.config.box_size


def test_random_valid_configs_survive_extreme_actions():
    """A short run of the config fuzz (python -m swarm_env.bench.fuzz): random valid
    configs under every action pattern, nothing non-finite, outside the box or raised."""
    from swarm_env.bench.fuzz import FUZZ_ACTIONS, bench_fuzz

    result = bench_fuzz(steps=4000, seed=8)  # three configs, the first with the velocity map observed
    assert result["env_steps"] >= 4000 and result["configs"] >= 2
    assert result["failures"] == [] and result["exceptions"] == 0
    assert result["non_finite"] == 0 and result["outside_box"] == 0
    assert result["outside_observation_space"] == 0
    assert set(result["configs_per_action_pattern"]) == set(FUZZ_ACTIONS)


def test_a_rendering_the_pipeline_cannot_read_is_redrawn(monkeypatch):
    """A valid config never fails to reset because the vision pipeline could not read a photo
    the env drew itself (the fuzz met one in about 10^4 resets): the next hand is drawn, the
    same way on every run."""
    calls = []
    real = task.extract_features

    def unreadable_first(image):
        calls.append(image)
        if len(calls) % 2 == 1:  # the first rendering of each target
            raise ValueError("no hand-like shape in the image: the region has no elongated stroke")
        return real(image)

    monkeypatch.setattr(task, "extract_features", unreadable_first)
    cfg = task.EnvConfig(target_style="photo", randomize_pose=True)
    first = task.draw_target(cfg, np.random.default_rng(5), {"preshape": "u", "aperture": 0.5})
    again = task.draw_target(cfg, np.random.default_rng(5), {"preshape": "u", "aperture": 0.5})
    assert len(calls) == 4 and not np.array_equal(calls[0], calls[1])
    np.testing.assert_array_equal(first.mask, again.mask)
    np.testing.assert_array_equal(first.features, again.features)
    assert (first.kind, first.aperture) == ("u", 0.5)
    monkeypatch.setattr(task, "extract_features", lambda image: (_ for _ in ()).throw(ValueError("nothing")))
    with pytest.raises(RuntimeError, match="read none of 8 photo renderings of 'u'"):
        task.draw_target(cfg, np.random.default_rng(5), {"preshape": "u", "aperture": 0.5})
