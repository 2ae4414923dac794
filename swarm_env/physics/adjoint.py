"""Reverse-mode (adjoint) kernels of sph.step_swarm: exact gradients of the engine's own step.

The forward is the engine's (step_swarms_recorded runs sph.step_swarm_recording, which keeps
the state at the start of each substep and the final one: the same bits as the env, see
sph.step_swarm_in); step_adjoint_swarms walks the substeps backwards, recomputes each one's
intermediates from its recorded start (density, pressure, the pair and image entries,
through the engine's own density_pass and image_pass; the final reflection's branch is read
off the recorded end state; the Verlet list starts from the one the forward's workspace held
after its last substep, saved_lists) and applies the transpose of its Jacobian. With the state
after a substep s' = S(s, F) and an adjoint g' = dL/ds', a substep (see sph's module doc) is

    drift:   x1 = R(x + dt/2 v), v1 = R'(v)        (reflection backstop; R, R' piecewise linear)
    kick:    v2 = v1 + dt (a(x1, v1) + f(x1; F) + spring(x1) - drag v1)
    drift:   x2 = R(x1 + dt/2 v2), v2' = R'(v2)

and its adjoint runs the other way: through the second reflection, the kick (d/dv1 = 1 -
dt drag, plus the viscous terms), the body force (bilinear in x1, linear in F), the spring
(slope -(c0/gap)^2 inside the gap), and the pair forces a(x1, v1). For each real pair or
image entry e of target a and source b (r = x_a - x_b, or its mirror image),

    a_a += s_e r,  s_e = f_s w (p_a/rho_a^2 + p_b/rho_b^2 + Pi_e),  w = exp(-|r|^2/h^2),
    Pi_e = (-alpha c0 mu + beta mu^2) 2 / (rho_a + rho_b),  mu = h min(v_ab.r, 0) / (|r|^2 + eps)

gives dL/ds_e = g_a . r (g_a - g_b for a real pair, which acts on both), and from it the
adjoints of r (through w, mu and the direct factor), of the velocities (through mu), of the
pressure terms and of the densities; the pressure terms add to the densities through the
Tait slope (0 where clipped), and the densities rho_a = m/(pi h^2) sum W_s(r_e) return it to
the positions through dW_s/dr = -2 w r / h^2. An image's r depends on its source's
coordinate with the sign + where mirrored (x_a + x_b, x_a + x_b - 2W), - otherwise.

The kernel is the gradient of the exact piecewise-smooth map: where a pair crosses 2h (the
force's cut), a particle meets a wall, the pressure clip switches or a particle crosses a
region centre, the map is not differentiable and the one-sided value is returned.
Arrays float64; one swarm's arithmetic never depends on the others (prange over swarms).
"""

import numpy as np
from numba import njit, prange

from swarm_env.physics import sph


@njit(cache=True)
def reflect_jacobian(x, v, length):
    """sph.reflect_into_box(x, v, length) with its slopes: (x', v', dx'/dx, dv'/dv).

    dx'/dx is -1 after a reflection, 1 without, 0 where the final clamp acts; dv'/dv is
    sign(v) below the box (v' = |v|), -sign(v) above (v' = -|v|), 1 inside.
    """
    dx = 1.0
    dv = 1.0
    if x < 0.0:
        x = -x
        dx = -1.0
        dv = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)
        v = abs(v)
    elif x > length:
        x = 2.0 * length - x
        dx = -1.0
        dv = -1.0 if v > 0.0 else (1.0 if v < 0.0 else 0.0)
        v = -abs(v)
    clamped = min(max(x, 0.0), length)
    if clamped != x:
        dx = 0.0
    return clamped, v, dx, dv


@njit(cache=True)
def wall_slope(x, length, gap, c0):
    """d wall_accel / dx [1/s^2]: -(c0/gap)^2 within gap of either wall, else 0."""
    if x < gap or length - x < gap:
        return -(c0 / gap) ** 2
    return 0.0


@njit(cache=True)
def _cell_with_slope(x, length, cells):
    # sph.split_cell(sph.cell_coordinate(x, length, cells), cells) (so the same f) and d f / d x:
    # cells / length between the end regions' centres, 0 where the coordinate is clamped
    u = sph.cell_coordinate(x, length, cells)
    k0, k1, f = sph.split_cell(u, cells)
    return k0, k1, f, (cells / length if 0.0 < u < cells - 1.0 else 0.0)


@njit(cache=True)
def body_cells(xs, ys, width, height, field, cells, fractions):
    """Each particle's bilinear cell of sph.sample_body_accel and its slopes, for body_accel_adjoint.

    xs, ys (N,) [m]; field (Gy, Gx, 2) (its shape only). Writes cells int64 (4, N): i0, i1, j0,
    j1 (sph.split_cell's, by its operations, so the same weights), and fractions (4, N):
    fu, fv and d fu / dx, d fv / dy. One loop with no stores into shared cells, apart from the
    scatter of body_accel_adjoint (its divisions and conversions then overlap from particle to
    particle: the kick's adjoint took 32 ns a particle, against 45 with both in one loop).
    """
    for k in range(xs.shape[0]):
        cells[0, k], cells[1, k], fractions[0, k], fractions[2, k] = _cell_with_slope(xs[k], width, field.shape[1])
        cells[2, k], cells[3, k], fractions[1, k], fractions[3, k] = _cell_with_slope(ys[k], height, field.shape[0])


@njit(cache=True)
def body_accel_adjoint(field, cells, fractions, k, gax, gay, gfield):
    """Adjoint of sph.sample_body_accel at particle k (its cell from body_cells) for the
    acceleration adjoint (gax, gay).

    Adds the field's adjoint into gfield (Gy, Gx, 2) (the bilinear weights times g) and
    returns (dL/dx, dL/dy) through the weights' dependence on the position.
    """
    # unsigned: no wraparound test
    i0 = np.uint64(cells[0, k])
    i1 = np.uint64(cells[1, k])
    j0 = np.uint64(cells[2, k])
    j1 = np.uint64(cells[3, k])
    fu = fractions[0, k]
    fv = fractions[1, k]
    w00 = (1.0 - fu) * (1.0 - fv)
    w10 = fu * (1.0 - fv)
    w01 = (1.0 - fu) * fv
    w11 = fu * fv
    gfield[j0, i0, 0] += w00 * gax
    gfield[j0, i0, 1] += w00 * gay
    gfield[j0, i1, 0] += w10 * gax
    gfield[j0, i1, 1] += w10 * gay
    gfield[j1, i0, 0] += w01 * gax
    gfield[j1, i0, 1] += w01 * gay
    gfield[j1, i1, 0] += w11 * gax
    gfield[j1, i1, 1] += w11 * gay
    p00 = gax * field[j0, i0, 0] + gay * field[j0, i0, 1]
    p10 = gax * field[j0, i1, 0] + gay * field[j0, i1, 1]
    p01 = gax * field[j1, i0, 0] + gay * field[j1, i0, 1]
    p11 = gax * field[j1, i1, 0] + gay * field[j1, i1, 1]
    d_fu = (1.0 - fv) * (p10 - p00) + fv * (p11 - p01)
    d_fv = (1.0 - fu) * (p01 - p00) + fu * (p11 - p10)
    return d_fu * fractions[2, k], d_fv * fractions[3, k]


@njit(cache=True)
def tait_slope(rho, rho0, b_const, gamma, clip_negative):
    """d tait_pressure / d rho [Pa m^3/kg]: B gamma (rho/rho0)^(gamma-1) / rho0, 0 where clipped.

    For gamma = 7 the powers by multiplication, as sph.tait_pressure takes them (two pow calls
    per particle cost more than the rest of its per-particle terms), so the clip is decided on
    the very (rho/rho0)^7 the pressure was clipped on."""
    ratio = rho / rho0
    if gamma == 7.0:
        r2 = ratio * ratio
        below = r2 * r2 * r2
        powered = below * ratio
    else:
        below = ratio ** (gamma - 1.0)
        powered = ratio ** gamma
    if clip_negative and powered < 1.0:
        return 0.0
    return b_const * gamma * below / rho0


@njit(cache=True)
def pressure_terms(rho, w_scale, rho0, b_const, gamma, clip_negative, pterm, dpterm):
    """rho (N,) scaled by w_scale in place (the density pass's units to kg/m^3); pterm = p/rho^2
    (sph.tait_pressure's p, its bits) and dpterm = d pterm / d rho written.

    The test of gamma = 7 stands outside the loop: inside it, LLVM turns the branch of
    tait_pressure / tait_slope into selects to vectorise the loop and so calls pow for every
    particle (measured: about 40 % of the adjoint's per-particle terms)."""
    n = rho.shape[0]
    if gamma == 7.0:
        for k in range(n):
            rho[k] *= w_scale
            ratio = rho[k] / rho0
            r2 = ratio * ratio
            below = r2 * r2 * r2
            powered = below * ratio
            p = b_const * (powered - 1.0)
            slope = b_const * gamma * below / rho0
            if clip_negative and p < 0.0:
                p = 0.0
                slope = 0.0
            pterm[k] = p / (rho[k] * rho[k])
            dpterm[k] = slope / (rho[k] * rho[k]) - 2.0 * p / (rho[k] * rho[k] * rho[k])
    else:
        for k in range(n):
            rho[k] *= w_scale
            p = sph.tait_pressure(rho[k], rho0, b_const, gamma, clip_negative)
            pterm[k] = p / (rho[k] * rho[k])
            dpterm[k] = (tait_slope(rho[k], rho0, b_const, gamma, clip_negative) / (rho[k] * rho[k])
                         - 2.0 * p / (rho[k] * rho[k] * rho[k]))


@njit(cache=True, error_model="numpy")
def _entry_adjoint(rx, ry, w, dvx, dvy, pt_sum, rho_sum, gdx, gdy, h, eps, f_scale, visc, beta, inv_h2):
    """Adjoint of one pair or image entry's acceleration s r (see the module doc) for the adjoint
    (gdx, gdy) of s r; pt_sum = pterm_a + pterm_b, rho_sum = rho_a + rho_b. Returns (g_rx, g_ry,
    c, g_pterm, g_rho): the adjoint of r, the factor c such that the adjoint of v_ab is c r, the
    adjoint of each pterm and of each density of the entry. Branch-free (v_ab.r < 0 as
    selects), so that a loop of these vectorises (_entries_adjoint). numpy's error model: the
    divisors r^2 + eps and rho_a + rho_b are > 0 (no ZeroDivisionError test)."""
    r2 = rx * rx + ry * ry
    den = r2 + eps
    vr = dvx * rx + dvy * ry
    approaching = vr < 0.0
    mu = h * vr / den if approaching else 0.0
    dmu_dvr = h / den if approaching else 0.0
    q = 2.0 / rho_sum
    pi_ab = (visc * mu + beta * mu * mu) * q
    fw = f_scale * w
    s = (pt_sum + pi_ab) * fw
    gs = gdx * rx + gdy * ry
    g_mu = gs * fw * (visc + 2.0 * beta * mu) * q
    c = g_mu * dmu_dvr
    # r enters through w (dw/dr = -2 w r / h^2), through mu's denominator (dmu/dr = -2 mu r /
    # den) and through v_ab.r (c v_ab), besides the direct factor s
    coef = gs * (pt_sum + pi_ab) * fw * (-2.0 * inv_h2) - g_mu * 2.0 * mu / den
    return (s * gdx + coef * rx + c * dvx, s * gdy + coef * ry + c * dvy, c, gs * fw,
            gs * fw * (-0.5 * pi_ab * q))


# rows of substep_adjoint's per-entry scratch: inputs rx, ry, w, dvx, dvy, pterm_a + pterm_b,
# rho_a + rho_b, gdx, gdy; outputs (_entry_adjoint's) g_rx, g_ry, c, g_pterm, g_rho
ENTRY_ROWS = 14


@njit(cache=True)
def _entries_adjoint(ent, count, h, eps, f_scale, visc, beta, inv_h2):
    """_entry_adjoint over the first count columns of ent (ENTRY_ROWS, capacity), in one flat
    loop that LLVM vectorises."""
    for k in range(count):
        (ent[9, k], ent[10, k], ent[11, k], ent[12, k],
         ent[13, k]) = _entry_adjoint(ent[0, k], ent[1, k], ent[2, k], ent[3, k], ent[4, k], ent[5, k], ent[6, k],
                                      ent[7, k], ent[8, k], h, eps, f_scale, visc, beta, inv_h2)


@njit(cache=True)
def _second_drift_slopes(x1, x_out, v_out, half):
    """Slopes (dx'/dx, dv'/dv) of the substep's final reflect_into_box(x1 + dt/2 v2, v2), read
    off its recorded result (x_out, v_out) instead of recomputing the forces for v2: without a
    reflection v_out = v2 and x_out = x1 + dt/2 v_out bit for bit (the engine's own
    operations); with one, v_out = -v2 and x_out is the mirror image, and both slopes are -1."""
    if x1 + half * v_out == x_out:
        return 1.0, 1.0
    return -1.0, -1.0


@njit(cache=True, error_model="numpy")
def substep_adjoint(pos, vel, pos_out, vel_out, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
                    c0, drag, dt, clip_negative, no_slip, gap, gx, gy, gvx, gvy, gfield, workspace):
    """Adjoint of one sph.step_swarm substep of one swarm, from its start state.

    pos, vel (N, 2): the state before the substep [m], [m/s] (read in place: rows of the
    recorded history); pos_out, vel_out (N, 2): the state after it (as the engine computed
    it); field (Gy, Gx, 2);
    the physical arguments as sph.step_swarm. gx, gy, gvx, gvy (N,): the adjoint of the
    state after the substep, overwritten with the adjoint of the state before it; gfield
    (Gy, Gx, 2): the field's adjoint, added to. workspace: (meta, built, nbr_start, nbr,
    wall_i, wall_j) as in sph.new_workspace, holding a Verlet list across calls.
    """
    n = pos.shape[0]
    half = 0.5 * dt
    support = sph.SUPPORT_RADIUS * h
    inv_h2 = 1.0 / (h * h)
    w_scale = mass / (np.pi * h * h)
    eps = 0.01 * h * h
    f_scale = 2.0 / (h * h) * mass / (np.pi * h * h)
    visc = -alpha * c0
    x1 = np.empty(n)
    y1 = np.empty(n)
    vx1 = np.empty(n)
    vy1 = np.empty(n)
    jac = np.empty((4, n))  # the first drift's slopes dx1/dx, dvx1/dvx, dy1/dy, dvy1/dvy
    for i in range(n):
        x1[i], vx1[i], jac[0, i], jac[1, i] = reflect_jacobian(pos[i, 0] + half * vel[i, 0], vel[i, 0], width)
        y1[i], vy1[i], jac[2, i], jac[3, i] = reflect_jacobian(pos[i, 1] + half * vel[i, 1], vel[i, 1], height)
    # the substep's pairs: the Verlet list of workspace (reach 2h + SKIN h), rebuilt as
    # sph.step_swarm_in rebuilds it, whenever sph.list_holds says it may miss a pair
    meta, built, nbr_start, nbr, wall_i, wall_j = workspace
    skin = sph.SKIN * h
    if not (meta[0] == 1 and sph.list_holds(x1, y1, built, width, height, support, skin)):
        count, nwall = sph.build_neighbour_list(x1, y1, width, height, support + skin, support + 0.5 * skin,
                                                nbr_start, nbr, wall_i, wall_j)
        meta[0] = 1 if count <= nbr.shape[0] else 0
        if count > nbr.shape[0]:  # a list too long for the workspace: built in scratch, not kept
            nbr = np.empty(count, dtype=np.int32)
            wall_i = np.empty(count, dtype=np.int32)
            wall_j = np.empty(count, dtype=np.int32)
            count, nwall = sph.build_neighbour_list(x1, y1, width, height, support + skin, support + 0.5 * skin,
                                                    nbr_start, nbr, wall_i, wall_j)
        meta[1] = count
        meta[2] = nwall
        built[0, :] = x1
        built[1, :] = y1
    cap = nbr_start[n]
    nwall = meta[2]
    pair_f = np.empty((sph.PAIR_ROWS, cap))
    act_start = np.empty(n + 1, dtype=np.int64)
    act_j = np.empty(cap, dtype=np.int32)
    ent = np.empty((ENTRY_ROWS, cap))
    rho = np.empty(n)
    sph.density_pass(x1, y1, h, nbr_start, nbr, rho, pair_f)
    flags = np.empty(n, dtype=np.int64)
    for i in range(n):
        flags[i] = sph.wall_flags(x1[i], y1[i], width, height, support)
    need = 3 * n + 6 * nwall
    ghost_ts = np.empty(2 * need, dtype=np.int32)
    ghost_f = np.empty((need, 5))
    nghost = sph.image_pass(x1, y1, flags, width, height, h, no_slip, wall_i, wall_j, nwall, rho,
                            ghost_ts, ghost_f)
    pterm = np.empty(n)
    dpterm = np.empty(n)
    pressure_terms(rho, w_scale, rho0, b_const, gamma, clip_negative, pterm, dpterm)
    # adjoints of x1, v1 and of the total acceleration, back through the second drift and the kick
    gx1 = np.empty(n)
    gy1 = np.empty(n)
    gvx1 = np.empty(n)
    gvy1 = np.empty(n)
    gax = np.empty(n)
    gay = np.empty(n)
    kick_v = 1.0 - dt * drag
    spring = -(c0 / gap) ** 2  # wall_slope within gap of a wall
    cells = np.empty((4, n), dtype=np.int64)
    fractions = np.empty((4, n))
    body_cells(x1, y1, width, height, field, cells, fractions)
    for k in range(n):
        jx, jvx = _second_drift_slopes(x1[k], pos_out[k, 0], vel_out[k, 0], half)
        jy, jvy = _second_drift_slopes(y1[k], pos_out[k, 1], vel_out[k, 1], half)
        gxd = jx * gx[k]
        gyd = jy * gy[k]
        gvx2 = jvx * gvx[k] + half * gxd
        gvy2 = jvy * gvy[k] + half * gyd
        gax_k = dt * gvx2
        gay_k = dt * gvy2
        gax[k] = gax_k
        gay[k] = gay_k
        gvx1[k] = gvx2 * kick_v
        gvy1[k] = gvy2 * kick_v
        bx, by = body_accel_adjoint(field, cells, fractions, k, gax_k, gay_k, gfield)
        gx1[k] = gxd + bx + gax_k * (spring if (x1[k] < gap or width - x1[k] < gap) else 0.0)
        gy1[k] = gyd + by + gay_k * (spring if (y1[k] < gap or height - y1[k] < gap) else 0.0)
    g_pt = np.zeros(n)
    g_rho = np.zeros(n)
    # the pair forces: real pairs act on both particles, image entries on their target only.
    # The candidates within 2h (w != 0; beyond it, inside w >= e^-4) are listed with their
    # inputs, branch-free (every candidate written, the count advanced only for those within
    # 2h), particle by particle in the list's order; their adjoints are computed in one flat
    # loop that LLVM vectorises (_entries_adjoint) and scattered particle by particle, i's
    # own share summed in registers (a store-to-load chain on x_i's adjoint otherwise): first
    # the pressure terms' and the densities' adjoints, which the densities' own adjoint needs
    # complete, then, in one pass with it, the positions' and the velocities' (one scatter of
    # each position's two terms instead of two passes: the adjoint about 3 % faster)
    active = 0
    for i in range(n):
        act_start[i] = active
        vxi = vx1[i]
        vyi = vy1[i]
        pti = pterm[i]
        rhoi = rho[i]
        gaxi = gax[i]
        gayi = gay[i]
        for q in range(nbr_start[i], nbr_start[i + 1]):
            j = np.uint64(nbr[q])  # unsigned: no wraparound test (sph.density_pass)
            w = pair_f[2, q]
            act_j[active] = nbr[q]
            ent[0, active] = pair_f[0, q]
            ent[1, active] = pair_f[1, q]
            ent[2, active] = w
            ent[3, active] = vxi - vx1[j]
            ent[4, active] = vyi - vy1[j]
            ent[5, active] = pti + pterm[j]
            ent[6, active] = rhoi + rho[j]
            ent[7, active] = gaxi - gax[j]
            ent[8, active] = gayi - gay[j]
            active += w != 0.0
    act_start[n] = active
    _entries_adjoint(ent, active, h, eps, f_scale, visc, beta, inv_h2)
    for i in range(n):
        spt = 0.0
        srho = 0.0
        for k in range(act_start[i], act_start[i + 1]):
            j = np.uint64(act_j[k])
            gpt = ent[12, k]
            grho = ent[13, k]
            spt += gpt
            g_pt[j] += gpt
            srho += grho
            g_rho[j] += grho
        g_pt[i] += spt
        g_rho[i] += srho
    for e in range(nghost):
        a = ghost_ts[2 * e]
        b = ghost_ts[2 * e + 1]
        rx = ghost_f[e, 0]
        ry = ghost_f[e, 1]
        w = ghost_f[e, 2]
        sx = ghost_f[e, 3]
        sy = ghost_f[e, 4]
        # image_pass stores x_a - x_b where the x coordinate is not mirrored (bit for bit: the
        # reversed entry's -(x_b - x_a) is the same float), x_a + x_b (- 2W) where it is
        ssx = -1.0 if rx == x1[a] - x1[b] else 1.0
        ssy = -1.0 if ry == y1[a] - y1[b] else 1.0
        dvx = vx1[a] - sx * vx1[b]
        dvy = vy1[a] - sy * vy1[b]
        grx, gry, c, gpt, grho = _entry_adjoint(rx, ry, w, dvx, dvy, pterm[a] + pterm[b], rho[a] + rho[b],
                                                gax[a], gay[a], h, eps, f_scale, visc, beta, inv_h2)
        gx1[a] += grx
        gx1[b] += ssx * grx
        gy1[a] += gry
        gy1[b] += ssy * gry
        gvx1[a] += c * rx
        gvx1[b] -= sx * c * rx
        gvy1[a] += c * ry
        gvy1[b] -= sy * c * ry
        g_pt[a] += gpt
        g_pt[b] += gpt
        g_rho[a] += grho
        g_rho[b] += grho
    # pressure terms into densities, densities into positions (dW_s/dr = -2 w r / h^2) beside the
    # pair forces' adjoint of the positions and the velocities
    for k in range(n):
        g_rho[k] += g_pt[k] * dpterm[k]
    slope = -2.0 * inv_h2 * w_scale
    for i in range(n):
        g_rho_i = g_rho[i]
        sx = 0.0
        sy = 0.0
        svx = 0.0
        svy = 0.0
        for k in range(act_start[i], act_start[i + 1]):
            j = np.uint64(act_j[k])
            rx = ent[0, k]
            ry = ent[1, k]
            coef = (g_rho_i + g_rho[j]) * slope * ent[2, k]
            c = ent[11, k]
            tx = ent[9, k] + coef * rx
            ty = ent[10, k] + coef * ry
            crx = c * rx
            cry = c * ry
            sx += tx
            gx1[j] -= tx
            sy += ty
            gy1[j] -= ty
            svx += crx
            gvx1[j] -= crx
            svy += cry
            gvy1[j] -= cry
        gx1[i] += sx
        gy1[i] += sy
        gvx1[i] += svx
        gvy1[i] += svy
    for e in range(nghost):
        a = ghost_ts[2 * e]
        b = ghost_ts[2 * e + 1]
        rx = ghost_f[e, 0]
        ry = ghost_f[e, 1]
        coef = g_rho[a] * slope * ghost_f[e, 2]
        gx1[a] += coef * rx
        gx1[b] += (-1.0 if rx == x1[a] - x1[b] else 1.0) * coef * rx
        gy1[a] += coef * ry
        gy1[b] += (-1.0 if ry == y1[a] - y1[b] else 1.0) * coef * ry
    # back through the first drift
    for i in range(n):
        gxd = jac[0, i] * gx1[i]
        gyd = jac[2, i] * gy1[i]
        gx[i] = gxd
        gy[i] = gyd
        gvx[i] = half * gxd + jac[1, i] * gvx1[i]
        gvy[i] = half * gyd + jac[3, i] * gvy1[i]


@njit(cache=True, parallel=True)
def step_swarms_recorded(pos, vel, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
                         c0, drag, dt, n_substeps, clip_negative, no_slip, gap, pos_hist, vel_hist, workspaces):
    """sph.step_swarms_parallel, keeping the state at the start of every substep.

    pos, vel (B, N, 2), in place, with the same bits as sph.step_swarm; pos_hist, vel_hist
    (B, n_substeps + 1, N, 2), written: the state before each substep, and the final one.
    workspaces: sph.new_batch_workspace(B, N), whose Verlet lists carry over between calls as
    the env's do (the bits do not depend on them). Returns nothing.
    """
    for b in prange(pos.shape[0]):
        sph.step_swarm_recording(pos[b], vel[b], field[b], width, height, h, mass, rho0, b_const, gamma, alpha,
                                 beta, c0, drag, dt, n_substeps, clip_negative, no_slip, gap,
                                 sph.swarm_workspace(workspaces, b), pos_hist[b], vel_hist[b])


@njit(cache=True)
def _adjoint_workspace(n, lists, b):
    """substep_adjoint's workspace for swarm b: a new one holding saved_lists' list of b when
    that list was valid and kept (else none: the first substep builds one)."""
    meta_s, built_s, start_s, nbr_s, wall_i_s, wall_j_s = lists
    meta, built, nbr_start, nbr, wall_i, wall_j = sph.new_workspace(n)[:6]
    count = start_s[b, n]
    nwall = meta_s[b, 2]
    if meta_s[b, 0] == 1 and count <= nbr_s.shape[1] and nwall <= wall_i_s.shape[1]:
        meta[0] = 1
        meta[1] = count
        meta[2] = nwall
        built[:, :] = built_s[b]
        nbr_start[:] = start_s[b]
        nbr[:count] = nbr_s[b, :count]
        wall_i[:nwall] = wall_i_s[b, :nwall]
        wall_j[:nwall] = wall_j_s[b, :nwall]
    return meta, built, nbr_start, nbr, wall_i, wall_j


def saved_lists(workspaces):
    """The Verlet lists of a batch's workspaces (sph.new_batch_workspace) as they stand, copied
    (each swarm's candidates and wall candidates up to the batch's longest): the forward's
    last lists, for step_adjoint_swarms to start from."""
    meta, built, nbr_start, nbr, wall_i, wall_j = workspaces[:6]
    count = int(nbr_start[:, -1].max()) if nbr_start.shape[0] else 0
    nwall = int(meta[:, 2].max()) if meta.shape[0] else 0
    count = min(count, nbr.shape[1])
    nwall = min(nwall, wall_i.shape[1])
    return (meta.copy(), built.copy(), nbr_start.copy(), nbr[:, :count].copy(), wall_i[:, :nwall].copy(),
            wall_j[:, :nwall].copy())


@njit(cache=True, parallel=True)
def step_adjoint_swarms(pos_hist, vel_hist, field, width, height, h, mass, rho0, b_const, gamma, alpha, beta,
                        c0, drag, dt, n_substeps, clip_negative, no_slip, gap, gpos, gvel, gfield, lists):
    """Adjoint of step_swarms_recorded: pos_hist, vel_hist (B, S + 1, N, 2) as it recorded them;
    gpos, gvel (B, N, 2): dL/d(state after the S substeps), overwritten with dL/d(state before
    them); gfield (B, Gy, Gx, 2): dL/d field, overwritten. Arguments as sph.step_swarm.
    lists: the Verlet lists the forward's workspaces held after its last substep
    (saved_lists), the start of each swarm's list here: valid for the last substeps (the
    forward used it there), rebuilt on the forward's test further back."""
    for b in prange(pos_hist.shape[0]):
        gx = gpos[b, :, 0].copy()
        gy = gpos[b, :, 1].copy()
        gvx = gvel[b, :, 0].copy()
        gvy = gvel[b, :, 1].copy()
        gfield[b] = 0.0
        workspace = _adjoint_workspace(pos_hist.shape[2], lists, b)
        for s in range(pos_hist.shape[1] - 2, -1, -1):
            # the recorded rows themselves (C-contiguous (N, 2) views): eight copies per substep
            # cost 4 % of the adjoint
            substep_adjoint(pos_hist[b, s], vel_hist[b, s], pos_hist[b, s + 1], vel_hist[b, s + 1], field[b],
                            width, height, h, mass, rho0, b_const, gamma, alpha, beta, c0, drag, dt, clip_negative,
                            no_slip, gap, gx, gy, gvx, gvy, gfield[b], workspace)
        gpos[b, :, 0] = gx
        gpos[b, :, 1] = gy
        gvel[b, :, 0] = gvx
        gvel[b, :, 1] = gvy
