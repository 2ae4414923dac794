"""The feature extractor's numba kernels (swarm_env.vision.kernels) against known answers."""

import numpy as np
import pytest

from swarm_env.vision import handgen
from swarm_env.vision.kernels import prune_spurs, thinning_table, walk_from_tip, zhang_suen_thin


def _full_scan_thinning(mask):
    """Zhang-Suen with Lu & Wang's B >= 3 as the papers state it, every pixel decided at once
    by whole-array operations each sub-iteration: an independent reference."""
    img = (mask != 0).astype(np.int64)
    while True:
        before = img.copy()
        for step in range(2):
            pad = np.pad(img, 1)
            h, w = img.shape
            # P2..P9: north, then clockwise
            p = [pad[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
                 for dr, dc in ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))]
            b = sum(p)
            a = sum((p[j] == 0) & (p[(j + 1) % 8] == 1) for j in range(8))
            if step == 0:
                rule = (p[0] * p[2] * p[4] == 0) & (p[2] * p[4] * p[6] == 0)
            else:
                rule = (p[0] * p[2] * p[6] == 0) & (p[0] * p[4] * p[6] == 0)
            img = img * ~((img == 1) & (b >= 3) & (b <= 6) & (a == 1) & rule)
        if np.array_equal(img, before):
            return img.astype(np.uint8)


def _framed(binary):
    out = np.zeros((binary.shape[0] + 2, binary.shape[1] + 2), np.uint8)
    out[1:-1, 1:-1] = binary
    return out


def test_thinning_table_holds_the_papers_conditions():
    table = thinning_table()
    assert table.shape == (2, 256) and table.dtype == np.bool_
    assert not table[:, 255].any() and not table[:, 0].any()  # interior and isolated pixels stay
    # an edge pixel with its two neighbours south of it and beside it (P4, P5, P6: east,
    # south-east, south): sub-iteration 1 deletes it (P4 P6 P8 = 0, P2 P4 P6 = 0)
    corner = (1 << 2) | (1 << 3) | (1 << 4)
    assert table[0, corner] and table[1, corner]
    # a pixel joining two parts (north and north-east against south: B = 3, A = 2) never goes
    bridge = (1 << 0) | (1 << 1) | (1 << 4)
    assert not table[:, bridge].any()
    # with the south neighbour moved beside the others (north, north-east, east: A = 1) it may
    assert table[1, (1 << 0) | (1 << 1) | (1 << 2)]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_outline_visits_give_the_full_scans_skeleton(seed):
    rng = np.random.default_rng(seed)
    masks = [_framed(h.silhouette[::2, ::2] > 0) for h in handgen.sample_set("dev", 6, seed, size=128)]
    masks += [_framed(rng.random((40, 50)) < p) for p in (0.3, 0.6, 0.9)]
    for mask in masks:
        np.testing.assert_array_equal(zhang_suen_thin(mask), _full_scan_thinning(mask))


def test_thin_shapes_have_known_skeletons():
    bar = _framed(np.ones((5, 30), bool))  # a 5-pixel bar thins to its middle row
    skel = zhang_suen_thin(bar)
    assert set(np.unique(skel)) <= {0, 1}
    rows, cols = np.nonzero(skel)
    assert set(rows) == {3} and cols.max() - cols.min() >= 24
    line = np.zeros((12, 12), np.uint8)
    line[6, 2:10] = 1  # already one pixel wide: nothing to remove but its end pixels' B < 3 keeps them
    np.testing.assert_array_equal(zhang_suen_thin(line), line)
    assert not zhang_suen_thin(np.zeros((6, 6), np.uint8)).any()


def _tee(spur: int) -> np.ndarray:
    """A skeleton: a horizontal ridge (row 10, columns 2-37) with a vertical side branch of
    ``spur`` pixels leaving it at column 20."""
    skel = np.zeros((40, 40), np.uint8)
    skel[10, 2:38] = 1
    skel[11:11 + spur, 20] = 1
    return skel


def test_prune_spurs_removes_the_traces_shorter_than_the_radius():
    dist = np.full((40, 40), 6.0, np.float32)  # the stroke's inscribed radius at the junction: 6 px
    short, long = _tee(4), _tee(12)
    pruned = prune_spurs(short, dist, 3.0)
    np.testing.assert_array_equal(pruned, _tee(0))  # the 4-pixel spur goes, the ridge stays whole
    np.testing.assert_array_equal(prune_spurs(long, dist, 3.0), long)  # a branch past the radius stays
    np.testing.assert_array_equal(prune_spurs(short, np.zeros_like(dist), 5.0), _tee(0))  # the floor
    np.testing.assert_array_equal(prune_spurs(short, np.zeros_like(dist), 4.0), short)
    line = np.zeros((9, 9), np.uint8)
    line[4, 1:8] = 1  # no junction: a lone stroke is no spur, however short
    np.testing.assert_array_equal(prune_spurs(line, np.full((9, 9), 9.0, np.float32), 3.0), line)


def test_walk_from_tip_stops_at_the_branch_and_not_in_a_hook():
    dist = np.zeros((40, 40), np.float32)
    dist[10, :] = np.arange(40, dtype=np.float32) / 4.0  # the ridge deepens toward the branch
    skel = _tee(12)
    walk = walk_from_tip(skel, dist, 10, 2, 0.1, 2, 100)
    assert tuple(walk[0]) == (10, 2) and abs(int(walk[-1][1]) - 20) <= 1 and set(walk[:, 0]) == {10}
    # A one-pixel hook at the start (the ragged cut end of an arm, row 11) that lies deeper than
    # the ridge: the walk takes the ridge, which leads on, rather than stopping in the hook.
    hooked = skel.copy()
    hooked[11, 2] = 1
    dist[11, 2] = 5.0
    walk = walk_from_tip(hooked, dist, 10, 2, 0.1, 2, 100)
    assert len(walk) > 10 and abs(int(walk[-1][1]) - 20) <= 1
