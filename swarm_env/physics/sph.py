"""Numba kernels of the 2D weakly-compressible SPH swarm (pure functions over arrays).

Equations (Tilki, Erkmen & Erkmen, "Imitation of Hand Postures with Particle Based
Fluidics Method"):

* kernel (eq. 3): W(r, h) = exp(-R^2) / (pi h^2), R = r / h, cut at R < K = 2;
  grad_a W_ab = -(2 / h^2) W_ab r_ab, r_ab = x_a - x_b;
* summation density: rho_a = sum_b m W_s,ab (the sum includes b = a) with the kernel lowered
  by its cut value, W_s = W - W(2h), so that rho is continuous (see density_kernel_w);
  rho0 is the lattice sum (lattice_density), so a lattice at rest has p = 0;
* Tait equation of state (eq. 5): p = B ((rho / rho0)^gamma - 1), B = rho0 c0^2 / gamma;
* momentum (eq. 4): dv_a/dt = -sum_b m (p_a / rho_a^2 + p_b / rho_b^2 + Pi_ab) grad_a W_ab
  + F(x_a) - drag v_a (+ the wall spring below), with Monaghan's artificial viscosity
  Pi_ab = (-alpha c0 mu_ab + beta mu_ab^2) / rho_ab, mu_ab = h v_ab.r_ab / (r_ab^2 + eps)
  for v_ab.r_ab < 0 (else 0), rho_ab = (rho_a + rho_b) / 2, eps = 0.01 h^2.

Walls: the box [0, W] x [0, H] is closed by mirror (ghost) particles. Every particle b
within the support of a wall has an image b' reflected across it (and across both walls
near a corner) carrying b's density and pressure; its velocity is -v_b for no-slip walls
(the wall at rest halfway between b and b') or v_b with the normal component reversed for
free-slip walls. An image of b can only reach a if the real pair (a, b) is itself within
the support, so images come from the real pair list. A lattice placed dx/2 from a wall is
continued exactly by its images, so the wall changes nothing at rest. As a hard backstop
a particle that crosses a wall within a step is reflected specularly (position and normal
velocity), so no particle ever leaves the box whatever the force; and a stiff spring
(wall_accel) holds the first row at its rest distance dx/2, where the images' repulsion
is weakest.

Neighbour search: a cell list with cells at least h wide, built by a stable counting sort
each substep; the particles are gathered in cell order, each pair is visited once (a
forward stencil of whole cells), and the pairs found by the density pass (with their
separation and exp(-R^2)) are reused by the force pass; per-particle terms (p/rho^2) are
computed once per particle. exp(-R^2) in the pair loops comes from a cubic Hermite table
(gaussian_table, absolute error < 1e-11), cheaper than libm's exp. Nothing is reordered
across particles or swarms, and there is no fastmath: a swarm gives the same bits alone
or in any batch.

Integrator (per substep of length dt): drift-kick-drift leapfrog (symplectic, second order):
x += dt/2 v; v += dt a(x, v); x += dt/2 v. It needs one force evaluation per step and
carries no state between calls, so 10 substeps in one call and 5 + 5 in two calls give
the same bits.

Units: SI, 2D per unit depth: mass kg/m, density kg/m^3, pressure Pa. Arrays float64.
"""

import numpy as np
from numba import njit, prange

SUPPORT_RADIUS = 2.0  # K of eq. 3: the kernel support is r < K h
CUT = np.exp(-SUPPORT_RADIUS ** 2)  # exp(-R^2) at the cut
TABLE_INTERVALS = 512  # of the exp(-R^2) table: error < 1e-11 (gaussian_table)
# cells are at least support / CELLS_PER_SUPPORT wide: with 2, the forward stencil covers
# 12.5 cells of h^2 instead of 4.5 cells of 4 h^2, 30 % fewer candidate pairs
CELLS_PER_SUPPORT = 2


@njit(cache=True)
def kernel_w(r, h):
    """Truncated Gaussian kernel W(r, h) = exp(-(r/h)^2) / (pi h^2) for r < 2h, else 0 (eq. 3).

    r: distance [m] (float or float64 array of any shape), h: smoothing length [m].
    Returns W [1/m^2], same shape as r.
    """
    q2 = (r / h) ** 2
    return np.where(q2 < SUPPORT_RADIUS * SUPPORT_RADIUS, np.exp(-q2), 0.0) / (np.pi * h * h)


@njit(cache=True)
def density_kernel_w(r, h):
    """Kernel of the density sum: W_s(r, h) = (exp(-(r/h)^2) - e^-4) / (pi h^2) for r < 2h, else 0.

    The paper's Gaussian (eq. 3) lowered by its value at the cut, so that the density,
    and with it the Tait energy, is continuous when a neighbour crosses r = 2h. Its
    gradient is the paper's, grad_a W_ab = -(2/h^2) exp(-R^2)/(pi h^2) r_ab, and the
    pressure force of eq. 4 is then exactly minus the gradient of the energy: with the bare
    cut (a 1.8 % jump of W) every crossing adds or removes energy and heats the swarm.
    r: distance [m] (float or float64 array), h [m]. Returns W_s [1/m^2] (integral 1 - 5 e^-4).
    """
    q2 = (r / h) ** 2
    return np.where(q2 < SUPPORT_RADIUS * SUPPORT_RADIUS, np.exp(-q2) - CUT, 0.0) / (np.pi * h * h)


@njit(cache=True)
def gaussian_table(n_intervals):
    """Cubic Hermite table of exp(-s) on s = (r/h)^2 in [0, K^2): float64 (n_intervals + 1, 4).

    Row k holds c0..c3 with exp(-(k + t) d) = c0 + t (c1 + t (c2 + t c3)), d = K^2 / n,
    0 <= t < 1, matching value and slope at both ends: error below d^4 / 384 (1e-11 for
    n = 512), cheaper than a libm exp in the pair loop. The extra row keeps an index at
    s = K^2 - 0 in range.
    """
    d = SUPPORT_RADIUS * SUPPORT_RADIUS / n_intervals
    table = np.empty((n_intervals + 1, 4))
    for k in range(n_intervals + 1):
        f0 = np.exp(-k * d)
        f1 = np.exp(-(k + 1) * d)
        d0 = -f0 * d
        d1 = -f1 * d
        table[k, 0] = f0
        table[k, 1] = d0
        table[k, 2] = 3.0 * (f1 - f0) - 2.0 * d0 - d1
        table[k, 3] = 2.0 * (f0 - f1) + d0 + d1
    return table


@njit(cache=True)
def gaussian_from_table(table, s):
    """exp(-s) for 0 <= s < K^2 from gaussian_table's coefficients (see there)."""
    u = s * ((table.shape[0] - 1) / (SUPPORT_RADIUS * SUPPORT_RADIUS))
    k = int(u)
    t = u - k
    return table[k, 0] + t * (table[k, 1] + t * (table[k, 2] + t * table[k, 3]))


@njit(cache=True)
def lattice_density(dx, h, mass):
    """Summation density of an infinite square lattice at rest: rho = sum_ij m W_s(|(i, j)| dx, h).

    dx: lattice spacing [m], h: smoothing length [m], mass: particle mass [kg/m].
    Returns rho [kg/m^3]. Used as the rest density rho0, so a lattice at rest has p = 0
    whatever the truncation takes away (the K = 2 trap: the lattice sums to about 0.91 m/dx^2
    with W_s, and 0.985 m/dx^2 with the bare truncated Gaussian).
    """
    n = int(SUPPORT_RADIUS * h / dx) + 1
    offsets = np.arange(-n, n + 1) * dx
    total = 0.0
    for i in range(offsets.shape[0]):
        total += np.sum(density_kernel_w(np.sqrt(offsets[i] ** 2 + offsets ** 2), h))
    return mass * total


@njit(cache=True)
def interpolation_cell(x, length, cells):
    """Linear interpolation between the centres of ``cells`` equal regions of [0, length].

    x: coordinate [m]. Returns (k0, k1, f): the value at x is (1 - f) value[k0] + f value[k1],
    with k1 = k0 + 1 (or k0 when there is one region) and f in [0, 1]; within half a region
    of either end the end region's value holds (f clamped).
    """
    if cells == 1:
        return 0, 0, 0.0
    u = min(max(x * cells / length - 0.5, 0.0), cells - 1.0)
    k0 = min(max(int(u), 0), cells - 2)
    return k0, k0 + 1, u - k0


@njit(cache=True)
def sample_body_accel(field, x, y, width, height):
    """Body acceleration at (x, y) from a grid of regions, by bilinear interpolation.

    field: float64 (Gy, Gx, 2) [m/s^2], region (j, i) covers
    [i W/Gx, (i+1) W/Gx] x [j H/Gy, (j+1) H/Gy] (row 0 at the bottom). The value is
    attached to the region's centre; between centres it is interpolated bilinearly and
    within half a region of a wall it is held constant. Returns (ax, ay) [m/s^2].
    """
    gy = field.shape[0]
    gx = field.shape[1]
    i0, i1, fu = interpolation_cell(x, width, gx)
    j0, j1, fv = interpolation_cell(y, height, gy)
    w00 = (1.0 - fu) * (1.0 - fv)
    w10 = fu * (1.0 - fv)
    w01 = (1.0 - fu) * fv
    w11 = fu * fv
    ax = w00 * field[j0, i0, 0] + w10 * field[j0, i1, 0] + w01 * field[j1, i0, 0] + w11 * field[j1, i1, 0]
    ay = w00 * field[j0, i0, 1] + w10 * field[j0, i1, 1] + w01 * field[j1, i0, 1] + w11 * field[j1, i1, 1]
    return ax, ay


@njit(cache=True)
def reflect_into_box(x, v, length):
    """Specular reflection of one coordinate into [0, length]: x -> -x or 2L - x, v -> -v.

    x: coordinate [m], v: its velocity component [m/s]. Returns (x, v). The final clamp
    only matters for a step longer than the box, so the result is always inside.
    """
    if x < 0.0:
        x = -x
        v = abs(v)
    elif x > length:
        x = 2.0 * length - x
        v = -abs(v)
    return min(max(x, 0.0), length), v


@njit(cache=True)
def wall_accel(x, length, gap, c0):
    """Repulsive wall spring along one axis: a = (c0/gap)^2 (gap - d) for a wall distance d < gap.

    x: coordinate [m] in [0, length]; gap: rest distance of the first particle row from a
    wall, dx/2 [m]; c0: sound speed [m/s]. Returns the acceleration [m/s^2] away from the
    nearer wall (0 at rest distance and beyond). The Gaussian's repulsion from a particle's
    own image, at 2d, peaks at d = h/(2 sqrt 2) = 0.46 dx (h = 1.3 dx) and fades closer in,
    so without it a loaded first row collapses onto the wall; the spring is as stiff as the
    fluid (frequency c0/gap, about the lattice's acoustic one) and conservative.
    """
    k = (c0 / gap) ** 2
    if x < gap:
        return k * (gap - x)
    if length - x < gap:
        return -k * (gap - (length - x))
    return 0.0


@njit(cache=True)
def tait_pressure(rho, rho0, b_const, gamma, clip_negative):
    """Tait equation of state (eq. 5): p = B ((rho/rho0)^gamma - 1) [Pa], clipped at 0 if asked.

    rho, rho0: densities [kg/m^3]; b_const: B = rho0 c0^2 / gamma; gamma: exponent.
    Summation density underestimates rho where the support reaches into empty space (a
    free surface), and the clip keeps that deficit from acting as tension.
    """
    ratio = rho / rho0
    if gamma == 7.0:
        r2 = ratio * ratio
        powered = r2 * r2 * r2 * ratio
    else:
        powered = ratio ** gamma
    p = b_const * (powered - 1.0)
    if clip_negative and p < 0.0:
        p = 0.0
    return p


@njit(cache=True)
def grid_shape(width, height, h):
    """Cell grid (ncx, ncy) over the box, cells at least 2h / CELLS_PER_SUPPORT wide."""
    cell = SUPPORT_RADIUS * h / CELLS_PER_SUPPORT
    return max(1, int(width / cell)), max(1, int(height / cell))


@njit(cache=True)
def sort_into_cells(pos, width, height, h, cstart, cursor, cell_of, order, xs, ys, flags):
    """Stable counting sort of particles into the cell grid of grid_shape(width, height, h).

    pos: float64 (N, 2) [m] inside the box. Fills cstart (ncell + 1,) int64 (particles of
    cell c are sorted slots cstart[c]:cstart[c+1], cells row-major from the bottom left),
    order (N,) int64 (sorted slot -> particle), xs, ys (N,) sorted positions [m] and flags
    (N,) int64: bits 1/2/4/8 set when within 2h of the left/right/bottom/top wall.
    cursor, cell_of: scratch (ncell,), (N,) int64. Cost O(N + ncell).
    """
    n = pos.shape[0]
    support = SUPPORT_RADIUS * h
    ncx, ncy = grid_shape(width, height, h)
    inv_cw = ncx / width
    inv_ch = ncy / height
    cstart[:] = 0
    for i in range(n):
        # clamped both ways so that even a non-finite position cannot index out of bounds
        c = (min(max(int(pos[i, 1] * inv_ch), 0), ncy - 1) * ncx
             + min(max(int(pos[i, 0] * inv_cw), 0), ncx - 1))
        cell_of[i] = c
        cstart[c + 1] += 1
    for c in range(ncx * ncy):
        cstart[c + 1] += cstart[c]
        cursor[c] = cstart[c]
    for i in range(n):
        c = cell_of[i]
        k = cursor[c]
        cursor[c] = k + 1
        order[k] = i
    for k in range(n):
        i = order[k]
        x = pos[i, 0]
        y = pos[i, 1]
        xs[k] = x
        ys[k] = y
        fl = 0
        if x < support:
            fl |= 1
        if width - x < support:
            fl |= 2
        if y < support:
            fl |= 4
        if height - y < support:
            fl |= 8
        flags[k] = fl


@njit(cache=True)
def _row_range(cstart, cx, cy, dy, ncx, ncy):
    # slots of the forward stencil's row dy: cells cx .. cx+S (dy = 0) or cx-S .. cx+S
    # (dy = 1..S) of row cy + dy, contiguous because cells are numbered row by row
    # (S = CELLS_PER_SUPPORT). The pair (i, j) is thus visited once.
    y = cy + dy
    if y >= ncy:
        return 0, 0
    lo = cx if dy == 0 else max(cx - CELLS_PER_SUPPORT, 0)
    hi = min(cx + CELLS_PER_SUPPORT, ncx - 1)
    return cstart[y * ncx + lo], cstart[y * ncx + hi + 1]


@njit(cache=True)
def candidate_pair_bound(cstart, ncx, ncy):
    """Upper bound on the pairs real_pairs can find: sum over cells of n_c x (stencil slots)."""
    total = 0
    for cy in range(ncy):
        for cx in range(ncx):
            c = cy * ncx + cx
            if cstart[c + 1] == cstart[c]:
                continue  # a swarm fills a small part of the box: most cells are empty
            cand = 0
            for dy in range(CELLS_PER_SUPPORT + 1):
                lo, hi = _row_range(cstart, cx, cy, dy, ncx, ncy)
                cand += hi - lo
            total += (cstart[c + 1] - cstart[c]) * cand
    return total


@njit(cache=True)
def real_pairs(xs, ys, flags, cstart, ncx, ncy, h, mass, table, rho, pair_ij, pair_f, near_wall):
    """Summation density over real particles, rho_a = sum_b m W_s,ab (b = a included), and the pair list.

    xs, ys, flags (N,) sorted by cell, cstart (ncx*ncy + 1,) from sort_into_cells (grid
    grid_shape). Writes rho (N,) [kg/m^3]; records each pair within 2h once:
    pair_ij[2q], pair_ij[2q+1] = (i, j) with i < j (int32), pair_f[q] = (rx, ry,
    exp(-R^2) from table, see gaussian_table), r = x_i - x_j; and in near_wall the
    indices q of the pairs whose particles are both near the same wall. The buffers must hold candidate_pair_bound pairs.
    Returns (pair count, near-wall pair count).
    """
    n = xs.shape[0]
    support2 = (SUPPORT_RADIUS * h) ** 2
    inv_h2 = 1.0 / (h * h)
    w_scale = mass / (np.pi * h * h)
    for k in range(n):
        rho[k] = 1.0 - CUT
    row_lo = np.empty(CELLS_PER_SUPPORT + 1, dtype=np.int64)
    row_hi = np.empty(CELLS_PER_SUPPORT + 1, dtype=np.int64)
    npair = 0
    nnear = 0
    for cy in range(ncy):
        for cx in range(ncx):
            c = cy * ncx + cx
            if cstart[c + 1] == cstart[c]:
                continue
            for dy in range(CELLS_PER_SUPPORT + 1):
                row_lo[dy], row_hi[dy] = _row_range(cstart, cx, cy, dy, ncx, ncy)
            for i in range(cstart[c], cstart[c + 1]):
                xi = xs[i]
                yi = ys[i]
                fi = flags[i]
                rho_i = 0.0
                for dy in range(CELLS_PER_SUPPORT + 1):
                    lo = i + 1 if dy == 0 else row_lo[dy]
                    for j in range(lo, row_hi[dy]):
                        rx = xi - xs[j]
                        ry = yi - ys[j]
                        r2 = rx * rx + ry * ry
                        if r2 < support2:
                            w = gaussian_from_table(table, r2 * inv_h2)
                            rho_i += w - CUT
                            rho[j] += w - CUT
                            pair_ij[2 * npair] = i
                            pair_ij[2 * npair + 1] = j
                            pair_f[npair, 0] = rx
                            pair_f[npair, 1] = ry
                            pair_f[npair, 2] = w
                            if fi & flags[j]:
                                near_wall[nnear] = npair
                                nnear += 1
                            npair += 1
                rho[i] += rho_i
    for k in range(n):
        rho[k] *= w_scale
    return npair, nnear


@njit(cache=True)
def _image_velocity_signs(mx, my, no_slip):
    # image velocity = (sx vx, sy vy); mirrored twice (corner) the no-slip signs cancel
    if no_slip:
        s = -1.0 if (mx != 0) != (my != 0) else 1.0
        return s, s
    return (-1.0 if mx != 0 else 1.0), (-1.0 if my != 0 else 1.0)


@njit(cache=True)
def image_pairs(xs, ys, flags, width, height, h, mass, no_slip, table, pair_ij, near_wall, nnear, rho,
                ghost_ts, ghost_f):
    """Wall images' share of the density, rho_a += sum_b' m W_s(|x_a - x_b'|), and their entries.

    b' is b mirrored across a wall (mx, my = 0 none, 1 left/bottom, 2 right/top; both near
    a corner). An image of b is never nearer to a than b itself, so only b = a and the
    recorded real pairs with both particles near the same wall are tried. xs, ys, flags
    (N,) from sort_into_cells; pair_ij, near_wall, nnear from real_pairs; rho (N,) updated
    [kg/m^3]. Each image interaction is a directed entry: ghost_ts[2q] = target,
    ghost_ts[2q+1] = source, ghost_f[q] = (rx, ry, exp(-R^2), sx, sy), r = target - image,
    image velocity (sx vx, sy vy) of the source's. The buffers must hold 3 N + 6 nnear
    entries. Returns the entry count.
    """
    n = xs.shape[0]
    support2 = (SUPPORT_RADIUS * h) ** 2
    inv_h2 = 1.0 / (h * h)
    w_scale = mass / (np.pi * h * h)
    nghost = 0
    for q in range(-n, nnear):
        if q < 0:
            i = q + n
            j = i
        else:
            i = pair_ij[2 * near_wall[q]]
            j = pair_ij[2 * near_wall[q] + 1]
        fb = flags[i] & flags[j]
        if fb == 0:
            continue
        xi = xs[i]
        yi = ys[i]
        xj = xs[j]
        yj = ys[j]
        for mx in range(3):
            if (mx == 1 and (fb & 1) == 0) or (mx == 2 and (fb & 2) == 0):
                continue
            gxr = xi - xj if mx == 0 else (xi + xj if mx == 1 else xi + xj - 2.0 * width)
            for my in range(3):
                if (mx == 0 and my == 0) or (my == 1 and (fb & 4) == 0) or (my == 2 and (fb & 8) == 0):
                    continue
                gyr = yi - yj if my == 0 else (yi + yj if my == 1 else yi + yj - 2.0 * height)
                r2 = gxr * gxr + gyr * gyr
                if r2 >= support2:
                    continue
                w = gaussian_from_table(table, r2 * inv_h2)
                sx, sy = _image_velocity_signs(mx, my, no_slip)
                rho[i] += w_scale * (w - CUT)
                ghost_ts[2 * nghost] = i
                ghost_ts[2 * nghost + 1] = j
                ghost_f[nghost, 0] = gxr
                ghost_f[nghost, 1] = gyr
                ghost_f[nghost, 2] = w
                ghost_f[nghost, 3] = sx
                ghost_f[nghost, 4] = sy
                nghost += 1
                if i != j:
                    # j seen from i's image: the mirrored component is shared, the
                    # other one changes sign
                    rho[j] += w_scale * (w - CUT)
                    ghost_ts[2 * nghost] = j
                    ghost_ts[2 * nghost + 1] = i
                    ghost_f[nghost, 0] = gxr if mx != 0 else -gxr
                    ghost_f[nghost, 1] = gyr if my != 0 else -gyr
                    ghost_f[nghost, 2] = w
                    ghost_f[nghost, 3] = sx
                    ghost_f[nghost, 4] = sy
                    nghost += 1
    return nghost


@njit(cache=True)
def density_pass(xs, ys, flags, cstart, width, height, h, mass, no_slip, table, rho,
                 pair_ij, pair_f, near_wall, ghost_ts, ghost_f):
    """Summation density with walls (real_pairs then image_pairs), growing the buffers as needed.

    Arguments as real_pairs and image_pairs (cells from sort_into_cells).
    Returns (npair, pair_ij, pair_f, near_wall, nghost, ghost_ts, ghost_f), the buffers
    possibly new.
    """
    ncx, ncy = grid_shape(width, height, h)
    need = candidate_pair_bound(cstart, ncx, ncy)
    if need > pair_f.shape[0]:
        pair_f = np.empty((need + need // 4, 3))
        pair_ij = np.empty(2 * pair_f.shape[0], dtype=np.int32)
        near_wall = np.empty(pair_f.shape[0], dtype=np.int32)
    npair, nnear = real_pairs(xs, ys, flags, cstart, ncx, ncy, h, mass, table, rho, pair_ij, pair_f, near_wall)
    need = 3 * xs.shape[0] + 6 * nnear
    if need > ghost_f.shape[0]:
        ghost_f = np.empty((need + need // 4, 5))
        ghost_ts = np.empty(2 * ghost_f.shape[0], dtype=np.int32)
    nghost = image_pairs(xs, ys, flags, width, height, h, mass, no_slip, table, pair_ij, near_wall, nnear,
                         rho, ghost_ts, ghost_f)
    return npair, pair_ij, pair_f, near_wall, nghost, ghost_ts, ghost_f


@njit(cache=True)
def force_pass(vxs, vys, rho, pterm, h, mass, alpha, beta, c0, npair, pair_ij, pair_f,
               nghost, ghost_ts, ghost_f, axs, ays):
    """Pressure and viscous acceleration of eq. 4 over the pairs recorded by density_pass.

    dv_a/dt = sum_b m (p_a/rho_a^2 + p_b/rho_b^2 + Pi_ab) (2/h^2) W_ab r_ab (that is,
    -sum_b m (...) grad_a W_ab). vxs, vys, rho (N,) sorted velocities [m/s] and densities;
    pterm (N,) = p/rho^2 per particle (hoisted out of the pair loop). Writes axs, ays (N,)
    [m/s^2]; real pairs act antisymmetrically, image entries on their target only.
    """
    n = vxs.shape[0]
    eps = 0.01 * h * h
    f_scale = 2.0 / (h * h) * mass / (np.pi * h * h)
    for k in range(n):
        axs[k] = 0.0
        ays[k] = 0.0
    for q in range(npair):
        i = pair_ij[2 * q]
        j = pair_ij[2 * q + 1]
        rx = pair_f[q, 0]
        ry = pair_f[q, 1]
        # min() instead of a branch: Pi vanishes for receding pairs (mu = 0), and the sign
        # of v.r is unpredictable, so a branch would mispredict half the time
        mu = h * min((vxs[i] - vxs[j]) * rx + (vys[i] - vys[j]) * ry, 0.0) / (rx * rx + ry * ry + eps)
        s = pterm[i] + pterm[j] + (-alpha * c0 * mu + beta * mu * mu) * 2.0 / (rho[i] + rho[j])
        s *= f_scale * pair_f[q, 2]
        axs[i] += s * rx
        ays[i] += s * ry
        axs[j] -= s * rx
        ays[j] -= s * ry
    for q in range(nghost):
        a = ghost_ts[2 * q]
        b = ghost_ts[2 * q + 1]
        rx = ghost_f[q, 0]
        ry = ghost_f[q, 1]
        vr = (vxs[a] - ghost_f[q, 3] * vxs[b]) * rx + (vys[a] - ghost_f[q, 4] * vys[b]) * ry
        mu = h * min(vr, 0.0) / (rx * rx + ry * ry + eps)
        s = pterm[a] + pterm[b] + (-alpha * c0 * mu + beta * mu * mu) * 2.0 / (rho[a] + rho[b])
        s *= f_scale * ghost_f[q, 2]
        axs[a] += s * rx
        ays[a] += s * ry


@njit(cache=True)
def swarm_density(pos, width, height, h, mass, no_slip):
    """Summation density of each particle of one swarm, walls' images included.

    pos: float64 (N, 2) [m] inside [0, width] x [0, height]. Returns float64 (N,) [kg/m^3]
    in the particles' own order.
    """
    n = pos.shape[0]
    ncx, ncy = grid_shape(width, height, h)
    ncell = ncx * ncy
    cstart = np.empty(ncell + 1, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    xs = np.empty(n)
    ys = np.empty(n)
    flags = np.empty(n, dtype=np.int64)
    sort_into_cells(pos, width, height, h, cstart, np.empty(ncell, dtype=np.int64),
                    np.empty(n, dtype=np.int64), order, xs, ys, flags)
    rho_sorted = np.empty(n)
    density_pass(xs, ys, flags, cstart, width, height, h, mass, no_slip, gaussian_table(TABLE_INTERVALS), rho_sorted,
                 np.empty(0, dtype=np.int32), np.empty((0, 3)), np.empty(0, dtype=np.int32),
                 np.empty(0, dtype=np.int32), np.empty((0, 5)))
    rho = np.empty(n)
    for k in range(n):
        rho[order[k]] = rho_sorted[k]
    return rho


@njit(cache=True)
def step_swarm(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
               c0, drag, dt, n_substeps, clip_negative, no_slip, gap, table):
    """Advance one swarm by n_substeps drift-kick-drift steps of dt (eqs. 3-5, see module doc).

    pos, vel: float64 (N, 2) positions [m] in [0, width] x [0, height] and velocities
    [m/s], updated in place. field: float64 (Gy, Gx, 2) body acceleration per region
    [m/s^2] (see sample_body_accel), sampled at the mid-step position of every substep.
    width, height [m]; h [m]; mass [kg/m]; rho0 [kg/m^3]; b_const = B [Pa]; gamma;
    alpha, beta (viscosity); c0 [m/s]; drag [1/s]; dt [s]; clip_negative: clip negative
    pressure to 0; no_slip: no-slip (else free-slip) wall images; gap: rest distance of
    the first row from a wall, dx/2 [m] (wall_accel); table: gaussian_table(TABLE_INTERVALS).
    Returns the number of real pairs evaluated (summed over substeps).
    """
    n = pos.shape[0]
    ncx, ncy = grid_shape(width, height, h)
    ncell = ncx * ncy
    cstart = np.empty(ncell + 1, dtype=np.int64)
    cursor = np.empty(ncell, dtype=np.int64)
    cell_of = np.empty(n, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    xs = np.empty(n)
    ys = np.empty(n)
    vxs = np.empty(n)
    vys = np.empty(n)
    flags = np.empty(n, dtype=np.int64)
    rho = np.empty(n)
    pterm = np.empty(n)
    axs = np.empty(n)
    ays = np.empty(n)
    # sized for a dense swarm's candidate bound (about 30 per particle): no regrowth per call
    pair_f = np.empty((32 * n + 64, 3))
    pair_ij = np.empty(2 * pair_f.shape[0], dtype=np.int32)
    near_wall = np.empty(pair_f.shape[0], dtype=np.int32)
    ghost_f = np.empty((4 * n + 16, 5))
    ghost_ts = np.empty(2 * ghost_f.shape[0], dtype=np.int32)
    half = 0.5 * dt
    total_pairs = 0
    for _ in range(n_substeps):
        for i in range(n):
            x, vx = reflect_into_box(pos[i, 0] + half * vel[i, 0], vel[i, 0], width)
            y, vy = reflect_into_box(pos[i, 1] + half * vel[i, 1], vel[i, 1], height)
            pos[i, 0] = x
            pos[i, 1] = y
            vel[i, 0] = vx
            vel[i, 1] = vy
        sort_into_cells(pos, width, height, h, cstart, cursor, cell_of, order, xs, ys, flags)
        for k in range(n):
            vxs[k] = vel[order[k], 0]
            vys[k] = vel[order[k], 1]
        npair, pair_ij, pair_f, near_wall, nghost, ghost_ts, ghost_f = density_pass(
            xs, ys, flags, cstart, width, height, h, mass, no_slip, table, rho,
            pair_ij, pair_f, near_wall, ghost_ts, ghost_f)
        total_pairs += npair
        for k in range(n):
            pterm[k] = tait_pressure(rho[k], rho0, b_const, gamma, clip_negative) / (rho[k] * rho[k])
        force_pass(vxs, vys, rho, pterm, h, mass, alpha, beta, c0, npair, pair_ij, pair_f,
                   nghost, ghost_ts, ghost_f, axs, ays)
        for k in range(n):
            i = order[k]
            fx, fy = sample_body_accel(field, xs[k], ys[k], width, height)
            fx += wall_accel(xs[k], width, gap, c0)
            fy += wall_accel(ys[k], height, gap, c0)
            vx = vxs[k] + dt * (axs[k] + fx - drag * vxs[k])
            vy = vys[k] + dt * (ays[k] + fy - drag * vys[k])
            x, vx = reflect_into_box(xs[k] + half * vx, vx, width)
            y, vy = reflect_into_box(ys[k] + half * vy, vy, height)
            pos[i, 0] = x
            pos[i, 1] = y
            vel[i, 0] = vx
            vel[i, 1] = vy
    return total_pairs


@njit(cache=True, parallel=True)
def step_swarms_parallel(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha,
                         beta, c0, drag, dt, n_substeps, clip_negative, no_slip, gap, table):
    """Advance B independent swarms, one thread per swarm (prange), each as step_swarm.

    pos, vel: float64 (B, N, 2) [m], [m/s], in place; field: float64 (B, Gy, Gx, 2)
    [m/s^2]; other arguments as step_swarm. Swarm b gets exactly the arithmetic of
    step_swarm(pos[b], vel[b], field[b], ...). Returns the total real pairs evaluated.
    """
    nb = pos.shape[0]
    pairs = np.zeros(nb, dtype=np.int64)
    for b in prange(nb):
        pairs[b] = step_swarm(pos[b], vel[b], field[b], width, height, h, mass, rho0, b_const,
                              gamma, alpha, beta, c0, drag, dt, n_substeps, clip_negative, no_slip, gap, table)
    return pairs.sum()
