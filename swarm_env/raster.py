"""Numba kernels that turn a swarm's particles into the env's observation and score.

Pure functions over arrays, like the physics in ``swarm_env.physics.sph``; the task layer
(``swarm_env.task``) calls them for one swarm (single env) or a batch (vector env).
Raster convention everywhere: array (rows, cols), row 0 at the bottom of the box (y up),
cell (j, i) covers [i W/cols, (i+1) W/cols] x [j H/rows, (j+1) H/rows].
"""

import numpy as np
from numba import njit, prange

from swarm_env.physics import sph
from swarm_env.physics.sph import SUPPORT_RADIUS

# Feature vector, occupancy grid, then centroid (2), spread (2) and mean velocity (2).
SUMMARY_SIZE = 6


@njit(cache=True)
def number_density_raster(pos, dx, h, width, height, out):
    """SPH number density at raster cell centres, normalised by its lattice rest value.

    n(x_c) = sum_j dx^2 W(|x_c - x_j|, h) / n_rest, with W the truncated Gaussian (eq. 3) and
    n_rest the same sum over an infinite square lattice of spacing dx, so n = 1 inside a swarm
    at rest spacing and n = 0.5 on its edge, half a spacing beyond the outer particles.
    pos: float64 (N, 2) [m]; out: float64 (rows, cols), overwritten (dimensionless).
    """
    rows, cols = out.shape
    out[:] = 0.0
    cw = width / cols
    ch = height / rows
    support = SUPPORT_RADIUS * h
    support2 = support * support
    inv_h2 = 1.0 / (h * h)
    # The lattice sum of dx^2 W, to normalise by; the common 1 / (pi h^2) cancels, so the
    # pair loop below only evaluates exp(-r^2 / h^2) inside the cut (eq. 3).
    lattice = 0.0
    reach = int(support / dx) + 1
    for a in range(-reach, reach + 1):
        for b in range(-reach, reach + 1):
            r2 = (a * dx) ** 2 + (b * dx) ** 2
            if r2 < support2:
                lattice += np.exp(-r2 * inv_h2)
    scale = 1.0 / lattice
    # exp(-r^2/h^2) = exp(-dx^2/h^2) exp(-dy^2/h^2): a particle's 5-6 columns and rows cost
    # one exp each instead of one per cell (the product differs from the exp of the sum
    # by an ulp or so, which moves the 0.5 threshold of the IoU nowhere measurable)
    span = int(2.0 * support / min(cw, ch)) + 3
    col_w = np.empty(span)
    col_d2 = np.empty(span)
    for p in range(pos.shape[0]):
        x = pos[p, 0]
        y = pos[p, 1]
        i_lo = max(int((x - support) / cw), 0)
        i_hi = min(int((x + support) / cw), cols - 1, i_lo + span - 1)
        j_lo = max(int((y - support) / ch), 0)
        j_hi = min(int((y + support) / ch), rows - 1, j_lo + span - 1)
        for i in range(i_lo, i_hi + 1):
            d2 = ((i + 0.5) * cw - x) ** 2
            col_d2[i - i_lo] = d2
            col_w[i - i_lo] = scale * np.exp(-d2 * inv_h2)
        for j in range(j_lo, j_hi + 1):
            dy2 = ((j + 0.5) * ch - y) ** 2
            row_w = np.exp(-dy2 * inv_h2)
            for i in range(i_lo, i_hi + 1):
                if col_d2[i - i_lo] + dy2 < support2:
                    out[j, i] += col_w[i - i_lo] * row_w


PAIRWISE_BLOCK = 128
"""numpy's pairwise summation adds up to this many terms without splitting them in halves."""


@njit(cache=True, inline="always")
def _pairwise_block(values, start, n):
    """values[start:start + n] (float32, n <= PAIRWISE_BLOCK) summed in numpy's pairwise order,
    so its bits: one by one below 8 terms, else eight running sums combined as a tree. Inlined
    by numba (a call per block row cost cell_shares 3x)."""
    if n < 8:
        total = np.float32(-0.0)
        for k in range(n):
            total += values[start + k]
        return total
    sums = values[start:start + 8].copy()
    whole = n - n % 8
    for i in range(8, whole, 8):
        for k in range(8):
            sums[k] += values[start + i + k]
    total = ((sums[0] + sums[1]) + (sums[2] + sums[3])) + ((sums[4] + sums[5]) + (sums[6] + sums[7]))
    for i in range(whole, n):
        total += values[start + i]
    return total


@njit(cache=True)
def _pairwise_sum(values, start, n):
    """values[start:start + n] (float32) summed in numpy's pairwise order: _pairwise_block up to
    PAIRWISE_BLOCK terms, halves (cut at a multiple of 8) beyond."""
    if n <= PAIRWISE_BLOCK:
        return _pairwise_block(values, start, n)
    half = n // 2
    half -= half % 8
    return _pairwise_sum(values, start, half) + _pairwise_sum(values, start + half, n - half)


@njit(cache=True)
def cell_shares(fine, supersample, out):
    """Mean of each supersample x supersample block of a fine raster: out[a, c] = mean of
    fine[a s:(a+1) s, c s:(c+1) s], s = supersample.

    fine: float32 (rows s, cols s); out: float32 (rows, cols), written. The sums run in the
    order of numpy's fine.reshape(rows, s, cols, s).mean(axis=(1, 3)) (each block row's s
    terms pairwise, the rows one after another; the division by s^2), so the bits are that
    mean's, which the target rasters were drawn with, at a twenty-fifth of its time (49 x 49
    cells of 4 x 4: 8 against 210 us).
    """
    for a in range(out.shape[0]):
        for c in range(out.shape[1]):
            total = np.float32(0.0)
            for b in range(supersample):
                row = fine[a * supersample + b]
                if supersample <= PAIRWISE_BLOCK:
                    total += _pairwise_block(row, c * supersample, supersample)
                else:
                    total += _pairwise_sum(row, c * supersample, supersample)
            out[a, c] = total / np.float32(supersample * supersample)


@njit(cache=True)
def cell_values(pos, maps, box, out):
    """Each particle's raster cell's value: out[b, p] = maps[b, j, i], (i, j) = the cell of
    pos[b, p], int(x cells / box) clipped to [0, cells - 1] per axis (numpy's astype and clip,
    so the same cells).

    pos: float64 (B, N, 2) [m]; maps: (B, cells, cells), row 0 at the bottom; box [m]; out:
    (B, N) of maps' dtype, written. One call for the batch: numpy's index arithmetic and
    fancy indexing took five times as long at 16 swarms.
    """
    cells = maps.shape[1]
    scale = cells / box
    for b in range(pos.shape[0]):
        for p in range(pos.shape[1]):
            i = min(max(int(pos[b, p, 0] * scale), 0), cells - 1)
            j = min(max(int(pos[b, p, 1] * scale), 0), cells - 1)
            out[b, p] = maps[b, j, i]


@njit(cache=True, nogil=True)
def squared_distances(pos, sites):
    """The squared distance of every particle to every site: float64 (N, M) [m^2], entry (p, s) =
    (x_p - x_s)^2 + (y_p - y_s)^2, numpy's ((pos[:, None] - sites[None]) ** 2).sum(axis=2) bit for
    bit (the same two squares, added in that order). pos (N, 2), sites (M, 2) [m]. The cost matrix
    of the optimal-transport matching (task.assign_goals): numpy's (N, M, 2) temporary and its
    reduction over a length-2 axis took 0.7 ms a swarm of 144, a fifth of the matching. nogil:
    the matchings of a batch run on two threads (diff.DiffSwarmEnv.transport_goals)."""
    out = np.empty((pos.shape[0], sites.shape[0]))
    for p in range(pos.shape[0]):
        x = pos[p, 0]
        y = pos[p, 1]
        for s in range(sites.shape[0]):
            dx = x - sites[s, 0]
            dy = y - sites[s, 1]
            out[p, s] = dx * dx + dy * dy
    return out


@njit(cache=True)
def mask_iou(swarm_mask, target_mask):
    """Intersection over union |A and B| / |A or B| of two boolean rasters of equal shape.

    Returns a float in [0, 1]; 0 when both are empty.
    """
    inter = 0
    union = 0
    for j in range(swarm_mask.shape[0]):
        for i in range(swarm_mask.shape[1]):
            a = swarm_mask[j, i]
            b = target_mask[j, i]
            inter += a and b
            union += a or b
    return inter / union if union > 0 else 0.0


@njit(cache=True)
def summarise_swarm(pos, vel, dx, h, width, height, max_speed, target_mask, density, out):
    """Observation summary of one swarm and its IoU with the target.

    Writes into out (float32, rows*cols + 6): the occupancy grid, count per cell times dx^2
    over the cell area (1 = rest density), clipped to [0, 2] and halved into [0, 1], row-major,
    rows x cols = out's grid (given by the square root of its length less 6); then the centroid
    (x, y) mapped to [-1, 1] over the box; the spread (std of x, y) over half the box, in
    [0, 1]; the mean velocity over max_speed, clipped to [-1, 1].
    The IoU uses density (float64, raster), overwritten with the number density; the swarm's
    shape is where it is >= 0.5 (see number_density_raster).
    pos, vel: float64 (N, 2) [m], [m/s]; target_mask: bool raster of density's shape.
    Returns the IoU in [0, 1].
    """
    n = pos.shape[0]
    side = int(np.sqrt(out.shape[0] - SUMMARY_SIZE) + 0.5)
    out[:] = 0.0
    cw = width / side
    ch = height / side
    fill = dx * dx / (cw * ch)
    sx = 0.0
    sy = 0.0
    svx = 0.0
    svy = 0.0
    for p in range(n):
        x = pos[p, 0]
        y = pos[p, 1]
        i = min(int(x / cw), side - 1)
        j = min(int(y / ch), side - 1)
        out[j * side + i] += fill
        sx += x
        sy += y
        svx += vel[p, 0]
        svy += vel[p, 1]
    for k in range(side * side):
        out[k] = 0.5 * min(out[k], 2.0)
    cx = sx / n
    cy = sy / n
    vx2 = 0.0
    vy2 = 0.0
    for p in range(n):
        vx2 += (pos[p, 0] - cx) ** 2
        vy2 += (pos[p, 1] - cy) ** 2
    base = side * side
    out[base + 0] = 2.0 * cx / width - 1.0
    out[base + 1] = 2.0 * cy / height - 1.0
    out[base + 2] = min(np.sqrt(vx2 / n) / (0.5 * width), 1.0)
    out[base + 3] = min(np.sqrt(vy2 / n) / (0.5 * height), 1.0)
    out[base + 4] = min(max(svx / n / max_speed, -1.0), 1.0)
    out[base + 5] = min(max(svy / n / max_speed, -1.0), 1.0)
    number_density_raster(pos, dx, h, width, height, density)
    return mask_iou(density >= 0.5, target_mask)


VELOCITY_MAP_SCALE = 0.2
"""The velocity map's full scale as a share of max_speed (EnvConfig.velocity_in_obs): a
settling swarm moves at a few per cent of max_speed, so the map resolves those speeds and
clips what goes faster than a fifth of it."""


@njit(cache=True)
def velocity_map(pos, vel, width, height, full_scale, out):
    """Each observation cell's mean particle velocity over full_scale, clipped to [-1, 1].

    v(c) = clip(sum_{j in c} v_j / (n_c full_scale), -1, 1), 0 where the cell holds no
    particle; the cells are the occupancy grid's (side = sqrt(len(out) / 2)), a particle in
    the cell of summarise_swarm's histogram. pos, vel: float64 (N, 2) [m], [m/s]; full_scale
    [m/s]; out: float32 (2 side^2,), written: x components row-major from the bottom, then y.
    """
    side = int(np.sqrt(out.shape[0] // 2) + 0.5)
    cells = side * side
    cw = width / side
    ch = height / side
    sums = np.zeros(2 * cells)
    counts = np.zeros(cells)
    for p in range(pos.shape[0]):
        i = min(int(pos[p, 0] / cw), side - 1)
        j = min(int(pos[p, 1] / ch), side - 1)
        k = j * side + i
        counts[k] += 1.0
        sums[k] += vel[p, 0]
        sums[cells + k] += vel[p, 1]
    for k in range(cells):
        for c in range(2):
            value = 0.0 if counts[k] == 0.0 else sums[c * cells + k] / counts[k] / full_scale
            out[c * cells + k] = min(max(value, -1.0), 1.0)


@njit(cache=True)
def velocity_map_batch(pos, vel, width, height, full_scale, out):
    """velocity_map for each of B swarms (serially: a few microseconds each).

    pos, vel: float64 (B, N, 2); out: float32 (B, 2 side^2), written."""
    for b in range(pos.shape[0]):
        velocity_map(pos[b], vel[b], width, height, full_scale, out[b])


@njit(cache=True)
def summarise_batch(pos, vel, dx, h, width, height, max_speed, target_masks, density, out, iou):
    """summarise_swarm for each of B swarms, serially (for B = 1, where threads only cost).

    pos, vel: float64 (B, N, 2); target_masks: bool (B, rows, cols); density: float64
    (B, rows, cols) scratch; out: float32 (B, grid^2 + 6); iou: float64 (B,), written.
    """
    for b in range(pos.shape[0]):
        iou[b] = summarise_swarm(pos[b], vel[b], dx, h, width, height, max_speed,
                                 target_masks[b], density[b], out[b])


@njit(cache=True, parallel=True)
def summarise_batch_parallel(pos, vel, dx, h, width, height, max_speed, target_masks, density,
                             out, iou):
    """summarise_batch with one thread per swarm; each swarm's arithmetic is unchanged, so
    results are bitwise equal to the serial version."""
    for b in prange(pos.shape[0]):
        iou[b] = summarise_swarm(pos[b], vel[b], dx, h, width, height, max_speed,
                                 target_masks[b], density[b], out[b])


@njit(cache=True)
def _is_finite(pos, vel):
    for p in range(pos.shape[0]):
        if not (np.isfinite(pos[p, 0]) and np.isfinite(pos[p, 1])
                and np.isfinite(vel[p, 0]) and np.isfinite(vel[p, 1])):
            return False
    return True


@njit(cache=True)
def step_and_summarise_swarm(b, pos, vel, fields, physics, workspaces, dx, h, width, height, max_speed,
                             target_masks, density, out, iou, finite):
    """Swarm b of the batch: sph.step_swarm_in, then summarise_swarm unless the state became
    non-finite (finite[b] False; a non-finite position must not index the rasters)."""
    sph.step_swarm_in(pos[b], vel[b], fields[b], *physics, sph.swarm_workspace(workspaces, b))
    finite[b] = _is_finite(pos[b], vel[b])
    if finite[b]:
        iou[b] = summarise_swarm(pos[b], vel[b], dx, h, width, height, max_speed, target_masks[b],
                                 density[b], out[b])


@njit(cache=True)
def step_and_summarise_batch(pos, vel, fields, physics, workspaces, dx, h, width, height, max_speed,
                             target_masks, density, out, iou, finite):
    """One env step of B swarms, swarm by swarm, serially (step_and_summarise_swarm).

    physics: the tuple of sph.step_swarm's arguments after (pos, vel, field)
    (swarm_env.physics.solver.kernel_args); workspaces: sph.new_batch_workspace(B, N), whose
    Verlet lists carry over to the next call; fields: float64 (B, Gy, Gx, 2) [m/s^2];
    finite: bool (B,), written; dx ... iou as summarise_batch.
    """
    for b in range(pos.shape[0]):
        step_and_summarise_swarm(b, pos, vel, fields, physics, workspaces, dx, h, width, height, max_speed,
                                 target_masks, density, out, iou, finite)


@njit(cache=True, parallel=True)
def step_and_summarise_parallel(pos, vel, fields, physics, workspaces, dx, h, width, height, max_speed,
                                target_masks, density, out, iou, finite):
    """step_and_summarise_batch with one thread per swarm, physics and summary in one parallel
    region; each swarm's arithmetic is unchanged, so results are bitwise equal to the serial version."""
    for b in prange(pos.shape[0]):
        step_and_summarise_swarm(b, pos, vel, fields, physics, workspaces, dx, h, width, height, max_speed,
                                 target_masks, density, out, iou, finite)


SOFT_REACH = 4.0
"""Half-width of the soft raster's square stencil in kernel lengths h: a particle adds to the
cells whose centres are within 4h of it in x and in y, where the Gaussian has fallen to e^-16."""


@njit(cache=True)
def _soft_weights(x, cells, length, h, q, out, slope):
    """exp(-(c - x)^2 / h^2) and its derivative in x at the cell centres c within the stencil
    |c - x| < SOFT_REACH h: written into out[:k], slope[:k] for cells first .. first + k - 1.
    Returns (first, k). Along the row the Gaussian is a product recurrence (two exp per
    particle and axis instead of one per cell): w_{k+1} = w_k r_k, r_{k+1} = r_k q with
    r_k = exp(-(2 d_k dc + dc^2) / h^2) and q = exp(-2 dc^2 / h^2) (the caller's, one per
    axis), dc the cell width (relative rounding below 1e-14 over a stencil)."""
    cell = length / cells
    reach = SOFT_REACH * h
    first = max(int(np.floor((x - reach) / cell - 0.5)), 0)
    while first < cells and abs((first + 0.5) * cell - x) >= reach:
        first += 1
    inv_h2 = 1.0 / (h * h)
    d = (first + 0.5) * cell - x
    w = np.exp(-(d * d) * inv_h2)
    r = np.exp(-(2.0 * d * cell + cell * cell) * inv_h2)
    k = 0
    while first + k < cells and d < reach:
        out[k] = w
        slope[k] = w * 2.0 * d * inv_h2
        k += 1
        d = (first + k + 0.5) * cell - x
        w *= r
        r *= q
    return first, k


@njit(cache=True)
def soft_iou_swarm(pos, h, width, height, n_rest, target, sharpness, density, grad):
    """Soft IoU of one swarm with its target and its gradient in the positions.

    n(c) = sum_j exp(-|c - x_j|^2/h^2) / n_rest, the number density on target's raster over
    the square stencil |c - x_j| < SOFT_REACH h in x and in y (separable; density, float64
    (rows, cols), is scratch); m = sigmoid(sharpness (n - 0.5));
    IoU~ = sum(m t) / sum(m + t - m t) with t the bool target (rows, cols).
    pos: float64 (N, 2) [m]; grad: float64 (N, 2), written with d IoU~ / d pos [1/m].
    Returns IoU~ (0 when the union is empty).
    """
    rows, cols = target.shape
    span = int(2.0 * SOFT_REACH * h / min(width / cols, height / rows)) + 3
    n = pos.shape[0]
    # each particle's stencil weights and slopes, kept for the gradient pass
    first = np.empty((n, 2), dtype=np.int64)
    count = np.empty((n, 2), dtype=np.int64)
    wx = np.empty((n, span))
    sx = np.empty((n, span))
    wy = np.empty((n, span))
    sy = np.empty((n, span))
    inv_h2 = 1.0 / (h * h)
    q_x = np.exp(-2.0 * (width / cols) ** 2 * inv_h2)
    q_y = np.exp(-2.0 * (height / rows) ** 2 * inv_h2)
    inv_rest = 1.0 / n_rest
    density[:] = 0.0
    for p in range(n):
        fx, kx = _soft_weights(pos[p, 0], cols, width, h, q_x, wx[p], sx[p])
        fy, ky = _soft_weights(pos[p, 1], rows, height, h, q_y, wy[p], sy[p])
        first[p, 0] = fx
        first[p, 1] = fy
        count[p, 0] = kx
        count[p, 1] = ky
        wxp = wx[p, :kx]
        for b in range(ky):
            row = density[fy + b, fx:fx + kx]
            wyb = wy[p, b] * inv_rest
            for a in range(kx):
                row[a] += wyb * wxp[a]
    inter = 0.0
    union = 0.0
    # most cells are beyond every particle's stencil: their sigmoid is one constant
    empty = 1.0 / (1.0 + np.exp(-sharpness * (0.0 - 0.5)))
    for j in range(rows):
        for i in range(cols):
            n_c = density[j, i]
            m = empty if n_c == 0.0 else 1.0 / (1.0 + np.exp(-sharpness * (n_c - 0.5)))
            t = 1.0 if target[j, i] else 0.0
            inter += m * t
            union += m + t - m * t
            density[j, i] = m
    if union <= 0.0:
        grad[:] = 0.0
        return 0.0
    iou = inter / union
    # d IoU~ / d n per cell, in place of m: (t U - I (1 - t)) / U^2 * sharpness m (1 - m)
    scale = sharpness / (union * n_rest)
    for j in range(rows):
        for i in range(cols):
            m = density[j, i]
            t = 1.0 if target[j, i] else 0.0
            density[j, i] = (t - iou * (1.0 - t)) * scale * m * (1.0 - m)
    # the stencil is separable: per row b, two dot products over its columns, then the row's weights
    for p in range(n):
        fx = first[p, 0]
        fy = first[p, 1]
        kx = count[p, 0]
        wxp = wx[p, :kx]
        sxp = sx[p, :kx]
        gx = 0.0
        gy = 0.0
        for b in range(count[p, 1]):
            row = density[fy + b, fx:fx + kx]
            dot_slope = 0.0
            dot_weight = 0.0
            for a in range(kx):
                dot_slope += row[a] * sxp[a]
                dot_weight += row[a] * wxp[a]
            gx += wy[p, b] * dot_slope
            gy += sy[p, b] * dot_weight
        grad[p, 0] = gx
        grad[p, 1] = gy
    return iou


@njit(cache=True)
def iou_batch(pos, dx, h, width, height, target_masks, density, iou):
    """The benchmark's IoU of each of B swarms, serially: number_density_raster and mask_iou of
    swarm b (summarise_swarm's IoU, its bits). pos float64 (B, N, 2); target_masks bool
    (B, rows, cols); density float64 (rows, cols) scratch; iou (B,) written."""
    for b in range(pos.shape[0]):
        number_density_raster(pos[b], dx, h, width, height, density)
        iou[b] = mask_iou(density >= 0.5, target_masks[b])


@njit(cache=True, parallel=True)
def soft_iou_batch(pos, h, width, height, n_rest, targets, sharpness, iou, grad):
    """soft_iou_swarm for each of B swarms, one thread per swarm: pos (B, N, 2), targets bool
    (B, rows, cols); iou (B,) and grad (B, N, 2), written."""
    for b in prange(pos.shape[0]):
        density = np.empty(targets.shape[1:])
        iou[b] = soft_iou_swarm(pos[b], h, width, height, n_rest, targets[b], sharpness, density, grad[b])
