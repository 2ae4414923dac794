"""The gradient learner (swarm_env.agents.training.apg) end to end on a tiny budget: the run folder, the
exactness of its step (a small step along the gradient lowers the window's loss), bit-identical
runs and resume, the critic's TD(lambda) targets, its controller in the benchmark env and in
eval.py, and bad input."""

import json
import shutil
from dataclasses import asdict, replace

import numpy as np
import pytest
import torch

import train
from swarm_env.agents.controllers.apg import load_apg_policy
from swarm_env.agents.evaluation.evaluate import EvalConfig, evaluate
from swarm_env.agents.training import apg
from swarm_env.agents.training.config import APGConfig, TrainConfig, read_run_config
from swarm_env import diff
from swarm_env.env import SwarmHandEnv
from swarm_env.task import EnvConfig

NO_TARGET_ENV = {"n_particles": 36, "max_episode_steps": 16}
TINY_ENV = {**NO_TARGET_ENV, "target_in_obs": True}  # the default job's observation, which the conv policy reads
EPISODE = 2 * 16  # env steps of one batch episode of the tiny config


def tiny(tmp_path, name="tiny", env=TINY_ENV, **apg_overrides) -> TrainConfig:
    options = dict(env_steps=3 * EPISODE, num_envs=2, window=8, action_repeat=4, net_arch=(32, 32),
                   conv_channels=8, eval_every=2 * EPISODE, checkpoint_every=EPISODE)
    return TrainConfig(out=str(tmp_path), name=name, algo="apg", eval_episodes=2, progress_bar=False,
                       env=env, apg=APGConfig(**{**options, **apg_overrides}))


def policy_bits(run_dir) -> list[bytes]:
    policy, _ = load_apg_policy(run_dir / apg.POLICY_PATH)
    return [t.numpy().tobytes() for t in policy.state_dict().values()]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    cfg = tiny(tmp_path_factory.mktemp("apg"))
    return cfg, train.main(cfg)


def test_run_folder(trained):
    cfg, metrics = trained
    run = cfg.run_dir
    assert read_run_config(run) == cfg
    assert (run / "apg" / "policy.pt").is_file()
    assert apg.latest_checkpoint(run / "checkpoints")[0] == 3 * EPISODE
    assert sorted(p.name for p in (run / "checkpoints").glob("apg_*")) == [
        f"apg_{s}_steps.pt" for s in sorted(map(str, (EPISODE, 2 * EPISODE, 3 * EPISODE)))]
    assert list((run / "tb" / "apg_1").glob("events.out.tfevents.*"))
    on_disk = json.loads((run / "metrics.json").read_text())
    assert on_disk == json.loads(json.dumps(metrics))
    entry = on_disk["apg"]
    assert entry["learned_via"] == "simulator gradients" and entry["algorithm"] == "apg"
    assert entry["env_steps"] == 3 * EPISODE and not entry["interrupted"]
    history = entry["eval_history"]
    assert [h["env_steps"] for h in history] == [0, 2 * EPISODE, 3 * EPISODE]
    assert [h["timesteps"] for h in history] == [0, 2 * EPISODE // 4, 3 * EPISODE // 4]
    walls = [h["wall_s"] for h in history]
    assert walls[0] < walls[1] <= walls[2] <= entry["sessions"][0]["wall_s"]
    assert entry["final_eval"] == history[-1] and history[-1]["episodes"] == 2
    session = entry["sessions"][0]
    parts = session["seconds"]
    assert parts["forward"] > 0 and parts["backward"] > 0 and parts["critic"] == 0
    assert sum(parts.values()) <= session["wall_s"]
    assert "ppo" not in on_disk and "mlp" not in on_disk


@pytest.mark.parametrize("terms", [{"distance_weight": 1.0, "transport_weight": 0.0},
                                   {"distance_weight": 1.0, "transport_weight": 1.0}])
def test_a_small_step_along_the_gradient_lowers_the_window_loss(terms):
    cfg = tiny("unused", **terms)
    learner = apg.Learner(cfg)
    env = diff.make(2, config=cfg.apg_env_config)

    def loss():
        obs = env.reset(seed=5)
        return apg.window_loss(learner, env, obs, 8, cfg.apg, episode_ends=False)["loss"]

    before = loss()
    learner.optimizer.zero_grad()
    before.backward()
    params = list(learner.policy.parameters())
    grads = [p.grad.clone() for p in params]
    norm = torch.sqrt(sum((g ** 2).sum() for g in grads))
    with torch.no_grad():
        for p, g in zip(params, grads):
            p -= 1e-3 * g / norm
    after = loss()
    assert after.item() < before.item()
    # first order: the drop is about the step times the gradient's norm
    assert before.item() - after.item() == pytest.approx(1e-3 * norm.item(), rel=0.2)


def test_two_runs_of_one_seed_are_bit_identical(trained, tmp_path):
    cfg, metrics = trained
    again = train.main(replace(cfg, out=str(tmp_path)))
    assert policy_bits(cfg.run_dir) == policy_bits(tmp_path / cfg.run_name)
    assert [h["mean_final_iou"] for h in again["apg"]["eval_history"]] == \
        [h["mean_final_iou"] for h in metrics["apg"]["eval_history"]]
    other = train.main(replace(cfg, out=str(tmp_path), name="seed1", seed=1))
    assert policy_bits(tmp_path / "seed1") != policy_bits(cfg.run_dir)
    assert other["apg"]["env_steps"] == 3 * EPISODE


@pytest.mark.parametrize("critic", [False, True])
def test_resume_after_ctrl_c_ends_with_the_uninterrupted_bits(tmp_path, monkeypatch, critic):
    whole = tiny(tmp_path / "whole", critic=critic)
    train.main(whole)
    cut = tiny(tmp_path / "cut", critic=critic)
    real, calls = apg.run_episode, []

    def interrupted_in_the_second_episode(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(apg, "run_episode", interrupted_in_the_second_episode)
    first = train.main(cut)
    monkeypatch.undo()
    assert first["apg"]["interrupted"] and first["apg"]["env_steps"] == EPISODE  # the unfinished one dropped
    assert not (cut.run_dir / "apg" / "policy.pt").exists() and "ppo" not in first
    assert apg.latest_checkpoint(cut.run_dir / "checkpoints")[0] == EPISODE
    resumed = train.main(replace(cut, resume=True))
    assert policy_bits(cut.run_dir) == policy_bits(whole.run_dir)
    sessions = resumed["apg"]["sessions"]
    assert [(s["from_env_steps"], s["to_env_steps"]) for s in sessions] == [(0, EPISODE), (EPISODE, 3 * EPISODE)]
    whole_history = json.loads((whole.run_dir / "metrics.json").read_text())["apg"]["eval_history"]
    assert [(h["env_steps"], h["mean_final_iou"]) for h in resumed["apg"]["eval_history"]] == \
        [(h["env_steps"], h["mean_final_iou"]) for h in whole_history]
    if critic:
        assert resumed["apg"]["algorithm"] == "shac"
        assert sessions[1]["seconds"]["critic"] > 0


def test_resume_of_a_finished_run_changes_nothing_and_a_longer_budget_goes_on(trained, tmp_path):
    cfg, _ = trained
    shutil.copytree(cfg.run_dir, tmp_path / cfg.run_name)
    copy = replace(cfg, out=str(tmp_path), resume=True)
    before = policy_bits(copy.run_dir)
    again = train.main(copy)
    assert policy_bits(copy.run_dir) == before and len(again["apg"]["sessions"]) == 1
    longer = train.main(replace(copy, apg=replace(cfg.apg, env_steps=4 * EPISODE)))
    assert longer["apg"]["env_steps"] == 4 * EPISODE and policy_bits(copy.run_dir) != before
    assert read_run_config(copy.run_dir).apg.env_steps == 4 * EPISODE


def test_td_lambda_targets_by_hand():
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[10.0], [20.0], [30.0]])  # V after steps 0, 1, 2
    gamma = 0.5
    one_step = apg.td_lambda_targets(rewards, values, gamma, 0.0)
    assert one_step[:, 0].tolist() == [1 + 0.5 * 10, 2 + 0.5 * 20, 3 + 0.5 * 30]
    monte_carlo = apg.td_lambda_targets(rewards, values, gamma, 1.0)
    assert monte_carlo[:, 0].tolist() == [1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 30, 2 + 0.5 * 3 + 0.25 * 30, 3 + 15]
    half = apg.td_lambda_targets(rewards, values, gamma, 0.5)
    g2 = 3 + 0.5 * 30
    g1 = 2 + 0.5 * (0.5 * 20 + 0.5 * g2)
    g0 = 1 + 0.5 * (0.5 * 10 + 0.5 * g1)
    assert half[:, 0].tolist() == pytest.approx([g0, g1, g2])


def test_the_controller_acts_as_trained(trained):
    cfg, _ = trained
    controller = apg.load_apg_controller(cfg.run_dir)
    assert (controller.name, controller.trained_from, controller.learned_via) == ("apg", "reward", "simulator gradients")
    env = SwarmHandEnv(config=cfg.apg_env_config)
    env.reset(seed=7)
    twin = diff.make(1, config=cfg.apg_env_config)
    obs = twin.reset(seed=7)
    with torch.no_grad():
        expected = np.clip(controller.policy(obs)[0].numpy(), -1, 1)
    actions = []
    for _ in range(5):
        actions.append(controller.act(env))
        env.step(actions[-1])
    np.testing.assert_allclose(actions[0], expected, atol=1e-5)  # the diff env's observation, to float32
    assert all(np.array_equal(actions[0], a) for a in actions[1:4])  # held for action_repeat = 4 env steps
    assert not np.array_equal(actions[0], actions[4])


def test_eval_reports_how_it_learned(trained, tmp_path):
    cfg, _ = trained
    report = evaluate(EvalConfig(run=str(cfg.run_dir), controllers=("apg", "zero"), episodes=1, video=False,
                                 out=str(tmp_path / "report")))
    row = report["controllers"]["apg"]
    assert (row["trained_from"], row["learned_via"], row["backend"]) == ("reward", "simulator gradients", "diff")
    assert report["controllers"]["zero"]["learned_via"] == "nothing"
    markdown = (tmp_path / "report" / "report.md").read_text()
    assert "| learned via |" in markdown and "simulator gradients" in markdown
    assert "exact adjoint" in markdown and "convolutional policy (8 channels) on the occupancy, target and velocity maps" in markdown


def test_a_damaged_or_foreign_policy_file_is_refused(trained, tmp_path):
    cfg, _ = trained
    path = cfg.run_dir / apg.POLICY_PATH
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(ValueError, match="corrupt APG policy .*truncated.pt"):
        load_apg_policy(truncated)
    saved = torch.load(path, weights_only=True)
    older = tmp_path / "older.pt"
    torch.save({**saved, "format": "swarm_env.agents.controllers.apg.APGPolicy/0"}, older)
    with pytest.raises(ValueError, match="older.pt is not an APG policy of this version"):
        load_apg_policy(older)
    with pytest.raises(FileNotFoundError, match="no APG policy"):
        load_apg_policy(tmp_path / "missing.pt")


def test_a_run_without_apg_has_no_apg_controller(tmp_path):
    cfg = tiny(tmp_path)
    cfg.run_dir.mkdir(parents=True)
    (cfg.run_dir / "config.json").write_text(json.dumps({"train": cfg.to_dict(), "env": cfg.env_config.to_dict()}))
    with pytest.raises(FileNotFoundError, match="no APG policy .* and no APG checkpoint"):
        apg.load_apg_controller(cfg.run_dir)
    with pytest.raises(FileNotFoundError, match="no APG checkpoint"):
        train.main(replace(cfg, resume=True))


@pytest.mark.parametrize("changes, match", [
    ({"window": 6}, "multiple of apg.action_repeat"), ({"num_envs": 0}, "apg.num_envs"),
    ({"learning_rate": 0.0}, "apg.learning_rate"), ({"lr_schedule": "cosine"}, "apg.lr_schedule"),
    ({"distance_weight": -1.0}, "apg.distance_weight"), ({"target_critic_alpha": 1.0}, "apg.target_critic_alpha"),
    ({"transport_weight": float("nan")}, "apg.transport_weight"),
    ({"critic": 1}, "apg.critic"), ({"net_arch": ()}, "apg.net_arch"), ({"activation": "gelu"}, "apg.activation"),
])
def test_bad_apg_options_are_named(changes, match):
    with pytest.raises(ValueError, match=match):
        APGConfig(**changes)


def test_a_config_saved_before_the_conv_policy_loads_as_its_mlp():
    saved = asdict(TrainConfig(env=NO_TARGET_ENV, apg=APGConfig(policy="mlp", action_modes=6)))
    del saved["apg"]["policy"], saved["apg"]["conv_channels"]  # the fields that release did not have
    loaded = TrainConfig.from_dict(json.loads(json.dumps(saved)))
    assert loaded.apg.policy == "mlp" and loaded.apg.action_modes == 6 and not loaded.env_config.observes_target


def test_learning_rate_schedule():
    options = APGConfig(env_steps=1000, learning_rate=1e-3, final_learning_rate=1e-4)
    assert options.learning_rate_at(0) == 1e-3 and options.learning_rate_at(1000) == pytest.approx(1e-4)
    assert options.learning_rate_at(500) == pytest.approx(5.5e-4)
    assert replace(options, lr_schedule="constant").learning_rate_at(500) == 1e-3


def test_train_cli_apg_flags(capsys):
    cfg = train.parse_args(["--algo", "apg", "--apg-env-steps", "6400", "--num-envs", "8", "--action-repeat", "2"])
    assert (cfg.apg.env_steps, cfg.apg.num_envs, cfg.apg.action_repeat) == (6400, 8, 2)
    assert cfg.num_envs == TrainConfig().num_envs and cfg.action_repeat == TrainConfig().action_repeat
    default = train.parse_args([])
    assert default.algo == "all" and default.apg == APGConfig() and default.env == TrainConfig().env
    assert default.apg.observe_velocity and not train.parse_args(["--no-apg-velocity"]).apg.observe_velocity
    assert default.apg.policy == "conv" and default.env_config.observes_target
    mlp = train.parse_args(["--algo", "apg", "--apg-policy", "mlp", "--env", "target_in_obs=false",
                            "--env", "region_grid=[8, 8]", "--env", "target_style=photo"])
    assert mlp.apg.policy == "mlp"
    assert mlp.env == {**TrainConfig().env, "target_in_obs": False, "region_grid": [8, 8], "target_style": "photo"}
    assert not mlp.env_config.observes_target and mlp.env_config.target_style == "photo"
    assert train.parse_args(["--algo", "ppo", "--env", "target_in_obs=false"]).apg.policy == "conv"  # no APG: no check
    for argv, match in ((["--algo", "apg", "--env", "target_in_obs=false"], "--apg-policy mlp"),
                        (["--env", "target_in_obs=false"], "--env target_in_obs=true"),
                        (["--env", "target_in_obs"], "KEY=VALUE"),
                        (["--env", "no_such_option=1"], "unknown SwarmHand option"),
                        (["--apg-policy", "cnn"], "invalid choice")):
        with pytest.raises(SystemExit):
            train.parse_args(argv)
        assert match in capsys.readouterr().err
    for argv, match in ((["--algo", "apg", "--timesteps", "10"], "--apg-env-steps"),
                        (["--algo", "ppo", "--apg-env-steps", "10"], "trains no APG")):
        with pytest.raises(SystemExit):
            train.parse_args(argv)
        assert match in capsys.readouterr().err


def test_learning_curves_and_study_read_apg_runs(trained, tmp_path):
    from swarm_env.agents.evaluation import study
    from swarm_env.agents.training import curves

    cfg, metrics = trained
    assert curves.learners_of(cfg.run_dir) == ["apg"]
    assert curves.read_history(cfg.run_dir, "apg") == metrics["apg"]["eval_history"]
    assert curves.main([str(cfg.run_dir), "--out", str(tmp_path / "curve.png")]).is_file()
    run = tmp_path / "tiny_seed0"
    shutil.copytree(cfg.run_dir, run)
    evaluate(EvalConfig(run=str(run), controllers=("apg",), episodes=1, video=False))
    result = study.study([run], record=str(tmp_path / "records"))
    arm = result["arms"]["tiny"]
    assert arm["env_steps"] == [3 * EPISODE] and arm["decisions"] == [3 * EPISODE // 4]
    kept = study.study([tmp_path / "records" / "tiny_seed0.json"])  # the record alone gives the same
    assert kept["arms"]["tiny"]["iqm"] == arm["iqm"] and kept["arms"]["tiny"]["per_class"] == arm["per_class"]


def test_conv_policy_reads_its_maps_where_they_lie_and_acts_in_the_envs_layout():
    from swarm_env.agents.controllers.apg import APGPolicy

    env_cfg = TrainConfig(env=TINY_ENV).env_config
    policy = APGPolicy(env_cfg.observation_dim, env_cfg.region_grid, action_modes=0, kind="conv",
                       obs_grid=env_cfg.obs_grid, channels=4)
    trunk = policy.net[0]
    obs = torch.zeros(1, env_cfg.observation_dim)
    g = env_cfg.obs_grid
    obs[0, 6 + 2 * g + 13] = 1.0                    # occupancy at row 2, column 13
    obs[0, 6 + g * g + 6 + 9 * g + 4] = 0.5          # target map at row 9, column 4
    obs[0, 0] = 0.25                                  # the first feature
    image = trunk.image(obs)
    assert image.shape == (1, 16, g, g)
    assert image[0, 0].nonzero().tolist() == [[2, 13]] and image[0, 1].nonzero().tolist() == [[9, 4]]
    assert image[0, 2, 2, 13].item() == pytest.approx((13.5 / g) * 2 - 1)   # x of the cell's centre
    assert image[0, 3, 2, 13].item() == pytest.approx((2.5 / g) * 2 - 1)    # y
    assert torch.all(image[0, 4] == 0.25)

    class Fixed(torch.nn.Module):  # channel c at region (r, q): 100 c + 10 r + q
        def forward(self, image):
            c, r, q = torch.meshgrid(torch.arange(4.0), torch.arange(8.0), torch.arange(8.0), indexing="ij")
            return (100 * c + 10 * r + q).expand(image.shape[0], -1, -1, -1)

    trunk.body = Fixed()
    with torch.no_grad():
        trunk.out.weight.zero_()
        trunk.out.weight[0, 0] = trunk.out.weight[1, 1] = 1.0
        trunk.out.bias.zero_()
    field = trunk(obs)[0].reshape(8, 8, 2)  # the env's action: row-major from the bottom-left, x then y
    assert field[3, 5].tolist() == [35.0, 135.0]
    with pytest.raises(ValueError, match="occupancy and the target map"):
        APGPolicy(EnvConfig(**NO_TARGET_ENV).observation_dim, (8, 8), kind="conv")


def test_conv_policy_reads_the_velocity_map_as_two_more_channels_and_old_files_still_load(tmp_path):
    from swarm_env.agents.controllers.apg import APGPolicy, save_apg_policy

    env_cfg = EnvConfig(**TINY_ENV, velocity_in_obs=True)
    g = env_cfg.obs_grid
    policy = APGPolicy(env_cfg.observation_dim, env_cfg.region_grid, action_modes=0, kind="conv",
                       obs_grid=g, channels=4, velocity=True)
    obs = torch.zeros(1, env_cfg.observation_dim)
    obs[0, -2 * g * g + 5 * g + 7] = 0.75    # velocity x at row 5, column 7
    obs[0, -g * g + 3] = -0.5                # velocity y at row 0, column 3
    obs[0, 6 + g * g + 6 + 2] = 1.0          # the target map stays where it was
    image = policy.net[0].image(obs)
    assert image.shape == (1, 18, g, g)
    assert image[0, 16].nonzero().tolist() == [[5, 7]] and image[0, 17].nonzero().tolist() == [[0, 3]]
    assert image[0, 1].nonzero().tolist() == [[0, 2]] and image[0, 0].abs().sum() == 0
    saved = tmp_path / "velocity.pt"
    save_apg_policy(saved, policy)
    loaded, _ = load_apg_policy(saved)
    assert loaded.arch["velocity"] and torch.equal(loaded(obs), policy(obs))
    with pytest.raises(ValueError, match="velocity map"):
        APGPolicy(EnvConfig(**TINY_ENV).observation_dim, (8, 8), kind="conv", velocity=True)
    # a policy file written before the velocity map (no "velocity" in its arch) loads without it
    old = APGPolicy(EnvConfig(**TINY_ENV).observation_dim, (8, 8), kind="conv", channels=4)
    save_apg_policy(saved, old)
    state = torch.load(saved, weights_only=True)
    del state["arch"]["velocity"]
    torch.save(state, saved)
    assert load_apg_policy(saved)[0].arch["velocity"] is False


def test_apg_observes_the_velocity_map_where_the_runs_env_does_not_and_acts_on_it_in_eval(tmp_path):
    cfg = tiny(tmp_path, name="velocity", env_steps=EPISODE)
    assert cfg.apg.observe_velocity and not cfg.env_config.velocity_in_obs  # the defaults
    assert cfg.apg_env_config == replace(cfg.env_config, velocity_in_obs=True)
    assert not replace(cfg, apg=replace(cfg.apg, observe_velocity=False)).apg_env_config.velocity_in_obs
    train.main(cfg)
    controller = apg.load_apg_controller(cfg.run_dir)
    assert controller.policy.arch["velocity"] and controller.policy.net[0].body[0].in_channels == 18
    assert controller.env_config == cfg.apg_env_config
    env = SwarmHandEnv(config=cfg.apg_env_config)
    twin = diff.make(1, config=cfg.apg_env_config)
    env.reset(seed=7)
    twin.reset(seed=7)
    rng = np.random.default_rng(0)
    for _ in range(3):  # a moving swarm, so that the velocity map is not all zero
        push = rng.uniform(-1, 1, 128)
        env.step(push)
        twin.step(torch.tensor(push[None]))
    obs = twin.observation()
    assert obs[0, -2 * 16 * 16:].abs().max() > 0.01
    with torch.no_grad():
        expected = np.clip(controller.policy(obs)[0].numpy(), -1, 1)
    np.testing.assert_allclose(controller.act(env), expected, atol=1e-5)
    # one report, one task: APG on its observation, the zero controller on the run's env
    report = evaluate(EvalConfig(run=str(cfg.run_dir), controllers=("apg", "zero"), episodes=1, video=False,
                                 out=str(tmp_path / "report")))
    assert "on the occupancy, target and velocity maps" in (tmp_path / "report" / "report.md").read_text()
    assert report["controllers"]["apg"]["learned_via"] == "simulator gradients"
    assert report["env_config"] == cfg.env_config.to_dict()
    # an APG config saved before the velocity map loads as it trained, without it
    saved = json.loads((cfg.run_dir / "config.json").read_text())
    del saved["train"]["apg"]["observe_velocity"]
    assert not APGConfig.from_dict(saved["train"]["apg"]).observe_velocity


def test_conv_policy_with_occupancy_gradient_trains_saves_and_acts(tmp_path):
    cfg = tiny(tmp_path, name="conv", env=TINY_ENV, policy="conv", conv_channels=4, action_modes=4,
               occupancy_gradient=True)
    metrics = train.main(cfg)
    assert metrics["apg"]["env_steps"] == 3 * EPISODE
    policy, _ = load_apg_policy(cfg.run_dir / apg.POLICY_PATH)
    assert policy.arch["kind"] == "conv" and policy.arch["channels"] == 4
    trained = apg.Learner(cfg)
    trained.load_state_dict(apg.load_checkpoint(apg.latest_checkpoint(cfg.run_dir / "checkpoints")[1])["learner"])
    obs = torch.rand(3, cfg.apg_env_config.observation_dim)
    with torch.no_grad():
        assert torch.equal(policy(obs), trained.policy(obs))
        actions = policy(obs)
    # with 4 x 4 modes its forces lie in their span: the projection leaves them as they are
    np.testing.assert_allclose((actions @ policy.basis.T).numpy(), actions.numpy(), atol=1e-5)
    controller = apg.load_apg_controller(cfg.run_dir)
    env = SwarmHandEnv(config=cfg.apg_env_config)
    env.reset(seed=3)
    assert controller.act(env).shape == (cfg.apg_env_config.action_dim,)


def test_the_mlp_policy_on_the_flat_observation_trains_saves_and_acts(tmp_path):
    cfg = tiny(tmp_path, name="mlp", env=NO_TARGET_ENV, policy="mlp", action_modes=6)
    train.main(cfg)
    policy, _ = load_apg_policy(cfg.run_dir / apg.POLICY_PATH)
    assert policy.arch["kind"] == "mlp" and policy.arch["action_modes"] == 6 and policy.arch["hidden"] == [32, 32]
    assert policy.basis.shape == (cfg.apg_env_config.action_dim, 2 * 6 * 6)  # 6 x 6 modes per component
    controller = apg.load_apg_controller(cfg.run_dir)
    env = SwarmHandEnv(config=cfg.apg_env_config)
    env.reset(seed=3)
    assert controller.act(env).shape == (cfg.apg_env_config.action_dim,)


@pytest.mark.parametrize("changes, env, match", [
    ({"policy": "cnn"}, TINY_ENV, "apg.policy must be one of"),
    ({"policy": "conv"}, NO_TARGET_ENV, "reads the target map"),
    ({"policy": "conv"}, {**TINY_ENV, "obs_grid": 12}, "divides obs_grid"),
    ({"occupancy_gradient": 1}, TINY_ENV, "apg.occupancy_gradient"),
    ({"conv_channels": 0}, TINY_ENV, "apg.conv_channels"),
    ({"action_modes": 9}, TINY_ENV, "apg.action_modes must be <="),
])
def test_bad_policy_options_are_named(changes, env, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(algo="apg", env=env, apg=APGConfig(**changes))


@pytest.mark.parametrize("kinds, env, match", [
    ("v", TINY_ENV, "apg.train_preshapes must be None or a non-empty sequence"),
    ((), TINY_ENV, "apg.train_preshapes must be None or a non-empty sequence"),
    (("v", "w"), TINY_ENV, "apg.train_preshapes must be None or a non-empty sequence"),
    (("u", "v"), {**TINY_ENV, "preshapes": ["u"]}, r"names \['v'\], which the env's preshapes"),
])
def test_bad_train_preshapes_are_named(kinds, env, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(algo="apg", env=env, apg=APGConfig(train_preshapes=kinds))


def test_train_preshapes_set_the_training_draw_only(tmp_path):
    """APG's training env draws its kinds from train_preshapes (a kind named twice twice as often);
    its evaluation and its controller's env keep the run's preshapes; None leaves the env as it was."""
    weighted = tiny(tmp_path, num_envs=400, train_preshapes=["u", "line_curve", "line_curve"])
    assert weighted.apg.train_preshapes == ("u", "line_curve", "line_curve")
    assert read_run_config_roundtrip(weighted) == weighted
    env = apg.make_env(weighted)
    env.reset(seed=0)
    drawn = [t.kind for t in env.targets]
    assert set(drawn) == {"u", "line_curve"}
    assert 0.6 < drawn.count("line_curve") / len(drawn) < 0.73  # 2/3, 400 draws
    assert weighted.apg_env_config.preshapes == EnvConfig().preshapes  # evaluation, controller, same_task
    plain = tiny(tmp_path)
    assert plain.apg.train_preshapes is None and plain.apg_train_env_config == plain.apg_env_config


def read_run_config_roundtrip(cfg: TrainConfig) -> TrainConfig:
    """cfg through config.json's JSON form and back."""
    return TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))


def test_the_report_says_which_kinds_apg_trained_on(tmp_path):
    from swarm_env.agents.evaluation.reporting import _apg_description
    weighted = tiny(tmp_path, train_preshapes=("u", "v", "v")).to_dict()
    assert "trained on the kinds u, v, v (uniform over the list)" in _apg_description(weighted)
    assert "trained on the kinds" not in _apg_description(tiny(tmp_path).to_dict())


def test_openmp_threading_layer_keeps_torch_threads_and_every_bit(tmp_path):
    """Under numba's OpenMP layer (NUMBA_THREADING_LAYER=omp, README's speed section) the launch of
    numba's threads resets the OpenMP thread count torch shares; train.main launches them before
    it sets torch_threads, so the run keeps its torch setting and its bits."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    try:
        import numba.np.ufunc.omppool  # noqa: F401  (the layer needs libgomp)
    except ImportError:
        pytest.skip("numba's OpenMP layer cannot load here (no libgomp)")
    cfg = tiny(tmp_path, name="workqueue")
    train.main(cfg)
    code = (f"import sys; sys.path.insert(0, {str(Path(train.__file__).resolve().parent)!r})\n"
            "from dataclasses import replace\nimport numba, torch\nimport train\n"
            "from swarm_env.agents.training.config import read_run_config\n"
            f"train.main(replace(read_run_config({str(cfg.run_dir)!r}), name='omp'))\n"
            "print(numba.threading_layer(), torch.get_num_threads())\n")
    env = {**os.environ, "NUMBA_THREADING_LAYER": "omp", "GOMP_SPINCOUNT": "1000"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split()[-2:] == ["omp", str(cfg.torch_threads)]
    assert policy_bits(tmp_path / "omp") == policy_bits(cfg.run_dir)
