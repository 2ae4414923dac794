"""The PyTorch twin (swarm_env.physics.twin) against the numba engine: same numbers, exact gradients."""

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarm_env import task  # noqa: E402
from swarm_env.physics import PhysicsConfig, lattice_block, step_swarms, summation_density  # noqa: E402
from swarm_env.physics.twin import Twin, engine_step, gaussian  # noqa: E402
from swarm_env.physics import sph  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
CFG = task.EnvConfig()


def _rel(a, b):
    """Max-norm relative difference |a - b|_max / |b|_max (velocities pass through 0, so an
    entry-wise ratio would measure nothing)."""
    return float(np.abs(np.asarray(a) - b).max() / np.abs(b).max())


def driven_states(cfg=CFG, seed=0):
    """Four swarms of cfg's start block after 300 env steps under constant forces: one in a
    corner, one on the bottom wall, one on the top wall, one in the open with random region
    forces, so that wall images, corners, the spring, compressed and free-surface pressure
    all take part. float64 (4, N, 2) positions and velocities."""
    rng = np.random.default_rng(seed)
    phys = cfg.physics
    pos = np.stack([task.start_positions(cfg, rng) for _ in range(4)])
    vel = np.zeros_like(pos)
    field = np.zeros((4, cfg.region_rows, cfg.region_cols, 2))
    field[0] = (-3.0, -3.0)
    field[1] = (0.5, -3.5)
    field[2] = (0.0, 3.5)
    field[3] = rng.uniform(-1.0, 1.0, field[3].shape)
    step_swarms(pos, vel, field, phys, 40 * cfg.substeps)
    field[3] = rng.uniform(-1.0, 1.0, field[3].shape)
    step_swarms(pos, vel, field, phys, 260 * cfg.substeps)
    return pos, vel


@pytest.fixture(scope="module")
def states():
    return driven_states()


def _random_fields(rng, batch, cfg=CFG):
    return rng.uniform(-1.0, 1.0, (batch, cfg.region_rows, cfg.region_cols, 2)) * cfg.max_force


def test_importing_the_physics_does_not_load_torch():
    code = "import sys, swarm_env.physics; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "False"


def test_gaussian_is_the_engines_polynomial():
    s = np.linspace(0.0, 4.0, 1001)
    engine = np.array([sph.gaussian(v) for v in s])
    assert np.array_equal(gaussian(torch.tensor(s)).numpy(), engine)


def test_states_touch_walls_and_corners(states):
    pos, _ = states
    h2 = sph.SUPPORT_RADIUS * CFG.physics.h
    near = (pos < h2) | (pos > CFG.box_size - h2)
    assert near[0].all(axis=1).sum() >= 3  # corner particles: both coordinates near walls
    assert near[1, :, 1].sum() >= 10 and near[2, :, 1].sum() >= 10
    assert not near[3].any()


def test_density_equals_the_engines(states):
    pos, _ = states
    phys = CFG.physics
    expected = summation_density(pos, phys)
    assert _rel(Twin(phys).density(torch.tensor(pos)).numpy(), expected) < 1e-13


@pytest.mark.parametrize("no_slip", [True, False])
def test_one_env_step_equals_the_engine(states, no_slip):
    phys = CFG.physics if no_slip else dataclasses.replace(CFG.physics, no_slip=False)
    pos, vel = (a.copy() for a in states)
    fields = _random_fields(np.random.default_rng(1), pos.shape[0]) / np.sqrt(2.0)
    new_pos, new_vel = Twin(phys).step(torch.tensor(pos), torch.tensor(vel), torch.tensor(fields), CFG.substeps)
    step_swarms(pos, vel, fields, phys, CFG.substeps)
    for b in range(pos.shape[0]):
        assert _rel(new_pos[b].numpy(), pos[b]) < 1e-10
        assert _rel(new_vel[b].numpy(), vel[b]) < 1e-10


def test_reflection_backstop_and_spring_match_the_engine():
    # a fast block thrown at the left wall: particles cross it within a substep and are reflected
    phys = PhysicsConfig(dx=0.03)
    pos = lattice_block(4, 4, phys.dx, origin=(0.006, 0.4))[None].copy()
    vel = np.zeros_like(pos)
    vel[..., 0] = -4.0
    field = np.zeros((1, 1, 1, 2))
    new_pos, new_vel = Twin(phys).step(torch.tensor(pos), torch.tensor(vel), torch.tensor(field), 6)
    step_swarms(pos, vel, field, phys, 6)
    assert (vel[..., 0] > 0).any()  # the case happened: some particles were turned round
    assert _rel(new_pos.numpy(), pos) < 1e-12 and _rel(new_vel.numpy(), vel) < 1e-10


def test_default_episode_keeps_the_engines_iou():
    from swarm_env import diff
    from swarm_env.env import SwarmHandEnv

    env = SwarmHandEnv()
    env.reset(seed=5)
    twin_env = diff.make(1, backend="twin")
    twin_env.reset(seed=5)
    rng = np.random.default_rng(7)
    # smooth actions that move the swarm across the box and back: a random walk of region forces
    action = np.zeros(CFG.action_dim)
    worst = 0.0
    with torch.no_grad():
        for _ in range(CFG.max_episode_steps):
            action = np.clip(0.9 * action + 0.3 * rng.normal(size=action.shape), -1.0, 1.0)
            _, _, _, truncated, info = env.step(action)
            _, _, _, twin_truncated, twin_info = twin_env.step(torch.tensor(action[None]))
            worst = max(worst, abs(info["iou"] - twin_info["iou"][0]))
    assert truncated and bool(twin_truncated[0])
    assert worst <= 0.01


def _loss_fn(pos0, vel0, actions, weights, twin):
    pos, vel = pos0, vel0
    for a in actions:
        pos, vel = twin.step(pos, vel, a.reshape(-1, CFG.region_rows, CFG.region_cols, 2) * CFG.max_force,
                             CFG.substeps)
    return (weights * pos).sum()


def splash_state(cfg=CFG, seed=3):
    """A block thrown into the bottom-left corner, 4 env steps on: moving particles within 2h
    of both walls (images, corner images, the spring), pairs at generic distances. float64
    (1, N, 2) positions and velocities. (A swarm pressed against a wall at rest is no place
    for finite differences: its first row sits on the spring's onset, where the force has a
    kink of slope (c0 / gap)^2.)"""
    pos = lattice_block(12, 12, cfg.dx, origin=(0.05, 0.04))[None].copy()
    vel = np.zeros_like(pos)
    vel[..., 0] = -0.8
    vel[..., 1] = -0.5
    step_swarms(pos, vel, _random_fields(np.random.default_rng(seed), 1) * 0.4, cfg.physics, 4 * cfg.substeps)
    return pos, vel


@pytest.mark.parametrize("k", [1, 8])
def test_gradients_match_central_differences(states, k):
    """d loss / d (actions, initial positions, initial velocities) along random directions,
    loss = sum(w * positions after k env steps), against central differences.

    The pressure and viscous forces jump by e^-4 of their peak where a pair crosses r = 2h
    (the engine's kernel gradient is cut there), so a difference whose two points straddle a
    crossing measures the jump, not the derivative; the chance of one falls with the step
    and rounding grows as it falls. Each direction is therefore tried at three steps a decade
    apart and must agree within 1e-4 at one of them at least: a wrong gradient agrees at none.
    """
    rng = np.random.default_rng(10 + k)
    twin = Twin(CFG.physics)
    splash_pos, splash_vel = splash_state()
    pos_np = np.concatenate([splash_pos, states[0][3:]])
    vel_np = np.concatenate([splash_vel, states[1][3:]])
    pos0 = torch.tensor(pos_np, requires_grad=True)
    vel0 = torch.tensor(vel_np, requires_grad=True)
    actions = torch.tensor(rng.uniform(-0.6, 0.6, (k, 2, CFG.action_dim)), requires_grad=True)
    weights = torch.tensor(rng.normal(size=pos0.shape))
    inputs = [actions, pos0, vel0]
    grads = torch.autograd.grad(_loss_fn(pos0, vel0, actions, weights, twin), inputs)
    steps = {"actions": (1e-5, 1e-6, 1e-7), "positions": (1e-7, 1e-8, 1e-9), "velocities": (1e-6, 1e-7, 1e-8)}
    with torch.no_grad():
        for index, (name, epsilons) in enumerate(steps.items()):
            for _ in range(2):
                d = torch.tensor(rng.normal(size=inputs[index].shape))
                analytic = float((grads[index] * d).sum())
                errors = []
                for eps in epsilons:
                    values = []
                    for sign in (1.0, -1.0):
                        args = list(inputs)
                        args[index] = inputs[index] + sign * eps * d
                        values.append(float(_loss_fn(args[1], args[2], args[0], weights, twin)))
                    fd = (values[0] - values[1]) / (2.0 * eps)
                    errors.append(abs(analytic - fd) / abs(fd))
                assert min(errors) <= 1e-4, (name, analytic, errors)


def test_engine_adjoint_equals_the_twins_autograd(states):
    """The engine's step through swarm_env.physics.adjoint: its states are the engine's bits and
    its gradients (to positions, velocities and the field) the twin's autograd ones, on the
    wall, corner and open swarms and the splash, for a loss of positions and velocities."""
    splash_pos, splash_vel = splash_state()
    pos_np = np.concatenate([states[0], splash_pos])
    vel_np = np.concatenate([states[1], splash_vel])
    rng = np.random.default_rng(5)
    field_np = _random_fields(rng, pos_np.shape[0]) * 0.6
    weights = [torch.tensor(rng.normal(size=pos_np.shape)) for _ in range(2)]
    results = []
    for step in (lambda p, v, f: Twin(CFG.physics).step(p, v, f, CFG.substeps),
                 lambda p, v, f: engine_step(p, v, f, CFG.physics, CFG.substeps)):
        inputs = [torch.tensor(a, requires_grad=True) for a in (pos_np, vel_np, field_np)]
        pos, vel = step(*inputs)
        loss = (weights[0] * pos).sum() + (weights[1] * vel).sum()
        results.append([pos.detach().numpy()] + [g.numpy() for g in torch.autograd.grad(loss, inputs)])
    expected_pos, expected_vel = pos_np.copy(), vel_np.copy()
    step_swarms(expected_pos, expected_vel, field_np, CFG.physics, CFG.substeps)
    assert np.array_equal(results[1][0], expected_pos)
    for twin_value, engine_value in zip(results[0], results[1]):
        for b in range(pos_np.shape[0]):
            assert _rel(engine_value[b], twin_value[b]) < 1e-10


def test_bad_inputs_raise():
    twin = Twin(CFG.physics)
    pos = torch.zeros(1, 4, 2, dtype=torch.float64) + 0.5
    field = torch.zeros(1, 1, 1, 2, dtype=torch.float64)
    with pytest.raises(ValueError, match="float64"):
        twin.step(pos.float(), pos, field, 1)
    with pytest.raises(ValueError, match="vel"):
        twin.step(pos, pos[:, :2], field, 1)
    with pytest.raises(ValueError, match="field"):
        twin.step(pos, pos, field[0], 1)
    with pytest.raises(ValueError, match="n_substeps"):
        twin.step(pos, pos, field, 0)
    with pytest.raises(ValueError, match="wider"):
        Twin(PhysicsConfig(box_width=0.05, box_height=0.05, dx=0.03))
