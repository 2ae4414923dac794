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

Neighbour search: a Verlet list (build_neighbour_list) of the pairs within 2h + SKIN h,
found through a cell grid of cells at least that wide (3 x 3 stencil over the occupied
cells only) and kept while every particle is within SKIN h / 2 of where it stood at the
build, or else of where the swarm's common motion has carried it and no particle has come
near a wall it was not near then (list_holds), so it always holds every pair within 2h.
Particles keep their own order in structure-of-arrays form; each pair is visited once (i < j,
ascending j), the density pass records its separation and exp(-R^2) for the force pass, and
per-particle terms (p/rho^2) are computed once per particle. Candidates beyond 2h are
evaluated branch-free and add exactly 0. exp(-R^2) is a polynomial in plain arithmetic (gaussian,
relative error < 3e-13), evaluated for all candidates of the density pass in one flat loop
that LLVM vectorises, between a gather of the separations and a scatter of the sums; the
force pass has the same three loops (its per-pair terms, a division among them, in the flat
one).
Nothing is reordered across particles or swarms, and there is no fastmath (a vector lane
does the same IEEE operations as scalar code): a swarm gives the same bits alone or in any
batch, and, because the list's order depends on particle indices only, whenever the list
was built. (The pair order, and with it the last bits, differ from the cell-ordered list of
earlier versions: the dam break validation and the oracle's IoU are unchanged to 1e-5. The
polynomial replaced a cubic Hermite table of error 1e-11, which moved the last bits again:
see the note at gaussian.)

Integrator (per substep of length dt): drift-kick-drift leapfrog (symplectic, second order):
x += dt/2 v; v += dt a(x, v); x += dt/2 v. It needs one force evaluation per step and
carries no state between calls that the result depends on (a workspace may keep the
Verlet list, which does not change the bits: step_swarm_in), so 10 substeps in one call
and 5 + 5 in two calls give the same bits.

Units: SI, 2D per unit depth: mass kg/m, density kg/m^3, pressure Pa. Arrays float64.
"""

import numpy as np
from numba import njit, prange

SUPPORT_RADIUS = 2.0  # K of eq. 3: the kernel support is r < K h
CUT = np.exp(-SUPPORT_RADIUS ** 2)  # exp(-R^2) at the cut
# Verlet skin over h: the neighbour list holds the pairs within (2 + SKIN) h and is rebuilt
# once a particle has moved SKIN h / 2 since its build, both absolutely and relative to the
# swarm's common motion (list_holds)
SKIN = 0.3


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


# exp(-u) = sum_k (-u)^k / k!, k <= GAUSSIAN_DEGREE, on u = s / 2^GAUSSIAN_SQUARINGS in [0, 1/4]
GAUSSIAN_DEGREE = 10
GAUSSIAN_SQUARINGS = 4
# rows of the per-candidate scratch of density_pass and force_pass (pair_f): rx, ry,
# exp(-R^2) (0 beyond 2h), kept from the density pass for the force pass; then scratch of
# each pass (W_s = exp(-R^2) - e^-4; force_pass's gathered and per-pair terms)
PAIR_ROWS = 6


@njit(cache=True)
def gaussian(s):
    """exp(-s) for 0 <= s <= K^2 = 4 in plain arithmetic: relative error below 3e-13.

    exp(-s) = exp(-u)^16, u = s / 16 in [0, 1/4], with exp(-u) its Taylor polynomial of
    degree 10 (truncation u^11 / 11! < 6e-15) by Horner; the four squarings multiply the
    relative error by 16. No table and no libm call: a loop of these has no gather and no
    call, so LLVM vectorises it, and the same operations in the same order give the same
    bits in a vector lane as in scalar code (no fastmath, no contraction). It replaced a
    cubic Hermite table (error 1e-11, a gather per pair that kept the loop scalar); results
    differ from that version in the last bits, the validations are unchanged (dam break
    front error, the oracle's per-class IoU: see the commit that introduced it).
    """
    u = s * (1.0 / 2.0 ** GAUSSIAN_SQUARINGS)
    p = 1.0 / 3628800.0  # 1 / 10!
    p = 1.0 / 362880.0 - u * p
    p = 1.0 / 40320.0 - u * p
    p = 1.0 / 5040.0 - u * p
    p = 1.0 / 720.0 - u * p
    p = 1.0 / 120.0 - u * p
    p = 1.0 / 24.0 - u * p
    p = 1.0 / 6.0 - u * p
    p = 0.5 - u * p
    p = 1.0 - u * p
    p = 1.0 - u * p
    p *= p
    p *= p
    p *= p
    p *= p
    return p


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


@njit(cache=True, inline="always")
def cell_coordinate(x, length, cells):
    """x in region-centre units for linear interpolation between the centres of ``cells`` equal
    regions of [0, length]: u = clamp(x cells / length - 1/2, 0, cells - 1), so that region k's
    centre sits at u = k, and within half a region of either end the end region's value holds.
    x [m]; length [m]. split_cell gives the two regions and the weight."""
    return min(max(x * cells / length - 0.5, 0.0), cells - 1.0)


@njit(cache=True, inline="always")
def split_cell(u, cells):
    """(k0, k1, f) of a clamped cell coordinate u (cell_coordinate): the value at u is
    (1 - f) value[k0] + f value[k1] with f in [0, 1], k1 = k0 + 1 (k0 = k1 = 0, f = 0 for one
    region)."""
    k0 = max(min(int(u), cells - 2), 0)
    return k0, min(k0 + 1, cells - 1), u - k0


@njit(cache=True, inline="always")
def bilinear_at(field, u, v):
    """The field's bilinear value at clamped cell coordinates (u, v) (cell_coordinate of x
    and y): (ax, ay) [m/s^2]. field: float64 (Gy, Gx, 2)."""
    i0, i1, fu = split_cell(u, field.shape[1])
    j0, j1, fv = split_cell(v, field.shape[0])
    # unsigned: no wraparound test on the eight loads
    i0 = np.uint64(i0)
    i1 = np.uint64(i1)
    j0 = np.uint64(j0)
    j1 = np.uint64(j1)
    w00 = (1.0 - fu) * (1.0 - fv)
    w10 = fu * (1.0 - fv)
    w01 = (1.0 - fu) * fv
    w11 = fu * fv
    ax = w00 * field[j0, i0, 0] + w10 * field[j0, i1, 0] + w01 * field[j1, i0, 0] + w11 * field[j1, i1, 0]
    ay = w00 * field[j0, i0, 1] + w10 * field[j0, i1, 1] + w01 * field[j1, i0, 1] + w11 * field[j1, i1, 1]
    return ax, ay


@njit(cache=True)
def sample_body_accel(field, x, y, width, height):
    """Body acceleration at (x, y) from a grid of regions, by bilinear interpolation.

    field: float64 (Gy, Gx, 2) [m/s^2], region (j, i) covers
    [i W/Gx, (i+1) W/Gx] x [j H/Gy, (j+1) H/Gy] (row 0 at the bottom). The value is
    attached to the region's centre; between centres it is interpolated bilinearly and
    within half a region of a wall it is held constant. Returns (ax, ay) [m/s^2].
    """
    return bilinear_at(field, cell_coordinate(x, width, field.shape[1]), cell_coordinate(y, height, field.shape[0]))


@njit(cache=True)
def body_accels(field, xs, ys, width, height, axs, ays):
    """sample_body_accel at every particle, the same bits: xs, ys (N,) [m]; axs, ays (N,)
    written [m/s^2]. Two loops: the clamped cell coordinates (LLVM vectorises it), then the
    bilinear gather (9 ns a particle on the env's swarm, against 20 for sample_body_accel
    called particle by particle in the kick, whose conversions and divisions then waited on
    one another)."""
    for k in range(xs.shape[0]):
        axs[k] = cell_coordinate(xs[k], width, field.shape[1])
        ays[k] = cell_coordinate(ys[k], height, field.shape[0])
    for k in range(xs.shape[0]):
        axs[k], ays[k] = bilinear_at(field, axs[k], ays[k])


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
def grid_shape(width, height, reach):
    """Cell grid (ncx, ncy) over the box with cells at least reach wide (3 x 3 stencil)."""
    return max(1, int(width / reach)), max(1, int(height / reach))


@njit(cache=True)
def wall_flags(x, y, width, height, margin):
    """Bits 1/2/4/8 set when (x, y) is within margin of the left/right/bottom/top wall."""
    fl = 0
    if x < margin:
        fl |= 1
    if width - x < margin:
        fl |= 2
    if y < margin:
        fl |= 4
    if height - y < margin:
        fl |= 8
    return fl


@njit(cache=True)
def list_holds(xs, ys, built, width, height, support, skin):
    """Whether a Verlet list built from the positions built (2, N) [m] (build_neighbour_list at
    reach support + skin, wall margin support + skin / 2) still holds, at xs, ys (N,) [m],
    every pair within support and every wall candidate pair.

    Pairs: with d_i the displacement since the build, |r_ij| >= |r_ij(built)| - |d_i - d_j| and,
    for any vector c, |d_i - d_j| <= |d_i - c| + |d_j - c|; so a pair missing from the list
    (farther than support + skin at the build) is still beyond support while every
    |d_i - c| <= skin / 2. First c = 0, every particle within skin / 2 of where it stood (then
    no particle can have come near a new wall either); where that fails, c is the centre of
    the displacements' bounding box, so that a swarm that drifts as a whole keeps its list, and
    as walls fix no frame, a particle now within support of a wall must also have been within
    the wall margin of it at the build, where its wall candidates were listed. The list's order
    depends on the particle indices only, so the step's bits do not depend on when the list was
    built.
    """
    n = xs.shape[0]
    limit2 = (0.5 * skin) ** 2
    near = True
    for i in range(n):
        dxi = xs[i] - built[0, i]
        dyi = ys[i] - built[1, i]
        if not dxi * dxi + dyi * dyi <= limit2:  # also a non-finite position
            near = False
            break
    if near:
        return True
    lo_x = np.inf
    hi_x = -np.inf
    lo_y = np.inf
    hi_y = -np.inf
    for i in range(n):
        dxi = xs[i] - built[0, i]
        dyi = ys[i] - built[1, i]
        lo_x = min(lo_x, dxi)
        hi_x = max(hi_x, dxi)
        lo_y = min(lo_y, dyi)
        hi_y = max(hi_y, dyi)
    cx = 0.5 * (lo_x + hi_x)
    cy = 0.5 * (lo_y + hi_y)
    margin = support + 0.5 * skin
    for i in range(n):
        dxi = xs[i] - built[0, i] - cx
        dyi = ys[i] - built[1, i] - cy
        if not dxi * dxi + dyi * dyi <= limit2:
            return False
        now = wall_flags(xs[i], ys[i], width, height, support)
        if now != 0 and now & ~wall_flags(built[0, i], built[1, i], width, height, margin) != 0:
            return False
    return True


@njit(cache=True)
def build_neighbour_list(xs, ys, width, height, reach, wall_margin, nbr_start, nbr, wall_i, wall_j):
    """Verlet list: for every particle i, the particles j > i within reach, in ascending j.

    xs, ys: float64 (N,) positions [m] in the box; reach = 2h + skin [m]. Found through a
    cell grid of cells >= reach (grid_shape) filled by a counting sort, each particle
    scanning the 3 x 3 cells around its own. Writes nbr_start (N + 1,) int64 and nbr
    (capacity,) int32: the candidates of i are nbr[nbr_start[i]:nbr_start[i+1]]; and, in
    the same (i, j) order, the candidate pairs whose particles are both within wall_margin
    of the same wall into wall_i, wall_j (capacity,) int32. The order of the list depends
    only on the particle indices, so any list built from any earlier state that still
    contains every pair within 2h gives the same sums (see step_swarm).
    Returns (candidates, wall candidates); when candidates exceed nbr's capacity nothing
    past it is written and the caller must grow the buffers and build again.
    """
    n = xs.shape[0]
    cap = nbr.shape[0]
    reach2 = reach * reach
    ncx, ncy = grid_shape(width, height, reach)
    inv_cw = ncx / width
    inv_ch = ncy / height
    ncell = ncx * ncy
    cstart = np.zeros(ncell + 1, dtype=np.int64)
    cell_of = np.empty(n, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    flags = np.empty(n, dtype=np.int64)
    for i in range(n):
        # clamped both ways so that even a non-finite position cannot index out of bounds
        c = (min(max(int(ys[i] * inv_ch), 0), ncy - 1) * ncx
             + min(max(int(xs[i] * inv_cw), 0), ncx - 1))
        cell_of[i] = c
        cstart[c + 1] += 1
        flags[i] = wall_flags(xs[i], ys[i], width, height, wall_margin)
    for c in range(ncell):
        cstart[c + 1] += cstart[c]
    cursor = cstart[:ncell].copy()
    for i in range(n):
        c = cell_of[i]
        order[cursor[c]] = i
        cursor[c] += 1
    count = 0
    nwall = 0
    nbr_start[0] = 0
    for i in range(n):
        xi = xs[i]
        yi = ys[i]
        cx = cell_of[i] % ncx
        cy = cell_of[i] // ncx
        first = count
        for gy in range(max(cy - 1, 0), min(cy + 2, ncy)):
            lo = cstart[gy * ncx + max(cx - 1, 0)]
            hi = cstart[gy * ncx + min(cx + 1, ncx - 1) + 1]
            for k in range(lo, hi):
                j = order[k]
                if j <= i:
                    continue
                rx = xi - xs[j]
                ry = yi - ys[j]
                if rx * rx + ry * ry < reach2:
                    if count < cap:
                        # insertion into the sorted run of i's candidates
                        m = count
                        while m > first and nbr[m - 1] > j:
                            nbr[m] = nbr[m - 1]
                            m -= 1
                        nbr[m] = j
                    count += 1
        nbr_start[i + 1] = count
        if count <= cap and flags[i] != 0:
            for q in range(first, count):
                if flags[i] & flags[nbr[q]]:
                    wall_i[nwall] = i
                    wall_j[nwall] = nbr[q]
                    nwall += 1
    return count, nwall


@njit(cache=True)
def _image_velocity_signs(mx, my, no_slip):
    # image velocity = (sx vx, sy vy); mirrored twice (corner) the no-slip signs cancel
    if no_slip:
        s = -1.0 if (mx != 0) != (my != 0) else 1.0
        return s, s
    return (-1.0 if mx != 0 else 1.0), (-1.0 if my != 0 else 1.0)


@njit(cache=True)
def density_pass(xs, ys, h, nbr_start, nbr, rho, pair_f):
    """Real particles' share of the summation density, rho_a = sum_b m W_s,ab (b = a included).

    Over the Verlet list of build_neighbour_list (each pair once, i < j), every candidate
    tried, branch-free: a candidate beyond 2h adds exactly 0. Three loops, so that the
    arithmetic vectorises: a gather of r = x_i - x_j [m] per candidate into pair_f rows
    0-1; exp(-R^2) and W_s (gaussian; 0 beyond 2h) over the flat rows into rows 2-3, a
    loop with no gather and no shared store, which LLVM vectorises; and the scatter of W_s,
    i's own sum in ascending j and each rho[j] in ascending i. pair_f: float64 (PAIR_ROWS,
    capacity), rows 0-2 kept for force_pass. Writes rho (N,) in units of m / (pi h^2) (the
    caller scales). Returns the number of pairs within 2h.
    """
    n = xs.shape[0]
    count = nbr_start[n]
    support2 = (SUPPORT_RADIUS * h) ** 2
    inv_h2 = 1.0 / (h * h)
    top = SUPPORT_RADIUS * SUPPORT_RADIUS
    rxs = pair_f[0]
    rys = pair_f[1]
    ws = pair_f[2]
    dws = pair_f[3]
    for i in range(n):
        xi = xs[i]
        yi = ys[i]
        for q in range(nbr_start[i], nbr_start[i + 1]):
            # an unsigned index: numba then skips the negative-index wraparound of every
            # array access, which costs a fifth of the force pass
            j = np.uint64(nbr[q])
            rxs[q] = xi - xs[j]
            rys[q] = yi - ys[j]
    active = 0
    for q in range(count):
        rx = rxs[q]
        ry = rys[q]
        r2 = rx * rx + ry * ry
        inside = r2 < support2
        w = gaussian(min(r2 * inv_h2, top))
        ws[q] = w if inside else 0.0
        dws[q] = w - CUT if inside else 0.0
        active += inside
    for i in range(n):
        rho[i] = 1.0 - CUT
    for i in range(n):
        rho_i = 0.0
        for q in range(nbr_start[i], nbr_start[i + 1]):
            dw = dws[q]
            rho_i += dw
            rho[np.uint64(nbr[q])] += dw
        rho[i] += rho_i
    return active


@njit(cache=True)
def image_pass(xs, ys, flags, width, height, h, no_slip, wall_i, wall_j, nwall, rho,
               ghost_ts, ghost_f):
    """Wall images' share of the density, rho_a += sum_b' W_s(|x_a - x_b'|), and their entries.

    b' is b mirrored across a wall (mx, my = 0 none, 1 left/bottom, 2 right/top; both near
    a corner). An image of b is never nearer to a than b itself, so only b = a and the
    candidate pairs with both particles near the same wall (wall_i, wall_j, nwall from
    build_neighbour_list) are tried. flags (N,) from wall_flags at margin 2h; rho (N,)
    updated in units of m / (pi h^2). Each image interaction is a directed entry:
    ghost_ts[2q] = target, ghost_ts[2q+1] = source, ghost_f[q] = (rx, ry, exp(-R^2), sx,
    sy), r = target - image, image velocity (sx vx, sy vy) of the source's. The buffers
    must hold 3 N + 6 nwall entries. Returns the entry count.
    """
    n = xs.shape[0]
    support2 = (SUPPORT_RADIUS * h) ** 2
    inv_h2 = 1.0 / (h * h)
    nghost = 0
    for q in range(-n, nwall):
        if q < 0:
            i = q + n
            j = i
        else:
            i = wall_i[q]
            j = wall_j[q]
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
                w = gaussian(r2 * inv_h2)
                sx, sy = _image_velocity_signs(mx, my, no_slip)
                rho[i] += w - CUT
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
                    rho[j] += w - CUT
                    ghost_ts[2 * nghost] = j
                    ghost_ts[2 * nghost + 1] = i
                    ghost_f[nghost, 0] = gxr if mx != 0 else -gxr
                    ghost_f[nghost, 1] = gyr if my != 0 else -gyr
                    ghost_f[nghost, 2] = w
                    ghost_f[nghost, 3] = sx
                    ghost_f[nghost, 4] = sy
                    nghost += 1
    return nghost


@njit(cache=True, error_model="numpy")
def force_pass(vxs, vys, rho, pterm, h, mass, alpha, beta, c0, nbr_start, nbr, pair_f,
               nghost, ghost_ts, ghost_f, axs, ays):
    """Pressure and viscous acceleration of eq. 4 over the candidates of density_pass.

    dv_a/dt = sum_b m (p_a/rho_a^2 + p_b/rho_b^2 + Pi_ab) (2/h^2) W_ab r_ab (that is,
    -sum_b m (...) grad_a W_ab). vxs, vys, rho (N,) velocities [m/s] and densities;
    pterm (N,) = p/rho^2 per particle (hoisted out of the pair loop). Writes axs, ays (N,)
    [m/s^2]; real pairs act antisymmetrically, image entries on their target only. A
    candidate beyond 2h has W = 0 in pair_f and adds exactly 0. As in density_pass, three
    loops so that the arithmetic (a division among it) vectorises: a gather of each
    candidate's h min(v_ab.r_ab, 0), rho_a + rho_b and pterm_a + pterm_b into pair_f rows
    3-5 (row 3, W_s, is spent by then), the pair terms s r_ab over the flat rows into rows
    3-4, and their scatter in the order of the single loop this replaced (the same bits).
    numpy's error model: the divisors are r^2 + eps > 0 and rho > 0, so the
    ZeroDivisionError test Python semantics put before every division is dropped (the
    results are the same).
    """
    n = vxs.shape[0]
    count = nbr_start[n]
    eps = 0.01 * h * h
    f_scale = 2.0 / (h * h) * mass / (np.pi * h * h)
    visc = -alpha * c0
    rxs = pair_f[0]
    rys = pair_f[1]
    ws = pair_f[2]
    for i in range(n):
        vxi = vxs[i]
        vyi = vys[i]
        pti = pterm[i]
        rhoi = rho[i]
        for q in range(nbr_start[i], nbr_start[i + 1]):
            j = np.uint64(nbr[q])  # unsigned: no wraparound test (density_pass)
            # min() instead of a branch: Pi vanishes for receding pairs (mu = 0), and the
            # sign of v.r is unpredictable, so a branch would mispredict half the time
            pair_f[3, q] = rhoi + rho[j]
            pair_f[4, q] = pti + pterm[j]
            pair_f[5, q] = h * min((vxi - vxs[j]) * rxs[q] + (vyi - vys[j]) * rys[q], 0.0)
    for q in range(count):
        rx = rxs[q]
        ry = rys[q]
        sum_rho = pair_f[3, q]
        hvr = pair_f[5, q]
        # Pi_ab = mu (visc + beta mu) / rho_ab with mu = h vr / (r^2 + eps) and
        # 1 / rho_ab = 2 / (rho_a + rho_b), through one division instead of two
        inv = 1.0 / ((rx * rx + ry * ry + eps) * sum_rho)
        mu = hvr * sum_rho * inv
        s = pair_f[4, q] + 2.0 * hvr * (visc + beta * mu) * inv
        s *= f_scale * ws[q]
        pair_f[3, q] = s * rx
        pair_f[4, q] = s * ry
    for k in range(n):
        axs[k] = 0.0
        ays[k] = 0.0
    for i in range(n):
        axi = 0.0
        ayi = 0.0
        for q in range(nbr_start[i], nbr_start[i + 1]):
            j = np.uint64(nbr[q])
            sx = pair_f[3, q]
            sy = pair_f[4, q]
            axi += sx
            ayi += sy
            axs[j] -= sx
            ays[j] -= sy
        axs[i] += axi
        ays[i] += ayi
    for q in range(nghost):
        a = ghost_ts[2 * q]
        b = ghost_ts[2 * q + 1]
        rx = ghost_f[q, 0]
        ry = ghost_f[q, 1]
        vr = (vxs[a] - ghost_f[q, 3] * vxs[b]) * rx + (vys[a] - ghost_f[q, 4] * vys[b]) * ry
        mu = h * min(vr, 0.0) / (rx * rx + ry * ry + eps)
        s = pterm[a] + pterm[b] + (visc * mu + beta * mu * mu) * 2.0 / (rho[a] + rho[b])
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
    xs = pos[:, 0].copy()
    ys = pos[:, 1].copy()
    support = SUPPORT_RADIUS * h
    nbr_start = np.empty(n + 1, dtype=np.int64)
    cap = 32 * n + 64
    while True:
        nbr = np.empty(cap, dtype=np.int32)
        wall_i = np.empty(cap, dtype=np.int32)
        wall_j = np.empty(cap, dtype=np.int32)
        count, nwall = build_neighbour_list(xs, ys, width, height, support, support, nbr_start, nbr,
                                            wall_i, wall_j)
        if count <= cap:
            break
        cap = count
    rho = np.empty(n)
    density_pass(xs, ys, h, nbr_start, nbr, rho, np.empty((PAIR_ROWS, cap)))
    flags = np.empty(n, dtype=np.int64)
    for i in range(n):
        flags[i] = wall_flags(xs[i], ys[i], width, height, support)
    need = 3 * n + 6 * nwall
    image_pass(xs, ys, flags, width, height, h, no_slip, wall_i, wall_j, nwall, rho,
               np.empty(2 * need, dtype=np.int32), np.empty((need, 5)))
    return rho * (mass / (np.pi * h * h))


@njit(cache=True)
def workspace_capacity(n):
    """Candidate pairs and image entries a workspace of an N-particle swarm holds: sized for a
    dense swarm (about 14 candidates per particle at rest), so no call needs to grow it."""
    return 24 * n + 64, 4 * n + 16


@njit(cache=True)
def new_workspace(n):
    """Scratch of step_swarm_in for one N-particle swarm, holding no neighbour list yet.

    A tuple (meta, built, nbr_start, nbr, wall_i, wall_j, pair_f, ghost_ts, ghost_f): meta
    int64 (3,) = (list valid, candidates, wall candidates); built float64 (2, N), the
    positions the list was built from; then the buffers of build_neighbour_list,
    density_pass and image_pass (capacities from workspace_capacity).
    """
    cap, gcap = workspace_capacity(n)
    return (np.zeros(3, dtype=np.int64), np.empty((2, n)), np.empty(n + 1, dtype=np.int64),
            np.empty(cap, dtype=np.int32), np.empty(cap, dtype=np.int32), np.empty(cap, dtype=np.int32),
            np.empty((PAIR_ROWS, cap)), np.empty(2 * gcap, dtype=np.int32), np.empty((gcap, 5)))


@njit(cache=True)
def step_swarm(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
               c0, drag, dt, n_substeps, clip_negative, no_slip, gap):
    """Advance one swarm by n_substeps drift-kick-drift steps of dt (eqs. 3-5, see module doc).

    pos, vel: float64 (N, 2) positions [m] in [0, width] x [0, height] and velocities
    [m/s], updated in place. field: float64 (Gy, Gx, 2) body acceleration per region
    [m/s^2] (see sample_body_accel), sampled at the mid-step position of every substep.
    width, height [m]; h [m]; mass [kg/m]; rho0 [kg/m^3]; b_const = B [Pa]; gamma;
    alpha, beta (viscosity); c0 [m/s]; drag [1/s]; dt [s]; clip_negative: clip negative
    pressure to 0; no_slip: no-slip (else free-slip) wall images; gap: rest distance of
    the first row from a wall, dx/2 [m] (wall_accel).
    Returns the number of real pairs within 2h evaluated (summed over substeps).
    step_swarm_in with a fresh workspace: the same bits.
    """
    return step_swarm_in(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
                         c0, drag, dt, n_substeps, clip_negative, no_slip, gap, new_workspace(pos.shape[0]))


@njit(cache=True)
def _record_state(xs, ys, vxs, vys, pos, vel):
    # structure-of-arrays state (N,) into (N, 2) arrays
    for i in range(xs.shape[0]):
        pos[i, 0] = xs[i]
        pos[i, 1] = ys[i]
        vel[i, 0] = vxs[i]
        vel[i, 1] = vys[i]


@njit(cache=True)
def step_swarm_in(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
                  c0, drag, dt, n_substeps, clip_negative, no_slip, gap, workspace):
    """step_swarm with its scratch and Verlet list in workspace (new_workspace), kept across calls:
    step_swarm_recording without a record (see there)."""
    empty = np.empty((0, pos.shape[0], 2))
    return step_swarm_recording(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
                                c0, drag, dt, n_substeps, clip_negative, no_slip, gap, workspace, empty, empty)


@njit(cache=True)
def step_swarm_recording(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
                         c0, drag, dt, n_substeps, clip_negative, no_slip, gap, workspace, pos_hist, vel_hist):
    """step_swarm with its scratch and Verlet list in workspace (new_workspace), kept across calls,
    and the state at the start of every substep and the final one written into pos_hist,
    vel_hist (n_substeps + 1, N, 2) [m], [m/s] (for the adjoint), or nothing where they have
    no rows (step_swarm_in).

    The Verlet list (build_neighbour_list, reach 2h + SKIN h) is rebuilt whenever list_holds
    says it may miss a pair within 2h, so it always holds every pair within 2h; a list left
    in the workspace by an earlier call is reused on the same test, whatever happened to the
    particles in between. Because the list's order depends only on particle indices and
    candidates beyond 2h add exactly 0, the result does not depend on when, or whether, the
    list was rebuilt: 10 substeps in one call and 4 + 6 in two, with or without the workspace,
    give the same bits. A list that outgrows the workspace is built in scratch of this call
    and not kept; image entries that outgrow its buffers are scratch of the call and leave the
    list kept.
    """
    meta, built, nbr_start, nbr, wall_i, wall_j, pair_f, ghost_ts, ghost_f = workspace
    n = pos.shape[0]
    support = SUPPORT_RADIUS * h
    skin = SKIN * h
    reach = support + skin
    w_scale = mass / (np.pi * h * h)
    xs = pos[:, 0].copy()
    ys = pos[:, 1].copy()
    vxs = vel[:, 0].copy()
    vys = vel[:, 1].copy()
    flags = np.empty(n, dtype=np.int64)
    rho = np.empty(n)
    pterm = np.empty(n)
    axs = np.empty(n)
    ays = np.empty(n)
    fxs = np.empty(n)
    fys = np.empty(n)
    half = 0.5 * dt
    total_pairs = 0
    valid = meta[0] == 1
    nwall = meta[2]
    kept = True
    record = pos_hist.shape[0] > 0
    if record and (pos_hist.shape != (n_substeps + 1, pos.shape[0], 2) or vel_hist.shape != pos_hist.shape):
        raise ValueError("pos_hist and vel_hist must have shape (n_substeps + 1, N, 2)")
    for sub in range(n_substeps):
        if record:
            _record_state(xs, ys, vxs, vys, pos_hist[sub], vel_hist[sub])
        for i in range(n):
            xs[i], vxs[i] = reflect_into_box(xs[i] + half * vxs[i], vxs[i], width)
            ys[i], vys[i] = reflect_into_box(ys[i] + half * vys[i], vys[i], height)
        if not (valid and list_holds(xs, ys, built, width, height, support, skin)):
            while True:
                count, nwall = build_neighbour_list(xs, ys, width, height, reach, support + 0.5 * skin,
                                                    nbr_start, nbr, wall_i, wall_j)
                if count <= nbr.shape[0]:
                    break
                cap = count + count // 4
                nbr = np.empty(cap, dtype=np.int32)
                wall_i = np.empty(cap, dtype=np.int32)
                wall_j = np.empty(cap, dtype=np.int32)
                pair_f = np.empty((PAIR_ROWS, cap))
                kept = False
            built[0, :] = xs
            built[1, :] = ys
            valid = True
        total_pairs += density_pass(xs, ys, h, nbr_start, nbr, rho, pair_f)
        for i in range(n):
            flags[i] = wall_flags(xs[i], ys[i], width, height, support)
        need = 3 * n + 6 * nwall
        if need > ghost_f.shape[0]:
            # image entries beyond the workspace's buffers (a swarm along the walls: the
            # bound exceeds 4 N + 16) go to scratch of this call; they are no part of the
            # list, which stays the workspace's and is kept
            ghost_f = np.empty((need + need // 4, 5))
            ghost_ts = np.empty(2 * ghost_f.shape[0], dtype=np.int32)
        nghost = image_pass(xs, ys, flags, width, height, h, no_slip, wall_i, wall_j, nwall, rho,
                            ghost_ts, ghost_f)
        for k in range(n):
            rho[k] *= w_scale
            pterm[k] = tait_pressure(rho[k], rho0, b_const, gamma, clip_negative) / (rho[k] * rho[k])
        force_pass(vxs, vys, rho, pterm, h, mass, alpha, beta, c0, nbr_start, nbr, pair_f,
                   nghost, ghost_ts, ghost_f, axs, ays)
        body_accels(field, xs, ys, width, height, fxs, fys)
        for k in range(n):
            fx = fxs[k] + wall_accel(xs[k], width, gap, c0)
            fy = fys[k] + wall_accel(ys[k], height, gap, c0)
            vx = vxs[k] + dt * (axs[k] + fx - drag * vxs[k])
            vy = vys[k] + dt * (ays[k] + fy - drag * vys[k])
            xs[k], vxs[k] = reflect_into_box(xs[k] + half * vx, vx, width)
            ys[k], vys[k] = reflect_into_box(ys[k] + half * vy, vy, height)
    _record_state(xs, ys, vxs, vys, pos, vel)
    if record:
        _record_state(xs, ys, vxs, vys, pos_hist[n_substeps], vel_hist[n_substeps])
    meta[0] = 1 if (valid and kept) else 0
    meta[2] = nwall
    return total_pairs


@njit(cache=True)
def new_batch_workspace(batch, n):
    """new_workspace for each of B swarms, every array with a leading B axis (swarm_workspace)."""
    cap, gcap = workspace_capacity(n)
    return (np.zeros((batch, 3), dtype=np.int64), np.empty((batch, 2, n)),
            np.empty((batch, n + 1), dtype=np.int64), np.empty((batch, cap), dtype=np.int32),
            np.empty((batch, cap), dtype=np.int32), np.empty((batch, cap), dtype=np.int32),
            np.empty((batch, PAIR_ROWS, cap)), np.empty((batch, 2 * gcap), dtype=np.int32), np.empty((batch, gcap, 5)))


@njit(cache=True)
def swarm_workspace(workspaces, b):
    """Swarm b's workspace (new_workspace's tuple) out of a batch's, whose arrays have a leading B axis."""
    meta, built, nbr_start, nbr, wall_i, wall_j, pair_f, ghost_ts, ghost_f = workspaces
    return (meta[b], built[b], nbr_start[b], nbr[b], wall_i[b], wall_j[b], pair_f[b], ghost_ts[b], ghost_f[b])


@njit(cache=True, parallel=True)
def step_swarms_parallel(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha,
                         beta, c0, drag, dt, n_substeps, clip_negative, no_slip, gap):
    """Advance B independent swarms, one thread per swarm (prange), each as step_swarm.

    pos, vel: float64 (B, N, 2) [m], [m/s], in place; field: float64 (B, Gy, Gx, 2)
    [m/s^2]; other arguments as step_swarm. Swarm b gets exactly the arithmetic of
    step_swarm(pos[b], vel[b], field[b], ...). Returns the total real pairs evaluated.
    """
    nb = pos.shape[0]
    pairs = np.zeros(nb, dtype=np.int64)
    for b in prange(nb):
        pairs[b] = step_swarm(pos[b], vel[b], field[b], width, height, h, mass, rho0, b_const,
                              gamma, alpha, beta, c0, drag, dt, n_substeps, clip_negative, no_slip, gap)
    return pairs.sum()
