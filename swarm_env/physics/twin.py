"""Differentiable twin of the numba SPH engine in PyTorch: the same equations, batched, float64.

    import torch
    from swarm_env.physics import PhysicsConfig, twin
    cfg = PhysicsConfig(dx=0.03)
    engine = twin.Twin(cfg)
    pos, vel = engine.step(pos, vel, field, n_substeps=8)   # (B, N, 2) tensors, gradients flow
    pos, vel = twin.engine_step(pos, vel, field, cfg, 8)     # the numba engine, same numbers, CPU

engine_step runs the numba engine itself (its bits) as an autograd node whose backward is the
hand-written adjoint of swarm_env.physics.adjoint; the Twin below is the independent PyTorch
form of the same equations, for any device and as the reference the adjoint is tested against.

Imported on demand only (``swarm_env.physics`` does not import it), so that neither
``import swarm_env`` nor ``import swarm_env.physics`` loads torch.

It is the arithmetic of ``sph.step_swarm`` (module docstring of swarm_env.physics.sph) on
tensors, in the same order per substep: drift half a step with the specular reflection
backstop; summation density with W_s = W - W(2h) over the real pairs and the walls' mirror
images (the self term 1 - e^-4 included, every kernel value from the same degree-10
polynomial ``sph.gaussian`` uses); Tait pressure with the negative clip; Monaghan's
viscosity over real pairs and images (image velocity -v for no-slip walls, the normal
component reversed for free-slip ones); the bilinear body force from the region grid, the
wall spring and drag; the kick; drift half a step with the reflection. The constants are
``solver.kernel_args``' own, so the twin cannot drift from the engine's configuration.
Only the summation order differs (the engine visits each pair once, i < j; the twin sums each
particle's row of gathered neighbours), which moves results by a few ulps per substep.

Neighbours: a fixed-capacity list per swarm, as JAX-SPH does: for every particle the indices of
the particles within (2 + sph.SKIN) h, found from the detached positions by one dense
distance matrix (N^2 per swarm: fine up to a few thousand particles; beyond that a cell
grid would be needed) and padded to the batch's largest count, rebuilt whenever a particle
has moved SKIN h / 2 since the build (the engine's Verlet list is also kept where the
particles are within it of the swarm's common motion, sph.list_holds: either test keeps every
pair within 2h). The list is a constant of the graph; every distance, kernel value and
cut-off test is recomputed from the live positions, so the result is differentiable in the
positions (and the velocities and the field) everywhere except on the measure-zero sets where
a pair crosses r = 2h, a particle hits a wall, the pressure clip switches, or a particle
crosses a region centre.

Images: an image of b can only reach a when a and b are both within 2h of that wall, so only
the particles within 2h of a wall (few, in the task) evaluate the image terms, through the
same neighbour rows. The box must be wider and taller than 2h, so that at most one x image
and one y image of a pair can be within reach (the engine allows both; no task box is that small).
"""

import math

import numpy as np
import torch

from swarm_env.physics import adjoint, sph
from swarm_env.physics.solver import PhysicsConfig, kernel_args

# Horner coefficients of sph.gaussian: 1/10!, 1/9!, ..., 1/0!
_TAYLOR = tuple(1.0 / math.factorial(k) for k in range(sph.GAUSSIAN_DEGREE, -1, -1))
# image sets: (x mirrored, y mirrored)
_MIRRORS = ((True, False), (False, True), (True, True))


def gaussian(s):
    """exp(-s) for 0 <= s <= 4 by sph.gaussian's polynomial (same operations, same order).

    s: float64 tensor of any shape. Returns a tensor of its shape (relative error < 3e-13).
    """
    u = s * (1.0 / 2.0 ** sph.GAUSSIAN_SQUARINGS)
    p = _TAYLOR[0]
    for c in _TAYLOR[1:]:
        p = c - u * p
    for _ in range(sph.GAUSSIAN_SQUARINGS):
        p = p * p
    return p


def reflect_into_box(x, v, length):
    """sph.reflect_into_box on tensors: x -> -x, v -> |v| below 0; x -> 2L - x, v -> -|v| above L."""
    low = x < 0.0
    high = x > length
    x = torch.where(low, -x, torch.where(high, 2.0 * length - x, x))
    v = torch.where(low, v.abs(), torch.where(high, -v.abs(), v))
    return x.clamp(0.0, length), v


def wall_accel(x, length, gap, c0):
    """sph.wall_accel on tensors: (c0/gap)^2 (gap - d) away from a wall nearer than gap [m/s^2]."""
    k = (c0 / gap) ** 2
    far = length - x
    return torch.where(x < gap, k * (gap - x), torch.where(far < gap, -k * (gap - far), torch.zeros_like(x)))


def _interpolation_cell(x, length, cells):
    # sph.split_cell(sph.cell_coordinate(x, length, cells), cells): (k0, k1, f) with the value
    # (1 - f) v[k0] + f v[k1]
    if cells == 1:
        zero = torch.zeros_like(x, dtype=torch.int64)
        return zero, zero, torch.zeros_like(x)
    u = (x * cells / length - 0.5).clamp(0.0, cells - 1.0)
    k0 = u.detach().to(torch.int64).clamp(0, cells - 2)
    return k0, k0 + 1, u - k0


def sample_body_accel(field, x, y, width, height):
    """sph.sample_body_accel for a batch: field (B, Gy, Gx, 2) [m/s^2], x, y (B, N) [m].

    Returns (ax, ay), each (B, N) [m/s^2], bilinear between region centres.
    """
    batch, gy, gx, _ = field.shape
    i0, i1, fu = _interpolation_cell(x, width, gx)
    j0, j1, fv = _interpolation_cell(y, height, gy)
    weights = ((1.0 - fu) * (1.0 - fv), fu * (1.0 - fv), (1.0 - fu) * fv, fu * fv)
    corners = (j0 * gx + i0, j0 * gx + i1, j1 * gx + i0, j1 * gx + i1)
    flat = field.reshape(batch, gy * gx, 2)
    out = []
    for c in range(2):
        v = [torch.gather(flat[:, :, c], 1, k) for k in corners]
        out.append(weights[0] * v[0] + weights[1] * v[1] + weights[2] * v[2] + weights[3] * v[3])
    return out[0], out[1]


def tait_pressure(rho, rho0, b_const, gamma, clip_negative):
    """sph.tait_pressure on tensors: B ((rho/rho0)^gamma - 1) [Pa], clipped at 0 if asked."""
    ratio = rho / rho0
    if gamma == 7.0:
        r2 = ratio * ratio
        powered = r2 * r2 * r2 * ratio
    else:
        powered = ratio ** gamma
    p = b_const * (powered - 1.0)
    return p.clamp(min=0.0) if clip_negative else p


def neighbour_list(x, y, reach):
    """Fixed-capacity neighbour rows: for every particle, the others within reach.

    x, y: (B, N) positions [m] (detached inside). Returns (index, valid): int64 and bool
    (B, N, K), K the largest count in the batch (at least 1); row a lists its neighbours in
    ascending index, padded with entries whose valid is False. One dense N x N pass per swarm
    (a running count places each neighbour in its slot; no sort).
    """
    with torch.no_grad():
        x = x.detach()
        y = y.detach()
        dx = x[:, :, None] - x[:, None, :]
        dy = y[:, :, None] - y[:, None, :]
        near = dx * dx + dy * dy < reach * reach
        near.diagonal(dim1=1, dim2=2).fill_(False)
        counts = near.sum(-1)
        k = max(1, int(counts.max()))
        # slot of each neighbour in its row; the others go to a spare slot k, dropped below
        slot = torch.where(near, near.cumsum(-1) - 1, k)
        batch, n = x.shape
        order = torch.zeros(batch, n, k + 1, dtype=torch.int64, device=x.device)
        order.scatter_(2, slot, torch.arange(n, device=x.device).expand(batch, n, n))
        valid = torch.arange(k, device=x.device) < counts[..., None]
        return order[..., :k], valid


def _rows(values, index):
    # values (B, N) gathered along rows of index (B, M, K) -> (B, M, K)
    batch, rows, k = index.shape
    return torch.gather(values, 1, index.reshape(batch, rows * k)).reshape(batch, rows, k)


class Twin:
    """The SPH step of a PhysicsConfig on (B, N, 2) float64 tensors (any device), differentiable.

    step(pos, vel, field, n_substeps) advances like solver.step_swarms but returns new tensors
    (no in-place update, so the graph holds); density(pos) is solver.summation_density's.
    """

    def __init__(self, cfg: PhysicsConfig):
        if not isinstance(cfg, PhysicsConfig):
            raise ValueError(f"cfg must be a PhysicsConfig, got {type(cfg).__name__}")
        (self.width, self.height, self.h, self.mass, self.rho0, self.b_const, self.gamma, self.alpha,
         self.beta, self.c0, self.drag, self.dt, _, self.clip_negative, self.no_slip, self.gap) = kernel_args(cfg, 1)
        self.support = sph.SUPPORT_RADIUS * self.h
        if min(self.width, self.height) <= self.support:
            raise ValueError(f"the twin needs a box wider and taller than 2h = {self.support:.6g} m, "
                             f"got {self.width!r} x {self.height!r}")
        self.skin = sph.SKIN * self.h
        self.cfg = cfg

    # -- pieces of a substep ------------------------------------------------------------
    def _pairs(self, rx, ry, valid):
        # exp(-R^2) and W_s of the entries, 0 outside the support or where invalid
        r2 = rx * rx + ry * ry
        inside = valid & (r2 < self.support * self.support)
        w = gaussian((r2 * (1.0 / (self.h * self.h))).clamp(max=sph.SUPPORT_RADIUS ** 2))
        zero = torch.zeros_like(w)
        return r2, torch.where(inside, w, zero), torch.where(inside, w - sph.CUT, zero)

    def _image_entries(self, x, y, index, valid):
        """The image sets of the particles within 2h of a wall: (rows, sets) where rows (M,)
        are flat indices b * N + a of those particles and sets a list of (rx, ry, src, sx, sy,
        r2, w, ws) over their rows (M, K + 1) of [self, neighbours]."""
        batch, n = x.shape
        s = self.support
        near = (x < s) | (self.width - x < s) | (y < s) | (self.height - y < s)
        rows = torch.nonzero(near.reshape(-1)).squeeze(1)
        if rows.numel() == 0:
            return rows, []
        swarm = torch.div(rows, n, rounding_mode="floor")
        flat_index = index.reshape(batch * n, -1)[rows]
        src = torch.cat([rows[:, None], swarm[:, None] * n + flat_index], dim=1)  # flat source indices
        ok = torch.cat([torch.ones_like(rows[:, None], dtype=torch.bool), valid.reshape(batch * n, -1)[rows]],
                       dim=1)
        xf = x.reshape(-1)
        yf = y.reshape(-1)
        xa = xf[rows][:, None]
        ya = yf[rows][:, None]
        xb = xf[src]
        yb = yf[src]
        sum_x = xa + xb
        sum_y = ya + yb
        # the nearer wall's image (sph.image_pass: x_a + x_b or x_a + x_b - 2W); the other is
        # beyond the support in a box wider than 2h
        mx = torch.where(sum_x < self.width, sum_x, sum_x - 2.0 * self.width)
        my = torch.where(sum_y < self.height, sum_y, sum_y - 2.0 * self.height)
        sets = []
        for mirror_x, mirror_y in _MIRRORS:
            rx = mx if mirror_x else xa - xb
            ry = my if mirror_y else ya - yb
            r2, w, ws = self._pairs(rx, ry, ok)
            if self.no_slip:
                sx = sy = 1.0 if (mirror_x and mirror_y) else -1.0
            else:
                sx = -1.0 if mirror_x else 1.0
                sy = -1.0 if mirror_y else 1.0
            sets.append((rx, ry, src, sx, sy, r2, w, ws))
        return rows, sets

    def _density(self, x, y, index, valid):
        """Summation density rho (B, N) [kg/m^3] with the real entries (rx, ry, r2, w) over the
        neighbour rows and the image entries (rows, sets) of _image_entries."""
        rx = x[:, :, None] - _rows(x, index)
        ry = y[:, :, None] - _rows(y, index)
        r2, w, ws = self._pairs(rx, ry, valid)
        rows, images = self._image_entries(x, y, index, valid)
        flat = ws.sum(-1).reshape(-1)
        for entry in images:
            flat = flat.index_add(0, rows, entry[7].sum(-1))
        rho = ((1.0 - sph.CUT) + flat.reshape(x.shape)) * (self.mass / (math.pi * self.h * self.h))
        return rho, (rx, ry, r2, w), (rows, images)

    def _accel(self, x, y, vx, vy, index, valid):
        """Pressure and viscous acceleration (ax, ay), each (B, N) [m/s^2]."""
        batch, n = x.shape
        h = self.h
        eps = 0.01 * h * h
        f_scale = 2.0 / (h * h) * self.mass / (math.pi * h * h)
        visc = -self.alpha * self.c0
        rho, (rx, ry, r2, w), (rows, images) = self._density(x, y, index, valid)
        pterm = tait_pressure(rho, self.rho0, self.b_const, self.gamma, self.clip_negative) / (rho * rho)

        def pair_scale(pt_a, pt_b, rho_a, rho_b, vr, r2, w):
            mu = h * vr.clamp(max=0.0) / (r2 + eps)
            s = pt_a + pt_b + (visc * mu + self.beta * mu * mu) * 2.0 / (rho_a + rho_b)
            return s * (f_scale * w)

        vr = (vx[:, :, None] - _rows(vx, index)) * rx + (vy[:, :, None] - _rows(vy, index)) * ry
        s = pair_scale(pterm[:, :, None], _rows(pterm, index), rho[:, :, None], _rows(rho, index), vr, r2, w)
        ax = (s * rx).sum(-1).reshape(-1)
        ay = (s * ry).sum(-1).reshape(-1)
        if images:
            vxf, vyf, ptf, rhof = vx.reshape(-1), vy.reshape(-1), pterm.reshape(-1), rho.reshape(-1)
            for irx, iry, src, sx, sy, ir2, iw, _ in images:
                vr = (vxf[rows][:, None] - sx * vxf[src]) * irx + (vyf[rows][:, None] - sy * vyf[src]) * iry
                s = pair_scale(ptf[rows][:, None], ptf[src], rhof[rows][:, None], rhof[src], vr, ir2, iw)
                ax = ax.index_add(0, rows, (s * irx).sum(-1))
                ay = ay.index_add(0, rows, (s * iry).sum(-1))
        return ax.reshape(batch, n), ay.reshape(batch, n)

    # -- public ---------------------------------------------------------------------------
    def density(self, pos):
        """Summation density [kg/m^3] of every particle, wall images included: (B, N)."""
        self._check(pos)
        x, y = pos[..., 0], pos[..., 1]
        return self._density(x, y, *neighbour_list(x, y, self.support))[0]

    def step(self, pos, vel, field, n_substeps):
        """Advance B swarms by n_substeps drift-kick-drift steps of cfg.dt (sph.step_swarm).

        pos, vel: float64 (B, N, 2) [m], [m/s], positions inside the box; field: float64
        (B, Gy, Gx, 2) body acceleration per region [m/s^2] (not checked against
        max_body_accel: clip upstream). Returns new (pos, vel) tensors.
        """
        self._check(pos)
        if vel.shape != pos.shape or vel.dtype != torch.float64 or vel.device != pos.device:
            raise ValueError(f"vel must be a float64 tensor of pos's shape {tuple(pos.shape)} on {pos.device}")
        if (not isinstance(field, torch.Tensor) or field.dtype != torch.float64 or field.ndim != 4
                or field.shape[0] != pos.shape[0] or field.shape[3] != 2 or field.device != pos.device):
            raise ValueError(f"field must be a float64 tensor of shape ({pos.shape[0]}, Gy, Gx, 2) on {pos.device}")
        if isinstance(n_substeps, bool) or not isinstance(n_substeps, int) or n_substeps < 1:
            raise ValueError(f"n_substeps must be an integer >= 1, got {n_substeps!r}")
        x, y = pos[..., 0], pos[..., 1]
        vx, vy = vel[..., 0], vel[..., 1]
        half = 0.5 * self.dt
        built = None
        for _ in range(n_substeps):
            x, vx = reflect_into_box(x + half * vx, vx, self.width)
            y, vy = reflect_into_box(y + half * vy, vy, self.height)
            if built is None or bool((((x - built[0]) ** 2 + (y - built[1]) ** 2) > (0.5 * self.skin) ** 2).any()):
                built = (x.detach(), y.detach())
                index, valid = neighbour_list(x, y, self.support + self.skin)
            ax, ay = self._accel(x, y, vx, vy, index, valid)
            fx, fy = sample_body_accel(field, x, y, self.width, self.height)
            fx = fx + wall_accel(x, self.width, self.gap, self.c0)
            fy = fy + wall_accel(y, self.height, self.gap, self.c0)
            vx = vx + self.dt * (ax + fx - self.drag * vx)
            vy = vy + self.dt * (ay + fy - self.drag * vy)
            x, vx = reflect_into_box(x + half * vx, vx, self.width)
            y, vy = reflect_into_box(y + half * vy, vy, self.height)
        return torch.stack([x, y], dim=-1), torch.stack([vx, vy], dim=-1)

    def _check(self, pos):
        if not isinstance(pos, torch.Tensor) or pos.dtype != torch.float64:
            raise ValueError("pos must be a float64 torch tensor of shape (B, N, 2)")
        if pos.ndim != 3 or pos.shape[2] != 2 or pos.shape[0] < 1 or pos.shape[1] < 1:
            raise ValueError(f"pos must have shape (B, N, 2) with B, N >= 1, got {tuple(pos.shape)}")


class _EngineStep(torch.autograd.Function):
    """The numba engine's step as an autograd node: forward by the engine itself (its bits),
    backward by its adjoint (swarm_env.physics.adjoint)."""

    @staticmethod
    def forward(ctx, pos, vel, field, args, workspaces):
        p = np.ascontiguousarray(pos.detach().cpu().numpy(), dtype=np.float64).copy()
        v = np.ascontiguousarray(vel.detach().cpu().numpy(), dtype=np.float64).copy()
        f = np.ascontiguousarray(field.detach().cpu().numpy(), dtype=np.float64)
        substeps = args[12]
        hist_p = np.empty((p.shape[0], substeps + 1) + p.shape[1:])
        hist_v = np.empty_like(hist_p)
        if workspaces is None:
            workspaces = sph.new_batch_workspace(p.shape[0], p.shape[1])
        adjoint.step_swarms_recorded(p, v, f, *args, hist_p, hist_v, workspaces)
        ctx.saved = (hist_p, hist_v, f, args, adjoint.saved_lists(workspaces))
        return torch.from_numpy(p).to(pos.device), torch.from_numpy(v).to(pos.device)

    @staticmethod
    def backward(ctx, g_pos, g_vel):
        hist_p, hist_v, f, args, lists = ctx.saved
        shape = hist_p.shape[:1] + hist_p.shape[2:]
        gp = np.zeros(shape) if g_pos is None else np.ascontiguousarray(g_pos.cpu().numpy(), dtype=np.float64).copy()
        gv = np.zeros(shape) if g_vel is None else np.ascontiguousarray(g_vel.cpu().numpy(), dtype=np.float64).copy()
        gf = np.empty_like(f)
        adjoint.step_adjoint_swarms(hist_p, hist_v, f, *args, gp, gv, gf, lists)
        device = (g_pos if g_pos is not None else g_vel).device
        return (torch.from_numpy(gp).to(device), torch.from_numpy(gv).to(device), torch.from_numpy(gf).to(device),
                None, None)


def engine_step(pos, vel, field, cfg: PhysicsConfig, n_substeps, workspaces=None):
    """The numba engine's step (sph.step_swarm: the benchmark's bits) on tensors, differentiable
    through its hand-written adjoint: same arguments and result as Twin(cfg).step, gradients
    equal to the twin's up to rounding. Runs on the CPU (tensors on another device are copied).
    workspaces: optional sph.new_batch_workspace(B, N) kept by the caller across calls, so the
    Verlet lists carry over as in the env (same bits either way)."""
    Twin(cfg)._check(pos)
    if vel.shape != pos.shape or field.ndim != 4 or field.shape[0] != pos.shape[0] or field.shape[3] != 2:
        raise ValueError(f"vel must have pos's shape {tuple(pos.shape)} and field (B, Gy, Gx, 2)")
    if isinstance(n_substeps, bool) or not isinstance(n_substeps, int) or n_substeps < 1:
        raise ValueError(f"n_substeps must be an integer >= 1, got {n_substeps!r}")
    return _EngineStep.apply(pos, vel, field, kernel_args(cfg, n_substeps), workspaces)
