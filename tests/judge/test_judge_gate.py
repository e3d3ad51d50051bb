"""The judge's gate and relevance backend on synthetic features with a known task space."""
import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray
from operators.common.relevance import TaskSpace
from operators.judge.backends import RelevanceJudge, parse_yes
from operators.judge.gate import gate
from operators.judge.operator import Judge
from operators.msgs import RGBD, FeatureMap, Intrinsics, Pose, TaskEmbedding


def _space(rng, D=16, d=4):
    comps = np.linalg.qr(rng.normal(size=(D, d)))[0].T.astype(np.float32)  # d×D orthonormal rows
    target = comps[0] / np.linalg.norm(comps[0])
    negs = np.stack([comps[1], comps[2]]).astype(np.float32)
    return TaskSpace(embedding=target, negatives=negs / np.linalg.norm(negs, axis=1, keepdims=True),
                     mean=np.zeros(D, np.float32), components=comps)


def _features(h, w, d, hot_box):
    f = np.zeros((h, w, d), np.float32)
    f[..., 1] = 1.0                       # background looks like a negative
    r0, r1, c0, c1 = hot_box
    f[r0:r1, c0:c1] = 0
    f[r0:r1, c0:c1, 0] = 1.0              # the target
    return f


def test_gate_masks_far_pixels_and_finds_the_target():
    rng = np.random.default_rng(0)
    ts = _space(rng)
    feats = _features(12, 16, 4, (4, 8, 10, 14))
    depth = np.full((48, 64), 2.0, np.float32)
    g = gate(feats, depth, ts, threshold=0.6, max_depth=3.0)
    assert g.hot_fraction == pytest.approx(16 / (12 * 16))
    assert g.valid_fraction == 1.0
    assert 40 <= g.peak_uv[0] < 56 and 16 <= g.peak_uv[1] < 32
    far = depth.copy()
    far[:, 32:] = 10.0                    # the target half is out of range
    g2 = gate(feats, far, ts, threshold=0.6, max_depth=3.0)
    assert g2.hot_fraction == 0.0 and g2.valid_fraction == pytest.approx(0.5)


def test_a_view_whose_best_match_lies_beyond_the_range_is_not_hot_yet():
    """A couch in range looks half like the cushion task, the cushion itself lies 1.5 m away:
    not done while the better match is further on; done once it is in range."""
    rng = np.random.default_rng(2)
    ts = _space(rng)
    f = _features(12, 16, 4, (6, 12, 0, 16))          # the cushion: bottom half of the view
    f[0:6] = 0
    f[0:6, :, 0] = 0.8                                 # the couch: the top half, mostly the target ...
    f[0:6, :, 1] = 0.6                                 # ... partly a negative
    depth = np.full((48, 64), 1.0, np.float32)         # the couch at 1.0 m ...
    depth[24:] = 1.5                                   # ... the cushion at 1.5 m
    rgb = np.zeros((48, 64, 3), np.uint8)
    g = gate(f, depth, ts, threshold=0.5, max_depth=1.2, look_depth=3.0)
    assert g.hot_fraction > 0.4 and g.best_is_beyond(0.02)
    blind = gate(f, depth, ts, threshold=0.5, max_depth=1.2)           # without look_depth
    assert blind.beyond_peak == float("-inf") and not blind.best_is_beyond(0.02)
    looking = RelevanceJudge(frames=1, beyond_margin=0.02)
    assert not looking.judge("t", g, rgb, None).done
    assert RelevanceJudge(frames=1).judge("t", blind, rgb, None).done   # the couch alone would have ended it
    assert np.isnan(g.rel[6:]).all() and not np.isnan(g.rel[:6]).any()  # the map returned is the range's
    assert g.hot_fraction == blind.hot_fraction and g.score == blind.score
    near = gate(f, np.full((48, 64), 1.0, np.float32), ts, threshold=0.5, max_depth=1.2, look_depth=3.0)
    assert not near.best_is_beyond(0.02) and looking.judge("t", near, rgb, None).done


def test_relevance_backend_needs_consecutive_hot_frames():
    rng = np.random.default_rng(1)
    ts = _space(rng)
    depth = np.full((48, 64), 2.0, np.float32)
    hot = gate(_features(12, 16, 4, (4, 8, 10, 14)), depth, ts, threshold=0.6)
    cold = gate(_features(12, 16, 4, (0, 0, 0, 0)), depth, ts, threshold=0.6)
    j = RelevanceJudge(frames=3)
    rgb = np.zeros((48, 64, 3), np.uint8)
    assert [j.judge("t", g, rgb, None).done for g in (hot, hot, cold, hot, hot)] == [False] * 5
    assert j.judge("t", hot, rgb, "cushion").done
    assert "cushion" in j.judge("t", hot, rgb, "cushion").description


def test_parse_yes():
    assert parse_yes("Yes, there are cushions on the couch.")
    assert parse_yes("**yes** the lot")
    assert not parse_yes("No. It is a corridor.")
    assert not parse_yes("")


def test_judge_operator_says_yes_once_with_evidence():
    rng = np.random.default_rng(2)
    ts = _space(rng)
    h = Harness(Judge, {"frames": 2, "threshold": 0.6, "max_depth": 2.3})   # the frames are 2 m deep
    task = TaskEmbedding(text="find it", backend="test", embedding=NDArray.of(ts.embedding),
                         negatives=NDArray.of(ts.negatives), pca_mean=NDArray.of(ts.mean),
                         pca_components=NDArray.of(ts.components))
    h.feed("task", task)
    intr = Intrinsics(fx=50, fy=50, cx=32, cy=24, width=64, height=48)
    for k in range(4):
        frame = RGBD(rgb=NDArray.of(np.full((48, 64, 3), 100, np.uint8)),
                     depth=NDArray.of(np.full((48, 64), 2.0, np.float32)), intrinsics=intr, pose=Pose())
        frame.header.stamp = 1000 + k
        fm = FeatureMap(features=NDArray.of(_features(12, 16, 4, (4, 8, 10, 14)).astype(np.float16)), dim=4, full_dim=16)
        fm.header.stamp = 1000 + k
        h.feed("rgbd", frame)
        h.feed("features", fm)
    verdicts = h.take("verdict")
    assert [v.done for v in verdicts] == [False, True]   # then silent: the task is done
    assert verdicts[1].evidence is not None and verdicts[1].task == "find it"


def test_the_judge_says_yes_only_going_to_or_at_the_planners_target():
    """With the planner's paths heard: hot frames far from the ends of the paths of the last at_target_s
    (a tree driven past on the way to the pier) are not a yes; the same frames near such an end are,
    even when the planner has just turned to a target farther off."""
    from operators.msgs import Path

    rng = np.random.default_rng(2)
    ts = _space(rng)
    h = Harness(Judge, {"frames": 2, "threshold": 0.6, "max_depth": 2.3})
    h.feed("task", TaskEmbedding(text="find it", backend="test", embedding=NDArray.of(ts.embedding),
                                 negatives=NDArray.of(ts.negatives), pca_mean=NDArray.of(ts.mean),
                                 pca_components=NDArray.of(ts.components)))
    intr = Intrinsics(fx=50, fy=50, cx=32, cy=24, width=64, height=48)
    stamp = [1000]

    def look(n):
        for _ in range(n):
            frame = RGBD(rgb=NDArray.of(np.full((48, 64, 3), 100, np.uint8)),
                         depth=NDArray.of(np.full((48, 64), 2.0, np.float32)), intrinsics=intr, pose=Pose())
            frame.header.stamp = fm_stamp = stamp[0] = stamp[0] + 1
            fm = FeatureMap(features=NDArray.of(_features(12, 16, 4, (4, 8, 10, 14)).astype(np.float16)), dim=4,
                            full_dim=16)
            fm.header.stamp = fm_stamp
            h.feed("rgbd", frame)
            h.feed("features", fm)
        return h.take("verdict")

    def plan(status, end, t_s=0.0):
        p = Path(points=NDArray.of(np.array([[0, 0, 0], [*end, 0]], np.float32)), status=status)
        p.header.stamp = int(t_s * 1e9)
        h.feed("plan", p)

    plan("ok", (120.0, 40.0))                       # on the way to a far target
    v = look(3)
    assert not any(x.done for x in v) and v[-1].description.startswith("not at a target")
    plan("none", (0.0, 0.0))
    assert not any(x.done for x in look(2))
    plan("ok", (3.5, 1.0), t_s=-11.0)               # a target just ahead, but longer ago than at_target_s
    assert not any(x.done for x in look(2))
    plan("explore", (3.5, 1.0), t_s=-5.0)           # ... a frontier 5 s ago, the planner since gone for a target
    plan("ok", (120.0, 40.0))
    assert [x.done for x in look(2)] == [True]


def test_range_gate_measures_along_the_ray():
    rng = np.random.default_rng(3)
    ts = _space(rng)
    feats = _features(12, 16, 4, (4, 8, 0, 4))            # the target at the left edge of the view
    depth = np.full((48, 64), 2.0, np.float32)
    # a wide lens: at the left edge the ray is ~1.5x longer than the z depth
    intr = (24.0, 24.0, 31.5, 23.5)
    assert gate(feats, depth, ts, threshold=0.6, max_depth=2.3).hot_fraction > 0
    g = gate(feats, depth, ts, threshold=0.6, max_depth=2.3, intrinsics=intr)
    assert g.hot_fraction == 0.0                           # 2 m deep but ~3 m away: out of range
    assert 0.0 < g.valid_fraction < 1.0                    # the centre of the view stays in range
    near = gate(feats, np.full((48, 64), 1.4, np.float32), ts, threshold=0.6, max_depth=2.3, intrinsics=intr)
    assert near.hot_fraction > 0
    with pytest.raises(ValueError):
        gate(feats, depth, ts, threshold=0.6, intrinsics=(0.0, 24.0, 31.5, 23.5))


def test_class_check_keeps_only_pixels_whose_nearest_class_the_task_names():
    """A feature between the target and another class can clear the threshold; with the class
    check it counts only if its nearest vocabulary class is one the task names."""
    import dataclasses

    from operators.common.relevance import task_classes
    rng = np.random.default_rng(3)
    ts = _space(rng)
    comps = ts.components
    target, other, wall = comps[0], comps[3], comps[1]
    vocab = np.stack([target, other, wall]).astype(np.float32)       # "chair", "counter", "wall"
    ts = dataclasses.replace(ts, vocabulary=vocab)
    feats = np.zeros((12, 16, 4), np.float32)
    feats[..., 1] = 1.0                                              # walls
    feats[2:6, 2:6, 0] = 1.0                                         # a chair: nearest class the target
    feats[2:6, 2:6, 1] = 0.0
    feats[8:12, 8:14, 0], feats[8:12, 8:14, 3] = 0.8, 1.0            # nearer "counter", close to the target
    feats[8:12, 8:14, 1] = 0.0
    depth = np.full((48, 64), 1.0, np.float32)
    cos_between = 0.8 / np.hypot(0.8, 1.0)                           # 0.62: above the threshold below
    plain = gate(feats, depth, ts, threshold=0.55, max_depth=3.0, mode="cosine")
    named = task_classes(ts, 0.55)
    assert list(named) == [0]                                        # the task names only "chair"
    checked = gate(feats, depth, ts, threshold=0.55, max_depth=3.0, mode="cosine", named_classes=named)
    assert cos_between > 0.55
    assert plain.hot_fraction == pytest.approx((16 + 24) / 192)
    assert checked.hot_fraction == pytest.approx(16 / 192)
    with pytest.raises(ValueError, match="vocabulary"):                # no vocabulary, no classes to name
        task_classes(dataclasses.replace(ts, vocabulary=None), 0.55)


def test_judge_operator_applies_the_class_check_from_the_tasks_vocabulary():
    """With ``class_check`` the judge reads the task's vocabulary once per task: a target whose
    nearest class the task does not name never makes it say yes; without the check it does."""
    rng = np.random.default_rng(2)
    ts = _space(rng)
    comps = ts.components
    # the hot box's features (comps[0]) are nearest the second class, which the task does not name
    # (cos 0.64 with the task, over the threshold; 0.89 with that class, whose own score is 0.57)
    vocab = np.stack([(comps[0] + 1.2 * comps[3]) / np.hypot(1.0, 1.2),
                      (comps[0] + 0.5 * comps[2]) / np.hypot(1.0, 0.5)]).astype(np.float32)
    intr = Intrinsics(fx=50, fy=50, cx=32, cy=24, width=64, height=48)
    done = {}
    for check in (False, True):
        h = Harness(Judge, {"frames": 2, "threshold": 0.6, "max_depth": 2.3, "mode": "cosine", "class_check": check})
        h.feed("task", TaskEmbedding(text="find it", backend="test", embedding=NDArray.of(vocab[0]),
                                     negatives=NDArray.of(ts.negatives), pca_mean=NDArray.of(ts.mean),
                                     pca_components=NDArray.of(comps), vocabulary=NDArray.of(vocab)))
        for k in range(3):
            frame = RGBD(rgb=NDArray.of(np.full((48, 64, 3), 100, np.uint8)),
                         depth=NDArray.of(np.full((48, 64), 2.0, np.float32)), intrinsics=intr, pose=Pose())
            frame.header.stamp = 1000 + k
            fm = FeatureMap(features=NDArray.of(_features(12, 16, 4, (4, 8, 10, 14)).astype(np.float16)), dim=4,
                            full_dim=16)
            fm.header.stamp = 1000 + k
            h.feed("rgbd", frame)
            h.feed("features", fm)
        done[check] = any(v.done for v in h.take("verdict"))
    assert done == {False: True, True: False}


def test_the_judge_tells_where_its_best_match_beyond_the_range_lies():
    """A couch in range, a cushion 1.5 m off (beyond the 1.2 m range): no yes, and the verdict
    carries the cushion's world point (the frame's pose: rotated 90° about z, at (1, 2, 0.8))."""
    ts = _space(np.random.default_rng(2))
    f = np.zeros((12, 16, 4), np.float32)
    f[..., 1] = 1.0                                    # background: a negative
    f[0:6, :, 1] = 0.6
    f[0:6, :, 0] = 0.8                                 # the couch (top half), partly the target
    f[8:10, 6:8] = 0
    f[8:10, 6:8, 0] = 1.0                              # the cushion: feature cells (8..9, 6..7)
    depth = np.full((48, 64), 1.0, np.float32)
    depth[24:] = 1.5
    h = Harness(Judge, {"frames": 1, "threshold": 0.5, "mode": "pairwise", "max_depth": 1.2, "look_depth": 3.0,
                        "flat_relief_m": 0.0})
    h.feed("task", TaskEmbedding(text="find cushions", embedding=NDArray.of(ts.embedding),
                                 negatives=NDArray.of(ts.negatives), pca_mean=NDArray.of(ts.mean),
                                 pca_components=NDArray.of(ts.components)))
    s = float(np.sin(np.pi / 4))
    pose = Pose(t=[1.0, 2.0, 0.8], q=[0.0, 0.0, s, s])
    intr = Intrinsics(fx=100, fy=100, cx=32, cy=24, width=64, height=48)

    def verdict(d, stamp):
        frame = RGBD(rgb=NDArray.of(np.zeros((48, 64, 3), np.uint8)), depth=NDArray.of(d), intrinsics=intr, pose=pose)
        fm = FeatureMap(features=NDArray.of(f.astype(np.float16)), dim=4, full_dim=16)
        frame.header.stamp = fm.header.stamp = stamp
        h.feed("rgbd", frame)
        h.feed("features", fm)
        return h.take("verdict")[-1]

    v = verdict(depth, 1)
    assert not v.done and v.sighting is not None and v.sighting_score > 0.5
    # the box's first cell samples image pixel (26, 34): camera (-0.09, 0.15, 1.5) -> world
    assert np.allclose(v.sighting, [1.0 - 0.15, 2.0 - 0.09, 0.8 + 1.5], atol=1e-3)
    near = verdict(np.full((48, 64), 1.0, np.float32), 2)   # all of it in range: a yes, nothing further on
    assert near.done and near.sighting is None

    def task(vocabulary):
        h.feed("task", TaskEmbedding(text=f"find cushions {len(vocabulary)}", embedding=NDArray.of(ts.embedding),
                                     negatives=NDArray.of(ts.negatives), pca_mean=NDArray.of(ts.mean),
                                     pca_components=NDArray.of(ts.components), vocabulary=NDArray.of(vocabulary)))

    task(np.stack([ts.embedding, ts.negatives[0]]))          # the cell's nearest class is the one the task names
    assert verdict(depth, 3).sighting is not None
    h.op.named_classes = np.array([1])                         # ... were it another (a wall read as the thing): none
    assert verdict(depth, 4).sighting is None
