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
