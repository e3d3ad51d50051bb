import numpy as np
import pytest
from scipy.cluster.hierarchy import cophenet, linkage
from scipy.spatial.distance import pdist, squareform

from operators.clusterer.linkage import average_linkage, cut_levels


def test_unit_sizes_match_scipy_average_linkage():
    x = np.random.default_rng(1).normal(size=(120, 3))
    d = pdist(x)
    ref = linkage(d, "average")
    ours = average_linkage(squareform(d))
    np.testing.assert_allclose(ours[:, 2], ref[:, 2], atol=1e-12)
    np.testing.assert_array_equal(ours[:, :2], ref[:, :2])
    np.testing.assert_array_equal(ours[:, 3], ref[:, 3])
    # scipy accepts it as a valid linkage
    np.testing.assert_allclose(cophenet(ours), cophenet(ref))


def test_weights_equal_duplicated_points():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(40, 2))
    reps = rng.integers(1, 5, 40)
    dup = np.repeat(x, reps, axis=0)
    ref = linkage(pdist(dup), "average")
    # merges among duplicates happen at distance 0 first; the rest must match the weighted run
    ours = average_linkage(squareform(pdist(x)), reps)
    np.testing.assert_allclose(ref[-39:, 2], ours[:, 2], atol=1e-12)


def test_cuts_are_nested_and_sized():
    x = np.random.default_rng(3).normal(size=(60, 3))
    z = average_linkage(squareform(pdist(x)))
    a, b, c = cut_levels(z, 60, [4, 20, 1])
    assert len(set(a)) == 4 and len(set(b)) == 20 and set(c) == {0}
    for lab in np.unique(b):
        assert len(set(a[b == lab])) == 1          # each fine cluster inside one coarse cluster
    # largest cluster first
    counts = np.bincount(a)
    assert list(counts) == sorted(counts, reverse=True)
    # k beyond the number of units is clamped
    (all_units,) = cut_levels(z, 60, [500])
    assert len(set(all_units)) == 60


def test_bad_input():
    with pytest.raises(ValueError, match="square"):
        average_linkage(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="sizes"):
        average_linkage(np.zeros((3, 3)), np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="non-finite"):
        average_linkage(np.full((2, 2), np.nan))
    assert average_linkage(np.zeros((1, 1))).shape == (0, 4)
