"""train.main end to end on a tiny budget (MLP + reward-only PPO, and DAgger), the run folder format,
resume, and bad input."""

import json
import re
import shutil
from dataclasses import replace

import numpy as np
import pytest

import train
from swarm_env.agents.controllers.mlp import MLPConfig, PaperMLP
from swarm_env.agents.training import callbacks
from swarm_env.agents.training import apg
from swarm_env.agents.training.config import PRESETS, APGConfig, TrainConfig, read_run_config
from swarm_env.agents.training.pipeline import train_mlp
from swarm_env.agents.training.ppo import latest_checkpoint, load_policy_controller, make_vec_env, resume_state_path
from swarm_env.env import SwarmHandEnv

TINY_ENV = {"n_particles": 36, "max_episode_steps": 16, "target_in_obs": True}  # observed as by the default job


TINY_APG = APGConfig(env_steps=64, num_envs=2, window=8, net_arch=(32, 32), conv_channels=8, eval_every=64,
                     checkpoint_every=32)
"""Two batch episodes of two 16-step swarms (algo "all" trains APG before PPO)."""


def tiny(tmp_path, **overrides) -> TrainConfig:
    base = dict(out=str(tmp_path), name="tiny", algo="ppo", total_timesteps=128, num_envs=2,
                n_steps=32, batch_size=32, n_epochs=1, net_arch=(32, 32), checkpoint_every=64, action_repeat=1,
                eval_every=64, eval_episodes=2, dagger_rounds=0, progress_bar=False, env=TINY_ENV, apg=TINY_APG)
    return TrainConfig(**{**base, **overrides})


def rollout_actions(controller, cfg: TrainConfig, steps: int = 5) -> np.ndarray:
    env = SwarmHandEnv(config=cfg.env_config)
    env.reset(seed=3)
    actions = []
    for _ in range(steps):
        action = controller.act(env)
        actions.append(action)
        env.step(action)
    return np.array(actions)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One tiny MLP + PPO run shared by the tests that read it (copy it before changing it)."""
    cfg = tiny(tmp_path_factory.mktemp("trained"), algo="all")
    return cfg, train.main(cfg)


@pytest.fixture(scope="module")
def imitated(tmp_path_factory):
    """One tiny DAgger run (two rounds of one episode)."""
    cfg = tiny(tmp_path_factory.mktemp("imitated"), algo="dagger", dagger_rounds=2, dagger_episodes=1)
    return cfg, train.main(cfg)


def copy_run(trained, tmp_path) -> tuple[TrainConfig, object]:
    cfg, _ = trained
    shutil.copytree(cfg.run_dir, tmp_path / cfg.run_name)
    return replace(cfg, out=str(tmp_path)), tmp_path / cfg.run_name


def test_end_to_end_artefacts(trained):
    cfg, metrics = trained
    run = cfg.run_dir
    saved = json.loads((run / "config.json").read_text())
    assert read_run_config(run) == cfg
    assert saved["env"]["n_particles"] == 36 and saved["env"]["region_grid"] == [8, 8]
    table = json.loads((run / "mlp_table.json").read_text())
    assert len(table["output"]) == 5
    assert (run / "mlp.pt").is_file()
    assert (run / "ppo" / "model.zip").is_file() and (run / "ppo" / "vecnormalize.pkl").is_file()
    assert latest_checkpoint(run / "checkpoints")[0] == 128
    assert list((run / "tb").rglob("events.out.tfevents.*"))
    assert sorted(p.name for p in (run / "tb").iterdir()) == ["apg_1", "ppo_1"]
    assert (run / "eval" / "evaluations.npz").is_file()
    on_disk = json.loads((run / "metrics.json").read_text())
    assert on_disk == json.loads(json.dumps(metrics))
    assert list(on_disk)[:4] == ["run_dir", "mlp", "apg", "ppo"]  # the stages in order
    assert on_disk["apg"]["env_steps"] == 64 and (run / "apg" / "policy.pt").is_file()
    assert apg.latest_checkpoint(run / "checkpoints")[0] == 64
    ppo = on_disk["ppo"]
    assert ppo["timesteps"] == 128 and not ppo["interrupted"]
    assert "dagger" not in on_disk and "dagger" not in ppo and not (run / "dagger").exists()
    history = ppo["eval_history"]
    assert [h["timesteps"] for h in history] == [0, 64, 128]  # the initial policy is evaluated too
    walls = [h["wall_s"] for h in history]
    assert walls[0] == 0.0 and walls == sorted(walls) and walls[-1] <= ppo["sessions"][0]["wall_s"]
    assert ppo["final_eval"]["episodes"] == 2
    assert 0.0 <= ppo["final_eval"]["mean_final_iou"] <= 1.0
    # The final eval re-seeds the eval env: it repeats the last periodic evaluation exactly.
    assert ppo["final_eval"]["mean_final_iou"] == ppo["eval_history"][-1]["mean_final_iou"]


def test_throughput_splits_the_ppo_wall_time(trained):
    _, metrics = trained
    figures = metrics["ppo"]["sessions"][0]["throughput"]
    assert figures["env_steps"] == 128  # 64 steps of 2 envs
    parts = figures["seconds"]
    assert all(v >= 0 for k, v in parts.items() if k != "other") and parts["evaluation"] > 0
    # "other" is the remainder (the parts sum to the wall time by construction): it is >= 0 only
    # if the timed phases do not overlap or count time twice
    assert parts["other"] >= 0
    assert all(0.0 <= v <= 1.0 for v in figures["share"].values())
    assert 0 < parts["env"] + parts["evaluation"] <= figures["wall_s"]
    assert figures["ppo_env_steps_per_s"] == pytest.approx(figures["env_steps"] / figures["wall_s"])
    assert figures["env_alone_env_steps_per_s"] == pytest.approx(figures["env_steps"] / parts["env"])
    # the env alone is faster than PPO as a whole, which also runs the policy and its updates
    assert figures["env_alone_env_steps_per_s"] > figures["ppo_env_steps_per_s"]


def test_throughput_counts_what_the_env_timer_measured(monkeypatch):
    """ThroughputCallback against a clock the test drives: the env part is the EnvTimer's time
    during learn (not the reset before it), each phase lands in its own part."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from swarm_env.agents.training import throughput

    clock = [100.0]
    monkeypatch.setattr(throughput.time, "perf_counter", lambda: clock[0])

    class Slow(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

        def reset(self, *, seed=None, options=None):
            clock[0] += 1.0
            return np.zeros(1, np.float32), {}

        def step(self, action):
            clock[0] += 0.25
            return np.zeros(1, np.float32), 0.0, False, False, {}

    timer = throughput.EnvTimer(DummyVecEnv([Slow, Slow]))
    timer.reset()  # before learn: 2 s and one step of env time that are not the run's
    timer.step_async(np.zeros((2, 1), np.float32))
    timer.step_wait()
    callback = throughput.ThroughputCallback(timer)
    callback._on_training_start()
    clock[0] += 0.125  # learn's own bookkeeping before the first rollout
    for _ in range(2):
        callback._on_rollout_start()
        for _ in range(3):
            clock[0] += 0.0625  # the policy's forward pass
            timer.step_async(np.zeros((2, 1), np.float32))
            timer.step_wait()  # 2 envs x 0.25 s
        clock[0] += 0.5  # a held-out evaluation
        callback._on_rollout_end()
        clock[0] += 0.75  # the PPO update (to the next rollout or the end of training)
    callback._on_training_end()
    assert timer.seconds == 2.5 + 3.0 and timer.env_steps == 2 + 12
    figures = callback.summary(evaluation_s=1.0)
    assert figures["env_steps"] == 12 and figures["wall_s"] == pytest.approx(6.0)
    assert figures["seconds"] == pytest.approx({"env": 3.0, "policy_forward_and_buffer": 0.375, "evaluation": 1.0,
                                                "ppo_update": 1.5, "other": 0.125})
    assert figures["env_alone_env_steps_per_s"] == pytest.approx(12 / 3.0)
    assert figures["ppo_env_steps_per_s"] == pytest.approx(12 / 6.0)
    assert figures["share"]["env"] == pytest.approx(3.0 / 6.0)


def test_dagger_is_its_own_policy(imitated):
    cfg, metrics = imitated
    run = cfg.run_dir
    assert set(metrics) == {"run_dir", "dagger", "wall_s"}  # no MLP, no PPO in a dagger run
    assert (run / "dagger" / "model.zip").is_file() and (run / "dagger" / "vecnormalize.pkl").is_file()
    assert not (run / "ppo").exists() and not (run / "checkpoints").exists()
    rounds = metrics["dagger"]["rounds"]
    assert [r["samples"] for r in rounds] == [16, 32]  # one 16-step episode per round, aggregated
    assert 0.0 <= metrics["dagger"]["final_eval"]["mean_final_iou"] <= 1.0
    controller = load_policy_controller(run, "dagger")
    assert controller.name == "dagger" and controller.trained_from == "oracle"
    # DAgger acts on the raw region forces (the oracle's labels), whatever action_modes says.
    assert controller.basis is None and cfg.action_modes > 0
    assert rollout_actions(controller, cfg).shape == (5, cfg.env_config.action_dim)
    with pytest.raises(FileNotFoundError, match="no PPO model"):
        load_policy_controller(run, "ppo")


def test_ppo_learns_from_reward_and_acts_with_force_modes(trained):
    cfg, _ = trained
    controller = load_policy_controller(cfg.run_dir, "ppo")
    assert controller.name == "ppo" and controller.trained_from == "reward"
    assert controller.model.action_space.shape == (2 * cfg.action_modes ** 2,)
    actions = rollout_actions(controller, cfg)
    assert actions.shape == (5, cfg.env_config.action_dim) and np.abs(actions).max() <= 1.0
    with pytest.raises(FileNotFoundError, match="no dagger policy.*--algo dagger"):
        load_policy_controller(cfg.run_dir, "dagger")


def test_gsde_and_raw_actions_are_honoured(tmp_path):
    cfg = tiny(tmp_path, use_sde=True, action_modes=0, total_timesteps=64, eval_every=0, checkpoint_every=0)
    train.main(cfg)
    controller = load_policy_controller(cfg.run_dir, "ppo")
    assert controller.model.use_sde and controller.basis is None
    assert controller.model.action_space.shape == (cfg.env_config.action_dim,)


def test_learning_rate_schedule_is_honoured(tmp_path):
    """lr_schedule "linear" takes the step size from learning_rate to final_learning_rate over the
    budget (the last update's at progress 0); left at "constant", it stays."""
    cfg = tiny(tmp_path, lr_schedule="linear", final_learning_rate=1e-5, eval_every=0, checkpoint_every=0)
    train.main(cfg)
    model = load_policy_controller(cfg.run_dir).model
    assert model.lr_schedule(1.0) == cfg.learning_rate and model.lr_schedule(0.0) == pytest.approx(1e-5)
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(1e-5)  # applied in training
    plain = tiny(tmp_path, name="plain", eval_every=0, checkpoint_every=0)
    train.main(plain)
    model = load_policy_controller(plain.run_dir).model
    assert model.lr_schedule(0.0) == plain.learning_rate
    assert model.policy.optimizer.param_groups[0]["lr"] == plain.learning_rate
    with pytest.raises(ValueError, match="rllib.*lr_schedule"):
        tiny(tmp_path, backend="rllib", action_modes=0, lr_schedule="linear")
    # a config saved before lr_schedule existed trained at a constant step size
    saved = {k: v for k, v in cfg.to_dict().items() if k != "lr_schedule"}
    assert TrainConfig.from_dict(saved).lr_schedule == "constant"


def test_action_repeat_is_trained_saved_and_held_at_evaluation(tmp_path):
    """A policy trained with action_repeat 2 decides at env steps 0, 2, 4, ... of every episode,
    in training (the wrapper), in train.py's eval env and through load_policy_controller."""
    from swarm_env.agents.controllers.actions import ActionRepeatVecEnv
    from swarm_env.agents.evaluation.episodes import EpisodeSpec, run_episode

    cfg = tiny(tmp_path, action_repeat=2, total_timesteps=64, eval_every=32, checkpoint_every=0)
    metrics = train.main(cfg)
    assert read_run_config(cfg.run_dir).action_repeat == 2
    history = metrics["ppo"]["eval_history"]
    assert [(h["timesteps"], h.get("env_steps", 0)) for h in history] == [(0, 0), (32, 64), (64, 128)]
    assert metrics["ppo"]["sessions"][0]["throughput"]["env_steps"] == 128  # 64 decisions held twice
    venv = make_vec_env(cfg)
    wrapper = venv
    while not isinstance(wrapper, ActionRepeatVecEnv):
        wrapper = wrapper.venv
    assert wrapper.repeat == 2
    venv.close()
    controller = load_policy_controller(cfg.run_dir)
    assert controller.action_repeat == 2
    actions = rollout_actions(controller, cfg, steps=6)
    np.testing.assert_array_equal(actions[0::2], actions[1::2])  # held for two env steps
    assert not np.array_equal(actions[0], actions[2])  # and then decided afresh

    env = SwarmHandEnv(config=cfg.env_config, render_mode="rgb_array")
    run_episode(env, controller, EpisodeSpec("u", 0.5, 7))
    env.reset(seed=9)
    controller.act(env)  # one decision more: a per-controller step counter would now be out of phase
    second = run_episode(env, controller, EpisodeSpec("u", 0.5, 8), record=True).states[2][1:]
    # A new episode starts with a decision on its own first observation, not the old hold.
    fresh = load_policy_controller(cfg.run_dir)
    env.reset(seed=8, options={"preshape": "u", "aperture": 0.5})
    np.testing.assert_allclose(second[0], fresh.act(env), rtol=0, atol=1e-6)
    np.testing.assert_array_equal(second[0::2], second[1::2])
    with pytest.raises(ValueError, match="action_repeat"):
        tiny(tmp_path, action_repeat=0)
    with pytest.raises(ValueError, match="action_repeat"):
        tiny(tmp_path, algo="dagger", action_repeat=2)
    with pytest.raises(ValueError, match="rllib.*action_repeat"):
        tiny(tmp_path, backend="rllib", action_modes=0, action_repeat=2)


def test_legacy_warm_started_ppo_is_reported_as_imitation(trained, tmp_path):
    cfg, run = copy_run(trained, tmp_path)
    metrics = json.loads((run / "metrics.json").read_text())
    metrics["ppo"]["dagger"] = {"rounds": []}  # what runs before the split recorded
    (run / "metrics.json").write_text(json.dumps(metrics))
    assert load_policy_controller(run, "ppo").trained_from == "oracle"


def without_action_modes(run):
    """Make run's config.json look written before PPO learned from reward alone (no action_modes field)."""
    config = json.loads((run / "config.json").read_text())
    del config["train"]["action_modes"]  # the tiny run's 6 is also what such a config reads back as
    (run / "config.json").write_text(json.dumps(config))


def test_ppo_provenance_is_never_guessed(trained, tmp_path):
    """metrics.json records what PPO learned from; where it is missing, config.json decides only
    if it was written since PPO learns from reward alone; otherwise an error naming the file."""
    cfg, run = copy_run(trained, tmp_path)
    metrics = run / "metrics.json"
    for text in ("{not json", "[]", '{"ppo": [1]}', '{"ppo": null}'):
        metrics.write_text(text)
        with pytest.raises(ValueError, match=f"corrupt.*{re.escape(str(metrics))}"):
            load_policy_controller(run, "ppo")
    metrics.unlink()
    metrics.mkdir()  # there, but unreadable
    with pytest.raises(ValueError, match=f"unreadable.*{re.escape(str(metrics))}"):
        load_policy_controller(run, "ppo")
    metrics.rmdir()
    # A run killed before train.py wrote metrics.json: this train.py never warm-starts PPO.
    assert load_policy_controller(run, "ppo").trained_from == "reward"
    metrics.write_text(json.dumps({"mlp": {}}))
    assert load_policy_controller(run, "ppo").trained_from == "reward"
    # A run from before the split may have started PPO from a DAgger warm start: only its
    # metrics.json's "ppo" entry can tell.
    without_action_modes(run)
    with pytest.raises(ValueError, match=f'{re.escape(str(metrics))} has no "ppo" entry'):
        load_policy_controller(run, "ppo")
    metrics.unlink()
    missing = f"cannot tell what the PPO policy.*no {re.escape(str(metrics))}.*restore"
    with pytest.raises(FileNotFoundError, match=missing):
        load_policy_controller(run, "ppo")
    metrics.write_text(json.dumps({"ppo": {"timesteps": 128}}))
    assert load_policy_controller(run, "ppo").trained_from == "reward"


def test_reload_gives_identical_actions(trained, tmp_path):
    cfg, run = copy_run(trained, tmp_path)
    first = rollout_actions(load_policy_controller(run), cfg)
    again = rollout_actions(load_policy_controller(run), cfg)
    np.testing.assert_array_equal(first, again)
    assert first.shape == (5, cfg.env_config.action_dim) and first.dtype == np.float32
    # The final checkpoint holds the same policy and statistics as ppo/.
    (run / "ppo" / "model.zip").unlink()
    np.testing.assert_array_equal(rollout_actions(load_policy_controller(run), cfg), first)


def test_same_seed_same_policy(trained, tmp_path):
    cfg, _ = trained
    # PPO alone, elsewhere, under the same seed: training the MLP first must not change it.
    again = replace(cfg, algo="ppo", out=str(tmp_path))
    train.main(again)
    np.testing.assert_array_equal(rollout_actions(load_policy_controller(again.run_dir), cfg),
                                  rollout_actions(load_policy_controller(cfg.run_dir), cfg))


def test_interrupt_saves_checkpoint_and_resume_continues(tmp_path, monkeypatch):
    cfg = tiny(tmp_path)

    def ctrl_c(self):
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(callbacks.IoULogCallback, "_on_rollout_end", ctrl_c)
        metrics = train.main(cfg)
    run = tmp_path / "tiny"
    assert metrics["ppo"]["interrupted"] and metrics["ppo"]["timesteps"] == 64
    assert latest_checkpoint(run / "checkpoints")[0] == 64
    # mid-rollout: no resume state, the resumed run starts fresh episodes
    assert not resume_state_path(run / "checkpoints", 64).exists()
    assert not (run / "ppo" / "model.zip").exists()
    load_policy_controller(run)  # an interrupted run is evaluated from its latest checkpoint
    resumed = train.main(replace(cfg, resume=True, total_timesteps=192))
    ppo = resumed["ppo"]
    assert ppo["timesteps"] == 192 and not ppo["interrupted"]
    assert [(s["from_timesteps"], s["to_timesteps"]) for s in ppo["sessions"]] == [(0, 64), (64, 192)]
    assert latest_checkpoint(run / "checkpoints")[0] == 192
    assert (run / "ppo" / "model.zip").is_file()
    assert [p.name for p in (run / "tb").iterdir()] == ["ppo_1"]  # one continued TensorBoard run


def test_existing_run_folder_is_not_clobbered(trained, tmp_path):
    cfg, run = copy_run(trained, tmp_path)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    with pytest.raises(FileExistsError, match="already exists"):
        train.main(cfg)
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize("field, value", [
    ("algo", "dqn"), ("num_envs", 0), ("total_timesteps", 0), ("gamma", 1.5), ("learning_rate", -1.0),
    ("clip_range", float("nan")), ("net_arch", ()), ("batch_size", 4096), ("ent_coef", -0.1),
    ("name", "a/b"), ("activation", "gelu"), ("norm_obs", 1), ("seed", -1), ("dagger_rounds", -1),
    ("dagger_lr", 0.0), ("action_modes", 9), ("action_modes", -1), ("sde_sample_freq", 0), ("use_sde", 1),
    ("lr_schedule", "cosine"), ("final_learning_rate", -1e-4), ("final_learning_rate", float("inf")),
])
def test_bad_config_names_the_field(tmp_path, field, value):
    with pytest.raises(ValueError, match=field):
        tiny(tmp_path, **{field: value})


def test_dagger_needs_rounds_and_cannot_resume(tmp_path):
    with pytest.raises(ValueError, match="dagger_rounds"):
        tiny(tmp_path, algo="dagger", dagger_rounds=0)
    with pytest.raises(ValueError, match="resume.*'dagger'"):
        tiny(tmp_path, algo="dagger", dagger_rounds=1, resume=True)


def test_bad_env_options_raise_value_error(tmp_path):
    with pytest.raises(ValueError, match="env.*bogus"):
        tiny(tmp_path, env={"bogus": 1})
    with pytest.raises(ValueError, match="env.*n_particles"):
        tiny(tmp_path, env={"n_particles": 2})


def test_missing_or_corrupt_run_folder(trained, tmp_path):
    missing = tmp_path / "nothing"
    with pytest.raises(FileNotFoundError, match="nothing"):
        load_policy_controller(missing)
    with pytest.raises(FileNotFoundError, match="nothing"):
        train.main(tiny(tmp_path, name="nothing", resume=True))
    cfg, run = copy_run(trained, tmp_path)
    (run / "ppo" / "vecnormalize.pkl").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="vecnormalize.pkl"):
        load_policy_controller(run)
    (run / "ppo" / "model.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="model.zip"):
        load_policy_controller(run)
    (run / "config.json").write_text('{"train": {"num_envs": 0}}')
    with pytest.raises(ValueError, match="config.json"):
        load_policy_controller(run)
    (run / "config.json").unlink()
    with pytest.raises(FileNotFoundError, match="config.json"):
        load_policy_controller(run)


def test_all_interrupted_in_apg_resumes_apg_then_trains_ppo(trained, tmp_path, monkeypatch):
    cfg, metrics = trained
    cut = replace(cfg, out=str(tmp_path))
    real = apg.run_episode

    def interrupted_in_the_second_episode(learner, *args, **kwargs):
        if learner.episodes == 1:
            raise KeyboardInterrupt
        return real(learner, *args, **kwargs)

    monkeypatch.setattr(apg, "run_episode", interrupted_in_the_second_episode)
    first = train.main(cut)
    monkeypatch.undo()
    assert first["apg"]["interrupted"] and "ppo" not in first  # Ctrl-C stops the job
    assert json.loads((cut.run_dir / "metrics.json").read_text())["apg"]["env_steps"] == 32
    resumed = train.main(replace(cut, resume=True))
    for name in ("apg/policy.pt", "ppo/model.zip"):
        assert (cut.run_dir / name).is_file()
    assert resumed["apg"]["eval_history"][-1]["mean_final_iou"] == metrics["apg"]["eval_history"][-1]["mean_final_iou"]
    assert resumed["ppo"]["timesteps"] == 128 and len(resumed["ppo"]["sessions"]) == 1  # PPO began now


def test_resume_without_checkpoint_is_a_clear_error(trained, tmp_path):
    cfg, run = copy_run(trained, tmp_path)
    shutil.rmtree(run / "checkpoints")
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        train.main(replace(cfg, resume=True, total_timesteps=256))
    (run / "ppo" / "model.zip").unlink()
    with pytest.raises(FileNotFoundError, match="checkpoint"):
        load_policy_controller(run)


def test_eval_env_statistics_frozen(tmp_path):
    venv = make_vec_env(tiny(tmp_path), num_envs=2, training=False)
    assert not venv.training and not venv.norm_reward
    venv.close()


def test_parse_args():
    cfg = train.parse_args(["--algo", "ppo", "--timesteps", "1000", "--num-envs", "4", "--seed", "3",
                            "--out", "x", "--name", "n", "--resume"])
    assert (cfg.algo, cfg.total_timesteps, cfg.num_envs, cfg.seed, cfg.out, cfg.name, cfg.resume) == \
        ("ppo", 1000, 4, 3, "x", "n", True)
    assert train.parse_args([]) == TrainConfig()
    assert train.parse_args(["--algo", "dagger"]).algo == "dagger"
    assert TrainConfig(seed=2, algo="ppo").run_name == "ppo_seed2"
    assert TrainConfig(algo="dagger").run_name == "dagger_seed0"
    with pytest.raises(SystemExit):
        train.parse_args(["--num-envs", "0"])


def test_presets():
    """--preset sets both learners' budgets and APG's width (an explicit value wins) and the run
    folder's name; the default preset is python train.py's job."""
    default, long = PRESETS["default"], PRESETS["long"]
    assert (default.apg_env_steps, default.total_timesteps, default.apg_conv_channels) == (
        TrainConfig().apg.env_steps, TrainConfig().total_timesteps, TrainConfig().apg.conv_channels)
    assert train.parse_args(["--preset", "default"]) == TrainConfig()
    cfg = train.parse_args(["--preset", "long", "--seed", "2"])
    assert (cfg.apg.env_steps, cfg.total_timesteps, cfg.run_name) == (long.apg_env_steps, long.total_timesteps,
                                                                       "all_long_seed2")
    assert cfg == TrainConfig(seed=2, name="all_long_seed2", total_timesteps=long.total_timesteps,
                              apg=replace(TrainConfig().apg, env_steps=long.apg_env_steps,
                                          conv_channels=long.apg_conv_channels,
                                          train_preshapes=long.apg_train_preshapes))
    assert long.apg_conv_channels == 64 != TrainConfig().apg.conv_channels
    assert train.parse_args(["--preset", "long", "--apg-conv-channels", "16"]).apg.conv_channels == 16
    assert train.parse_args(["--algo", "apg", "--apg-conv-channels", "48"]).apg.conv_channels == 48
    assert cfg.apg.train_preshapes == long.apg_train_preshapes
    mixed = train.parse_args(["--preset", "long", "--apg-train-preshapes", "u,v"])
    assert mixed.apg.train_preshapes == ("u", "v")
    assert train.parse_args(["--apg-train-preshapes", "env"]).apg.train_preshapes is None
    assert train.parse_args(["--algo", "apg", "--apg-train-preshapes", "u, v,v"]).apg.train_preshapes == ("u", "v", "v")
    cfg = train.parse_args(["--preset", "long", "--timesteps", "1000", "--name", "mine"])
    assert (cfg.apg.env_steps, cfg.total_timesteps, cfg.run_name) == (long.apg_env_steps, 1000, "mine")
    cfg = train.parse_args(["--preset", "long", "--algo", "apg", "--apg-env-steps", "5000"])
    assert (cfg.apg.env_steps, cfg.run_name) == (5000, "apg_long_seed0")
    assert long.apg_env_steps > default.apg_env_steps and long.total_timesteps > default.total_timesteps


def test_apg_flags_without_an_apg_to_apply_to_are_clear_errors(capsys):
    for argv, reason in ((["--algo", "ppo", "--apg-conv-channels", "64"], "--algo ppo trains no APG"),
                         (["--algo", "mlp", "--apg-train-preshapes", "u"], "--algo mlp trains no APG"),
                         (["--algo", "apg", "--apg-policy", "mlp", "--env", "target_in_obs=false",
                           "--apg-conv-channels", "64"], "--apg-policy mlp has no conv layers")):
        with pytest.raises(SystemExit) as exit_info:
            train.parse_args(argv)
        assert exit_info.value.code == 2
        assert reason in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train.parse_args(["--algo", "apg", "--apg-conv-channels", "0"])
    assert "apg.conv_channels must be an integer >= 1" in capsys.readouterr().err


def test_mlp_input_noise_is_the_mlps_and_honoured(tmp_path, capsys):
    """--mlp-input-noise reaches the MLP stage and the saved model (0: the 13 preshapes alone, no
    copies); the default is MLPConfig's; a value out of range or without an MLP to train is refused."""
    assert TrainConfig().mlp_input_noise == MLPConfig().input_noise
    assert train.parse_args(["--algo", "mlp", "--mlp-input-noise", "0"]).mlp_input_noise == 0.0
    assert train.parse_args(["--mlp-input-noise", "0.2"]).mlp_input_noise == 0.2
    for value, noise, copies, samples in ((0.0, 0.0, 0, 13), (0.2, 0.2, 40, 13 * 41)):
        run = tmp_path / f"noise{value}"
        run.mkdir()
        train_mlp(TrainConfig(algo="mlp", mlp_input_noise=value), run)
        model = PaperMLP.load(run / "mlp.pt")
        assert (model.config.input_noise, model.config.noise_copies, model.training["n_samples"]) == \
            (noise, copies, samples)
    for argv, reason in ((["--algo", "ppo", "--mlp-input-noise", "0"], "--algo ppo trains no MLP"),
                         (["--mlp-input-noise", "0.5"], "mlp_input_noise must be a number in [0, 0.5)")):
        with pytest.raises(SystemExit):
            train.parse_args(argv)
        assert reason in capsys.readouterr().err
    assert TrainConfig.from_dict({"algo": "mlp"}).mlp_input_noise == 0.0  # a run folder from before


def test_unknown_algo_is_a_clear_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        train.parse_args(["--algo", "dqn"])
    assert exit_info.value.code == 2
    assert "--algo: invalid choice: 'dqn'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="algo must be one of.*dagger"):
        TrainConfig(algo="dqn")
