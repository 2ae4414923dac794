"""The differentiable SwarmHand: the task on the PyTorch twin, observations and a smooth reward
as tensors that carry gradients to the actions and the state.

    import swarm_env.diff
    env = swarm_env.diff.make(16, device="cpu")          # any EnvConfig field as a keyword
    obs = env.reset(seed=0)                              # float64 (16, observation_dim)
    obs, reward, terminated, truncated, info = env.step(actions)   # actions (16, action_dim)
    loss = -reward.sum(); loss.backward()                # d reward / d actions, through the SPH
    env.detach()                                         # cut the graph (short windows)

The Gymnasium env (SwarmHand-v0) stays the benchmark; this module is for gradient-based
learners and planners. Sub-env i reset with seed s draws the target and starting block of the
vector env's sub-env i (seed s + i) through the same task functions, and the dynamics are the
numba engine's: on the CPU by default the engine itself, differentiated by its adjoint
kernels (swarm_env.physics.adjoint), so its states are the benchmark's bit for bit; with
backend="twin" (and on a GPU) the PyTorch twin (swarm_env.physics.twin), equal to rounding.

The smooth reward replaces the benchmark's IoU by a soft IoU (soft_iou): the swarm's number
density on the IoU raster with the Gaussian cut at 4h instead of 2h (raster.SOFT_REACH, where
it is e^-16 of its peak, so the density is smooth in the positions to 1e-7, unlike the
engine's raster whose cut at 2h jumps by e^-4) and normalised by its own lattice sum, so that
it is 1 inside a swarm at rest spacing as the hard raster is; the hard "density >= 0.5" is
replaced by sigmoid(sharpness (density - 0.5)), and the intersection and union by their
products and probabilistic sums with the binary target. As sharpness grows the soft mask
tends to this raster's hard mask, which differs from the benchmark's by the Gaussian's share
between 2h and 4h (e^-4 of its peak at 2h) and so moves only cells near the 0.5 level. The reward is then the
benchmark's terms with the soft IoU: overlap w_o IoU~_t + progress w_p (IoU~_t - IoU~_{t-1}) -
force w_f mean(a^2) + shaping w_s (Phi_t - Phi_{t-1}); Phi is task.potential (a cell lookup,
constant between cells: it carries no gradient). info["iou"] (the benchmark's own IoU, from the
numba raster of the twin's positions) is there to check against.

``target_distance()`` is the smooth counterpart of Phi for learners: the particles' mean distance
to the target read bilinearly from the same distance map (``particle_distance``), so it has a
gradient everywhere, also for particles far beyond the soft IoU's reach of 4h.
``transport_distance()`` is the particles' root-mean-square distance to the target cells a
minimum-cost assignment matches them to (the oracle's matching: an optimal-transport distance),
so that its gradient spreads the swarm over the whole target.
Actions are clipped to [-1, 1] as in the benchmark, so a saturated component gets no gradient.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
from gymnasium.utils import seeding

from swarm_env import raster, task
from swarm_env.physics import sph
from swarm_env.physics.twin import Twin, engine_step

BACKENDS = ("auto", "engine", "twin")
"""Dynamics: "engine", the numba engine itself (the benchmark's bits) with its hand-written
adjoint (swarm_env.physics.adjoint), CPU only; "twin", the PyTorch twin (any device, autograd);
"auto": the engine on the CPU, the twin elsewhere. Both give the same numbers and gradients up
to rounding."""
DEFAULT_SHARPNESS = 20.0
"""Slope of the soft threshold per unit density (the mask goes 0.12 -> 0.88 over 0.4 -> 0.6)."""


def soft_rest_density(cfg: task.EnvConfig) -> float:
    """The soft raster's normaliser: its unnormalised sum at a site of the infinite square lattice
    of spacing dx, (sum_i exp(-(i dx)^2/h^2))^2 over |i dx| < SOFT_REACH h (separable)."""
    phys = cfg.physics
    reach = raster.SOFT_REACH * phys.h
    offsets = np.arange(-int(reach / phys.dx) - 1, int(reach / phys.dx) + 2) * phys.dx
    offsets = offsets[np.abs(offsets) < reach]
    return float(np.sum(np.exp(-(offsets / phys.h) ** 2))) ** 2


def density_raster(pos, cfg: task.EnvConfig):
    """The soft number density of each swarm on the IoU raster: (B, cells, cells), row 0 at the
    bottom, differentiable in pos (float64 (B, N, 2) [m]).

    n(c) = sum_j exp(-|c - x_j|^2 / h^2) / soft_rest_density over the square stencil
    |c - x_j| < SOFT_REACH h in each axis (separable: one batched matrix product); the torch
    form of raster.soft_iou_swarm's density (any device).
    """
    phys = cfg.physics
    cells = cfg.iou_cells
    h = phys.h
    reach = raster.SOFT_REACH * h
    centres = (torch.arange(cells, dtype=pos.dtype, device=pos.device) + 0.5) * (cfg.box_size / cells)

    def weights(coord):  # (B, N, 1) -> (B, N, cells)
        d = centres - coord
        return torch.where(d.abs() < reach, torch.exp(-(d * d) / (h * h)), torch.zeros_like(d))

    wx = weights(pos[..., 0:1])
    wy = weights(pos[..., 1:2])
    return torch.bmm(wy.transpose(1, 2), wx) / soft_rest_density(cfg)


class _SoftIoU(torch.autograd.Function):
    """raster.soft_iou_batch as an autograd node (CPU): the kernel returns the gradient with the value."""

    @staticmethod
    def forward(ctx, pos, masks, cfg, sharpness):
        p = np.ascontiguousarray(pos.detach().numpy(), dtype=np.float64)
        iou = np.empty(p.shape[0])
        grad = np.empty_like(p)
        phys = cfg.physics
        raster.soft_iou_batch(p, phys.h, cfg.box_size, cfg.box_size, soft_rest_density(cfg),
                              np.ascontiguousarray(masks.numpy(), dtype=np.bool_), float(sharpness), iou, grad)
        ctx.grad = torch.from_numpy(grad)
        return torch.from_numpy(iou)

    @staticmethod
    def backward(ctx, g):
        return g[:, None, None] * ctx.grad, None, None, None


def soft_iou(pos, target_masks, cfg: task.EnvConfig, sharpness: float = DEFAULT_SHARPNESS):
    """Soft IoU of each swarm with its binary target raster: (B,), differentiable in pos.

    sum(m t) / sum(m + t - m t), m = sigmoid(sharpness (density_raster - 0.5)), t the target
    mask (B, cells, cells) bool; see the module docstring for its relation to the IoU. On the
    CPU by the numba kernel raster.soft_iou_batch (value and gradient in one pass), elsewhere
    in torch; the two agree to rounding.
    """
    if pos.device.type == "cpu":
        return _SoftIoU.apply(pos, target_masks.cpu(), cfg, sharpness)
    return _soft_iou_torch(pos, target_masks, cfg, sharpness)


def _soft_iou_torch(pos, target_masks, cfg, sharpness):
    m = torch.sigmoid(sharpness * (density_raster(pos, cfg) - 0.5))
    t = target_masks.to(m.dtype)
    inter = (m * t).sum(dim=(1, 2))
    return inter / (m + t - m * t).sum(dim=(1, 2))


def benchmark_iou(pos, target_masks, cfg: task.EnvConfig) -> np.ndarray:
    """The benchmark's IoU (swarm_env.raster's thresholded raster) of positions (B, N, 2), float64 (B,)."""
    phys = cfg.physics
    pos = np.ascontiguousarray(pos.detach().cpu().numpy() if isinstance(pos, torch.Tensor) else pos)
    masks = np.asarray(target_masks.cpu().numpy() if isinstance(target_masks, torch.Tensor) else target_masks)
    out = np.empty(pos.shape[0])
    raster.iou_batch(np.asarray(pos, dtype=np.float64), phys.dx, phys.h, phys.box_width, phys.box_height,
                     np.ascontiguousarray(masks, dtype=np.bool_), np.empty((cfg.iou_cells, cfg.iou_cells)), out)
    return out


def particle_distance(pos, distance_maps, cfg: task.EnvConfig):
    """The particles' mean distance to the target, bilinear in each particle's position: (B,)
    [rest spacings], differentiable in pos (float64 (B, N, 2) [m]).

    D = mean_j d(x_j), d the bilinear interpolation of the distance map (Target.distance:
    (B, cells, cells), each cell centre's distance to the nearest target cell, row 0 at the
    bottom) between cell centres, constant beyond the outer centres. Equal to the map at cell
    centres; task.potential is -D read at each particle's cell instead (a step function, no
    gradient).
    """
    grid = (2.0 * pos / cfg.box_size - 1.0)[:, :, None, :]  # (B, N, 1, 2): x, y in [-1, 1]
    maps = distance_maps.to(pos.dtype)[:, None]             # (B, 1, cells, cells): row = y
    sampled = torch.nn.functional.grid_sample(maps, grid, mode="bilinear", padding_mode="border",
                                              align_corners=False)  # (B, 1, N, 1)
    return sampled[:, 0, :, 0].mean(dim=1)


def goal_distance(pos, goals, cfg: task.EnvConfig):
    """The particles' root-mean-square distance to their goals, (B,) [rest spacings],
    differentiable in pos.

    G = sqrt(mean_j |x_j - g_j|^2 + delta^2) / dx with delta = 1e-6 dx, so that the gradient,
    (x_j - g_j) / (N G dx^2), stays finite with every particle on its goal. pos, goals: float64
    (B, N, 2) [m] (goals constant)."""
    delta2 = (1e-6 * cfg.dx) ** 2
    return ((pos - goals).pow(2).sum(dim=2).mean(dim=1) + delta2).sqrt() / cfg.dx


def bilinear_counts(pos, side: int, box: float):
    """Each particle's unit count shared among the 4 observation cells whose centres surround it,
    by bilinear (tent) weights: float64 (B, side^2), row-major from the bottom-left cell, summing
    to N per swarm, continuous and piecewise linear in the positions (the histogram's smooth
    counterpart; a particle within half a cell of the box's edge gives the edge cells its share
    of the cells beyond). pos (B, N, 2) [m]."""
    batch = pos.shape[0]
    u = pos / (box / side) - 0.5  # in cell-centre units
    low = torch.floor(u.detach())
    frac = u - low
    low = low.to(torch.int64)
    counts = torch.zeros(batch, side * side, dtype=pos.dtype, device=pos.device)
    for dx_, dy_ in ((0, 0), (1, 0), (0, 1), (1, 1)):
        wx = frac[..., 0] if dx_ else 1.0 - frac[..., 0]
        wy = frac[..., 1] if dy_ else 1.0 - frac[..., 1]
        i = (low[..., 0] + dx_).clamp(0, side - 1)
        j = (low[..., 1] + dy_).clamp(0, side - 1)
        counts.scatter_add_(1, j * side + i, wx * wy)
    return counts


def observation(pos, vel, features, target_maps, cfg: task.EnvConfig, occupancy_gradient: bool = False):
    """The benchmark's observation (swarm_env.raster.summarise_swarm's layout) as float64 (B, dim).

    The occupancy grid is a histogram: without occupancy_gradient it carries no gradient; with
    it, its values stay the histogram's and its gradient is that of the bilinear counts
    (bilinear_counts, a straight-through estimator), zero where the histogram is clipped.
    Centroid, spread and mean velocity carry gradients (but where clipped); features and target
    maps are constants of the episode. The velocity map (velocity_in_obs; raster.velocity_map)
    is, like the histogram, a constant of each step.
    """
    batch, n, _ = pos.shape
    side = cfg.obs_grid
    box = cfg.box_size
    cell = box / side
    index = (pos.detach() / cell).to(torch.int64).clamp(max=side - 1)
    flat = index[..., 1] * side + index[..., 0]
    fill = cfg.dx * cfg.dx / (cell * cell)
    counts = torch.zeros(batch, side * side, dtype=pos.dtype, device=pos.device)
    counts.scatter_add_(1, flat, torch.full_like(flat, 1, dtype=pos.dtype))
    filled = counts * fill
    grid = 0.5 * filled.clamp(max=2.0)
    if occupancy_gradient and pos.requires_grad:
        smooth = 0.5 * fill * bilinear_counts(pos, side, box)
        grid = grid + (smooth - smooth.detach()) * (filled < 2.0)
    centre = pos.mean(dim=1)
    spread = ((pos - centre[:, None, :]) ** 2).mean(dim=1).sqrt() / (0.5 * box)
    mean_v = vel.mean(dim=1) / cfg.max_speed
    parts = [features, grid, 2.0 * centre / box - 1.0, spread.clamp(max=1.0), mean_v.clamp(-1.0, 1.0)]
    if cfg.observes_target:
        parts.append(target_maps)
    if cfg.velocity_in_obs:
        sums = torch.zeros(batch, 2, side * side, dtype=pos.dtype, device=pos.device)
        sums.scatter_add_(2, flat[:, None, :].expand(-1, 2, -1), vel.detach().transpose(1, 2))
        mean_cell = torch.where(counts[:, None] > 0, sums / counts[:, None].clamp(min=1.0), 0.0)
        parts.append((mean_cell / (raster.VELOCITY_MAP_SCALE * cfg.max_speed)).clamp(-1.0, 1.0).reshape(batch, -1))
    return torch.cat(parts, dim=1)


class DiffSwarmEnv:
    """num_envs SwarmHand swarms on the twin (see the module docstring); no autoreset."""

    def __init__(self, num_envs: int, device="cpu", sharpness: float = DEFAULT_SHARPNESS,
                 backend: str = "auto", config: task.EnvConfig | None = None, occupancy_gradient: bool = False,
                 iou_in_info: bool = True, **options):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if config is not None and options:
            raise TypeError("pass either config=EnvConfig(...) or keyword options, not both")
        if not (isinstance(sharpness, (int, float)) and math.isfinite(sharpness) and sharpness > 0):
            raise ValueError(f"sharpness must be a finite number > 0, got {sharpness!r}")
        self.config = config if config is not None else task.EnvConfig.from_kwargs(**options)
        self.num_envs = int(num_envs)
        self.device = torch.device(device)
        self.sharpness = float(sharpness)
        if not isinstance(occupancy_gradient, bool):
            raise ValueError(f"occupancy_gradient must be True or False, got {occupancy_gradient!r}")
        self.occupancy_gradient = occupancy_gradient
        if not isinstance(iou_in_info, bool):
            raise ValueError(f"iou_in_info must be True or False, got {iou_in_info!r}")
        self.iou_in_info = iou_in_info
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if backend == "auto":
            backend = "engine" if self.device.type == "cpu" else "twin"
        self.backend = backend
        self.twin = Twin(self.config.physics)
        self._workspaces = sph.new_batch_workspace(self.num_envs, self.config.n_particles)
        self.targets: list[task.Target] = []
        self.pos = self.vel = None
        self._steps = 0

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Draw every sub-env's target and starting block (sub-env i from seed + i, as the vector
        env) and return the observation, float64 (B, observation_dim)."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))):
            raise ValueError(f"seed must be an int or None, got {seed!r}")
        cfg = self.config
        pos, self.targets = [], []
        for i in range(self.num_envs):
            rng, _ = seeding.np_random(None if seed is None else int(seed) + i)
            self.targets.append(task.draw_target(cfg, rng, options))
            pos.append(task.start_positions(cfg, rng))
        tensor = lambda a, dtype=torch.float64: torch.as_tensor(np.stack(a), dtype=dtype, device=self.device)
        self.pos = tensor(pos)
        self.vel = torch.zeros_like(self.pos)
        self.masks = tensor([t.mask for t in self.targets], torch.bool)
        self._mask_array = np.stack([t.mask for t in self.targets])
        self._distances = np.stack([t.distance for t in self.targets])
        self.distance_maps = tensor(self._distances)
        self.features = tensor([t.features for t in self.targets])
        self.target_maps = tensor([t.target_map for t in self.targets])
        self._sites = [task.goal_sites(t, cfg) for t in self.targets]
        self._steps = 0
        self._soft = soft_iou(self.pos, self.masks, cfg, self.sharpness)
        self._phi = self._potential()
        return self.observation()

    def step(self, actions):
        """One env step: actions (B, action_dim) tensor in [-1, 1] (clipped). Returns (obs, reward,
        terminated, truncated, info): obs float64 (B, dim) and reward (B,) carry gradients;
        terminated is all False, truncated True once max_episode_steps are done (then reset);
        info: "soft_iou" (tensor), "iou" (the benchmark's, numpy; left out with iou_in_info=False,
        see make) and the reward terms."""
        if self.pos is None:
            raise RuntimeError("call reset() before step()")
        cfg = self.config
        if not isinstance(actions, torch.Tensor):
            actions = torch.as_tensor(actions, dtype=torch.float64, device=self.device)
        if actions.shape != (self.num_envs, cfg.action_dim):
            raise ValueError(f"actions must have shape ({self.num_envs}, {cfg.action_dim}), got {tuple(actions.shape)}")
        if not torch.isfinite(actions).all():
            raise ValueError("actions contain NaN or infinite values")
        actions = actions.to(torch.float64).clamp(-1.0, 1.0)
        fields = actions.reshape(-1, cfg.region_rows, cfg.region_cols, 2) * cfg.max_force
        if self.backend == "engine":
            self.pos, self.vel = engine_step(self.pos, self.vel, fields, cfg.physics, cfg.substeps,
                                             self._workspaces)
        else:
            self.pos, self.vel = self.twin.step(self.pos, self.vel, fields, cfg.substeps)
        previous, previous_phi = self._soft, self._phi
        self._soft = soft_iou(self.pos, self.masks, cfg, self.sharpness)
        self._phi = self._potential()
        terms = task.reward_terms(self._soft, previous, self._phi, previous_phi, actions, cfg)
        reward = sum(terms.values())
        self._steps += 1
        done = torch.full((self.num_envs,), self._steps >= cfg.max_episode_steps, device=self.device)
        info = {"soft_iou": self._soft, **({"iou": self.iou()} if self.iou_in_info else {}),
                **{f"reward_{k}": v for k, v in terms.items()}}
        return self.observation(), reward, torch.zeros_like(done), done, info

    def observation(self):
        """The current observation, float64 (B, observation_dim), differentiable (see observation)."""
        return observation(self.pos, self.vel, self.features, self.target_maps, self.config,
                           self.occupancy_gradient)

    def target_distance(self):
        """The particles' mean distance to the target in rest spacings, (B,), differentiable
        (particle_distance: bilinear in the positions, unlike the shaping potential)."""
        return particle_distance(self.pos, self.distance_maps, self.config)

    def transport_distance(self):
        """The swarm's optimal-transport distance to the target, (B,) [rest spacings],
        differentiable: the root-mean-square distance of the particles to the target cells a
        minimum-cost assignment of squared distances matches them to, distinct cells where the
        target has enough (task.assign_goals, the oracle's matching), i.e. the 2-Wasserstein
        distance between the particles and the target's cells for equal counts. The matching is
        computed at the current positions and held constant (goal_distance); since it minimises
        the same sum, that gives the distance's own gradient wherever the matching is unique.
        Unlike target_distance, which pulls each particle to its nearest target cell (so a
        swarm may pile onto one arm), it spreads the swarm over the whole target."""
        return goal_distance(self.pos, self.transport_goals(), self.config)

    def transport_goals(self):
        """The target cell each particle is matched to at the current positions, float64 (B, N, 2)
        [m], constant (transport_distance's matching; hold it to measure a change under one
        matching, as the gradient learner does over a window)."""
        pos = self.pos.detach().cpu().numpy()
        # scipy's assignment releases the GIL: the swarms' matchings on two threads (each its own,
        # so the result does not depend on the threads)
        with ThreadPoolExecutor(max_workers=2) as pool:
            goals = list(pool.map(task.assign_goals, pos, self._sites))
        return torch.as_tensor(np.stack(goals), device=self.device)

    def iou(self) -> np.ndarray:
        """The benchmark's IoU of the current positions (numba raster), float64 (B,)."""
        return benchmark_iou(self.pos, self._mask_array, self.config)

    def detach(self):
        """Cut the graph: the state (and the last soft IoU, which the next progress term uses)
        become leaves, so the next backward stops here."""
        self.pos = self.pos.detach()
        self.vel = self.vel.detach()
        self._soft = self._soft.detach()

    def _potential(self):
        phi = task.shaping_potential(self.pos.detach().cpu().numpy(), self._distances, self.config)
        return torch.as_tensor(phi, device=self.device)


def make(num_envs: int = 1, device="cpu", sharpness: float = DEFAULT_SHARPNESS, backend: str = "auto",
         occupancy_gradient: bool = False, iou_in_info: bool = True, **env_config) -> DiffSwarmEnv:
    """A DiffSwarmEnv of num_envs swarms on device ("cpu", "cuda", a torch.device) with the
    dynamics of backend (BACKENDS), with any EnvConfig field as a keyword (or
    config=EnvConfig(...)); occupancy_gradient: the observation's occupancy grid passes the
    bilinear counts' gradient (observation); iou_in_info: step's info carries the benchmark's IoU
    (a numba raster per swarm, about a sixth of an engine forward step at 64 envs). A learner
    that needs it only now and then passes False and calls iou() where it does."""
    return DiffSwarmEnv(num_envs, device=device, sharpness=sharpness, backend=backend,
                        occupancy_gradient=occupancy_gradient, iou_in_info=iou_in_info, **env_config)
