import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from operators.testing.submaps import SynthWorld, synthetic_submap
from operators.clusterer.tree import Tree, TreeParams, build_tree

WORLD = SynthWorld.make(classes=8, seed=3)
METHODS = ["micro", "exact"]


def level_of_samples(tree: Tree, level: int) -> np.ndarray:
    node = tree.sample_leaf.astype(np.int64)
    while np.any(tree.level[node] > level):
        node = np.where(tree.level[node] > level, tree.parent[node], node)
    return node


def blob(rng, center, n, spread=0.15):
    return np.asarray(center) + rng.uniform(-spread, spread, (n, 3))


def three_objects(seed=0, n=500):
    rng = np.random.default_rng(seed)
    pos = np.concatenate([blob(rng, c, n) for c in ([0, 0, 0.5], [2, 0, 0.5], [0, 2, 0.5])])
    obj = np.repeat([0, 1, 2], n)
    feat = WORLD.features(rng, obj + 2)
    return pos.astype(np.float32), feat, obj


def pure(labels, truth):
    return all(len(set(truth[labels == v])) == 1 for v in np.unique(labels))


@pytest.mark.parametrize("method", METHODS)
def test_three_separated_objects_get_separate_leaves_and_regions(method):
    pos, feat, obj = three_objects()
    tree = build_tree(pos, feat, TreeParams(method=method))
    leaves = level_of_samples(tree, 2)
    regions = level_of_samples(tree, 1)
    assert pure(leaves, obj) and pure(regions, obj)
    # each object is one region or more, and 3 objects with root degree 4 use all 4 regions
    assert (tree.level == 1).sum() == 4
    # leaf positions are the centroids of their members
    for leaf in tree.leaves():
        np.testing.assert_allclose(tree.position[leaf], pos[tree.sample_index][tree.sample_leaf == leaf].mean(0),
                                   atol=1e-5)


def same_place_two_features(seed=0, n=800):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 1.0, (2 * n, 3)).astype(np.float32)   # both objects fill the same box
    obj = np.repeat([0, 1], n)
    return pos, WORLD.features(rng, obj + 2), obj


@pytest.mark.parametrize("method", METHODS)
def test_colocated_objects_are_separated_only_with_semantic_weight(method):
    pos, feat, obj = same_place_two_features()
    two = dict(max_depth=2, max_leaves=2, root_degree=2, method=method)
    split_sem = level_of_samples(build_tree(pos, feat, TreeParams(lambda_sem=1.0, **two)), 1)
    split_geo = level_of_samples(build_tree(pos, feat, TreeParams(lambda_sem=0.0, **two)), 1)
    assert pure(split_sem, obj)
    # purely spatial split: both halves hold both objects in similar shares
    for v in np.unique(split_geo):
        share = obj[split_geo == v].mean()
        assert 0.3 < share < 0.7
    # with the default tree every leaf is pure only when λ > 0
    sem = build_tree(pos, feat, TreeParams(lambda_sem=1.0, method=method))
    geo = build_tree(pos, feat, TreeParams(lambda_sem=0.0, method=method))
    assert pure(level_of_samples(sem, 2), obj)
    leaves_geo = level_of_samples(geo, 2)
    mixed = [v for v in np.unique(leaves_geo) if len(set(obj[leaves_geo == v])) > 1]
    assert len(mixed) > 0.5 * len(np.unique(leaves_geo))


def test_micro_tree_close_to_dense_tree_on_a_room():
    from sklearn.metrics import adjusted_rand_score
    sub = synthetic_submap(WORLD, n=3000, seed=4)
    raw = build_tree(sub.positions, sub.features, TreeParams(min_unit_samples=1))
    dense = build_tree(sub.positions, sub.features, TreeParams(method="exact"))
    # the approximation alone: leaf cut agrees about as well as dense trees on resamples do (~0.8)
    assert adjusted_rand_score(level_of_samples(dense, 2), level_of_samples(raw, 2)) > 0.7
    # with absorption no leaf is a lone floater and leaves stay object-pure
    micro = build_tree(sub.positions, sub.features, TreeParams())
    assert micro.count[micro.leaves()].min() >= 3
    truth = sub.instance[micro.sample_index]
    lab = level_of_samples(micro, 2)
    keep = truth >= 0
    agree = sum(np.bincount(truth[keep][lab[keep] == v]).max() for v in np.unique(lab[keep]))
    assert agree / keep.sum() > 0.95


def test_sampling_and_world_offsets():
    sub = synthetic_submap(WORLD, n=4000, seed=5, origin=(500.0, -300.0))
    tree = build_tree(sub.positions, sub.features, TreeParams(samples=1000), submap_id=7)
    assert tree.submap_id == 7 and tree.sample_index.size == 1000 and tree.count[0] == 1000
    np.testing.assert_allclose(tree.position[0], sub.positions[tree.sample_index].mean(0), atol=1e-3)
    again = build_tree(sub.positions, sub.features, TreeParams(samples=1000), submap_id=7)
    np.testing.assert_array_equal(tree.sample_index, again.sample_index)   # deterministic
    np.testing.assert_array_equal(tree.parent, again.parent)


def test_empty_and_tiny_submaps():
    empty = build_tree(np.zeros((0, 3)), np.zeros((0, 24)), TreeParams())
    assert empty.size == 1 and empty.count[0] == 0 and list(empty.leaves()) == [0]
    one = build_tree(np.ones((1, 3)), np.ones((1, 24)), TreeParams())
    assert one.depth == 3 and one.leaves().size == 1 and one.count[0] == 1
    five = build_tree(np.random.default_rng(0).normal(size=(5, 3)), np.ones((5, 24)), TreeParams())
    assert five.leaves().size == 5 and (five.level == 1).sum() == 4


def test_bad_input_and_params():
    with pytest.raises(ValueError, match="N×3"):
        build_tree(np.zeros((4, 2)), np.zeros((4, 8)))
    with pytest.raises(ValueError, match="features"):
        build_tree(np.zeros((4, 3)), np.zeros((5, 8)))
    with pytest.raises(ValueError, match="finite"):
        build_tree(np.full((4, 3), np.nan), np.zeros((4, 8)))
    with pytest.raises(ValueError, match="lambda"):
        build_tree(np.zeros((4, 3)), np.zeros((4, 8)), TreeParams(lambda_sem=-1))
    with pytest.raises(ValueError, match="method"):
        build_tree(np.zeros((4, 3)), np.zeros((4, 8)), TreeParams(method="ward"))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(0, 300), depth=st.integers(1, 4), leaves=st.integers(1, 30),
       degree=st.integers(1, 6), lam=st.sampled_from([0.0, 0.5, 3.0]), method=st.sampled_from(METHODS),
       target=st.integers(3, 80), samples=st.integers(1, 400), scale=st.sampled_from([0.01, 1.0, 50.0]),
       seed=st.integers(0, 2**16))
def test_limits_always_hold(n, depth, leaves, degree, lam, method, target, samples, scale, seed):
    rng = np.random.default_rng(seed)
    pos = rng.normal(scale=scale, size=(n, 3))
    if n and seed % 3 == 0:
        pos[: n // 2] = pos[0]                       # duplicates
    feat = rng.normal(size=(n, 6)).astype(np.float16)
    p = TreeParams(samples=samples, lambda_sem=lam, max_depth=depth, max_leaves=leaves, root_degree=degree,
                   method=method, micro_clusters=target, feature_codes=4)
    t = build_tree(pos, feat, p)
    s = min(n, samples)
    assert t.depth <= depth
    lv = t.leaves()
    assert lv.size <= leaves
    if depth >= 2:
        assert t.children(0).size <= degree
    assert t.count[0] == s and t.sample_index.size == s
    # structure: root first, parents one level up, siblings contiguous, counts add up
    assert t.parent[0] == -1 and t.level[0] == 0
    for node in range(1, t.size):
        assert t.level[t.parent[node]] == t.level[node] - 1
    for node in range(t.size):
        kids = t.children(node)
        if kids.size:
            assert np.all(np.diff(kids) == 1)
            assert t.count[kids].sum() == t.count[node]
            assert np.all(t.count[kids] > 0)
    if s:
        assert set(np.unique(t.sample_leaf)) == set(lv)
        np.testing.assert_array_equal(np.bincount(t.sample_leaf, minlength=t.size)[lv], t.count[lv])
        assert np.all(t.level[lv] == t.depth - 1)
    assert np.all(t.extent >= 0)
