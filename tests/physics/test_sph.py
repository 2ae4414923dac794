"""Known-answer tests of the SPH swarm kernels (swarm_env.physics.sph through swarm_env.physics)."""

import math

import numpy as np
import pytest

from swarm_env.physics import sph
from swarm_env.physics import PhysicsConfig, lattice_block, step_swarms, summation_density


def _uniform(b, ax=0.0, ay=0.0):
    field = np.zeros((b, 1, 1, 2))
    field[..., 0] = ax
    field[..., 1] = ay
    return field


def _radial_integral(kernel, h):
    edges = np.linspace(0.0, 2.0 * h, 200_001)
    r = 0.5 * (edges[1:] + edges[:-1])
    return np.sum(kernel(r, h) * 2.0 * np.pi * r) * (edges[1] - edges[0])


def test_kernel_integrates_to_truncated_gaussian_mass():
    h = 0.039
    assert _radial_integral(sph.kernel_w, h) == pytest.approx(1.0 - math.exp(-4.0), rel=1e-8)
    # lowered by W(2h) over the disc of radius 2h: 4 e^-4 less
    assert _radial_integral(sph.density_kernel_w, h) == pytest.approx(1.0 - 5.0 * math.exp(-4.0), rel=1e-8)
    beyond = np.array([2.0 * h * (1 + 1e-12)])
    assert sph.kernel_w(beyond, h)[0] == 0.0 and sph.density_kernel_w(beyond, h)[0] == 0.0


def test_gaussian_matches_exp_to_3e13_and_gives_the_same_bits_in_vector_and_scalar_code():
    s = np.linspace(0.0, 4.0, 100_001)
    exact = np.exp(-s)
    values = np.array([sph.gaussian(x) for x in s])  # one scalar call each
    assert np.max(np.abs(values / exact - 1.0)) < 3e-13
    assert sph.gaussian(0.0) == 1.0
    # a whole list at once, as density_pass runs it (vectorised): bit for bit the scalar
    # values. Particle 0 at the origin, its candidates at distances sqrt(s) along x, h = 1.
    xs = np.concatenate([[0.0], np.sqrt(s[1:])])
    m = xs.shape[0] - 1
    start = np.concatenate([[0], np.full(m + 1, m)]).astype(np.int64)
    pair_f = np.empty((sph.PAIR_ROWS, m))
    sph.density_pass(xs, np.zeros(m + 1), 1.0, start, np.arange(1, m + 1, dtype=np.int32), np.empty(m + 1), pair_f)
    r2 = xs[1:] * xs[1:]
    expected = [sph.gaussian(min(x, 4.0)) if x < 4.0 else 0.0 for x in r2]
    assert np.array_equal(pair_f[2], expected)


def test_rest_density_is_the_lattice_sum():
    cfg = PhysicsConfig(dx=0.03)
    h, dx = cfg.h, cfg.dx
    i = np.arange(-5, 6)
    r = np.hypot(*np.meshgrid(i * dx, i * dx)).ravel()
    inside = r < 2 * h
    bare = cfg.mass * np.sum(np.exp(-(r / h) ** 2)[inside]) / (np.pi * h * h)
    # the K = 2 trap: the bare truncated lattice sum is 1.5 % short of rho_ref
    assert bare / cfg.rho_ref == pytest.approx(0.9848, abs=1e-4)
    expected = bare - cfg.mass * inside.sum() * math.exp(-4.0) / (np.pi * h * h)
    assert cfg.rho0 == pytest.approx(expected, rel=1e-12)
    # a block touching the bottom-left corner: interior and wall particles all at rho0
    pos = lattice_block(12, 12, dx)[None]
    rho = summation_density(pos, cfg)[0].reshape(12, 12)
    assert np.allclose(rho[:7, :7], cfg.rho0, rtol=1e-12)
    # the free edges (top, right) lack neighbours
    assert rho[-1, 5] < 0.8 * cfg.rho0


def test_lattice_at_rest_stays_at_rest():
    cfg = PhysicsConfig(dx=0.04, drag=0.0)
    pos = lattice_block(10, 8, cfg.dx, origin=(0.0, 0.0))[None].copy()
    start = pos.copy()
    vel = np.zeros_like(pos)
    step_swarms(pos, vel, _uniform(1), cfg, 400)
    assert np.abs(vel).max() < 1e-9
    assert np.abs(pos - start).max() < 1e-9


def test_pair_forces_conserve_momentum_away_from_walls():
    cfg = PhysicsConfig(box_width=2.0, box_height=2.0, dx=0.04, drag=0.0, alpha=0.5, beta=0.5)
    rng = np.random.default_rng(0)
    pos = lattice_block(12, 12, cfg.dx, origin=(0.76, 0.76))[None]
    pos = np.ascontiguousarray(pos + rng.uniform(-0.3, 0.3, pos.shape) * cfg.dx)
    vel = rng.normal(0.0, 0.3, pos.shape)
    p0 = vel.sum(axis=1)
    step_swarms(pos, vel, _uniform(1), cfg, 200)
    margin = 2 * cfg.h
    assert pos.min() > margin and pos.max() < 2.0 - margin  # no wall ever involved
    assert np.abs(vel).max() > 0.01
    assert np.allclose(vel.sum(axis=1), p0, rtol=0, atol=1e-11)


def test_hydrostatic_tank_settles():
    cfg = PhysicsConfig(box_width=0.6, box_height=0.6, dx=0.03, drag=5.0)
    pos = lattice_block(20, 8, cfg.dx)[None].copy()
    vel = np.zeros_like(pos)
    field = _uniform(1, ay=-cfg.max_body_accel)
    step_swarms(pos, vel, field, cfg, 6000)
    # the square lattice repacks under load, so a few particles still creep: bound against
    # the free-fall speed sqrt(g H) = 1.1 m/s of the column
    speed = np.hypot(vel[..., 0], vel[..., 1])
    assert speed.max() < 0.03 and np.median(speed) < 3e-3
    # hydrostatic pressure at the bottom row: p = rho0 g (surface - y), Tait inverted
    rho = summation_density(pos, cfg)[0]
    bottom = pos[0, :, 1] < cfg.dx
    depth = pos[0, :, 1].max() + 0.5 * cfg.dx - pos[0, bottom, 1]
    expected = (1.0 + cfg.rho0 * cfg.max_body_accel * depth / cfg.pressure_constant) ** (1.0 / cfg.gamma)
    # the settled packing is no longer the square lattice rho0 refers to: 30 % slack
    assert np.mean(rho[bottom] / cfg.rho0 - 1.0) == pytest.approx(np.mean(expected - 1.0), rel=0.3)


@pytest.mark.parametrize("direction", [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 1.0), (-1.0, -1.0)])
def test_max_force_into_walls_never_leaks(direction):
    cfg = PhysicsConfig(dx=0.04, drag=0.0)
    d = np.array(direction) / np.hypot(*direction)
    pos = lattice_block(8, 8, cfg.dx, origin=(0.34, 0.34))[None].copy()
    vel = np.zeros_like(pos)
    field = _uniform(1, *(cfg.max_body_accel * d))
    for _ in range(20):
        step_swarms(pos, vel, field, cfg, 150)
        assert np.isfinite(pos).all() and np.isfinite(vel).all()
        assert pos[..., 0].min() >= 0 and pos[..., 0].max() <= cfg.box_width
        assert pos[..., 1].min() >= 0 and pos[..., 1].max() <= cfg.box_height


def test_batch_is_bitwise_equal_to_single_swarms():
    cfg = PhysicsConfig(dx=0.05)
    rng = np.random.default_rng(3)
    nb = 5
    pos = np.stack([lattice_block(9, 9, cfg.dx, origin=rng.uniform(0.0, 0.5, 2)) for _ in range(nb)])
    vel = rng.normal(0.0, 0.5, pos.shape)
    field = rng.uniform(-3.0, 3.0, (nb, 4, 5, 2))
    single = [(pos[b : b + 1].copy(), vel[b : b + 1].copy()) for b in range(nb)]
    step_swarms(pos, vel, field, cfg, 60)
    for b, (p, v) in enumerate(single):
        step_swarms(p, v, field[b : b + 1], cfg, 60)
        assert np.array_equal(p[0], pos[b]) and np.array_equal(v[0], vel[b])
    # substeps split over calls give the same bits (no hidden integrator state)
    p2, v2 = single[0][0].copy(), single[0][1].copy()
    p3, v3 = p2.copy(), v2.copy()
    step_swarms(p2, v2, field[:1], cfg, 10)
    step_swarms(p3, v3, field[:1], cfg, 4)
    step_swarms(p3, v3, field[:1], cfg, 6)
    assert np.array_equal(p2, p3) and np.array_equal(v2, v3)


def test_body_force_field_is_bilinear_between_region_centres():
    field = np.zeros((2, 3, 2))
    field[:, :, 0] = np.array([[0.0, 1.0, 2.0], [10.0, 11.0, 12.0]])
    # centres at x = 1/6, 1/2, 5/6 and y = 1/4, 3/4 of a unit box
    assert sph.sample_body_accel(field, 1 / 3, 0.25, 1.0, 1.0)[0] == pytest.approx(0.5)
    assert sph.sample_body_accel(field, 0.5, 0.5, 1.0, 1.0)[0] == pytest.approx(6.0)
    assert sph.sample_body_accel(field, 0.0, 0.0, 1.0, 1.0)[0] == pytest.approx(0.0)
    assert sph.sample_body_accel(field, 1.0, 1.0, 1.0, 1.0)[0] == pytest.approx(12.0)


def _bilinear_reference(field, x, y, width, height):
    # the interpolation written out in Python floats (the same IEEE operations): clamp to
    # the end regions' centres, then weight the four surrounding centres
    def cell(x, length, cells):
        if cells == 1:
            return 0, 0, 0.0
        u = min(max(x * cells / length - 0.5, 0.0), cells - 1.0)
        k0 = min(max(int(u), 0), cells - 2)
        return k0, k0 + 1, u - k0

    i0, i1, fu = cell(x, width, field.shape[1])
    j0, j1, fv = cell(y, height, field.shape[0])
    w = ((1.0 - fu) * (1.0 - fv), fu * (1.0 - fv), (1.0 - fu) * fv, fu * fv)
    return tuple(w[0] * field[j0, i0, c] + w[1] * field[j0, i1, c] + w[2] * field[j1, i0, c]
                 + w[3] * field[j1, i1, c] for c in (0, 1))


@pytest.mark.parametrize("rows, cols", [(1, 1), (1, 4), (3, 1), (2, 3), (6, 6)])
def test_body_accels_is_sample_body_accel_at_every_particle_bit_for_bit(rows, cols):
    rng = np.random.default_rng(rows * 10 + cols)
    field = rng.uniform(-5.0, 5.0, (rows, cols, 2))
    width, height = 1.3, 0.9
    # inside, on both walls and on the region centres and borders
    xs = np.concatenate([rng.uniform(0.0, width, 200), [0.0, width], (np.arange(2 * cols + 1) / (2 * cols)) * width,
                         np.full(rows + 1, 0.5 * width)])
    ys = np.concatenate([rng.uniform(0.0, height, 200), [height, 0.0], np.full(2 * cols + 1, 0.5 * height),
                         (np.arange(rows + 1) / rows) * height])
    axs, ays = np.empty_like(xs), np.empty_like(xs)
    sph.body_accels(field, xs, ys, width, height, axs, ays)
    for k in range(xs.size):
        expected = _bilinear_reference(field, float(xs[k]), float(ys[k]), width, height)
        assert (axs[k], ays[k]) == expected == sph.sample_body_accel(field, xs[k], ys[k], width, height)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"dx": 0.0}, "dx"), ({"dx": float("nan")}, "dx"), ({"c0": -1.0}, "c0"), ({"h_over_dx": 0}, "h_over_dx"),
     ({"drag": -0.1}, "drag"), ({"box_width": float("inf")}, "box_width"), ({"no_slip": 1}, "no_slip"),
     ({"alpha": "0.1"}, "alpha"), ({"dx": 2.0}, "dx")],
)
def test_config_validation_names_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        PhysicsConfig(**kwargs)


def test_config_derived_values():
    cfg = PhysicsConfig(dx=0.03, c0=10.0, max_body_accel=5.0, drag=5.0)
    assert cfg.h == pytest.approx(0.039)
    assert cfg.mass == pytest.approx(0.9)
    assert cfg.pressure_constant == pytest.approx(cfg.rho0 * 100.0 / 7.0)
    assert cfg.dt == pytest.approx(0.25 * 0.039 / 10.0)
    assert PhysicsConfig(dx=0.03, c0=1000.0, drag=0.0, max_body_accel=0.0).dt == pytest.approx(0.25 * 0.039 / 1000.0)
    assert PhysicsConfig(dx=0.03, c0=1.0, drag=0.0, max_body_accel=1e4).dt == pytest.approx(0.25 * math.sqrt(0.039 / 1e4))


def test_bad_arrays_raise_value_error():
    cfg = PhysicsConfig()
    pos = lattice_block(4, 4, cfg.dx, origin=(0.3, 0.3))[None].copy()
    vel = np.zeros_like(pos)
    ok = _uniform(1)
    bad = [
        (pos[0], vel, ok, 1, "pos"),
        (pos.astype(np.float32), vel, ok, 1, "pos"),
        (np.asfortranarray(np.repeat(pos, 2, 0)), np.zeros((2, 16, 2)), _uniform(2), 1, "pos"),
        (np.where(np.arange(32).reshape(1, 16, 2) == 3, np.nan, pos), vel, ok, 1, "pos"),
        (pos + 1.0, vel, ok, 1, "outside"),
        (pos, vel[:, :8], ok, 1, "vel"),
        (pos, np.full_like(vel, np.inf), ok, 1, "vel"),
        (pos, vel, np.zeros((1, 2, 2)), 1, "force_field"),
        (pos, vel, np.zeros((2, 1, 1, 2)), 1, "force_field"),
        (pos, vel, _uniform(1, ay=np.nan), 1, "force_field"),
        (pos, vel, _uniform(1, ay=2 * cfg.max_body_accel), 1, "max_body_accel"),
        (pos, vel, ok, 0, "n_substeps"),
        (pos, vel, ok, 2.0, "n_substeps"),
        (pos, pos, ok, 1, "share"),
    ]
    for p, v, f, n, msg in bad:
        with pytest.raises(ValueError, match=msg):
            step_swarms(p, v, f, cfg, n)
    with pytest.raises(ValueError, match="cfg"):
        step_swarms(pos, vel, ok, {"dx": 0.03}, 1)
    with pytest.raises(ValueError, match="nx"):
        lattice_block(0, 3, 0.03)


@pytest.mark.parametrize("no_slip", [True, False])
def test_optimised_kernels_match_plain_reference(no_slip):
    from swarm_env.bench.engine import reference_step
    from swarm_env.physics.solver import kernel_args

    cfg = PhysicsConfig(box_width=0.5, box_height=0.4, dx=0.04, no_slip=no_slip, beta=0.3)
    rng = np.random.default_rng(7)
    pos = lattice_block(9, 7, cfg.dx)[None]
    pos = np.ascontiguousarray(np.clip(pos + rng.uniform(-0.2, 0.2, pos.shape) * cfg.dx, 0.0, 0.4))
    vel = rng.normal(0.0, 0.5, pos.shape)
    field = rng.uniform(-3.0, 3.0, (1, 3, 2, 2))
    ref_pos, ref_vel = pos[0].copy(), vel[0].copy()
    step_swarms(pos, vel, field, cfg, 30)
    reference_step(ref_pos, ref_vel, field[0], *kernel_args(cfg, 30))
    assert np.allclose(pos[0], ref_pos, rtol=0, atol=1e-10)
    assert np.allclose(vel[0], ref_vel, rtol=0, atol=1e-8)


def _clumped_positions(rng, n, width, height, h):
    """Particles in clumps, some pressed against walls and into a corner."""
    centres = rng.uniform(0.0, 1.0, (6, 2)) * [width, height]
    centres[0] = [0.0, 0.0]
    centres[1] = [width, 0.5 * height]
    pos = centres[rng.integers(0, 6, n)] + rng.normal(0.0, 2.0 * h, (n, 2))
    return np.clip(pos, 0.0, [width, height])


def _list_buffers(n, cap):
    return (np.empty(n + 1, dtype=np.int64), np.empty(cap, dtype=np.int32), np.empty(cap, dtype=np.int32),
            np.empty(cap, dtype=np.int32))


def test_verlet_list_holds_exactly_the_pairs_within_reach_in_index_order():
    rng = np.random.default_rng(11)
    width, height, h = 0.7, 0.5, 0.02
    pos = _clumped_positions(rng, 300, width, height, h)
    xs, ys = pos[:, 0].copy(), pos[:, 1].copy()
    reach, margin = 2.3 * h, 2.15 * h
    start, nbr, wall_i, wall_j = _list_buffers(300, 40_000)
    count, nwall = sph.build_neighbour_list(xs, ys, width, height, reach, margin, start, nbr, wall_i, wall_j)
    d2 = (xs[:, None] - xs[None]) ** 2 + (ys[:, None] - ys[None]) ** 2
    i_all, j_all = np.nonzero(np.triu(d2 < reach * reach, k=1))
    expected = list(zip(i_all.tolist(), j_all.tolist()))  # row-major: ascending i, then j
    found = [(i, int(nbr[q])) for i in range(300) for q in range(start[i], start[i + 1])]
    assert count == len(expected) == start[-1] and found == expected
    flags = np.array([sph.wall_flags(x, y, width, height, margin) for x, y in pos])
    near = [(i, j) for i, j in expected if flags[i] & flags[j]]
    assert nwall == len(near) > 0
    assert list(zip(wall_i[:nwall].tolist(), wall_j[:nwall].tolist())) == near
    # a buffer too small is reported, not overrun
    small = _list_buffers(300, 10)
    assert sph.build_neighbour_list(xs, ys, width, height, reach, margin, *small)[0] == count


def _listed(xs, ys, width, height, h, skin):
    """The candidate pairs and wall candidate pairs of a list built at (xs, ys), as sets."""
    start, nbr, wall_i, wall_j = _list_buffers(len(xs), 60_000)
    _, nwall = sph.build_neighbour_list(xs, ys, width, height, 2.0 * h + skin, 2.0 * h + 0.5 * skin, start,
                                        nbr, wall_i, wall_j)
    pairs = {(i, int(nbr[q])) for i in range(len(xs)) for q in range(start[i], start[i + 1])}
    return pairs, set(zip(wall_i[:nwall].tolist(), wall_j[:nwall].tolist()))


def _list_holds(now, built, width, height, h, skin):
    return sph.list_holds(now[:, 0].copy(), now[:, 1].copy(), np.ascontiguousarray(built.T), width, height,
                          2.0 * h, skin)


def test_list_holds_while_the_swarm_moves_as_a_whole_and_keeps_off_new_walls():
    """A block near the left wall, each particle moved up to 0.14 h, keeps its list (within the
    skin's half, 0.15 h, of where it stood); moved 0.5 h as a whole (which the test of each
    displacement alone rebuilt on), it keeps it too; one particle moved 0.4 h more than the rest
    does not (0.2 h from the displacements' centre), nor does the block moved 1.5 h towards the
    wall it was 3.4 h from (now 1.9 h: inside 2h, where its list has no wall candidates), nor a
    non-finite position."""
    width = height = 1.0
    h, skin = 0.02, 0.3 * 0.02
    block = lattice_block(10, 10, h / 1.3, origin=(0.06, 0.4))
    assert 2.15 * h < block[:, 0].min() < 3.4 * h  # beyond the wall margin of the left wall
    angle = np.random.default_rng(3).uniform(0.0, 2.0 * np.pi, len(block))
    assert _list_holds(block + 0.14 * h * np.stack([np.cos(angle), np.sin(angle)], 1), block, width, height, h, skin)
    assert _list_holds(block + [0.3 * h, -0.4 * h], block, width, height, h, skin)
    shoved = block + [0.3 * h, -0.4 * h]
    shoved[37] += [0.4 * h, 0.0]
    assert not _list_holds(shoved, block, width, height, h, skin)
    assert not _list_holds(block - [1.5 * h, 0.0], block, width, height, h, skin)
    assert not _list_holds(block + [np.nan, 0.0], block, width, height, h, skin)


def test_a_list_that_holds_has_every_pair_and_wall_pair_within_2h():
    """Fuzz of list_holds' bound: clumps anywhere in the box (some against its walls), moved as a
    whole by up to 1.5 h and each particle by up to 0.1 h more (clipped into the box). Wherever
    list_holds says the list built before the move still holds, it lists every pair now within
    2h and every pair now within 2h of each other and of the same wall; both answers occur, and
    the list holds after moves the test of each displacement alone rebuilt on."""
    rng = np.random.default_rng(17)
    width, height, h = 0.6, 0.5, 0.02
    skin = 0.3 * h
    answers, lenient = set(), 0
    for _ in range(120):
        centres = rng.uniform(0.0, 1.0, (4, 2)) * [width, height]
        built = np.clip(centres[rng.integers(0, 4, 150)] + rng.normal(0.0, 2.0 * h, (150, 2)), 0.0, [width, height])
        shift = rng.uniform(-1.5, 1.5, 2) * h
        angle = rng.uniform(0.0, 2.0 * np.pi, 150)
        jitter = rng.uniform(0.0, 0.1, (150, 1)) * h * np.stack([np.cos(angle), np.sin(angle)], 1)
        now = np.clip(built + shift + jitter, 0.0, [width, height])
        holds = _list_holds(now, built, width, height, h, skin)
        answers.add(holds)
        if not holds:
            continue
        lenient += bool(np.any(np.hypot(*(now - built).T) > 0.5 * skin))
        pairs, wall_pairs = _listed(built[:, 0].copy(), built[:, 1].copy(), width, height, h, skin)
        d2 = (now[:, None, 0] - now[None, :, 0]) ** 2 + (now[:, None, 1] - now[None, :, 1]) ** 2
        close = list(zip(*np.nonzero(np.triu(d2 < (2.0 * h) ** 2, k=1))))
        assert all((int(i), int(j)) in pairs for i, j in close)
        flags = [sph.wall_flags(x, y, width, height, 2.0 * h) for x, y in now]
        assert all((int(i), int(j)) in wall_pairs for i, j in close if flags[i] & flags[j])
    assert answers == {True, False} and lenient >= 20, lenient


def test_density_and_forces_do_not_depend_on_when_the_list_was_built():
    rng = np.random.default_rng(5)
    width, height, h = 0.6, 0.6, 0.025
    now = _clumped_positions(rng, 200, width, height, h)
    # an older state, each particle at most 0.14 h away: its list with a 0.3 h skin still
    # holds every pair within 2h of now
    angle = rng.uniform(0.0, 2.0 * np.pi, 200)
    then = np.clip(now + 0.14 * h * np.stack([np.cos(angle), np.sin(angle)], 1), 0.0, width)
    vel = rng.normal(0.0, 0.3, (200, 2))
    results = []
    for built_from, skin in ((now, 0.0), (then, 0.3)):
        start, nbr, wall_i, wall_j = _list_buffers(200, 40_000)
        _, nwall = sph.build_neighbour_list(built_from[:, 0].copy(), built_from[:, 1].copy(), width, height,
                                            (2.0 + skin) * h, (2.0 + skin / 2) * h, start, nbr,
                                            wall_i, wall_j)
        xs, ys = now[:, 0].copy(), now[:, 1].copy()
        rho = np.empty(200)
        pair_f = np.empty((sph.PAIR_ROWS, 40_000))
        pairs = sph.density_pass(xs, ys, h, start, nbr, rho, pair_f)
        flags = np.array([sph.wall_flags(x, y, width, height, 2.0 * h) for x, y in now])
        ghost_ts, ghost_f = np.empty(2 * 20_000, dtype=np.int32), np.empty((20_000, 5))
        nghost = sph.image_pass(xs, ys, flags, width, height, h, True, wall_i, wall_j, nwall, rho,
                                ghost_ts, ghost_f)
        rho *= 1.0 / (np.pi * h * h)
        pterm = 1e3 * (rho - rho.mean())
        axs, ays = np.empty(200), np.empty(200)
        sph.force_pass(vel[:, 0].copy(), vel[:, 1].copy(), rho, pterm, h, 1.0, 0.1, 0.2, 10.0, start, nbr, pair_f,
                       nghost, ghost_ts, ghost_f, axs, ays)
        results.append((pairs, nghost, rho, axs, ays))
    (p0, g0, *arrays0), (p1, g1, *arrays1) = results
    assert p0 == p1 and g0 == g1 > 0
    for a, b in zip(arrays0, arrays1):
        assert np.array_equal(a, b)
    # and the density is the direct sum over all particles and their mirror images
    d = np.hypot(now[:, None, 0] - now[None, :, 0], now[:, None, 1] - now[None, :, 1])
    direct = np.sum(np.where(d < 2 * h, np.exp(-(d / h) ** 2) - sph.CUT, 0.0), axis=1)
    images = 0.0
    for mx in (None, 0.0, width):
        for my in (None, 0.0, height):
            if mx is None and my is None:
                continue
            gx = now[:, 0] if mx is None else 2.0 * mx - now[:, 0]
            gy = now[:, 1] if my is None else 2.0 * my - now[:, 1]
            dg = np.hypot(now[:, None, 0] - gx[None], now[:, None, 1] - gy[None])
            images = images + np.sum(np.where(dg < 2 * h, np.exp(-(dg / h) ** 2) - sph.CUT, 0.0), axis=1)
    # to the accuracy of sph.gaussian (< 3e-13 a term)
    assert np.allclose(rho * np.pi * h * h, direct + images, rtol=0, atol=1e-11)


def test_fast_swarm_rebuilds_the_list_within_a_call_and_stays_bitwise_reproducible():
    # 3 m/s as a whole with a spread of 2 m/s: the particles scatter fast enough from one
    # another that the list is rebuilt every substep or two (20 builds in the 40 substeps)
    cfg = PhysicsConfig(dx=0.04, drag=0.0, max_body_accel=0.0)
    rng = np.random.default_rng(9)
    pos = lattice_block(8, 8, cfg.dx, origin=(0.3, 0.3))[None].copy()
    vel = np.ascontiguousarray(np.broadcast_to([3.0, -2.0], pos.shape) + rng.normal(0.0, 2.0, pos.shape))
    field = np.zeros((1, 1, 1, 2))
    p1, v1 = pos.copy(), vel.copy()
    step_swarms(p1, v1, field, cfg, 40)
    p2, v2 = pos.copy(), vel.copy()
    for _ in range(40):
        step_swarms(p2, v2, field, cfg, 1)
    assert np.array_equal(p1, p2) and np.array_equal(v1, v2)
    assert np.isfinite(p1).all() and (p1 >= 0).all() and (p1 <= 1.0).all()


def test_swarm_along_the_walls_keeps_its_list_across_calls():
    # a column on the floor against both side walls: the image buffers' bound 3 N + 6 nwall
    # exceeds the workspace's 4 N + 16, which once made every call drop its list
    from swarm_env.physics.solver import kernel_args

    cfg = PhysicsConfig(box_width=0.24, box_height=0.6, dx=0.03)
    pos = lattice_block(8, 12, cfg.dx)
    vel = np.zeros_like(pos)
    field = _uniform(1, ay=-cfg.max_body_accel)[0]
    args = kernel_args(cfg, 4)
    workspace = sph.new_workspace(pos.shape[0])
    fresh = (pos.copy(), vel.copy())
    kept = (pos.copy(), vel.copy())
    for _ in range(5):
        sph.step_swarm(fresh[0], fresh[1], field, *args)
        sph.step_swarm_in(kept[0], kept[1], field, *args, workspace)
        assert 3 * pos.shape[0] + 6 * workspace[0][2] > workspace[8].shape[0]
        assert workspace[0][0] == 1
        assert np.array_equal(fresh[0], kept[0]) and np.array_equal(fresh[1], kept[1])


def test_workspace_list_kept_across_calls_gives_the_same_bits():
    from swarm_env.physics.solver import kernel_args

    cfg = PhysicsConfig(dx=0.04)
    rng = np.random.default_rng(13)
    pos = lattice_block(9, 9, cfg.dx, origin=(0.2, 0.3))
    vel = rng.normal(0.0, 0.3, pos.shape)
    field = rng.uniform(-3.0, 3.0, (3, 3, 2))
    args = kernel_args(cfg, 5)
    workspace = sph.new_workspace(pos.shape[0])
    fresh = (pos.copy(), vel.copy())
    kept = (pos.copy(), vel.copy())
    for call in range(12):
        if call == 6:  # moved behind the workspace's back: the kept list must be rebuilt
            for p, _ in (fresh, kept):
                p[:] = np.clip(p + [0.3, -0.1], 0.0, 1.0)
        sph.step_swarm(fresh[0], fresh[1], field, *args)
        sph.step_swarm_in(kept[0], kept[1], field, *args, workspace)
        assert workspace[0][0] == 1  # a valid list is left for the next call
        assert np.array_equal(fresh[0], kept[0]) and np.array_equal(fresh[1], kept[1])
