import numpy as np
import pytest

from operators.clusterer.scoring import Forest, compact_task_space
from operators.testing.submaps import SynthWorld
from operators.clusterer.tree import TreeParams, build_tree
from operators.common.relevance import TaskSpace, relevance

WORLD = SynthWorld.make(classes=8, seed=11)


def scene(classes, seed=0, n=400, offset=(0.0, 0.0)):
    """Objects of the given classes, 2 m apart on a line."""
    rng = np.random.default_rng(seed)
    pos = np.concatenate([np.array([offset[0] + 2.0 * k, offset[1], 0.5]) + rng.uniform(-0.2, 0.2, (n, 3))
                          for k in range(len(classes))])
    cls = np.repeat(classes, n)
    return pos.astype(np.float32), WORLD.features(rng, cls), cls


@pytest.mark.parametrize("mode", ["cosine", "pairwise"])
def test_compact_task_space_gives_the_same_relevance(mode):
    rng = np.random.default_rng(0)
    comps = np.linalg.qr(rng.normal(size=(384, 24)))[0].T.astype(np.float32)
    emb = rng.normal(size=384).astype(np.float32)
    neg = rng.normal(size=(4, 384)).astype(np.float32)
    task = TaskSpace(embedding=emb / np.linalg.norm(emb), negatives=neg / np.linalg.norm(neg, axis=1, keepdims=True),
                     mean=rng.normal(size=384).astype(np.float32), components=comps)
    small = compact_task_space(task)
    assert small.components.shape == (24, 30)
    x = rng.normal(size=(500, 24)).astype(np.float16)
    np.testing.assert_allclose(relevance(x, small, mode), relevance(x, task, mode), atol=2e-5)


def test_relevance_ordering_follows_the_prompt():
    pos, feat, cls = scene([2, 3, 4])
    tree = build_tree(pos, feat, TreeParams())
    forest = Forest("pairwise")
    forest.put(tree)
    member_cls = cls[tree.sample_index]
    own_class = np.full(tree.size, -1)
    for leaf in tree.leaves():
        own_class[leaf] = np.bincount(member_cls[tree.sample_leaf == leaf]).argmax()
    for target in (2, 3, 4):
        forest.set_task(WORLD.task(target))
        sc = forest.scores(0)
        leaves = tree.leaves()
        best = leaves[np.argmax(sc.score[leaves])]
        assert own_class[best] == target
        # every leaf of the named object outranks every other leaf
        hit = own_class[leaves] == target
        assert sc.score[leaves][hit].min() > sc.score[leaves][~hit].max()
        regions = tree.children(0)
        top = regions[np.argmax(sc.max_score[regions])]
        assert np.any(own_class[tree.children(top)] == target)


def test_scores_sum_up_the_tree_with_mean_and_max():
    pos, feat, _ = scene([2, 5, 6], seed=1)
    tree = build_tree(pos, feat, TreeParams())
    forest = Forest("pairwise")
    forest.put(tree)
    task = WORLD.task(5)
    forest.set_task(task)
    sc = forest.scores(0)
    leaves = tree.leaves()
    np.testing.assert_allclose(sc.score[leaves], relevance(tree.feature[leaves], task, "pairwise"), atol=1e-5)
    for node in range(tree.size):
        kids = tree.children(node)
        if kids.size:
            assert sc.score[node] == pytest.approx(sc.score[kids].sum(), rel=1e-5)
            assert sc.max_score[node] == pytest.approx(sc.max_score[kids].max())
            w = tree.count[kids]
            assert sc.mean_score[node] == pytest.approx((sc.mean_score[kids] * w).sum() / w.sum(), rel=1e-5)
    assert sc.score[0] == pytest.approx(sc.score[leaves].sum(), rel=1e-5)


def test_submap_utility_ranks_the_submap_holding_the_object():
    with_obj = build_tree(*scene([2, 7, 4], seed=2)[:2], TreeParams(), submap_id=1)
    without = build_tree(*scene([2, 6, 4], seed=3, offset=(0, 5))[:2], TreeParams(), submap_id=2)
    forest = Forest()
    forest.put(with_obj)
    forest.put(without)
    forest.set_task(WORLD.task(7))
    assert forest.scores(1).score[0] > forest.scores(2).score[0]
    assert forest.scores(1).max_score[0] > forest.scores(2).max_score[0]
    forest.set_task(WORLD.task(6))
    assert forest.scores(2).score[0] > forest.scores(1).score[0]


def test_retasking_changes_scores_not_trees():
    trees = [build_tree(*scene([2, 3, 4], seed=s, offset=(0, 4 * s))[:2], TreeParams(), submap_id=s) for s in range(3)]
    forest = Forest()
    for t in trees:
        forest.put(t)
    before = {s: {k: v.copy() for k, v in vars(forest.trees[s]).items() if isinstance(v, np.ndarray)} for s in range(3)}
    forest.set_task(WORLD.task(2))
    a = {s: forest.scores(s).score.copy() for s in range(3)}
    forest.set_task(WORLD.task(4))
    b = {s: forest.scores(s).score.copy() for s in range(3)}
    for s in range(3):
        assert forest.trees[s] is trees[s]
        for k, v in before[s].items():
            np.testing.assert_array_equal(getattr(forest.trees[s], k), v)
        assert not np.allclose(a[s], b[s])
        # same as a fresh forest scored for the second task only
    fresh = Forest()
    for t in trees:
        fresh.put(t)
    fresh.set_task(WORLD.task(4))
    for s in range(3):
        np.testing.assert_allclose(fresh.scores(s).score, b[s], rtol=1e-6)


def test_replace_remove_and_no_task():
    forest = Forest()
    t0 = build_tree(*scene([2, 3])[:2], TreeParams(), submap_id=4)
    forest.put(t0)
    assert np.all(forest.scores(4).score == 0)          # no task yet
    forest.set_task(WORLD.task(3))
    t1 = build_tree(*scene([3, 3, 3], seed=9)[:2], TreeParams(), submap_id=4)
    forest.put(t1)
    assert len(forest) == 1 and forest.scores(4).score.shape == (t1.size,)
    empty = build_tree(np.zeros((0, 3)), np.zeros((0, 24)), TreeParams(), submap_id=5)
    forest.put(empty)
    assert forest.scores(5).score[0] == 0.0
    forest.remove(4)
    assert list(forest.trees) == [5]
    with pytest.raises(ValueError, match="feature dim"):
        forest.put(build_tree(np.zeros((3, 3)), np.zeros((3, 8)), TreeParams(), submap_id=6))
    with pytest.raises(ValueError, match="mode"):
        Forest("dot")


def test_a_class_cap_bounds_every_leaf_and_what_sums_them_up():
    import dataclasses

    from operators.common.relevance import ClassCap

    pos, feat, _ = scene([2, 3], seed=2)
    tree = build_tree(pos, feat, TreeParams())
    forest = Forest("pairwise")
    forest.put(tree)
    task = WORLD.task(2)
    forest.set_task(task)
    plain = forest.scores(0)
    rng = np.random.default_rng(3)
    vocab = rng.normal(size=(5, task.embedding.shape[0])).astype(np.float32)
    full = dataclasses.replace(task, vocabulary=vocab / np.linalg.norm(vocab, axis=1, keepdims=True))
    forest.set_task(task, cap=ClassCap(full, np.full(5, 0.05)))     # no class named: each worth 0.05
    capped = forest.scores(0)
    assert plain.max_score[0] > 0.05 and capped.max_score[0] <= 0.05 + 1e-6
    assert np.all(capped.score <= plain.score + 1e-6)
