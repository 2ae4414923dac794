"""Physical parameters of the SPH swarm and validated entry points to the numba kernels.

    cfg = PhysicsConfig(box_width=1.0, box_height=1.0, dx=0.03)
    pos = lattice_block(10, 10, cfg.dx, origin=(0.0, 0.0))[None]   # (B=1, N=100, 2)
    vel = np.zeros_like(pos)
    field = np.zeros((1, 1, 1, 2)); field[..., 1] = -cfg.max_body_accel
    step_swarms(pos, vel, field, cfg, n_substeps=10)                  # advances 10 cfg.dt

The equations are in swarm_env.physics.sph (module docstring).
"""

from dataclasses import dataclass, fields
from functools import cached_property
import math
import os

import numba
import numpy as np

from swarm_env.physics import sph

# GNU OpenMP, numba's default threading layer where libgomp is present, keeps its workers
# spinning between parallel regions; on a loaded 2-core machine one prange region then
# took 4-8 ms even when empty, against 20-30 us with numba's own workqueue layer. Chosen
# before the first parallel launch, unless the user picked a layer (NUMBA_THREADING_LAYER).
# With a short spin (GOMP_SPINCOUNT=1000, set before libgomp loads) OpenMP is faster still, but
# not fork-safe and it shares its thread count with torch: the command lines take it
# (swarm_env.threads), a library import does not.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"

# Time-step factors (Monaghan 1992/2005 and the usual WCSPH practice, e.g. PySPH):
CFL_NUMBER = 0.25      # acoustic condition dt <= 0.25 h / c0
FORCE_NUMBER = 0.25    # body-force condition dt <= 0.25 sqrt(h / |F|max)
VISCOUS_NUMBER = 0.125  # viscous condition dt <= 0.125 h^2 / nu, nu = alpha h c0 / 8 (2D)
DRAG_NUMBER = 0.1      # explicit drag: dt <= 0.1 / drag keeps the damping per step below 10 %


@dataclass(frozen=True)
class PhysicsConfig:
    """Parameters of one SPH swarm world (all SI units, 2D per unit depth).

    Derived values (properties): h, mass, rho0, pressure_constant (B), eps, dt.
    """

    box_width: float = 1.0
    """Width W of the closed box [0, W] x [0, H] [m]."""
    box_height: float = 1.0
    """Height H of the box [m]."""
    dx: float = 0.03
    """Rest particle spacing [m]; each particle stands for a dx x dx patch."""
    h_over_dx: float = 1.3
    """Smoothing length over spacing, h = h_over_dx * dx (1.3 is the common WCSPH choice)."""
    rho_ref: float = 1000.0
    """Nominal density [kg/m^3] (water); particle mass m = rho_ref * dx^2 [kg/m]."""
    c0: float = 10.0
    """Artificial sound speed [m/s], about 10x the largest expected speed (1 m/s here)."""
    gamma: float = 7.0
    """Tait exponent (eq. 5)."""
    alpha: float = 0.1
    """Monaghan artificial viscosity, linear coefficient."""
    beta: float = 0.0
    """Monaghan artificial viscosity, quadratic coefficient (shocks only; 0 for slow flows)."""
    drag: float = 5.0
    """Linear drag of the medium, a = -drag * v [1/s]; with the default force limit the
    terminal speed max_body_accel / drag is 1 m/s, which matches c0 = 10 m/s."""
    max_body_accel: float = 5.0
    """Largest body acceleration magnitude step_swarms accepts [m/s^2]; sets the force time step."""
    no_slip: bool = True
    """Walls are no-slip (images carry -v) rather than free-slip (normal velocity reversed)."""
    clip_negative_pressure: bool = True
    """Clip negative Tait pressure to 0, so the summation-density deficit at free surfaces
    does not act as tension that clumps particles (a swarm is surface everywhere)."""

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type is bool or f.type == "bool":
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"{f.name} must be a bool, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"{f.name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{f.name} must be finite, got {value!r}")
        positive = ("box_width", "box_height", "dx", "h_over_dx", "rho_ref", "c0", "gamma")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("alpha", "beta", "drag", "max_body_accel"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.dx > min(self.box_width, self.box_height):
            raise ValueError(f"dx must not exceed the box size, got dx={self.dx!r}")

    @property
    def h(self) -> float:
        """Smoothing length h = h_over_dx * dx [m]."""
        return self.h_over_dx * self.dx

    @property
    def mass(self) -> float:
        """Particle mass m = rho_ref * dx^2 [kg/m]."""
        return self.rho_ref * self.dx * self.dx

    @cached_property
    def rho0(self) -> float:
        """Rest density [kg/m^3]: the summation density of the square lattice of spacing dx.

        About 0.98 rho_ref with the K = 2 cut; using it as rho0 gives p = 0 at rest.
        """
        return float(sph.lattice_density(self.dx, self.h, self.mass))

    @property
    def pressure_constant(self) -> float:
        """Tait constant B = rho0 c0^2 / gamma (eq. 5)."""
        return self.rho0 * self.c0 * self.c0 / self.gamma

    @property
    def eps(self) -> float:
        """Viscosity regulariser eps = 0.01 h^2 [m^2]."""
        return 0.01 * self.h * self.h

    @property
    def dt(self) -> float:
        """Fixed stable time step [s]: min of the acoustic, body-force, viscous and drag limits.

        dt = min(0.25 h / c0, 0.25 sqrt(h / max_body_accel), 0.125 h^2 / nu, 0.1 / drag),
        nu = alpha h c0 / 8 (terms with a zero denominator are dropped).
        """
        limits = [CFL_NUMBER * self.h / self.c0]
        if self.max_body_accel > 0:
            limits.append(FORCE_NUMBER * math.sqrt(self.h / self.max_body_accel))
        if self.alpha > 0:
            nu = self.alpha * self.h * self.c0 / 8.0
            limits.append(VISCOUS_NUMBER * self.h * self.h / nu)
        if self.drag > 0:
            limits.append(DRAG_NUMBER / self.drag)
        return min(limits)


def kernel_args(cfg, n_substeps):
    """The arguments of sph.step_swarm after (pos, vel, field), in order, for cfg and n_substeps."""
    return (cfg.box_width, cfg.box_height, cfg.h, cfg.mass, cfg.rho0, cfg.pressure_constant,
            cfg.gamma, cfg.alpha, cfg.beta, cfg.c0, cfg.drag, cfg.dt, int(n_substeps),
            bool(cfg.clip_negative_pressure), bool(cfg.no_slip), 0.5 * cfg.dx)


def lattice_block(nx, ny, dx, origin=(0.0, 0.0)):
    """Square lattice of nx x ny particles at spacing dx filling [x0, x0+nx dx] x [y0, y0+ny dx].

    The first particle sits at origin + (dx/2, dx/2), so a block with origin on a wall is
    continued exactly by its mirror images. Returns float64 (nx*ny, 2) [m], x fastest.
    """
    for name, value in (("nx", nx), ("ny", ny)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not (isinstance(dx, (int, float, np.integer, np.floating)) and math.isfinite(dx) and dx > 0):
        raise ValueError(f"dx must be a finite number > 0, got {dx!r}")
    origin = np.asarray(origin, dtype=np.float64)
    if origin.shape != (2,) or not np.isfinite(origin).all():
        raise ValueError(f"origin must be two finite numbers, got {origin!r}")
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * dx, (np.arange(ny) + 0.5) * dx)
    return np.ascontiguousarray(np.stack([gx.ravel(), gy.ravel()], axis=1) + origin)


def _check_state(name, arr, shape=None):
    if not isinstance(arr, np.ndarray):
        raise ValueError(f"{name} must be a numpy array, got {type(arr).__name__}")
    if arr.dtype != np.float64:
        raise ValueError(f"{name} must have dtype float64, got {arr.dtype}")
    if not arr.flags.c_contiguous or not arr.flags.writeable:
        raise ValueError(f"{name} must be a writeable C-contiguous array")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or infinite values")


def _check_positions(pos, cfg):
    _check_state("pos", pos)
    if pos.ndim != 3 or pos.shape[2] != 2 or pos.shape[0] < 1 or pos.shape[1] < 1:
        raise ValueError(f"pos must have shape (B, N, 2) with B, N >= 1, got {pos.shape}")
    if (pos[..., 0].min() < 0 or pos[..., 0].max() > cfg.box_width
            or pos[..., 1].min() < 0 or pos[..., 1].max() > cfg.box_height):
        raise ValueError("pos has particles outside the box [0, box_width] x [0, box_height]")


def step_swarms(pos, vel, force_field, cfg, n_substeps):
    """Advance B independent swarms in place by n_substeps * cfg.dt.

    pos, vel: float64 C-contiguous (B, N, 2) positions [m] (inside the box) and
    velocities [m/s]. force_field: float64 (B, Gy, Gx, 2) body acceleration [m/s^2] per
    region of a Gy x Gx grid over the box (row 0 at the bottom), |F| <= cfg.max_body_accel;
    interpolated bilinearly between region centres (see sph.sample_body_accel).
    cfg: PhysicsConfig. n_substeps: int >= 1. Swarms run in parallel over B (one thread per
    swarm) and each gives the same bits as when stepped alone. Returns the number of real
    particle pairs evaluated (for benchmarks).
    """
    if not isinstance(cfg, PhysicsConfig):
        raise ValueError(f"cfg must be a PhysicsConfig, got {type(cfg).__name__}")
    if isinstance(n_substeps, bool) or not isinstance(n_substeps, (int, np.integer)) or n_substeps < 1:
        raise ValueError(f"n_substeps must be an integer >= 1, got {n_substeps!r}")
    _check_positions(pos, cfg)
    _check_state("vel", vel, pos.shape)
    if np.may_share_memory(pos, vel):
        raise ValueError("pos and vel must not share memory")
    if not isinstance(force_field, np.ndarray) or force_field.dtype != np.float64:
        raise ValueError("force_field must be a float64 numpy array of shape (B, Gy, Gx, 2)")
    if (force_field.ndim != 4 or force_field.shape[0] != pos.shape[0] or force_field.shape[3] != 2
            or force_field.shape[1] < 1 or force_field.shape[2] < 1):
        raise ValueError(f"force_field must have shape ({pos.shape[0]}, Gy, Gx, 2), got {force_field.shape}")
    if not np.isfinite(force_field).all():
        raise ValueError("force_field contains NaN or infinite values")
    accel = np.sqrt(np.einsum("...i,...i->...", force_field, force_field)).max()
    if accel > cfg.max_body_accel * (1.0 + 1e-9):
        raise ValueError(f"force_field magnitude {accel:.6g} exceeds cfg.max_body_accel={cfg.max_body_accel}")
    field = np.ascontiguousarray(force_field)
    args = kernel_args(cfg, n_substeps)
    if pos.shape[0] == 1:
        # one swarm gains nothing from a parallel region, which costs tens of microseconds
        pairs = sph.step_swarm(pos[0], vel[0], field[0], *args)
    else:
        pairs = sph.step_swarms_parallel(pos, vel, field, *args)
    if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
        raise FloatingPointError("SPH state became non-finite; cfg.dt is too long for this configuration")
    return int(pairs)


def summation_density(pos, cfg):
    """Summation density [kg/m^3] of every particle, wall images included: float64 (B, N).

    pos: float64 C-contiguous (B, N, 2) [m] inside the box; cfg: PhysicsConfig.
    """
    if not isinstance(cfg, PhysicsConfig):
        raise ValueError(f"cfg must be a PhysicsConfig, got {type(cfg).__name__}")
    _check_positions(pos, cfg)
    return np.stack([sph.swarm_density(p, cfg.box_width, cfg.box_height, cfg.h, cfg.mass, bool(cfg.no_slip))
                     for p in pos])
