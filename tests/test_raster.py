"""swarm_env.raster's target-raster, cell-lookup and cost-matrix kernels against the numpy expressions
they replaced."""

import numpy as np
import pytest

from swarm_env import task
from swarm_env.raster import cell_shares, cell_values, squared_distances


@pytest.mark.parametrize("supersample", [1, 2, 3, 4, 7, 8, 9, 12, 17])
def test_cell_shares_has_the_bits_of_numpys_block_mean(supersample):
    """cell_shares sums in numpy's order (pairwise from 8 terms on), so the drawn targets keep the
    bits they had under fine.reshape(...).mean(axis=(1, 3)): random fractions, and the quantised
    values a linear warp of a 0 / 1 silhouette takes."""
    rng = np.random.default_rng(supersample)
    for trial in range(20):
        cells = int(rng.integers(3, 40))
        fine = rng.uniform(0.0, 1.0, (cells * supersample, cells * supersample)).astype(np.float32)
        if trial % 2:
            fine = (np.round(fine * 32) / 32).astype(np.float32)
        expected = fine.reshape(cells, supersample, cells, supersample).mean(axis=(1, 3))
        out = np.empty((cells, cells), np.float32)
        cell_shares(fine, supersample, out)
        assert out.dtype == expected.dtype and np.array_equal(out.view(np.uint32), expected.view(np.uint32))


def test_a_drawn_targets_raster_is_the_block_mean_of_its_warped_silhouette():
    """rasterise_target of a drawn target, recomputed through cv2 and numpy's block mean."""
    import cv2

    cfg = task.EnvConfig(randomize_pose=True)
    target = task.draw_target(cfg, np.random.default_rng(3))
    s, uc, vc, x0, y0 = target.transform
    cells, supersample = cfg.iou_cells, 4
    cell = cfg.box_size / (cells * supersample)
    inv = np.array([[cell / s, 0.0, uc + (0.5 * cell - x0) / s],
                    [0.0, cell / s, vc - (cfg.box_size - 0.5 * cell - y0) / s]])
    warped = cv2.warpAffine((target.silhouette > 127).astype(np.float32), inv, (cells * supersample,) * 2,
                            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT)
    expected = warped.reshape(cells, supersample, cells, supersample).mean(axis=(1, 3))[::-1].astype(np.float64)
    share = task.rasterise_target(target.silhouette, target.transform, cfg.box_size, cells, supersample)
    assert np.array_equal(share, expected)
    assert np.array_equal(share >= 0.5, target.mask)


def test_cell_values_reads_the_cells_numpys_index_arithmetic_picks():
    """cell_values against clip(astype(pos * cells / box)) and fancy indexing, the shaping
    potential's lookup before: positions inside, on the walls and on cell borders."""
    rng = np.random.default_rng(0)
    box, cells = 1.3, 49
    pos = rng.uniform(0.0, box, (5, 300, 2))
    pos[0, :50] = (np.arange(100).reshape(50, 2) % cells) * (box / cells)  # on cell borders
    pos[1, :4] = [[0.0, 0.0], [box, box], [0.0, box], [box, 0.0]]
    maps = rng.uniform(0.0, 9.0, (5, cells, cells)).astype(np.float32)
    index = np.clip((pos * (cells / box)).astype(np.int64), 0, cells - 1)
    expected = maps[np.arange(5)[:, None], index[..., 1], index[..., 0]]
    out = np.empty((5, 300), np.float32)
    cell_values(pos, maps, box, out)
    assert np.array_equal(out, expected)


def test_squared_distances_has_the_bits_of_numpys_cost_matrix():
    """The matching's cost matrix as ((pos[:, None] - sites[None]) ** 2).sum(axis=2) had it, byte for
    byte (so the assignment is the same): random points, sites on the IoU raster's cell centres
    (the goal sites), a site on a particle, and a one-by-one matrix."""
    rng = np.random.default_rng(0)
    box, cells = 1.3, 49
    for trial in range(30):
        n, m = (int(k) for k in rng.integers(1, 160, 2))
        pos = rng.uniform(0.0, box, (n, 2))
        sites = rng.uniform(0.0, box, (m, 2))
        if trial % 2:
            sites = (np.floor(sites * (cells / box)) + 0.5) * (box / cells)
        sites[0] = pos[0]
        expected = ((pos[:, None, :] - sites[None, :, :]) ** 2).sum(axis=2)
        got = squared_distances(pos, sites)
        assert got.shape == (n, m) and got.tobytes() == expected.tobytes()
    assert squared_distances(np.zeros((1, 2)), np.array([[3.0, 4.0]])).tolist() == [[25.0]]
