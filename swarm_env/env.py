"""SwarmHand-v0: steer an SPH fluid swarm with region body forces into a hand preshape."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from swarm_env import task
from swarm_env.render import render_frame


class SwarmHandEnv(gym.Env):
    """A 2D swarm of SPH fluid particles must take the shape of a human hand preshape.

    At every reset a target preshape (line, u, v, two_curves, line_curve at an aperture in
    [0, 1]) is rendered as an image, the paper's vision pipeline turns it into six features,
    and its silhouette is placed in the box with its area equal to the swarm's. The agent only
    sets body forces on a grid of regions; the swarm flows under SPH pressure, viscosity, wall
    and drag forces (``swarm_env.physics.sph``).

    ## Action Space
    ``Box(-1, 1, (2 * rows * cols,), float32)`` for ``region_grid = (rows, cols)`` (default
    8 x 8, 128 entries): the (x, y) body force of each region, row-major from the bottom-left
    region, scaled by ``max_force`` [m/s^2]. The force on a particle is the bilinear
    interpolation between region centres, held constant within half a region of the walls.
    Out-of-range values are clipped; NaN/inf or a wrong shape raise ValueError.

    ## Observation Space
    ``Box(float32)`` of ``6 + g^2 + 6`` entries (``g = obs_grid``, default 16: 268 entries),
    plus ``g^2`` when the target map is observed (``randomize_pose`` or ``target_in_obs``) and
    ``2 g^2`` when the velocity map is (``velocity_in_obs``):

    | slice | content | range |
    |---|---|---|
    | ``[0:6]`` | preshape features (line_edge, u_fit, v_fit, two_curves_fit, one_curve_fit, aperture) | [0, 1] |
    | ``[6:6+g^2]`` | occupancy grid, row-major from the bottom: particles per cell over the rest count, halved and clipped | [0, 1] |
    | next 2 | swarm centroid (x, y), -1 .. 1 across the box | [-1, 1] |
    | next 2 | spread (std of x, y) over half the box | [0, 1] |
    | next 2 | mean velocity over the terminal speed | [-1, 1] |
    | next g^2 (optional) | target map: covered share of each cell | [0, 1] |
    | last 2 g^2 (optional) | velocity map: each cell's mean particle velocity, x then y, over a fifth of the terminal speed, clipped (0 where empty) | [-1, 1] |

    ## Rewards
    A sum of named terms, each in ``info`` every step as ``reward_<name>``:
    ``overlap = reward_overlap * IoU`` (IoU of the swarm's density raster, threshold half the
    rest density, with the target raster), ``progress = reward_progress * (IoU_t - IoU_{t-1})``,
    ``force = -reward_force * mean(action^2)`` and ``shaping = reward_shaping * (Phi_t -
    Phi_{t-1})`` with Phi minus the particles' mean distance to the target in rest spacings
    (``reward_shaping`` is 0 by default). ``info["iou"]`` holds the IoU.

    ## Starting State
    A square block of ``n_particles`` at rest spacing, at rest, centred on the box centre
    shifted by up to ``start_offset`` of the box. The target is drawn from ``np_random`` or
    given by ``options={"preshape": kind, "aperture": a}``; or any hand image is the target
    with ``options={"target_image": image}`` (a path or an array: mask or photo): the image
    goes through the vision pipeline, its features fill the observation and its segmented
    silhouette (forearm removed) is placed like a drawn preshape, area-matched to the swarm;
    ``info["preshape"]`` is then ``"image"`` and ``info["aperture"]`` the aperture feature.
    An image the pipeline rejects raises ValueError naming the problem.

    ## Episode End
    Truncation after ``max_episode_steps`` env steps (an EnvConfig option, default 200; each
    step is ``substeps`` SPH steps, ``EnvConfig.step_seconds`` of physical time). The env
    truncates by itself, as the vector env does; the registered TimeLimit has the same default,
    and ``gym.make``'s own ``max_episode_steps`` argument can only shorten episodes further.
    The episode never terminates: the walls keep every particle in the box and a formed
    shape must still be held.

    ## Arguments
    ``gym.make("SwarmHand-v0", render_mode=None, **options)`` with any field of
    ``swarm_env.task.EnvConfig`` as a keyword (or ``config=EnvConfig(...)``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, config: task.EnvConfig | None = None, **options):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        if config is not None and options:
            raise TypeError("pass either config=EnvConfig(...) or keyword options, not both")
        self.config = config if config is not None else task.EnvConfig.from_kwargs(**options)
        self.render_mode = render_mode
        cfg = self.config
        self.action_space = spaces.Box(-1.0, 1.0, (cfg.action_dim,), np.float32)
        low, high = task.observation_bounds(cfg)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._summary = task.Summary(cfg, 1)
        self.target: task.Target | None = None
        self._pos = np.zeros((1, cfg.n_particles, 2))
        self._vel = np.zeros((1, cfg.n_particles, 2))
        self._action = np.zeros((1, cfg.action_dim))
        self._iou = np.zeros(1)
        self._phi = np.zeros(1)
        self._elapsed_steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.target = task.draw_target(self.config, self.np_random, options)
        self._pos[0] = task.start_positions(self.config, self.np_random)
        self._vel[:] = 0.0
        self._action[:] = 0.0
        self._elapsed_steps = 0
        obs, self._iou = self._observe()
        self._phi = self._potential()
        return obs[0], self._info({name: np.zeros(1) for name in task.REWARD_TERMS})

    def step(self, action):
        if self.target is None:
            raise RuntimeError("call reset() before step()")
        self._action = task.check_actions(action, self.config, 1)
        previous, previous_phi = self._iou, self._phi
        t = self.target
        obs, self._iou = self._summary.step(self._pos, self._vel, self._action, t.mask[None], t.features[None],
                                            t.target_map[None])
        self._phi = self._potential()
        terms = task.reward_terms(self._iou, previous, self._phi, previous_phi, self._action, self.config)
        reward = float(sum(terms.values())[0])
        self._elapsed_steps += 1
        truncated = self._elapsed_steps >= self.config.max_episode_steps
        return obs[0], reward, False, truncated, self._info(terms)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; use render_mode='rgb_array'")
            return None
        if self.target is None:
            raise RuntimeError("call reset() before render()")
        return render_frame(self.config, self.target, self._pos[0], self._vel[0], self._action[0])

    def close(self):
        pass

    def observation(self) -> np.ndarray:
        """The current observation (what the last reset or step returned), float32, fresh."""
        if self.target is None:
            raise RuntimeError("call reset() before observation()")
        return self._observe()[0][0]

    @property
    def elapsed_steps(self) -> int:
        """Env steps since the last reset (0 right after it)."""
        return self._elapsed_steps

    @property
    def particles(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the particle positions and velocities, float64 (N, 2) [m], [m/s]."""
        return self._pos[0].copy(), self._vel[0].copy()

    def _observe(self):
        t = self.target
        return self._summary(self._pos, self._vel, t.mask[None], t.features[None], t.target_map[None])

    def _potential(self):
        return task.shaping_potential(self._pos, self.target.distance[None], self.config)

    def _info(self, terms):
        info = {"iou": float(self._iou[0]), "preshape": self.target.kind,
                "aperture": float(self.target.aperture)}
        for name, value in terms.items():
            info[f"reward_{name}"] = float(value[0])
        return info
