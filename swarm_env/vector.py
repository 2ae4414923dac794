"""Native vector env: B SwarmHand swarms stepped by one batched kernel call per step."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from swarm_env import task
from swarm_env.env import SwarmHandEnv
from swarm_env.render import render_frame


class SwarmHandVectorEnv(VectorEnv):
    """``num_envs`` copies of SwarmHand-v0 (see ``SwarmHandEnv``) in one batch.

    All swarms advance in one call of the SPH kernel (one thread per swarm) and are
    summarised in one call of the raster kernel. Sub-env i reset with ``seed=s`` is bit for
    bit the single env reset with ``seed=s + i``. Episodes are truncated after
    ``max_episode_steps`` (default ``EnvConfig.max_episode_steps``) by the vector env itself.
    ``autoreset_mode`` is NEXT_STEP (Gymnasium's default: the step after an episode's end
    resets it and returns its first observation with reward 0) or SAME_STEP (the ending step
    returns the new episode's first observation, the last one in ``info["final_obs"]``).
    ``reset(options=...)`` takes the single env's options (``preshape``, ``aperture``,
    ``target_image``) for every sub-env it resets, plus ``reset_mask``; an autoreset draws a
    new random target.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": SwarmHandEnv.metadata["render_fps"],
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, render_mode: str | None = None,
                 max_episode_steps: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 config: task.EnvConfig | None = None, **options):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        if config is not None and options:
            raise TypeError("pass either config=EnvConfig(...) or keyword options, not both")
        cfg = config if config is not None else task.EnvConfig.from_kwargs(**options)
        if max_episode_steps is None:
            max_episode_steps = cfg.max_episode_steps
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) \
                or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}")
        self.autoreset_mode = AutoresetMode(autoreset_mode)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP")
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.config = cfg
        self.num_envs = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.render_mode = render_mode
        low, high = task.observation_bounds(cfg)
        self.single_observation_space = spaces.Box(low, high, dtype=np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (cfg.action_dim,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

        n = self.num_envs
        self._summary = task.Summary(cfg, n)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self.targets: list[task.Target | None] = [None] * n
        self._pos = np.zeros((n, cfg.n_particles, 2))
        self._vel = np.zeros((n, cfg.n_particles, 2))
        self._actions = np.zeros((n, cfg.action_dim))
        self._masks = np.zeros((n, cfg.iou_cells, cfg.iou_cells), dtype=bool)
        self._features = np.zeros((n, 6), dtype=np.float32)
        self._target_maps = np.zeros((n, cfg.obs_grid ** 2), dtype=np.float32)
        self._distance_maps = np.zeros((n, cfg.iou_cells, cfg.iou_cells), dtype=np.float32)
        self._iou = np.zeros(n)
        self._phi = np.zeros(n)
        self._steps = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._started = False

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed must be an int or a list of {n} seeds, got {len(seeds)}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        elif not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_ and mask.shape == (n,)):
            raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},)")
        elif not self._started and not mask.all():
            raise ValueError("the first reset must reset every sub-env (reset_mask all True)")
        for i in np.flatnonzero(mask):
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
            self._reset_one(i, options)
        self._started = True
        obs, self._iou = self._observe()
        self._phi = task.shaping_potential(self._pos, self._distance_maps, self.config)
        return obs, self._infos({name: np.zeros(n) for name in task.REWARD_TERMS})

    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        self._actions = task.check_actions(actions, self.config, self.num_envs)
        restarting = self._autoreset.copy()
        self._actions[restarting] = 0.0
        previous, previous_phi = self._iou, self._phi
        obs, self._iou = self._summary.step(self._pos, self._vel, self._actions, self._masks, self._features,
                                            self._target_maps)
        if restarting.any():
            for i in np.flatnonzero(restarting):
                self._reset_one(i, {})
            obs, self._iou = self._observe()
        self._phi = task.shaping_potential(self._pos, self._distance_maps, self.config)
        terms = task.reward_terms(self._iou, previous, self._phi, previous_phi, self._actions, self.config)
        rewards = sum(terms.values())
        self._steps[~restarting] += 1
        truncated = self._steps >= self.max_episode_steps
        terminated = np.zeros(self.num_envs, dtype=bool)
        rewards[restarting] = 0.0
        truncated[restarting] = False
        for values in terms.values():
            values[restarting] = 0.0
        infos = self._infos(terms)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            self._autoreset = truncated | terminated
        else:
            infos = self._restart_same_step(obs, truncated | terminated, infos)
        return obs, rewards, terminated, truncated, infos

    def render(self):
        if self.render_mode is None:
            return None
        if not self._started:
            raise RuntimeError("call reset() before render()")
        return tuple(render_frame(self.config, self.targets[i], self._pos[i], self._vel[i],
                                  self._actions[i]) for i in range(self.num_envs))

    def close_extras(self, **kwargs):
        pass

    def _reset_one(self, i, options):
        cfg = self.config
        target = task.draw_target(cfg, self._rngs[i], options)
        self.targets[i] = target
        self._pos[i] = task.start_positions(cfg, self._rngs[i])
        self._vel[i] = 0.0
        self._masks[i] = target.mask
        self._features[i] = target.features
        self._target_maps[i] = target.target_map
        self._distance_maps[i] = target.distance
        self._steps[i] = 0
        self._autoreset[i] = False

    def _observe(self):
        return self._summary(self._pos, self._vel, self._masks, self._features, self._target_maps)

    def _restart_same_step(self, obs, done, infos):
        if not done.any():
            return infos
        final_obs = np.full(self.num_envs, None, dtype=object)
        final_info = {key: value.copy() for key, value in infos.items()}
        for i in np.flatnonzero(done):
            final_obs[i] = obs[i].copy()
            self._reset_one(i, {})
        fresh, fresh_iou = self._observe()
        obs[done] = fresh[done]
        self._iou[done] = fresh_iou[done]
        self._phi[done] = task.shaping_potential(self._pos[done], self._distance_maps[done], self.config)
        infos = self._infos({name: np.where(done, 0.0, infos[f"reward_{name}"]) for name in task.REWARD_TERMS})
        infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
        infos["final_info"], infos["_final_info"] = final_info, done.copy()
        return infos

    def _infos(self, terms):
        n = self.num_envs
        infos = {
            "iou": self._iou.copy(),
            "preshape": np.array([t.kind for t in self.targets], dtype=object),
            "aperture": np.array([t.aperture for t in self.targets]),
        }
        for name, values in terms.items():
            infos[f"reward_{name}"] = np.asarray(values, dtype=np.float64).copy()
        for key in list(infos):
            infos[f"_{key}"] = np.ones(n, dtype=bool)
        return infos
