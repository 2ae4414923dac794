"""The gradient learner's policy (``APGPolicy``) and its controller (``APGController``).

``APGPolicy`` is a deterministic torch network on the env's observation: an MLP ("mlp") whose
tanh outputs are the coefficients of the smoothest force fields
(``swarm_env.agents.controllers.actions.force_modes``; or the raw region entries with
``action_modes`` 0), mapped to the env's 128 region forces by the fixed basis; or a fully
convolutional net ("conv") on the observation's occupancy and target maps, which puts out a
force per region (through tanh; with ``action_modes`` m, projected onto the m x m modes'
span) and, being translation-equivariant, follows a target wherever it lies (random poses,
hand silhouettes). ``swarm_env.agents.training.apg`` trains it by backpropagating the smooth reward through the SPH
engine's exact adjoint (``swarm_env.diff``); here it only acts. ``save_apg_policy`` /
``load_apg_policy`` read and write its file, refusing a file of another format or version,
or a damaged one, with an error naming the file; where a run folder keeps it is
``swarm_env.agents.training.apg``'s business.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from swarm_env.agents.controllers.actions import HeldDecisions, force_modes
from swarm_env.raster import SUMMARY_SIZE
from swarm_env.task import EnvConfig
from swarm_env.vision import FEATURE_NAMES

POLICY_FORMAT = "agents.controllers.apg.APGPolicy/1"
"""The format tag saved with every policy file (a file with another tag is refused); a tag, not an
import path: it kept its name when the package became swarm_env.agents."""
ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}
OUTPUT_INIT_SCALE = 0.01
"""The output layer's weights start at this scale (its bias at 0): the first actions are small,
so the first windows' gradients see the swarm near rest rather than saturated at the clip."""


def mlp_layers(input_dim: int, hidden: tuple[int, ...], activation: str) -> tuple[list[torch.nn.Module], int]:
    """The hidden layers (Linear then activation, per width) of an MLP on input_dim inputs, and
    the last width; the gradient learner's policy and critic are built on them."""
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {tuple(ACTIVATIONS)}, got {activation!r}")
    layers, width = [], input_dim
    for w in hidden:
        layers += [torch.nn.Linear(width, w), ACTIVATIONS[activation]()]
        width = w
    return layers, width


POLICY_KINDS = ("mlp", "conv")
"""APGPolicy's networks: "mlp" on the flat observation, "conv" on its maps (ConvTrunk)."""


class ConvTrunk(torch.nn.Module):
    """obs float32 (B, observation_dim) with the target map observed -> (B, 2 rows cols) before tanh.

    The input image, obs_grid x obs_grid, row 0 at the bottom: the occupancy, the target map, the
    cell centres' x and y in [-1, 1], and the 12 global entries (features, swarm summary)
    broadcast to every cell (16 channels); with ``velocity``, also the observation's velocity
    map (EnvConfig.velocity_in_obs: x and y, 18 channels). Then 3 x 3 convolutions of ``channels`` channels:
    one at the observation grid, one of stride obs_grid / rows down to the region grid, one
    dilated by 2 (receptive field 15 observation cells at 16 x 16 over 8 x 8 regions); a 1 x 1
    convolution to (fx, fy) per region, laid out as the env's action (row-major from the
    bottom-left region, x then y).
    """

    def __init__(self, obs_grid: int, region_grid: tuple[int, int], channels: int, activation: str,
                 velocity: bool = False):
        super().__init__()
        rows, cols = region_grid
        if rows != cols or obs_grid % rows:
            raise ValueError(f"the conv policy needs a square region grid whose side divides obs_grid "
                             f"(got region_grid {tuple(region_grid)}, obs_grid {obs_grid})")
        self.grid = int(obs_grid)
        self.velocity = bool(velocity)
        stride = obs_grid // rows
        act = ACTIVATIONS[activation]
        self.body = torch.nn.Sequential(
            torch.nn.Conv2d(4 + 12 + 2 * self.velocity, channels, 3, padding=1), act(),
            torch.nn.Conv2d(channels, channels, 3, stride=stride, padding=1), act(),
            torch.nn.Conv2d(channels, channels, 3, padding=2, dilation=2), act())
        self.out = torch.nn.Conv2d(channels, 2, 1)
        centres = (torch.arange(self.grid, dtype=torch.float32) + 0.5) * 2.0 / self.grid - 1.0
        y, x = torch.meshgrid(centres, centres, indexing="ij")
        self.register_buffer("coords", torch.stack([x, y]))  # (2, G, G)

    def image(self, obs: torch.Tensor) -> torch.Tensor:
        """The input image of observations (B, observation_dim): (B, 16 or 18, obs_grid, obs_grid),
        [:, c, j, i] channel c at cell row j (from the bottom), column i."""
        g2 = self.grid * self.grid
        batch = obs.shape[0]
        n_features = len(FEATURE_NAMES)
        occupancy = obs[:, n_features:n_features + g2]
        summary = obs[:, n_features + g2:n_features + g2 + SUMMARY_SIZE]
        target = obs[:, n_features + g2 + SUMMARY_SIZE:n_features + 2 * g2 + SUMMARY_SIZE]
        maps = torch.stack([occupancy, target], dim=1).reshape(batch, 2, self.grid, self.grid)
        glob = torch.cat([obs[:, :n_features], summary], dim=1)[:, :, None, None]
        channels = [maps, self.coords.expand(batch, -1, -1, -1), glob.expand(-1, -1, self.grid, self.grid)]
        if self.velocity:  # last, so a policy without it has the channels it always had
            channels.append(obs[:, n_features + 2 * g2 + SUMMARY_SIZE:].reshape(batch, 2, self.grid, self.grid))
        return torch.cat(channels, dim=1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        field = self.out(self.body(self.image(obs)))  # (B, 2, rows, cols)
        return field.permute(0, 2, 3, 1).reshape(obs.shape[0], -1)


class APGPolicy(torch.nn.Module):
    """obs float (B, observation_dim) -> region forces (B, 2 rows cols), float32.

    kind: "mlp" or "conv" (POLICY_KINDS). hidden: the MLP's layer widths; activation: "tanh" or
    "relu"; action_modes: m for m x m force modes per component, or 0 for the raw region
    entries. The MLP puts out 2 m^2 tanh coefficients times the fixed basis (the raw entries
    through tanh with m = 0); the conv net (ConvTrunk, ``channels`` wide, on an observation with
    the target map and an obs_grid x obs_grid occupancy) one tanh force per region entry,
    projected onto the m x m modes' span (none with m = 0); with ``velocity`` the conv net also
    reads the observation's velocity map (EnvConfig.velocity_in_obs). The env clips the forces
    to [-1, 1].
    """

    def __init__(self, observation_dim: int, region_grid: tuple[int, int], hidden: tuple[int, ...] = (256, 256),
                 activation: str = "tanh", action_modes: int = 6, kind: str = "mlp", obs_grid: int = 16,
                 channels: int = 32, velocity: bool = False):
        super().__init__()
        if kind not in POLICY_KINDS:
            raise ValueError(f"kind must be one of {POLICY_KINDS}, got {kind!r}")
        rows, cols = region_grid
        self.arch = {"observation_dim": int(observation_dim), "region_grid": [int(rows), int(cols)],
                     "hidden": [int(w) for w in hidden], "activation": activation,
                     "action_modes": int(action_modes), "kind": kind}
        modes = torch.from_numpy(force_modes(rows, cols, action_modes)) if action_modes else None
        if kind == "mlp":
            basis = modes if action_modes else torch.eye(2 * rows * cols)
            layers, width = mlp_layers(observation_dim, hidden, activation)
            out = torch.nn.Linear(width, basis.shape[1])
            self.net = torch.nn.Sequential(*layers, out, torch.nn.Tanh())
        else:
            expected = len(FEATURE_NAMES) + SUMMARY_SIZE + (4 if velocity else 2) * obs_grid * obs_grid
            if observation_dim != expected:
                raise ValueError(f"the conv policy reads the occupancy and the target map"
                                 f"{' and the velocity map' if velocity else ''}: an observation of "
                                 f"{expected} entries at obs_grid {obs_grid} (target_in_obs or randomize_pose"
                                 f"{', velocity_in_obs' if velocity else ''}), got {observation_dim}")
            self.arch.update(obs_grid=int(obs_grid), channels=int(channels), velocity=bool(velocity))
            # the orthogonal projection onto the modes' span (its columns are orthogonal)
            basis = (modes @ torch.diag(1.0 / (modes * modes).sum(0)) @ modes.T if action_modes
                     else torch.eye(2 * rows * cols))
            trunk = ConvTrunk(obs_grid, region_grid, channels, activation, velocity)
            out = trunk.out
            self.net = torch.nn.Sequential(trunk, torch.nn.Tanh())
        with torch.no_grad():
            out.weight.mul_(OUTPUT_INIT_SCALE)
            out.bias.zero_()
        self.register_buffer("basis", basis)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs.to(torch.float32)) @ self.basis.T

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The env's actions for observations (..., observation_dim) without a graph: float32,
        clipped to [-1, 1] as the env clips them."""
        with torch.no_grad():
            return np.clip(self(torch.as_tensor(obs)).numpy(), -1.0, 1.0).astype(np.float32)


def save_apg_policy(path, policy: APGPolicy, info: dict | None = None) -> None:
    """The policy's format tag, architecture and weights (and info, e.g. what it was trained on) to path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": POLICY_FORMAT, "arch": policy.arch, "state_dict": policy.state_dict(),
                "info": info or {}}, path)


def load_apg_policy(path) -> tuple[APGPolicy, dict]:
    """(policy in eval mode, its info) from a save_apg_policy file. A missing file raises
    FileNotFoundError; another format, an older version or a damaged file ValueError, naming it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no APG policy at {path}")
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises zipfile, pickle or runtime errors on a damaged file
        raise ValueError(f"corrupt APG policy {path}: {err}") from err
    tag = saved.get("format") if isinstance(saved, dict) else None
    if tag != POLICY_FORMAT:
        raise ValueError(f"{path} is not an APG policy of this version (format {tag!r}, expected "
                         f"{POLICY_FORMAT!r}): retrain it with this release's `python train.py --algo apg`")
    try:
        arch = saved["arch"]
        conv = ({"obs_grid": arch["obs_grid"], "channels": arch["channels"], "velocity": arch.get("velocity", False)}
                if arch.get("kind") == "conv" else {})
        policy = APGPolicy(arch["observation_dim"], tuple(arch["region_grid"]), tuple(arch["hidden"]),
                           arch["activation"], arch["action_modes"], arch.get("kind", "mlp"), **conv)
        policy.load_state_dict(saved["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise ValueError(f"corrupt APG policy {path}: {err}") from err
    return policy.eval(), saved.get("info", {})


class APGController(HeldDecisions):
    """A trained APGPolicy as an eval controller in the benchmark env (numba engine, hard IoU):
    ``act(env)`` decides on ``env.observation()`` every ``action_repeat`` env steps, as in
    training. ``name`` "apg"; ``trained_from`` "reward"; ``learned_via`` "simulator gradients"
    (it learned from the env's reward, differentiated through the engine)."""

    name = "apg"
    trained_from = "reward"
    learned_via = "simulator gradients"
    backend = "diff"

    def __init__(self, policy: APGPolicy, env_config: EnvConfig, action_repeat: int = 1):
        super().__init__(action_repeat)
        if policy.arch["observation_dim"] != env_config.observation_dim:
            raise ValueError(f"the APG policy observes {policy.arch['observation_dim']} entries, its env config "
                             f"{env_config.observation_dim}")
        if policy.basis.shape[0] != env_config.action_dim:
            raise ValueError(f"the APG policy acts with {policy.basis.shape[0]} region entries, its env config "
                             f"{env_config.action_dim}")
        self.policy = policy.eval()
        self.env_config = env_config

    def _decide(self, env) -> np.ndarray:
        obs = env.observation()
        if obs.shape != (self.policy.arch["observation_dim"],):
            raise ValueError(f"this APG policy was trained on {self.policy.arch['observation_dim']}-entry "
                             f"observations, the env gives {obs.shape[0]}; use the run's env config")
        return self.policy.act(obs[None])[0]
