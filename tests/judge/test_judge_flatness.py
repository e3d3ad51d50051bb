"""Hot pixels on the view's dominant plane (operators/judge/flatness.py, gate flat_relief_m)."""
import numpy as np

from operators.judge.flatness import on_dominant_plane, plane_distance
from operators.judge.gate import cell_points


def wall_points(n: int = 60, depth: float = 0.8, noise: float = 0.004, seed: int = 1) -> np.ndarray:
    """A wall facing the camera at ``depth`` m, slightly tilted, with depth noise."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(-0.5, 0.5, n), np.linspace(-0.4, 0.4, n))
    z = depth + 0.2 * x + rng.normal(0, noise, x.shape)
    return np.stack([x, y, z], -1).reshape(-1, 3)


def test_plane_distance_finds_the_wall():
    p = wall_points()
    dist, support = plane_distance(p)
    assert support > 0.95 and np.median(dist) < 0.005


def test_hot_patch_on_the_wall_is_flat_and_a_cushion_in_front_is_not():
    p = wall_points()
    hot = np.zeros(len(p), bool)
    hot[1000:1100] = True                      # a patch of the wall's texture read as the target
    assert on_dominant_plane(p, hot)[hot].all()
    q = p.copy()
    q[hot, 2] -= 0.12                          # a 12 cm cushion in front of the wall
    assert not on_dominant_plane(q, hot).any()


def test_no_dominant_plane_explains_nothing_away():
    rng = np.random.default_rng(0)
    p = rng.uniform([-1, -1, 0.5], [1, 1, 1.2], (2000, 3))      # clutter
    hot = np.ones(len(p), bool)
    assert not on_dominant_plane(p, hot).any()
    assert not on_dominant_plane(p[:2], hot[:2]).any()          # too few points for a plane


def test_cell_points_back_project_the_sampled_pixels():
    z = np.full((60, 80), 2.0, np.float32)
    pts = cell_points(z, (240, 320), (200.0, 200.0, 160.0, 120.0))
    assert pts.shape == (60, 80, 3)
    assert np.allclose(pts[..., 2], 2.0)
    # the cell sampling the centre column 162 (cells sample their centres): x = (162 - 160) / 200 * 2
    assert np.isclose(pts[30, 40, 0], (162 - 160) / 200 * 2)


def test_a_plane_that_is_mostly_hot_is_the_target_itself():
    p = wall_points()                          # the front of a refrigerator filling the view
    hot = np.zeros(len(p), bool)
    hot[: int(0.8 * len(p))] = True
    assert not on_dominant_plane(p, hot).any()


def _judge_says_yes(relief_in_front: float, surface: list[bool], flat_relief_m: float = 0.03) -> bool:
    """The judge operator on three frames of a wall 0.8 m ahead with a patch of target features,
    the patch ``relief_in_front`` metres in front of the wall."""
    from atlas_flow.harness import Harness
    from atlas_flow.messages import NDArray
    from operators.judge.operator import Judge
    from operators.msgs import RGBD, FeatureMap, Intrinsics, Pose, TaskEmbedding

    D, d = 16, 4
    comps = np.linalg.qr(np.random.default_rng(0).normal(size=(D, d)))[0].T.astype(np.float32)
    target = comps[0] / np.linalg.norm(comps[0])
    negs = np.stack([comps[1], comps[2]]).astype(np.float32)
    vocab = np.stack([target, comps[1]]).astype(np.float32)     # class 0: the target; class 1: "wall"
    h = Harness(Judge, {"frames": 2, "threshold": 0.6, "max_depth": 1.2, "mode": "cosine",
                        "flat_relief_m": flat_relief_m})
    h.feed("task", TaskEmbedding(text="find it", backend="test", embedding=NDArray.of(target),
                                 negatives=NDArray.of(negs), pca_mean=NDArray.of(np.zeros(D, np.float32)),
                                 pca_components=NDArray.of(comps), vocabulary=NDArray.of(vocab),
                                 vocabulary_surface=surface))
    intr = Intrinsics(fx=50, fy=50, cx=32, cy=24, width=64, height=48)
    depth = np.full((48, 64), 0.8, np.float32)
    depth[16:32, 40:56] -= relief_in_front
    feats = np.zeros((12, 16, d), np.float32)
    feats[..., 1] = 1.0
    feats[4:8, 10:14] = 0
    feats[4:8, 10:14, 0] = 1.0
    for k in range(3):
        frame = RGBD(rgb=NDArray.of(np.full((48, 64, 3), 100, np.uint8)), depth=NDArray.of(depth),
                     intrinsics=intr, pose=Pose())
        frame.header.stamp = 1000 + k
        fm = FeatureMap(features=NDArray.of(feats.astype(np.float16)), dim=d, full_dim=D)
        fm.header.stamp = 1000 + k
        h.feed("rgbd", frame)
        h.feed("features", fm)
    return any(v.done for v in h.take("verdict"))


def test_the_judge_operator_ignores_a_flat_patch_for_a_thing_and_not_for_a_surface():
    assert not _judge_says_yes(0.0, [False, True])              # a patch of the wall: no
    assert _judge_says_yes(0.12, [False, True])                 # a thing 12 cm in front of it: yes
    assert _judge_says_yes(0.0, [True, True])                   # the task names a surface: no check
    assert _judge_says_yes(0.0, [])                             # no surface list: no check
    assert _judge_says_yes(0.0, [False, True], flat_relief_m=0.0)   # switched off
