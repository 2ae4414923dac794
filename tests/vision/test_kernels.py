"""The feature extractor's numba kernels (swarm_env.vision.kernels) against known answers."""

import numpy as np
import pytest

from swarm_env.vision import handgen
from swarm_env.vision.kernels import thinning_table, zhang_suen_thin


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
