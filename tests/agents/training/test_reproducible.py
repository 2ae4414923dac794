"""Same seed, same config, same machine: PPO training gives the same bits (issue 19)."""

from dataclasses import replace

import numpy as np
import pytest

import train
from swarm_env.agents.controllers.policy import load_ppo_model, load_vecnormalize
from swarm_env.agents.training import callbacks
from swarm_env.agents.training.config import TrainConfig
from swarm_env.agents.training.ppo import latest_checkpoint, policy_paths, resume_state_path

# The issue's env (every 4 default step durations, distance shaping): with the shaping
# potential's distance map from cv2's precise transform (bits that depended on the heap), two
# such runs of 1,024 steps differed in 7 of 8 tries, of 2,048 steps in 8 of 8.
ISSUE_ENV = {"reward_shaping": 2.0, "step_duration": 0.0212, "max_episode_steps": 50}


def shaped(tmp_path, name: str, **overrides) -> TrainConfig:
    base = dict(out=str(tmp_path), name=name, algo="ppo", total_timesteps=2048, num_envs=16, n_steps=16,
                batch_size=32, n_epochs=2, net_arch=(32, 32), action_modes=6, action_repeat=1, checkpoint_every=0,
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
    first_cfg, second_cfg = shaped(tmp_path, "first"), shaped(tmp_path, "second")
    # Something allocated in between moves the heap, as another process's history would.
    filler = [np.empty(n) for n in range(1, 300, 7)]
    first = outcome(train.main(first_cfg), first_cfg)
    del filler
    second = outcome(train.main(second_cfg), second_cfg)
    assert first[0] == second[0]
    assert_same_bits(first[1], second[1])
    assert_same_bits(first[2], second[2])


SCHEDULES = {"lr_schedule": "linear", "final_learning_rate": 1e-5}
"""The step size annealed over the budget (TrainConfig.lr_schedule)."""


@pytest.mark.parametrize("use_sde, action_repeat, schedules", [(False, 1, {}), (True, 1, {}), (False, 4, {}),
                                                               (False, 1, SCHEDULES)])
def test_resumed_runs_go_on_bit_identically(tmp_path, monkeypatch, use_sde, action_repeat, schedules):
    """Resumed from a checkpoint at a rollout boundary (the end of a budget, a periodic one), a
    run ends with the bits of the uninterrupted run, with or without a decision interval, and with
    the step size's schedule where it holds: it follows the budget's total, not the session's."""
    small = dict(num_envs=4, total_timesteps=256, eval_every=128, use_sde=use_sde, sde_sample_freq=8,
                 action_repeat=action_repeat, **schedules)
    whole_cfg = shaped(tmp_path, "whole", checkpoint_every=128, **small)
    whole = outcome(train.main(whole_cfg), whole_cfg)
    assert [h.get("timesteps") for h in whole[0]] == [0, 128, 256, None]  # the final eval last

    # A budget of 128 steps, then --resume to 256. A schedule spans the budget given, so such a run
    # is not the 256-step one (its first half had the whole schedule): the crash below is its case.
    part_cfg = shaped(tmp_path, "part", **{**small, "total_timesteps": 128})
    train.main(part_cfg)
    assert resume_state_path(part_cfg.run_dir / "checkpoints", 128).is_file()
    resumed = train.main(replace(part_cfg, resume=True, total_timesteps=256))
    resumed = outcome(resumed, part_cfg)
    assert (resumed[0] == whole[0]) == (not schedules)
    if not schedules:
        assert_same_bits(resumed[1], whole[1])
        assert_same_bits(resumed[2], whole[2])

    # A crash after the periodic checkpoint at 128 steps (no metrics.json yet), then --resume.
    crash_cfg = shaped(tmp_path, "crash", checkpoint_every=128, **small)

    def crash(self):
        if self.model.num_timesteps > 128:
            raise RuntimeError("crash")

    with monkeypatch.context() as patch:
        patch.setattr(callbacks.IoULogCallback, "_on_rollout_end", crash)
        with pytest.raises(RuntimeError, match="crash"):
            train.main(crash_cfg)
    assert latest_checkpoint(crash_cfg.run_dir / "checkpoints")[0] == 128
    recovered = outcome(train.main(replace(crash_cfg, resume=True)), crash_cfg)
    assert recovered[0] == whole[0][2:]
    assert_same_bits(recovered[1], whole[1])
    assert_same_bits(recovered[2], whole[2])

    resume_state_path(crash_cfg.run_dir / "checkpoints", 256).write_bytes(b"garbage")
    with pytest.raises(ValueError, match="corrupt resume state.*ppo_resume_256_steps.pkl"):
        train.main(replace(crash_cfg, resume=True, total_timesteps=512))
