"""train.py --backend rllib: config and flags (always), and, where the ray extra is installed,
the RLlib network against SB3's, the env runners' native vector env, a tiny run on a local
cluster to a checkpoint that is restored and evaluated, and a run on a two-node cluster.

Every Ray cluster here is small (1-2 CPUs per node, 100-200 MB object store, no dashboard) and
shut down by the test or fixture that started it."""

import ast
import importlib.util
import json
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import eval as eval_cli
import train
from swarm_env.agents.training import pipeline
from swarm_env.agents.training.config import TrainConfig

HAS_RAY = importlib.util.find_spec("ray") is not None
requires_ray = pytest.mark.skipif(not HAS_RAY, reason="needs the ray extra (pip install -e '.[ray]')")
ROOT = Path(__file__).resolve().parents[3]
TINY_ENV = {"n_particles": 36, "max_episode_steps": 16}


def tiny(tmp_path, **overrides) -> TrainConfig:
    base = dict(out=str(tmp_path), name="tiny", algo="ppo", backend="rllib", total_timesteps=256,
                num_envs=4, num_env_runners=2, n_steps=32, batch_size=64, n_epochs=2, net_arch=(32, 32),
                learning_rate=1e-3, log_std_init=-1.0, checkpoint_every=128, eval_every=128,
                eval_episodes=2, dagger_rounds=0, progress_bar=False, env=TINY_ENV)
    return TrainConfig(**{**base, **overrides})


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------------------------------
# Config and flags (no ray needed)

@pytest.mark.parametrize("field, value", [
    ("backend", "tensorflow"), ("num_env_runners", -1), ("envs_per_runner", 0),
    ("ray_address", ""), ("algo", "dagger"), ("action_modes", 4), ("use_sde", True), ("norm_obs", True),
    ("num_envs", 5),
])
def test_bad_rllib_config_names_the_field(tmp_path, field, value):
    match = {"num_envs": "split evenly", "use_sde": "action_modes must be 0 and use_sde"}.get(field, field)
    with pytest.raises(ValueError, match=match):
        tiny(tmp_path, **{field: value})


def test_ray_options_apply_to_the_rllib_backend_only(tmp_path):
    with pytest.raises(ValueError, match="ray_address"):
        TrainConfig(ray_address="127.0.0.1:6379")
    with pytest.raises(ValueError, match="num_envs .* must equal"):
        tiny(tmp_path, envs_per_runner=3)


def test_flags():
    cfg = train.parse_args(["--backend", "rllib", "--ray-address", "10.0.0.1:6379", "--num-env-runners", "3",
                            "--envs-per-runner", "4", "--timesteps", "5000", "--seed", "2", "--name", "c"])
    assert (cfg.backend, cfg.ray_address, cfg.num_env_runners, cfg.num_envs, cfg.runner_envs) == \
        ("rllib", "10.0.0.1:6379", 3, 12, 4)
    assert (cfg.total_timesteps, cfg.seed, cfg.name, cfg.action_modes) == (5000, 2, "c", 0)
    assert train.parse_args(["--backend", "rllib", "--num-envs", "8"]).runner_envs == 4
    assert train.parse_args([]).backend == "sb3"


def test_unknown_backend_is_refused_within_seconds(tmp_path):
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "train.py", "--backend", "spark", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "invalid choice: 'spark'" in proc.stderr
    assert time.monotonic() - started < 30
    assert not list(tmp_path.iterdir())


def test_only_the_rllib_module_imports_ray():
    importers = []
    for path in [ROOT / "train.py", ROOT / "eval.py", *ROOT.glob("swarm_env/**/*.py"), *ROOT.glob("agents/**/*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n == "ray" or n.startswith("ray.") for n in names):
                importers.append(path.relative_to(ROOT).as_posix())
    assert sorted(set(importers)) == ["agents/training/rllib.py"]


@pytest.mark.skipif(HAS_RAY, reason="checks the message shown where ray is not installed")
def test_without_ray_the_extra_is_named(tmp_path):
    with pytest.raises(ValueError, match=r"pip install -e \"\.\[ray\]\""):
        pipeline.main(tiny(tmp_path))
    assert not (tmp_path / "tiny").exists()
    run = tmp_path / "fake"
    run.mkdir()
    cfg = tiny(tmp_path)
    (run / "config.json").write_text(json.dumps({"train": cfg.to_dict(), "env": cfg.env_config.to_dict()}))
    with pytest.raises(ValueError, match="ray extra"):
        eval_cli.main(eval_cli.parse_args(["--run", str(run), "--controllers", "ppo", "--no-video"]))


# ---------------------------------------------------------------------------------------
# With ray

@pytest.mark.ray
@requires_ray
@pytest.mark.parametrize("address", ["127.0.0.1:{port}", "ray://127.0.0.1:{port}"])
def test_unreachable_ray_address_fails_within_seconds(tmp_path, address):
    address = address.format(port=free_port())
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "train.py", "--backend", "rllib", "--ray-address", address,
                           "--out", str(tmp_path), "--name", "nobody"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert f"no Ray cluster at ray_address '{address}'" in proc.stderr
    assert time.monotonic() - started < 60  # the ray/torch imports; the refused connection is instant
    assert not (tmp_path / "nobody").exists()


@pytest.mark.ray
@requires_ray
def test_network_is_sb3s_mlp_policy(tmp_path):
    """The RLlib module has SB3's layers and init; with SB3's weights copied in, it computes
    SB3's mean action, log std and value."""
    import torch
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from swarm_env.agents.training.ppo import make_ppo, make_vec_env
    from swarm_env.agents.training.rllib import SB3MlpPPOModule, model_config

    cfg = tiny(tmp_path, backend="sb3", action_modes=0, num_env_runners=2, log_std_init=-1.5)
    venv = make_vec_env(cfg)
    policy = make_ppo(cfg, venv).policy
    module = RLModuleSpec(module_class=SB3MlpPPOModule, observation_space=venv.observation_space,
                          action_space=venv.action_space, model_config=model_config(cfg)).build()
    venv.close()
    mine = {name: p for name, p in module.named_parameters()}
    theirs = dict(policy.named_parameters())
    pairs = {"encoder.actor_encoder.net.mlp.0": "mlp_extractor.policy_net.0",
             "encoder.actor_encoder.net.mlp.2": "mlp_extractor.policy_net.2",
             "encoder.critic_encoder.net.mlp.0": "mlp_extractor.value_net.0",
             "encoder.critic_encoder.net.mlp.2": "mlp_extractor.value_net.2",
             "pi.net.mlp.0": "action_net", "vf.net.mlp.0": "value_net"}
    assert len(mine) == len(theirs) == 2 * len(pairs) + 1
    np.testing.assert_array_equal(module.pi.log_std.detach().numpy(), policy.log_std.detach().numpy())
    for ours, sb3 in pairs.items():
        for suffix in (".weight", ".bias"):
            a, b = mine[ours + suffix], theirs[sb3 + suffix]
            assert a.shape == b.shape
            if suffix == ".bias":
                assert not a.detach().any()
        weight = mine[ours + ".weight"].detach()
        rows = min(weight.shape)  # orthogonal init: orthonormal rows or columns, times the gain
        gram = weight @ weight.T if weight.shape[0] == rows else weight.T @ weight
        gain = {"pi.net.mlp.0": 0.01, "vf.net.mlp.0": 1.0}.get(ours, np.sqrt(2))
        np.testing.assert_allclose(gram.numpy(), gain ** 2 * np.eye(rows), atol=1e-5)
    assert [type(m).__name__ for m in module.encoder.actor_encoder.modules() if not list(m.children())] == \
        ["Linear", "Tanh", "Linear", "Tanh"]
    with torch.no_grad():
        for ours, sb3 in pairs.items():
            for suffix in (".weight", ".bias"):
                mine[ours + suffix].copy_(theirs[sb3 + suffix])
        obs = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (5, cfg.env_config.observation_dim)),
                              dtype=torch.float32)
        out = module.forward_train({"obs": obs})
        inputs = out["action_dist_inputs"]
        dist = policy.get_distribution(obs)
        dim = cfg.env_config.action_dim
        np.testing.assert_allclose(inputs[:, :dim].numpy(), dist.distribution.mean.numpy(), atol=1e-6)
        np.testing.assert_allclose(inputs[:, dim:].exp().numpy(), dist.distribution.stddev.numpy(), atol=1e-6)
        np.testing.assert_allclose(module.compute_values({"obs": obs}).numpy(),
                                   policy.predict_values(obs)[:, 0].numpy(), atol=1e-6)


@pytest.mark.ray
@requires_ray
def test_env_runner_steps_the_native_vector_env(tmp_path):
    """RLlib's own env runner builds one SwarmHandVectorEnv; runner k's envs are the SB3 run's
    envs (k - 1) * n .. k * n - 1 (seed + index), and the rewards are VecNormalize-scaled."""
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    from swarm_env.agents.training.rllib import ppo_config
    from swarm_env.env import SwarmHandEnv
    from swarm_env.vector import SwarmHandVectorEnv

    cfg = tiny(tmp_path, seed=7)
    for worker in (1, 2):
        runner = SingleAgentEnvRunner(config=ppo_config(cfg), worker_index=worker)
        try:
            vector = runner.env.unwrapped
            assert isinstance(vector, SwarmHandVectorEnv) and vector.num_envs == cfg.runner_envs == 2
            episodes = runner.sample(num_timesteps=8, explore=True)
            assert sum(len(e) for e in episodes) >= 8
            for i in range(vector.num_envs):
                single = SwarmHandEnv(**TINY_ENV)
                single.reset(seed=cfg.seed + (worker - 1) * cfg.runner_envs + i)
                assert vector.targets[i].kind == single.target.kind
                assert vector.targets[i].aperture == single.target.aperture
            assert type(runner.env.env).__name__ == "ClipReward"
        finally:
            runner.stop()


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """A tiny run on a local cluster with 2 env runners (train.main starts and stops Ray)."""
    import ray

    cfg = tiny(tmp_path_factory.mktemp("rllib"))
    metrics = pipeline.main(cfg)
    assert not ray.is_initialized()
    return cfg, metrics


@pytest.mark.ray
@requires_ray
def test_local_run_artefacts(local_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from swarm_env.agents.training.rllib import latest_checkpoint

    cfg, metrics = local_run
    run = cfg.run_dir
    saved = json.loads((run / "config.json").read_text())
    assert saved["train"]["backend"] == "rllib" and saved["env"]["n_particles"] == 36
    assert json.loads((run / "metrics.json").read_text()) == json.loads(json.dumps(metrics))
    ppo = metrics["ppo"]
    assert ppo["backend"] == "rllib" and ppo["timesteps"] >= 256 and not ppo["interrupted"]
    (session,) = ppo["sessions"]
    assert session["env_runners"] == 2 and len(session["env_runner_nodes"]) == 2
    assert [h["timesteps"] for h in ppo["eval_history"]][:2] == [128, 256]
    assert ppo["final_eval"]["episodes"] == 2 and 0 <= ppo["final_eval"]["mean_final_iou"] <= 1
    assert latest_checkpoint(run / "checkpoints")[0] == ppo["timesteps"]
    assert (run / "rllib" / "learner_group").is_dir()
    (events,) = (run / "tb" / "rllib_1").glob("events.out.tfevents.*")
    tags = EventAccumulator(str(events)).Reload().Tags()["scalars"]
    assert {"eval/mean_final_iou", "rollout/ep_final_iou_mean", "train/policy_loss", "time/fps"} <= set(tags)


@pytest.mark.ray
@requires_ray
def test_restore_and_evaluate(local_run, tmp_path):
    """The checkpoint restores (resume continues the step count) and eval.py evaluates the
    policy on the held-out set with the backend named in the report."""
    import torch

    from swarm_env.agents.training.rllib import checkpoint_path, load_module, load_rllib_controller, mean_actions

    cfg, metrics = local_run
    shutil.copytree(cfg.run_dir, tmp_path / cfg.run_name)
    run = tmp_path / cfg.run_name
    first_steps = metrics["ppo"]["timesteps"]
    before = load_module(run / "rllib")
    resumed = pipeline.main(replace(cfg, out=str(tmp_path), resume=True, total_timesteps=first_steps + 64))
    ppo = resumed["ppo"]
    assert [(s["from_timesteps"], s["to_timesteps"]) for s in ppo["sessions"]][0] == (0, first_steps)
    assert ppo["sessions"][1]["from_timesteps"] == first_steps and ppo["timesteps"] >= first_steps + 64
    assert len(ppo["eval_history"]) > len(metrics["ppo"]["eval_history"])
    assert [p.name for p in (run / "tb").iterdir()] == ["rllib_1"]
    # Resumed from the saved weights: the last checkpoint of the first session is the old policy.
    obs = np.random.default_rng(1).uniform(-1, 1, (3, cfg.env_config.observation_dim)).astype(np.float32)
    np.testing.assert_array_equal(mean_actions(load_module(checkpoint_path(run / "checkpoints", first_steps)), obs),
                                  mean_actions(before, obs))
    after = load_rllib_controller(run).model.module
    assert not all(torch.equal(a, b) for a, b in zip(before.parameters(), after.parameters()))

    report = eval_cli.main(eval_cli.parse_args(["--run", str(run), "--controllers", "zero,ppo",
                                                "--episodes", "1", "--no-video"]))
    ppo_report = report["controllers"]["ppo"]
    assert (ppo_report["backend"], ppo_report["trained_from"]) == ("rllib", "reward")
    assert report["controllers"]["zero"]["backend"] is None
    assert ppo_report["n_episodes"] == 5
    assert "PPO on Ray RLlib" in (Path(report["out"]) / "report.md").read_text()
    # The photo pipeline runs the RLlib policy too.
    import cv2

    from swarm_env.vision import render_preshape

    photo = tmp_path / "hand.png"
    assert cv2.imwrite(str(photo), render_preshape("line_curve", 0.5, size=256, canonical=True))
    image = eval_cli.main(eval_cli.parse_args(["--image", str(photo), "--run", str(run), "--controller", "ppo",
                                               "--no-video", "--out", str(tmp_path / "image")]))
    assert image["controller"] == "ppo" and 0.0 <= image["final_iou"] <= 1.0


@pytest.mark.ray
@requires_ray
def test_env_runners_on_both_nodes_of_a_two_node_cluster(tmp_path):
    """Two Ray nodes of one CPU each: the two env runners (one CPU each) land one per node,
    as the cluster's own node table and the runners' node ids show."""
    import ray
    from ray.cluster_utils import Cluster

    node = {"num_cpus": 1, "object_store_memory": 100 * 1024 ** 2}
    cluster = Cluster(initialize_head=True, head_node_args={**node, "include_dashboard": False})
    try:
        cluster.add_node(**node)
        cluster.wait_for_nodes()
        cfg = tiny(tmp_path, ray_address=cluster.address, total_timesteps=128, checkpoint_every=0,
                   eval_every=0)
        metrics = pipeline.main(cfg)
        assert not ray.is_initialized()  # train.main disconnected; the cluster runs on
        nodes = metrics["ppo"]["sessions"][0]["env_runner_nodes"]
        cluster_nodes = sorted(n.node_id for n in cluster.list_all_nodes())
        assert len(cluster_nodes) == 2
        assert sorted(nodes) == cluster_nodes
        assert metrics["ppo"]["timesteps"] >= 128
    finally:
        if ray.is_initialized():
            ray.shutdown()
        cluster.shutdown()


@pytest.mark.ray
@requires_ray
@pytest.mark.parametrize("former", ["agents.rllib", "agents.training.rllib"])
def test_checkpoint_from_before_a_move_still_loads(tmp_path, former):
    """A module saved when its class lived at agents.rllib (run folders trained before agents/ had
    rooms) or agents.training.rllib (before the package was installed as swarm_env.agents) loads
    with the same weights; the former names (and their parents' stand-ins) are gone afterwards."""
    import pickletools
    import sys
    import types

    import torch
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from swarm_env.agents.training import rllib
    from swarm_env.agents.training.ppo import make_vec_env

    cfg = tiny(tmp_path, action_modes=0)
    venv = make_vec_env(cfg)
    spec = RLModuleSpec(module_class=rllib.SB3MlpPPOModule, observation_space=venv.observation_space,
                        action_space=venv.action_space, model_config=rllib.model_config(cfg))
    venv.close()
    module = spec.build()
    checkpoint = tmp_path / "old"
    with pytest.MonkeyPatch.context() as patch:
        for parent in ("agents", "agents.training")[:former.count(".")]:  # pickling imports the parents
            patch.setitem(sys.modules, parent, types.ModuleType(parent))
        patch.setitem(sys.modules, former, rllib)
        patch.setattr(rllib.SB3MlpPPOModule, "__module__", former)
        module.save_to_path(checkpoint.joinpath(*rllib._MODULE_PATH))
    pickled = checkpoint.joinpath(*rllib._MODULE_PATH, "class_and_ctor_args.pkl").read_bytes()
    strings = {arg for _, arg, _ in pickletools.genops(pickled) if isinstance(arg, str)}
    assert former in strings and not any(s.startswith("swarm_env.agents") for s in strings)
    loaded = rllib.load_module(checkpoint)
    assert not {"agents", "agents.training", *rllib.FORMER_MODULE_NAMES} & set(sys.modules)
    assert all(torch.equal(a, b) for a, b in zip(module.parameters(), loaded.parameters()))
