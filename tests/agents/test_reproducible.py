"""Same seed, same config, same machine: PPO training gives the same bits (issue 19)."""

import numpy as np
import torch

import train
from agents.config import TrainConfig
from agents.ppo import load_ppo_model, load_vecnormalize, policy_paths

# The issue's env (every 4 default step durations, distance shaping): with the shaping
# potential's distance map from cv2's precise transform (bits that depended on the heap), two
# such runs differed in 5 of 5 tries (parameters and VecNormalize statistics).
ISSUE_ENV = {"reward_shaping": 2.0, "step_duration": 0.0212, "max_episode_steps": 50}


def shaped(tmp_path, name: str, **overrides) -> TrainConfig:
    base = dict(out=str(tmp_path), name=name, algo="ppo", total_timesteps=1024, num_envs=16, n_steps=16,
                batch_size=32, n_epochs=2, net_arch=(32, 32), action_modes=6, checkpoint_every=0,
                eval_every=512, eval_episodes=2, progress_bar=False, env=ISSUE_ENV)
    return TrainConfig(**{**base, **overrides})


def outcome(metrics: dict, cfg: TrainConfig) -> tuple[list, dict, dict]:
    """(evaluation history without wall times, policy parameters, VecNormalize statistics)."""
    history = [{k: v for k, v in h.items() if k != "wall_s"}
               for h in metrics["ppo"]["eval_history"] + [metrics["ppo"]["final_eval"]]]
    model_path, stats_path = policy_paths(cfg.run_dir, "ppo")
    params = {k: v.numpy() for k, v in load_ppo_model(model_path).policy.state_dict().items()}
    stats = load_vecnormalize(stats_path)
    moments = {f"{name}.{m}": getattr(vars(stats)[name], m) for name in ("ret_rms", "obs_rms")
               if name in vars(stats) for m in ("mean", "var", "count")}
    return history, params, moments


def assert_same_bits(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_two_runs_give_the_same_bits(tmp_path):
    threads = torch.get_num_threads()
    first_cfg, second_cfg = shaped(tmp_path, "first"), shaped(tmp_path, "second")
    # Something allocated in between moves the heap, as another process's history would.
    filler = [np.empty(n) for n in range(1, 300, 7)]
    first = outcome(train.main(first_cfg), first_cfg)
    del filler
    second = outcome(train.main(second_cfg), second_cfg)
    torch.set_num_threads(threads)
    assert first[0] == second[0]
    assert_same_bits(first[1], second[1])
    assert_same_bits(first[2], second[2])
