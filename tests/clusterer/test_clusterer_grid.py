import numpy as np
import pytest

from operators.clusterer.grid import bin_features, score_grid
from operators.testing.submaps import SynthWorld
from operators.common.relevance import relevance

WORLD = SynthWorld.make(classes=6, seed=5)


def test_binning_layout_band_and_weighted_means():
    pos = np.array([
        [0.03, 0.02, 0.5],     # cell (0, 0) once the origin snaps to (0, 0)
        [0.07, 0.08, 1.0],     # same cell
        [0.25, 0.01, 0.4],     # cell (row 0, col 2)
        [0.12, 0.31, 1.9],     # cell (row 3, col 1)
        [0.55, 0.55, 0.0],     # floor: out of the band
        [0.55, 0.55, 2.4],     # ceiling: out of the band
    ], np.float32)
    feat = np.eye(6, 4, dtype=np.float16)
    feat[1] = [0, 0, 0, 1]
    op = np.array([0.2, 0.6, 1, 1, 1, 1], np.float32)
    g = bin_features(pos, feat, op, resolution=0.1, z_band=(0.05, 2.0))
    assert g.origin == pytest.approx((0.0, 0.0))
    assert g.shape == (4, 3)
    assert list(g.cells) == [0, 2, 10]
    np.testing.assert_allclose(g.features[0], [0.25, 0, 0, 0.75])    # opacity-weighted mean
    np.testing.assert_array_equal(g.count, [2, 1, 1])
    np.testing.assert_allclose(g.weight, [0.8, 1, 1])


def test_origin_snaps_to_the_resolution():
    pos = np.array([[-3.27, 4.41, 1.0], [-2.0, 5.0, 1.0]], np.float32)
    g = bin_features(pos, np.ones((2, 3), np.float16), resolution=0.25)
    assert g.origin == pytest.approx((-3.5, 4.25))
    assert g.shape == (4, 7)


def test_scores_per_cell_match_the_shared_relevance_and_nan_when_empty():
    rng = np.random.default_rng(0)
    a = np.c_[rng.uniform(0, 0.1, (50, 2)), rng.uniform(0.2, 1.5, 50)]
    b = np.c_[rng.uniform(0.5, 0.6, (50, 2)), rng.uniform(0.2, 1.5, 50)]
    pos = np.concatenate([a, b]).astype(np.float32)
    feat = np.concatenate([WORLD.features(rng, np.full(50, 2)), WORLD.features(rng, np.full(50, 4))])
    g = bin_features(pos, feat, resolution=0.1)
    task = WORLD.task(4)
    s = score_grid(g, task, "pairwise")
    assert s.shape == g.shape and s.dtype == np.float32
    occupied = ~np.isnan(s)
    assert occupied.sum() == g.cells.size
    np.testing.assert_allclose(s.reshape(-1)[g.cells], relevance(g.features, task, "pairwise"), atol=1e-6)
    # the cell holding class 4 is the relevant one
    r_b, c_b = int((0.55 - g.origin[1]) / 0.1), int((0.55 - g.origin[0]) / 0.1)
    assert s[r_b, c_b] == np.nanmax(s)
    assert s[0, 0] < 0.5 < s[r_b, c_b]


def test_radius_empty_and_errors():
    pos = np.array([[0.0, 0.0, 1.0], [100.0, 0.0, 1.0]], np.float32)
    feat = np.ones((2, 3), np.float16)
    g = bin_features(pos, feat, center=(0.0, 0.0), radius=10.0)
    assert g.shape == (1, 1)
    empty = bin_features(pos, feat, z_band=(5.0, 6.0), center=(1.0, 2.0))
    assert empty.shape == (0, 0) and empty.features.shape == (0, 3)
    assert score_grid(empty, WORLD.task(1)).shape == (0, 0)
    with pytest.raises(ValueError, match="max_cells"):
        bin_features(pos, feat, resolution=0.001, max_cells=1000)
    with pytest.raises(ValueError, match="resolution"):
        bin_features(pos, feat, resolution=0.0)
    with pytest.raises(ValueError, match="opacity"):
        bin_features(pos, feat, np.ones(3))
