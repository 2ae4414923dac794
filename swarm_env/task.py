"""The SwarmHand task, for a batch of B swarms: configuration, targets, observation, reward.

The single env (``swarm_env.env``) is a batch of one and the native vector env
(``swarm_env.vector``) a batch of many; both call these functions and the same numba
kernels, so their dynamics cannot drift apart.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from dataclasses import dataclass, fields

import cv2
import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.optimize import linear_sum_assignment

from swarm_env import DEFAULT_MAX_EPISODE_STEPS
from swarm_env.physics import PhysicsConfig, lattice_block, sph
from swarm_env.physics.solver import kernel_args
from swarm_env.raster import (SUMMARY_SIZE, VELOCITY_MAP_SCALE, cell_shares, cell_values, squared_distances,
                              step_and_summarise_batch, step_and_summarise_parallel, summarise_batch,
                              summarise_batch_parallel, velocity_map_batch)
from swarm_env.vision import FEATURE_NAMES, PRESHAPES, analyse, extract_features, render_preshape

# The target raster is drawn at this many samples per cell side, then averaged: a cell
# belongs to the target when at least half of it is covered.
_SUPERSAMPLE = 4
# Threshold of the binary mask images (render_preshape gives 0 / 255).
_MASK_LEVEL = 127
# Physical time of an env step [s] when substeps is derived: 8 SPH steps of the default
# 144-particle swarm (dt = 0.663 ms), so its episodes are what they always were.
DEFAULT_STEP_DURATION = 0.0053


@dataclass(frozen=True)
class EnvConfig:
    """Parameters of SwarmHand-v0. Every field can be passed to ``gym.make`` as a keyword.

    Derived values (properties): dx, physics, region_rows, region_cols, action_dim,
    observation_dim, iou_cells, step_seconds, max_speed.
    """

    n_particles: int = 144
    """Number of fluid particles in the swarm."""
    fluid_area_fraction: float = 0.06
    """Share of the box the swarm covers at rest spacing; sets dx = sqrt(fraction W H / N).
    Small enough that the longest preshape (the line) still fits the box at matched area."""
    box_size: float = 1.0
    """Side of the square box [m]."""
    region_grid: tuple[int, int] = (8, 8)
    """Regions of the action (rows, cols); each region carries one 2D body force."""
    max_force: float = 5.0
    """Body acceleration at action +-1 in each component [m/s^2]; the force on a particle is
    the bilinear interpolation between region centres (swarm_env.physics.sph.sample_body_accel)."""
    drag: float = 5.0
    """Linear drag of the medium [1/s]; terminal speed is max_force / drag per axis."""
    sound_speed_factor: float = 10.0
    """Artificial sound speed over the largest expected speed (max_speed)."""
    substeps: int | None = None
    """SPH time steps per env step (each of PhysicsConfig.dt). None (default): derived from
    step_duration, so an env step, and an episode, last the same physical time whatever
    n_particles (dt shrinks with dx: 8 substeps at 144 particles, 16 at 576, 32 at 2,304).
    After construction it holds the resolved count."""
    step_duration: float | None = None
    """Physical time one env step should last [s]; substeps = max(1, round(step_duration /
    dt)), and the step then lasts step_seconds = substeps dt. None: DEFAULT_STEP_DURATION
    (unless substeps is given; giving both is an error). After construction it is None
    whenever substeps was resolved from it, so to_dict() round-trips."""
    max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS
    """Env steps per episode before truncation (the registered TimeLimit and the vector env)."""
    obs_grid: int = 16
    """Side of the occupancy grid (and of the target map) in the observation."""
    preshapes: tuple[str, ...] = PRESHAPES
    """Preshape kinds a reset draws from (uniformly)."""
    aperture_range: tuple[float, float] = (0.0, 1.0)
    """Apertures a reset draws from (uniformly), within [0, 1]."""
    target_style: str = "mask"
    """Image the features are extracted from: "mask" (clean silhouette) or "photo"."""
    image_size: int = 256
    """Side of the rendered preshape image [px]."""
    randomize_pose: bool = False
    """Draw the target's pose (rotation, proportions, position) at random instead of the
    canonical centred, upright hand; the target map then joins the observation."""
    target_in_obs: bool = False
    """Append the coarse target map to the observation even in the canonical pose."""
    velocity_in_obs: bool = False
    """Append the velocity map to the observation: each observation cell's mean particle
    velocity (x, then y) over raster.VELOCITY_MAP_SCALE x max_speed, clipped to [-1, 1], 0 in
    empty cells. The occupancy grid says where the swarm is, not where it goes: a controller
    that sees only positions cannot brake a swarm that is still flowing (the oracle reads the
    particles' velocities)."""
    start_offset: float = 0.1
    """The starting block's centre is shifted from the box centre by up to this share of the
    box in x and y (uniform)."""
    iou_cells_per_dx: float = 1.0
    """Resolution of the IoU raster: cells per rest spacing."""
    reward_overlap: float = 1.0
    """Weight of the IoU term (reward = weight * IoU, every step)."""
    reward_progress: float = 5.0
    """Weight of the IoU improvement term (weight * (IoU_t - IoU_{t-1}))."""
    reward_force: float = 0.01
    """Weight of the force penalty (-weight * mean squared action)."""
    reward_shaping: float = 0.0
    """Weight of the distance shaping term, weight * (Phi_t - Phi_{t-1}) with the potential
    Phi = -(mean distance of the particles to the nearest target cell, in rest spacings);
    0, the benchmark's default, leaves the reward as the three terms above."""

    def __post_init__(self):
        if self.substeps is not None and self.step_duration is not None:
            raise ValueError("give substeps or step_duration, not both (substeps = round(step_duration / dt))")
        if self.step_duration is not None:
            value = self.step_duration
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(value) or value <= 0:
                raise ValueError(f"step_duration must be a finite number > 0 [s], got {value!r}")
        ints = ("n_particles", "max_episode_steps", "obs_grid", "image_size") + (
            ("substeps",) if self.substeps is not None else ())
        for name in ints:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        reals = ("fluid_area_fraction", "box_size", "max_force", "drag", "sound_speed_factor",
                 "start_offset", "iou_cells_per_dx", "reward_overlap", "reward_progress",
                 "reward_force", "reward_shaping")
        for name in reals:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        for name in ("box_size", "max_force", "drag", "sound_speed_factor", "iou_cells_per_dx"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.fluid_area_fraction <= 0.5:
            raise ValueError(f"fluid_area_fraction must be in (0, 0.5], got {self.fluid_area_fraction!r}")
        if not 0 <= self.start_offset <= 0.25:
            raise ValueError(f"start_offset must be in [0, 0.25], got {self.start_offset!r}")
        for name in ("randomize_pose", "target_in_obs", "velocity_in_obs"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        for name in ("reward_overlap", "reward_progress", "reward_force", "reward_shaping"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        grid = tuple(self.region_grid)
        if len(grid) != 2 or any(isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < 1
                                 for g in grid):
            raise ValueError(f"region_grid must be two integers >= 1 (rows, cols), got {self.region_grid!r}")
        object.__setattr__(self, "region_grid", (int(grid[0]), int(grid[1])))
        kinds = tuple(self.preshapes)
        if not kinds:
            raise ValueError("preshapes must name at least one preshape")
        for kind in kinds:
            if kind not in PRESHAPES:
                raise ValueError(f"unknown preshape {kind!r} in preshapes; choose from {PRESHAPES}")
        object.__setattr__(self, "preshapes", kinds)
        lo, hi = self.aperture_range
        if not (0.0 <= lo <= hi <= 1.0):
            raise ValueError(f"aperture_range must satisfy 0 <= low <= high <= 1, got {self.aperture_range!r}")
        object.__setattr__(self, "aperture_range", (float(lo), float(hi)))
        if self.target_style not in ("mask", "photo"):
            raise ValueError(f"target_style must be 'mask' or 'photo', got {self.target_style!r}")
        if self.image_size < 32:
            raise ValueError(f"image_size must be >= 32, got {self.image_size!r}")
        if self.n_particles < 4:
            raise ValueError(f"n_particles must be >= 4, got {self.n_particles!r}")
        # Builds the PhysicsConfig once, so bad physics values fail here, naming their field.
        dt = self.physics.dt
        if self.substeps is None:
            duration = DEFAULT_STEP_DURATION if self.step_duration is None else float(self.step_duration)
            object.__setattr__(self, "substeps", max(1, int(round(duration / dt))))
            object.__setattr__(self, "step_duration", None)
        object.__setattr__(self, "substeps", int(self.substeps))

    @property
    def dx(self) -> float:
        """Rest spacing [m]: the swarm covers fluid_area_fraction of the box at rest."""
        return math.sqrt(self.fluid_area_fraction * self.box_size ** 2 / self.n_particles)

    @property
    def max_speed(self) -> float:
        """Terminal speed under the largest force along one axis, max_force / drag [m/s]
        (a diagonal force at the limit of both components goes sqrt(2) faster: Mach 0.14)."""
        return self.max_force / self.drag

    @property
    def physics(self) -> PhysicsConfig:
        """The SPH world of this task (c0 = sound_speed_factor * max_speed)."""
        return _physics(self.box_size, self.dx, self.sound_speed_factor * self.max_speed,
                        self.drag, self.max_force * math.sqrt(2.0))

    @property
    def region_rows(self) -> int:
        return self.region_grid[0]

    @property
    def region_cols(self) -> int:
        return self.region_grid[1]

    @property
    def action_dim(self) -> int:
        """2 force components per region."""
        return 2 * self.region_rows * self.region_cols

    @property
    def observes_target(self) -> bool:
        """Whether the coarse target map is part of the observation."""
        return self.randomize_pose or self.target_in_obs

    @property
    def observation_dim(self) -> int:
        """6 features + obs_grid^2 occupancy + 6 swarm statistics (+ obs_grid^2 target map)
        (+ 2 obs_grid^2 velocity map)."""
        grid = self.obs_grid ** 2
        return (len(FEATURE_NAMES) + grid + SUMMARY_SIZE + (grid if self.observes_target else 0)
                + (2 * grid if self.velocity_in_obs else 0))

    @property
    def iou_cells(self) -> int:
        """Side of the IoU raster (cells)."""
        return max(8, int(round(self.box_size / self.dx * self.iou_cells_per_dx)))

    @property
    def step_seconds(self) -> float:
        """Physical time of one env step [s]."""
        return self.substeps * self.physics.dt

    @classmethod
    def from_kwargs(cls, **kwargs) -> "EnvConfig":
        """EnvConfig from keyword arguments, naming any that is not a field."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise TypeError(f"unknown SwarmHand option(s) {unknown}; valid options: {sorted(names)}")
        return cls(**kwargs)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@functools.lru_cache(maxsize=64)
def _physics(box, dx, c0, drag, max_accel) -> PhysicsConfig:
    # PhysicsConfig.rho0 sums a lattice: build each world once, not at every property access.
    return PhysicsConfig(box_width=box, box_height=box, dx=dx, c0=c0, drag=drag, max_body_accel=max_accel)


@dataclass(frozen=True)
class Target:
    """One episode's target preshape.

    kind, aperture: what was drawn (IMAGE_KIND and the aperture feature for a target given as
    an image); image: the picture the features are extracted from (uint8, mask or photo, or the
    given image); silhouette: the hand's binary mask image (uint8 {0, 255}; for a given image
    the pipeline's segmentation, forearm removed, at its working size);
    features: float32 (6,); mask: bool (iou_cells, iou_cells), row 0 at the bottom; target_map:
    float32 (obs_grid^2,) covered share of each observation cell; transform: (s, uc, vc, x0, y0)
    mapping image pixel (u, v) to the box: x = x0 + s (u - uc), y = y0 - s (v - vc);
    distance: float32 (iou_cells, iou_cells) distance of each raster cell's centre to the
    nearest target cell's centre, in rest spacings (0 on the target).
    """

    kind: str
    aperture: float
    image: np.ndarray
    silhouette: np.ndarray
    features: np.ndarray
    mask: np.ndarray
    target_map: np.ndarray
    transform: tuple[float, float, float, float, float]
    distance: np.ndarray


IMAGE_KIND = "image"
"""Target.kind (and info["preshape"]) of a target given as an image."""
RESET_OPTIONS = ("preshape", "aperture", "target_image")
RENDER_ATTEMPTS = 8
"""Hands drawn for one target before a reset gives up: where the vision pipeline cannot read a
rendering (the fuzz met one photo in about 10^4 resets), the next one of the same class and
aperture is drawn from the same generator, so the reset stays deterministic."""


def draw_target(cfg: EnvConfig, rng: np.random.Generator, options: dict | None = None) -> Target:
    """Draw a target (kind and aperture from rng, or from options) and place it in the box.

    options: {"preshape": kind, "aperture": a} (either may be left out), or {"target_image":
    image}: any hand image (a path or an array, as ``swarm_env.vision.extract_features``
    takes); it goes through the vision pipeline, its features fill the observation and its
    segmented silhouette becomes the target, placed like a drawn one. A bad image raises
    ValueError naming the problem. The silhouette is
    scaled so its area equals the swarm's, N dx^2, and centred (canonical pose) or placed at a
    random position (randomize_pose); where the matched area would not fit in 90 % of the box
    it is scaled down to fit, and a perfect imitation then covers all of it. The scale is then
    refined so the binary target raster holds as many cells as the swarm covers. A drawn hand
    whose rendering the vision pipeline cannot read is replaced by the next one the generator
    draws (RENDER_ATTEMPTS).
    """
    options = dict(options or {})
    unknown = sorted(set(options) - set(RESET_OPTIONS))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; valid: {', '.join(map(repr, RESET_OPTIONS))}")
    if "target_image" in options:
        if "preshape" in options or "aperture" in options:
            raise ValueError("options['target_image'] sets the target: do not also pass 'preshape' or 'aperture'")
        return image_target(options["target_image"], cfg, rng)
    kind = options.get("preshape")
    if kind is None:
        kind = cfg.preshapes[int(rng.integers(len(cfg.preshapes)))]
    elif kind not in PRESHAPES:
        raise ValueError(f"unknown preshape {kind!r}; choose from {PRESHAPES}")
    aperture = options.get("aperture")
    if aperture is None:
        aperture = float(rng.uniform(*cfg.aperture_range))
    else:
        aperture = float(aperture)
        if not 0.0 <= aperture <= 1.0:
            raise ValueError(f"aperture must be in [0, 1], got {options['aperture']!r}")
    canonical = not cfg.randomize_pose
    photo = cfg.target_style == "photo"
    for _ in range(RENDER_ATTEMPTS):
        # render_preshape draws the hand's geometry first, whatever the style: a copy of the
        # generator gives the photo of the very hand whose mask is the target.
        photo_rng = copy.deepcopy(rng) if photo else None
        mask_img = render_preshape(kind, aperture, size=cfg.image_size, style="mask", rng=rng,
                                   canonical=canonical)
        image = mask_img
        if photo:
            image = render_preshape(kind, aperture, size=cfg.image_size, style="photo", rng=photo_rng,
                                    canonical=canonical)
        try:
            features = extract_features(image)
            break
        except ValueError as err:  # a drawn hand the pipeline cannot read: draw another one
            unreadable = err
    else:
        raise RuntimeError(f"the vision pipeline read none of {RENDER_ATTEMPTS} {cfg.target_style} "
                           f"renderings of {kind!r} at aperture {aperture:.3f}: {unreadable}")
    transform, mask = _placement(mask_img, cfg, rng)
    target_map = rasterise_target(mask_img, transform, cfg.box_size, cfg.obs_grid)
    return Target(kind, aperture, image, mask_img, features, mask, target_map.astype(np.float32).ravel(),
                  transform, distance_to_mask(mask, cfg))


def distance_to_mask(mask: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """Euclidean distance of every raster cell's centre to the nearest True cell's centre, in
    rest spacings: float32 (cells, cells), 0 on the mask (exact distance transform).

    scipy's transform, not cv2.distanceTransform(DIST_MASK_PRECISE): cv2's output bits depend
    on the output buffer's address modulo 32 (a SIMD path), so the same mask gave rewards that
    differed run to run in the last bits and training was not reproducible."""
    cells = distance_transform_edt(~np.asarray(mask, dtype=bool))
    return (cells * (cfg.box_size / mask.shape[0] / cfg.dx)).astype(np.float32)


def potential(pos: np.ndarray, distance_maps: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """The shaping potential Phi = -(mean over particles of the distance of the particle's raster
    cell to the target, Target.distance), float64 (B,). pos: float64 (B, N, 2) [m];
    distance_maps: (B, cells, cells), row 0 at the bottom."""
    values = np.empty(pos.shape[:2], dtype=distance_maps.dtype)
    cell_values(pos, distance_maps, cfg.box_size, values)
    return -values.mean(axis=1, dtype=np.float64)


def shaping_potential(pos: np.ndarray, distance_maps: np.ndarray, cfg: EnvConfig) -> np.ndarray:
    """What the envs keep as Phi for the shaping term: potential where the term weighs it
    (reward_shaping != 0), else zeros, float64 (B,): the term is then 0 whatever Phi is, and the
    lookup would cost a tenth of a default single-env step."""
    if cfg.reward_shaping == 0.0:
        return np.zeros(pos.shape[0])
    return potential(pos, distance_maps, cfg)


def goal_sites(target: Target, cfg: EnvConfig) -> np.ndarray:
    """Centres of the target's raster cells, float64 (M, 2) [m]."""
    rows, cols = np.nonzero(target.mask)
    cell = cfg.box_size / target.mask.shape[0]
    return np.stack([(cols + 0.5) * cell, (rows + 0.5) * cell], axis=1)


def assign_goals(pos: np.ndarray, sites: np.ndarray) -> np.ndarray:
    """Each particle's goal, float64 (N, 2) [m]: a minimum-cost assignment of squared distances
    to distinct sites; with more particles than sites the rest head for their nearest site."""
    cost = squared_distances(pos, sites)
    particle, site = linear_sum_assignment(cost)
    goals = pos.copy()
    goals[particle] = sites[site]
    if particle.size < pos.shape[0]:
        free = np.setdiff1d(np.arange(pos.shape[0]), particle)
        goals[free] = sites[cost[free].argmin(axis=1)]
    return goals


def image_target(image, cfg: EnvConfig, rng: np.random.Generator) -> Target:
    """The target of a hand image: its features, and its segmented silhouette placed in the box
    (area-matched and centred, or at a random position under randomize_pose, as draw_target)."""
    if image is None:
        raise ValueError("options['target_image'] is None; pass a hand image (a path or an array)")
    try:
        info = analyse(image)
    except ValueError as err:
        raise ValueError(f"options['target_image']: {err}") from None
    silhouette = (info["mask"] * 255).astype(np.uint8)
    features = info["features"]
    transform, mask = _placement(silhouette, cfg, rng)
    target_map = rasterise_target(silhouette, transform, cfg.box_size, cfg.obs_grid)
    shown = image if isinstance(image, np.ndarray) else info["image"]
    return Target(IMAGE_KIND, float(features[FEATURE_NAMES.index("aperture")]), shown, silhouette,
                  features, mask, target_map.astype(np.float32).ravel(), transform, distance_to_mask(mask, cfg))


def _uniform_between(rng: np.random.Generator, low: float, high: float) -> float:
    """A uniform draw in [low, high]. At the 90 % size cap the bounds meet in exact arithmetic,
    and rounding can put high a few ulps below low: then the draw is the point they meet at."""
    return float(rng.uniform(low, max(low, high)))


def _placement(mask_img, cfg, rng):
    """The target's transform (see Target) and its binary IoU raster."""
    covered = mask_img > _MASK_LEVEL
    area = np.count_nonzero(covered)
    if area == 0:
        raise ValueError("the rendered preshape is empty")
    left, top, width_px, height_px = cv2.boundingRect(covered.view(np.uint8))
    uc = 0.5 * (2 * left + width_px)
    vc = 0.5 * (2 * top + height_px)
    largest = 0.9 * cfg.box_size / max(width_px, height_px)
    scale = min(math.sqrt(cfg.n_particles * cfg.dx ** 2 / area), largest)
    x0 = y0 = 0.5 * cfg.box_size
    if cfg.randomize_pose:
        margin = 0.05 * cfg.box_size
        half_w = 0.5 * scale * width_px
        half_h = 0.5 * scale * height_px
        x0 = _uniform_between(rng, half_w + margin, cfg.box_size - half_w - margin)
        y0 = _uniform_between(rng, half_h + margin, cfg.box_size - half_h - margin)
    # Thin strokes binarise to more (or fewer) raster cells than their area: rescale until the
    # target raster holds the swarm's area, so that a perfect imitation scores an IoU near 1.
    cells = cfg.iou_cells
    wanted = cfg.n_particles * (cfg.dx * cells / cfg.box_size) ** 2
    silhouette = covered.astype(np.float32)
    best = None
    for _ in range(4):
        transform = (scale, uc, vc, x0, y0)
        mask = _rasterise_silhouette(silhouette, transform, cfg.box_size, cells, _SUPERSAMPLE) >= 0.5
        count = int(mask.sum())
        if best is None or abs(count - wanted) < abs(best[0] - wanted):
            best = (count, transform, mask)
        if count == 0 or scale >= largest and count < wanted:
            break
        scale = min(scale * math.sqrt(wanted / count), largest)
    return best[1], best[2]


def rasterise_target(mask_img, transform, box_size, cells, supersample=_SUPERSAMPLE):
    """Covered share of each of cells x cells raster cells by the silhouette (float64 in
    [0, 1], row 0 at the bottom), from the image through transform (see Target), sampled
    supersample x supersample times per cell."""
    return _rasterise_silhouette((mask_img > _MASK_LEVEL).astype(np.float32), transform, box_size, cells,
                                 supersample)


def _rasterise_silhouette(silhouette, transform, box_size, cells, supersample):
    # rasterise_target of the float32 0 / 1 silhouette, binarised once (_placement tries up to
    # four scales)
    s, uc, vc, x0, y0 = transform
    fine = cells * supersample
    cell = box_size / fine
    # Inverse map (fine column c, fine row from the top r) -> image (u, v).
    # x = (c + 0.5) cell, y = box - (r + 0.5) cell; u = uc + (x - x0)/s, v = vc - (y - y0)/s.
    inv = np.array([[cell / s, 0.0, uc + (0.5 * cell - x0) / s],
                    [0.0, cell / s, vc - (box_size - 0.5 * cell - y0) / s]])
    warped = cv2.warpAffine(silhouette, inv, (fine, fine), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    share = np.empty((cells, cells), dtype=np.float32)
    cell_shares(warped, supersample, share)
    return np.ascontiguousarray(share[::-1].astype(np.float64))


def start_positions(cfg: EnvConfig, rng: np.random.Generator) -> np.ndarray:
    """The starting block: a square lattice at rest spacing, ceil(sqrt(N)) particles wide,
    centred on the box centre shifted by up to start_offset of the box. float64 (N, 2) [m]."""
    n = cfg.n_particles
    nx = int(math.ceil(math.sqrt(n)))
    ny = int(math.ceil(n / nx))
    shift = rng.uniform(-cfg.start_offset, cfg.start_offset, size=2) * cfg.box_size
    origin = 0.5 * cfg.box_size + shift - 0.5 * cfg.dx * np.array([nx, ny])
    return lattice_block(nx, ny, cfg.dx, origin=origin)[:n].copy()


def check_actions(actions: np.ndarray, cfg: EnvConfig, batch: int) -> np.ndarray:
    """Validated actions as float64 (batch, action_dim) clipped to [-1, 1].

    Raises ValueError for a wrong shape or NaN/inf entries."""
    arr = np.asarray(actions)
    expected = (batch, cfg.action_dim)
    if arr.shape != expected and not (batch == 1 and arr.shape == (cfg.action_dim,)):
        shown = expected[1:] if batch == 1 else expected
        raise ValueError(f"action must have shape {shown}, got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"action must be numeric, got dtype {arr.dtype}")
    arr = arr.astype(np.float64).reshape(expected)
    if not np.isfinite(arr).all():
        raise ValueError("action contains NaN or infinite values")
    return np.clip(arr, -1.0, 1.0)


class Summary:
    """Scratch buffers and kernel calls that step a batch and fill its observations and IoU."""

    def __init__(self, cfg: EnvConfig, batch: int):
        self.cfg = cfg
        self.density = np.zeros((batch, cfg.iou_cells, cfg.iou_cells))
        self.swarm = np.zeros((batch, cfg.obs_grid ** 2 + SUMMARY_SIZE), dtype=np.float32)
        self.velocity = np.zeros((batch, 2 * cfg.obs_grid ** 2), dtype=np.float32) if cfg.velocity_in_obs else None
        self.iou = np.zeros(batch)
        self._finite = np.ones(batch, dtype=bool)
        serial = batch == 1  # one swarm gains nothing from a parallel region, which costs tens of us
        self._kernel = summarise_batch if serial else summarise_batch_parallel
        self._step_kernel = step_and_summarise_batch if serial else step_and_summarise_parallel
        phys = cfg.physics
        self._physics = kernel_args(phys, cfg.substeps)
        self._workspaces = sph.new_batch_workspace(batch, cfg.n_particles)
        self._scalars = (phys.dx, phys.h, phys.box_width, phys.box_height, cfg.max_speed)

    def __call__(self, pos, vel, target_masks, features, target_maps) -> tuple[np.ndarray, np.ndarray]:
        """Observations float32 (B, observation_dim) and IoU float64 (B,), fresh arrays."""
        self._kernel(pos, vel, *self._scalars, target_masks, self.density, self.swarm, self.iou)
        return self._assemble(pos, vel, features, target_maps)

    def step(self, pos, vel, actions, target_masks, features, target_maps) -> tuple[np.ndarray, np.ndarray]:
        """Apply clipped actions (B, action_dim) from check_actions as region forces for one env
        step, in place, then summarise as __call__ does, in one kernel call (one parallel
        region for a batch)."""
        cfg = self.cfg
        fields = actions.reshape(-1, cfg.region_rows, cfg.region_cols, 2) * cfg.max_force
        self._step_kernel(pos, vel, fields, self._physics, self._workspaces, *self._scalars, target_masks,
                          self.density, self.swarm, self.iou, self._finite)
        if not self._finite.all():
            raise FloatingPointError("SPH state became non-finite; the physics time step is too long "
                                     "for this configuration")
        return self._assemble(pos, vel, features, target_maps)

    def _assemble(self, pos, vel, features, target_maps):
        parts = [features, self.swarm]
        if self.cfg.observes_target:
            parts.append(target_maps)
        if self.velocity is not None:
            velocity_map_batch(pos, vel, self.cfg.box_size, self.cfg.box_size,
                               VELOCITY_MAP_SCALE * self.cfg.max_speed, self.velocity)
            parts.append(self.velocity)
        return np.concatenate(parts, axis=1), self.iou.copy()


OBSERVATION_OPTIONS = ("velocity_in_obs",)
"""EnvConfig fields that change what a controller observes and nothing else (targets, physics,
rewards and their bits stay): controllers in one report may differ in them."""


def same_task(a: EnvConfig, b: EnvConfig) -> bool:
    """Whether two env configs pose the same task, the same episodes bit for bit, observed
    perhaps differently (OBSERVATION_OPTIONS)."""
    return dataclasses.replace(a, **{name: getattr(b, name) for name in OBSERVATION_OPTIONS}) == b


def observation_bounds(cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Low and high of the observation Box: [0, 1] but for centroid, mean velocity and the
    velocity map ([-1, 1])."""
    low = np.zeros(cfg.observation_dim, dtype=np.float32)
    high = np.ones(cfg.observation_dim, dtype=np.float32)
    stats = len(FEATURE_NAMES) + cfg.obs_grid ** 2
    low[stats:stats + 2] = -1.0      # centroid
    low[stats + 4:stats + 6] = -1.0  # mean velocity
    if cfg.velocity_in_obs:
        low[-2 * cfg.obs_grid ** 2:] = -1.0
    return low, high


REWARD_TERMS = ("overlap", "progress", "force", "shaping")


def reward_terms(iou: np.ndarray, previous_iou: np.ndarray, phi: np.ndarray, previous_phi: np.ndarray,
                 actions: np.ndarray, cfg: EnvConfig) -> dict[str, np.ndarray]:
    """The named reward terms (each float64 (B,)); the reward is their sum. Arrays or, for
    swarm_env.diff, torch tensors (the terms then carry gradients).

    overlap = w_overlap IoU_t; progress = w_progress (IoU_t - IoU_{t-1});
    force = -w_force mean(a^2) over the clipped action; shaping = w_shaping (Phi_t - Phi_{t-1})
    with Phi the distance potential (``potential``). Shaping, like progress, is a difference of
    potentials without the discount factor: it telescopes to Phi_T - Phi_0 over an episode and
    pays nothing for standing still (gamma Phi_t - Phi_{t-1} with Phi <= 0 and gamma < 1
    would pay (1 - gamma) |Phi| per step for staying far from the target).
    """
    return {
        "overlap": cfg.reward_overlap * iou,
        "progress": cfg.reward_progress * (iou - previous_iou),
        # a method call, not np.mean, so that torch tensors (swarm_env.diff) work as well
        "force": -cfg.reward_force * (actions ** 2).mean(1),
        "shaping": cfg.reward_shaping * (phi - previous_phi),
    }
