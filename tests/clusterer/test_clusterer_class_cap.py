"""The class cap: a feature nearest a class the task does not name scores no more than that class
itself (a street that reads 1.0 for "find the parking lot" is a road)."""
import numpy as np

from operators.clusterer.grid import GridFeatures, score_grid
from operators.common.relevance import ClassCap, TaskSpace, class_scores, relevance


def _task():
    rng = np.random.default_rng(5)
    comps = np.linalg.qr(rng.normal(size=(16, 4)))[0].T.astype(np.float32)
    # class 0: the task's own ("parking lot"); class 1: "road", cos 0.58 with the task; class 2: far off
    vocab = np.stack([comps[0], (comps[0] + 1.4 * comps[1]) / np.hypot(1.0, 1.4), comps[3]]).astype(np.float32)
    return TaskSpace(embedding=comps[0], negatives=comps[2:3], mean=np.zeros(16, np.float32), components=comps,
                     vocabulary=vocab), comps


def test_a_feature_nearer_an_unnamed_class_scores_at_most_that_class():
    task, _ = _task()
    cap = ClassCap.of(task, 0.76)
    own = class_scores(task)
    assert np.isinf(cap.caps[0]) and cap.caps[1] == own[1] < 0.76
    lot = np.array([1.0, 0.0, 0.0, 0.0], np.float32)          # compressed coordinates
    street = np.array([1.0, 1.0, 0.0, 0.0], np.float32)       # above the tier, but nearer "road"
    feats = np.stack([lot, street])
    rel = relevance(feats, task, "calibrated")
    capped = cap.apply(rel, feats)
    assert rel[1] > 0.7 and capped[0] == rel[0] and np.isclose(capped[1], own[1])
    assert cap.apply(np.zeros(0, np.float32), np.zeros((0, 4), np.float32)).size == 0


def test_the_local_grid_takes_the_cap():
    task, _ = _task()
    cap = ClassCap.of(task, 0.76)
    feats = np.array([[1.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]], np.float32)
    grid = GridFeatures((0.0, 0.0), 0.1, (1, 2), np.array([0, 1]), feats, np.ones(2, np.float32), np.ones(2, np.int64))
    plain, capped = score_grid(grid, task, "calibrated"), score_grid(grid, task, "calibrated", cap)
    assert capped[0, 0] == plain[0, 0] and capped[0, 1] < plain[0, 1]


def test_a_surface_named_beside_an_object_is_where_not_what():
    """"inspect road blockage": the barrier and the road both score above the tier; the road is a
    surface, so only the barrier is named, and a road feature stays below the target tier."""
    task, comps = _task()
    import dataclasses

    from operators.common.relevance import task_classes
    # class 1 made as relevant as the task's own: named as well, until it is a surface beside an object
    vocab = task.vocabulary.copy()
    vocab[1] = (comps[0] + 0.2 * comps[1]) / np.hypot(1.0, 0.2)
    both = dataclasses.replace(task, vocabulary=vocab)
    assert class_scores(both)[1] >= 0.76 and set(task_classes(both, 0.76)) == {0, 1}
    road = dataclasses.replace(both, surface=np.array([False, True, False]))
    assert list(task_classes(road, 0.76)) == [0]
    cap = ClassCap.of(road, 0.76)
    street = np.array([[1.0, 0.2, 0.0, 0.0]], np.float32)
    assert relevance(street, road, "calibrated")[0] >= 0.76 > cap.apply(relevance(street, road, "calibrated"), street)[0]
    # a task naming only surfaces (a parking lot, a pier's entrance) keeps them
    lot = dataclasses.replace(both, surface=np.array([True, True, False]))
    assert set(task_classes(lot, 0.76)) == {0, 1}
