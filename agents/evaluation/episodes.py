"""Episodes of the held-out set: which targets and seeds (``held_out_set``; ``held_out_hands``
for hands of the independent renderer), one controller's run through one episode
(``run_episode``, optionally recorded for rendering), all of a controller's episodes
(``evaluate_controller``) and their final-IoU statistics (``summarise``).

Every controller meets the same targets: the j-th spec resets a single ``SwarmHandEnv`` with
``seed + j`` and ``options={"preshape": kind, "aperture": a}``, or for a hand
``options={"target_image": hand_image(spec)}``. The score of an episode is its final IoU
(``info["iou"]`` after the last step).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from swarm_env import task
from swarm_env.env import SwarmHandEnv


HAND_SEED = 100
"""Seed of the first held-out hand (hand j of class k, in handgen.KINDS order, draws from
default_rng(HAND_SEED + k + len(KINDS) j)); the renderer's dev and test splits of the vision
sweeps draw from other seeds."""
HAND_SIZE = 320
"""Side of a held-out hand's image [px]."""


@dataclass(frozen=True)
class EpisodeSpec:
    """One held-out episode: the reset options and seed. hand_seed: None for the canonical
    preshape (kind, aperture); else the target is the silhouette of the independent renderer's
    hand of that kind and aperture drawn from default_rng(hand_seed) (hand_image)."""

    kind: str
    aperture: float
    seed: int
    hand_seed: int | None = None


def hand_image(spec: EpisodeSpec) -> np.ndarray:
    """The mask image of spec's hand: swarm_env.vision.handgen.render_hand(kind, aperture,
    default_rng(hand_seed), size=HAND_SIZE, style="mask") (rotated, proportioned and placed at
    random, with or without forearm), uint8 (HAND_SIZE, HAND_SIZE)."""
    from swarm_env.vision import handgen

    rng = np.random.default_rng(spec.hand_seed)
    return handgen.render_hand(spec.kind, spec.aperture, rng, size=HAND_SIZE, style="mask").image


@dataclass
class Episode:
    """What one controller did in one episode.

    ious: float64 (T + 1,) IoU after reset and after every step. states: when recorded, the
    particle positions, velocities (float64 (T + 1, N, 2)) and the clipped actions
    (float64 (T + 1, action_dim), zero at reset) for rendering the episode afterwards.
    final_frame: env.render() at the episode end (uint8 (H, W, 3)) when recorded.
    """

    spec: EpisodeSpec
    ious: np.ndarray
    target: task.Target
    states: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    final_frame: np.ndarray | None = None

    @property
    def final_iou(self) -> float:
        return float(self.ious[-1])


def held_out_set(kinds: tuple[str, ...], episodes: int, apertures: tuple[float, ...],
                 seed: int) -> list[EpisodeSpec]:
    """episodes per kind, kind-major; episode i of a kind has apertures[i % len(apertures)];
    the j-th spec overall resets with seed + j."""
    specs = []
    for kind in kinds:
        for i in range(episodes):
            specs.append(EpisodeSpec(kind, apertures[i % len(apertures)], seed + len(specs)))
    return specs


def held_out_hands(kinds: tuple[str, ...], episodes: int, apertures: tuple[float, ...],
                   seed: int) -> list[EpisodeSpec]:
    """held_out_set's episodes with hands of the independent renderer as targets: hand i of a
    kind has apertures[i % len(apertures)] and hand_seed HAND_SEED + k + len(KINDS) i (k the
    kind's index in handgen.KINDS); the j-th spec overall resets with seed + j."""
    from swarm_env.vision import handgen

    return [EpisodeSpec(s.kind, s.aperture, s.seed,
                        HAND_SEED + handgen.KINDS.index(s.kind) + len(handgen.KINDS) * (i % episodes))
            for i, s in enumerate(held_out_set(kinds, episodes, apertures, seed))]


def run_episode(env: SwarmHandEnv, controller, spec: EpisodeSpec, record: bool = False,
                options: dict | None = None) -> Episode:
    """Reset env to spec (or to the given reset options, with spec's seed), let the controller
    act for config.max_episode_steps steps."""
    cfg = env.config
    if options is None and spec.hand_seed is not None:
        options = {"target_image": hand_image(spec)}
    elif options is None:
        options = {"preshape": spec.kind, "aperture": spec.aperture}
    _, info = env.reset(seed=spec.seed, options=options)
    steps = cfg.max_episode_steps
    ious = np.empty(steps + 1)
    ious[0] = info["iou"]
    if record:
        pos = np.empty((steps + 1, cfg.n_particles, 2))
        vel = np.empty_like(pos)
        actions = np.zeros((steps + 1, cfg.action_dim))
        pos[0], vel[0] = env.particles
    for t in range(1, steps + 1):
        action = controller.act(env)
        _, _, _, _, info = env.step(action)
        ious[t] = info["iou"]
        if record:
            pos[t], vel[t] = env.particles
            actions[t] = task.check_actions(action, cfg, 1)[0]
    if not record:
        return Episode(spec, ious, env.target)
    return Episode(spec, ious, env.target, (pos, vel, actions), env.render())


def evaluate_controller(env: SwarmHandEnv, controller, specs: list[EpisodeSpec]) -> list[Episode]:
    """All held-out episodes of one controller; the first episode of each class is recorded."""
    episodes = []
    started = time.perf_counter()
    for spec in specs:
        finals = [e.final_iou for e in episodes if e.spec.kind == spec.kind]
        episodes.append(run_episode(env, controller, spec, record=not finals))
        finals.append(episodes[-1].final_iou)
        if len(finals) == sum(s.kind == spec.kind for s in specs):
            print(f"[{controller.name}] {spec.kind:<10s} {len(finals)} episodes, mean final IoU "
                  f"{np.mean(finals):.3f} ({time.perf_counter() - started:.1f} s so far)", flush=True)
    return episodes


def summarise(episodes: list[Episode], kinds: tuple[str, ...], success_iou: float) -> dict:
    """Final-IoU statistics of one controller: overall and per class."""

    def stats(finals):
        finals = np.asarray(finals)
        return float(finals.mean()), float(finals.std()), float((finals >= success_iou).mean())

    finals = [e.final_iou for e in episodes]
    mean, std, success = stats(finals)
    per_class, per_class_std, per_class_success, per_class_episodes = {}, {}, {}, {}
    for kind in kinds:
        kind_finals = [e.final_iou for e in episodes if e.spec.kind == kind]
        per_class[kind], per_class_std[kind], per_class_success[kind] = stats(kind_finals)
        per_class_episodes[kind] = len(kind_finals)
    return {
        "mean_iou": mean, "std_iou": std, "success_rate": success, "n_episodes": len(finals),
        "per_class": per_class, "per_class_std": per_class_std,
        "per_class_success_rate": per_class_success, "per_class_episodes": per_class_episodes,
        "final_iou": [round(f, 6) for f in finals],
    }
