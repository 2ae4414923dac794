"""The differentiable env (swarm_env.diff): the benchmark's task on the twin, a smooth reward."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarm_env import diff, task  # noqa: E402
from swarm_env.physics import lattice_block  # noqa: E402
from swarm_env.vector import SwarmHandVectorEnv  # noqa: E402

CFG = task.EnvConfig()


@pytest.mark.parametrize("backend, velocity", [("engine", False), ("twin", False), ("engine", True)])
def test_reset_and_steps_match_the_vector_env(backend, velocity):
    venv = SwarmHandVectorEnv(2, target_in_obs=True, velocity_in_obs=velocity)
    env = diff.make(2, target_in_obs=True, velocity_in_obs=velocity, backend=backend)
    obs, info = venv.reset(seed=11)
    twin_obs = env.reset(seed=11)
    assert twin_obs.shape == obs.shape and twin_obs.dtype == torch.float64
    # float32 rounding of the numba occupancy sums
    assert np.abs(twin_obs.numpy() - obs).max() < 1e-6
    rng = np.random.default_rng(0)
    with torch.no_grad():
        for _ in range(3):
            actions = rng.uniform(-1.2, 1.2, (2, CFG.action_dim))
            obs, reward, _, _, info = venv.step(actions)
            twin_obs, twin_reward, terminated, truncated, twin_info = env.step(torch.tensor(actions))
            assert np.abs(twin_obs.numpy() - obs).max() < 1e-6
            assert not velocity or np.abs(obs[:, -512:]).max() > 0.01  # the velocity map is compared too
            np.testing.assert_array_equal(twin_info["iou"], info["iou"])
            if backend == "engine":  # the engine's own bits
                assert np.array_equal(env.pos.numpy(), venv._pos)
            # the force term is the benchmark's exactly (same clip, same mean)
            np.testing.assert_allclose(twin_info["reward_force"].numpy(), info["reward_force"], rtol=1e-12)
    assert not terminated.any() and not truncated.any()


def test_reward_carries_gradients_to_actions_and_detach_cuts_them():
    env = diff.make(2, n_particles=36, region_grid=(2, 2))
    env.reset(seed=0)
    actions = torch.full((2, env.config.action_dim), 0.3, dtype=torch.float64, requires_grad=True)
    _, reward, _, _, info = env.step(actions)
    _, reward2, _, _, _ = env.step(actions)
    (grad,) = torch.autograd.grad((reward + reward2).sum(), actions)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0
    assert env.pos.requires_grad
    env.detach()
    assert not env.pos.requires_grad and env.pos.grad_fn is None
    _, reward3, _, _, _ = env.step(torch.zeros_like(actions))
    assert not reward3.requires_grad  # nothing upstream of the cut needs a gradient


@pytest.mark.parametrize("backend", ["engine", "twin"])
def test_smooth_reward_gradient_matches_central_differences(backend):
    env = diff.make(1, n_particles=36, region_grid=(2, 2), backend=backend)
    env.reset(seed=4)
    start = env.pos.clone(), env.vel.clone(), env._soft.clone()
    rng = np.random.default_rng(1)
    base = torch.tensor(rng.uniform(-0.5, 0.5, (3, 1, env.config.action_dim)))

    def total(actions):
        env.pos, env.vel, env._soft = (t.clone() for t in start)
        env._steps = 0
        return sum(env.step(a)[1].sum() for a in actions)

    a = base.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(total(a), a)
    direction = torch.tensor(rng.normal(size=base.shape))
    eps = 1e-6
    with torch.no_grad():
        fd = (float(total(base + eps * direction)) - float(total(base - eps * direction))) / (2 * eps)
    assert float((grad * direction).sum()) == pytest.approx(fd, rel=1e-4)


def test_density_raster_is_one_inside_a_rest_lattice_and_half_on_its_edge():
    cfg = CFG
    block = lattice_block(30, 30, cfg.dx, origin=(0.2, 0.2))[None]
    density = diff.density_raster(torch.tensor(block), cfg)[0].numpy()
    cell = cfg.box_size / cfg.iou_cells
    centre = int(0.2 / cell + 15 * cfg.dx / cell)
    assert density[centre, centre] == pytest.approx(1.0, abs=1e-3)
    # on the block's straight edge, half a spacing beyond the outer particles (the profile
    # along a row through the middle, interpolated linearly between cell centres)
    edge_x = 0.2 + 30 * cfg.dx
    centres = (np.arange(cfg.iou_cells) + 0.5) * cell
    at = np.interp(edge_x, centres, density[centre])
    assert at == pytest.approx(0.5, abs=0.02)


def test_soft_iou_of_a_swarm_on_its_own_raster_is_high_and_falls_away_from_it():
    cfg = CFG
    pos = torch.tensor(lattice_block(12, 12, cfg.dx, origin=(0.3, 0.3))[None])
    mask = diff.density_raster(pos, cfg) >= 0.5
    own = diff.soft_iou(pos, mask, cfg, sharpness=200.0)
    shifted = diff.soft_iou(pos + 0.1, mask, cfg, sharpness=200.0)
    side = 12 * cfg.dx  # the raster's square: half a spacing beyond the outer particles
    overlap = (side - 0.1) ** 2
    assert float(own[0]) > 0.99
    assert float(shifted[0]) == pytest.approx(overlap / (2 * side ** 2 - overlap), abs=0.02)
    assert diff.benchmark_iou(pos, mask, cfg)[0] > 0.9


def test_benchmark_iou_of_a_batch_is_each_swarms_summary_iou_bit_for_bit():
    # raster.iou_batch reuses one density scratch across the batch (serially; a thread per swarm
    # measured slower): each swarm's IoU must still be the env's own (summarise_swarm), whatever
    # else the batch holds
    from swarm_env import raster

    cfg, phys = CFG, CFG.physics
    rng = np.random.default_rng(3)
    base = lattice_block(12, 12, cfg.dx, origin=(0.3, 0.3))
    pos = np.stack([base + rng.normal(0.0, s, base.shape) for s in (0.0, 0.005, 0.02, 0.05, 0.1, 0.2)])
    pos = np.clip(pos, 0.0, cfg.box_size)
    own = diff.density_raster(torch.tensor(pos[:1]), cfg)[0].numpy() >= 0.5
    masks = np.stack([own, np.roll(own, 3, axis=0), own, ~own, own, np.roll(own, -5, axis=1)])
    grid = cfg.obs_grid
    single = []
    for b in range(len(pos)):
        density = np.empty((cfg.iou_cells, cfg.iou_cells))
        out = np.empty(grid * grid + raster.SUMMARY_SIZE, dtype=np.float32)
        single.append(raster.summarise_swarm(pos[b], np.zeros_like(pos[b]), phys.dx, phys.h, phys.box_width,
                                             phys.box_height, 1.0, masks[b], density, out))
    batch = diff.benchmark_iou(pos, masks, cfg)
    assert batch.tolist() == single
    assert len(set(single)) > 3  # the swarms score apart: a mix-up between them would show


def test_iou_in_info_false_leaves_out_only_the_benchmark_iou_which_iou_still_gives():
    envs = [diff.make(2, n_particles=36, iou_in_info=flag) for flag in (True, False)]
    action = torch.full((2, CFG.action_dim), 0.4, dtype=torch.float64)
    infos = []
    for env in envs:
        env.reset(seed=4)
        with torch.no_grad():
            for _ in range(3):
                obs, reward, _, _, info = env.step(action)
        infos.append((obs, reward, info))
    (obs_a, reward_a, info_a), (obs_b, reward_b, info_b) = infos
    assert set(info_a) - set(info_b) == {"iou"} and set(info_b) < set(info_a)
    assert torch.equal(obs_a, obs_b) and torch.equal(reward_a, reward_b)
    assert envs[1].iou().tolist() == info_a["iou"].tolist()
    with pytest.raises(ValueError, match="iou_in_info"):
        diff.make(1, iou_in_info=1)


def test_soft_iou_kernel_equals_its_torch_form_in_value_and_gradient():
    env = diff.make(3)
    env.reset(seed=2)
    rng = np.random.default_rng(3)
    with torch.no_grad():
        for _ in range(5):
            env.step(torch.tensor(rng.uniform(-1.0, 1.0, (3, CFG.action_dim))))
    values, grads = [], []
    for fn in (diff.soft_iou, diff._soft_iou_torch):
        pos = env.pos.clone().requires_grad_(True)
        iou = fn(pos, env.masks, CFG, 20.0)
        (grad,) = torch.autograd.grad((iou * torch.tensor([1.0, -2.0, 0.5])).sum(), pos)
        values.append(iou.detach().numpy())
        grads.append(grad.numpy())
    np.testing.assert_allclose(values[0], values[1], rtol=1e-12)
    assert np.abs(grads[0] - grads[1]).max() < 1e-10 * np.abs(grads[1]).max()


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="num_envs"):
        diff.make(0)
    with pytest.raises(ValueError, match="backend"):
        diff.make(1, backend="jax")
    with pytest.raises(ValueError, match="sharpness"):
        diff.make(1, sharpness=-1.0)
    with pytest.raises(TypeError, match="unknown"):
        diff.make(1, no_such_option=3)
    env = diff.make(1, n_particles=16, region_grid=(1, 1))
    with pytest.raises(RuntimeError, match="reset"):
        env.step(torch.zeros(1, 2, dtype=torch.float64))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(1, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="NaN"):
        env.step(torch.full((1, 2), float("nan"), dtype=torch.float64))


def test_particle_distance_is_the_map_at_cell_centres_and_smooth_between():
    env = diff.make(2, n_particles=36)
    env.reset(seed=4)
    cfg = env.config
    cells = cfg.iou_cells
    cell = cfg.box_size / cells
    rng = np.random.default_rng(0)
    index = rng.integers(0, cells, size=(2, 36, 2))
    centres = torch.tensor((index + 0.5) * cell, dtype=torch.float64)
    at_centres = diff.particle_distance(centres, env.distance_maps, cfg)
    # at cell centres the bilinear read is the map itself, i.e. minus the shaping potential
    np.testing.assert_allclose(at_centres.numpy(), -task.potential(centres.numpy(), env._distances, cfg), rtol=1e-12)
    # off the centres: a gradient, equal to central differences
    pos = torch.tensor(rng.uniform(0.1, 0.9, (2, 36, 2)), requires_grad=True)
    (grad,) = torch.autograd.grad(diff.particle_distance(pos, env.distance_maps, cfg).sum(), pos)
    eps = 1e-6
    for b, j, k in ((0, 3, 0), (1, 17, 1), (0, 30, 1)):
        shifted = [pos.detach().clone() for _ in range(2)]
        shifted[0][b, j, k] += eps
        shifted[1][b, j, k] -= eps
        plus, minus = (diff.particle_distance(p, env.distance_maps, cfg)[b].item() for p in shifted)
        assert grad[b, j, k].item() == pytest.approx((plus - minus) / (2 * eps), rel=1e-5, abs=1e-9)
    assert grad.abs().sum() > 0
    assert torch.equal(env.target_distance(), diff.particle_distance(env.pos, env.distance_maps, cfg))


def test_transport_distance_is_the_oracles_matching_and_its_gradient_points_to_the_goals():
    env = diff.make(2, n_particles=36)
    env.reset(seed=4)
    cfg = env.config
    pos = env.pos.numpy()
    goals = np.stack([task.assign_goals(pos[b], task.goal_sites(env.targets[b], cfg)) for b in range(2)])
    rms = np.sqrt(((pos - goals) ** 2).sum(axis=2).mean(axis=1)) / cfg.dx
    np.testing.assert_allclose(env.transport_distance().numpy(), rms, rtol=1e-9)
    # one particle per cell while the target has cells enough; the rest share
    sites = [len(task.goal_sites(t, cfg)) for t in env.targets]
    assert [len(np.unique(g, axis=0)) for g in goals] == [min(cfg.n_particles, m) for m in sites]
    # goal_distance's gradient: central differences, and (x - g) / (N G dx^2)
    x = torch.tensor(pos, requires_grad=True)
    g = torch.as_tensor(goals)
    (grad,) = torch.autograd.grad(diff.goal_distance(x, g, cfg).sum(), x)
    expected = (pos - goals) / (cfg.n_particles * rms[:, None, None] * cfg.dx ** 2)
    np.testing.assert_allclose(grad.numpy(), expected, rtol=1e-6)
    eps = 1e-7
    for b, j, k in ((0, 3, 0), (1, 17, 1)):
        shifted = [x.detach().clone() for _ in range(2)]
        shifted[0][b, j, k] += eps
        shifted[1][b, j, k] -= eps
        plus, minus = (diff.goal_distance(p, g, cfg)[b].item() for p in shifted)
        assert grad[b, j, k].item() == pytest.approx((plus - minus) / (2 * eps), rel=1e-5)
    # finite at a goal (the delta of goal_distance), and zero there
    at = g.clone().requires_grad_()
    (at_goal,) = torch.autograd.grad(diff.goal_distance(at, g, cfg).sum(), at)
    assert torch.isfinite(at_goal).all() and at_goal.abs().max() == 0


def test_bilinear_counts_share_each_particle_and_match_central_differences():
    rng = np.random.default_rng(3)
    pos = torch.tensor(rng.uniform(0.0, 1.0, (2, 36, 2)), requires_grad=True)
    counts = diff.bilinear_counts(pos, 16, 1.0)
    np.testing.assert_allclose(counts.sum(dim=1).detach().numpy(), [36.0, 36.0], rtol=1e-12)
    # a particle at a cell centre counts wholly there (row-major from the bottom-left, as the histogram)
    centre = torch.tensor([[[(3 + 0.5) / 16, (5 + 0.5) / 16]]], dtype=torch.float64)
    assert diff.bilinear_counts(centre, 16, 1.0)[0, 5 * 16 + 3].item() == pytest.approx(1.0)
    weights = torch.tensor(rng.normal(size=(2, 256)))
    (grad,) = torch.autograd.grad((diff.bilinear_counts(pos, 16, 1.0) * weights).sum(), pos)
    eps = 1e-7
    for b, j, k in ((0, 3, 0), (1, 17, 1), (0, 30, 1)):
        shifted = [pos.detach().clone() for _ in range(2)]
        shifted[0][b, j, k] += eps
        shifted[1][b, j, k] -= eps
        plus, minus = ((diff.bilinear_counts(p, 16, 1.0) * weights)[b].sum().item() for p in shifted)
        assert grad[b, j, k].item() == pytest.approx((plus - minus) / (2 * eps), rel=1e-5, abs=1e-9)


def test_occupancy_gradient_keeps_the_histogram_and_passes_the_bilinear_counts_gradient():
    plain = diff.make(2, n_particles=36)
    passing = diff.make(2, n_particles=36, occupancy_gradient=True)
    actions = torch.full((2, plain.config.action_dim), 0.3, dtype=torch.float64, requires_grad=True)
    grads = []
    for env in (plain, passing):
        env.reset(seed=2)
        obs = env.step(actions)[0]
        grid = obs[:, 6:6 + 256]
        grads.append(torch.autograd.grad(grid.sum() + (grid ** 2).sum(), actions, allow_unused=True)[0])
        assert torch.equal(obs.detach(), plain.observation().detach())  # the same values, bit for bit
    assert grads[0] is None or grads[0].abs().sum() == 0  # a histogram: no gradient
    assert grads[1].abs().sum() > 0
    with pytest.raises(ValueError, match="occupancy_gradient"):
        diff.make(1, occupancy_gradient=1)
