"""The judge's ground memory: a place the robot stands on is confirmed from what it saw of it
before (the camera never sees ground within the judge's 1.2 m range)."""
import math

import numpy as np

from operators.common.camera import PinholeCamera
from operators.common.geometry import matrix_to_quat
from operators.judge.backends import RelevanceJudge
from operators.judge.gate import GateResult
from operators.judge.ground import GroundMemory
from operators.sim.geometry import camera_pose

CAM = PinholeCamera.from_fovy(320, 240, 60.0)     # the sim's robot camera
K = (CAM.fx, CAM.fy, CAM.cx, CAM.cy)
ALL = np.ones((60, 80), bool)                     # the 80×60 feature grid


def _ground_frame(x: float, height=0.8, pitch_deg=10.0, wall_at: float | None = None):
    """z depth of a flat ground (and optionally a wall across the view at x = wall_at) seen by the
    robot's camera at (x, 0) heading +x; returns depth, t, q."""
    R, t = camera_pose(x, 0.0, 0.0, height, math.radians(pitch_deg), 0.15)
    v, u = np.mgrid[0:CAM.height, 0:CAM.width]
    rays_c = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones_like(u, float)], -1)
    rays_w = rays_c @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(rays_w[..., 2] < 0, -t[2] / rays_w[..., 2], np.inf)     # z depth scale to the ground
        if wall_at is not None:
            sw = np.where(rays_w[..., 0] > 0, (wall_at - t[0]) / rays_w[..., 0], np.inf)
            s = np.minimum(s, sw)
    depth = np.where(np.isfinite(s) & (s < 5.0), s, 0.0).astype(np.float32)
    return depth, t, matrix_to_quat(R)


def test_the_camera_sees_no_ground_within_the_judges_range():
    depth, _, _ = _ground_frame(0.0)
    ray = depth * np.sqrt(1 + ((np.arange(320) - CAM.cx) / CAM.fx) ** 2 + ((np.arange(240)[:, None] - CAM.cy) / CAM.fy) ** 2)
    assert ray[depth > 0].min() > 1.2


def test_standing_on_ground_seen_hot_before():
    mem = GroundMemory()
    depth, t, q = _ground_frame(0.0)
    assert mem.add(ALL, ALL, depth, K, t, q) > 50       # every scored pixel matches the task
    here = mem.under(t[:2])
    assert here.seen == 0.0 and not here.hot_now        # it never saw where it stands
    ahead = mem.under((t[0] + 1.8, 0.0))                # two metres on: ground it saw
    assert ahead.seen > 0.9 and ahead.hot == 1.0 and ahead.hot_now
    # seen, but cold: not standing on the thing
    cold = GroundMemory()
    cold.add(ALL, ~ALL, depth, K, t, q)
    s = cold.under((t[0] + 1.8, 0.0))
    assert s.seen > 0.9 and s.hot == 0.0 and not s.hot_now
    # a wall is not ground: it is never remembered
    wall = GroundMemory()
    d, t2, q2 = _ground_frame(0.0, wall_at=1.5)
    wall.add(ALL, ALL, d, K, t2, q2)
    assert wall.under((t2[0] + 3.0, 0.0)).seen == 0.0


def test_the_relevance_judge_counts_standing_on_it_as_hot():
    mem = GroundMemory()
    depth, t, q = _ground_frame(0.0)
    mem.add(ALL, ALL, depth, K, t, q)
    nothing = GateResult(0.0, 0.0, 0.0, (0, 0), 0.0, np.full((60, 80), np.nan, np.float32))
    rgb = np.zeros((240, 320, 3), np.uint8)
    j = RelevanceJudge(frames=3)
    before = [j.judge("find the parking lot", nothing, rgb, None, mem.under(t[:2])).done for _ in range(3)]
    assert before == [False] * 3
    on = [j.judge("find the parking lot", nothing, rgb, None, mem.under((t[0] + 1.8, 0.0))) for _ in range(3)]
    assert [a.done for a in on] == [False, False, True]
    assert "standing on it" in on[-1].description


def test_the_judge_operator_says_yes_on_the_place_and_not_on_ground_nearer_another_class():
    """Through the operator: frames of a flat ground from the robot's camera, then the robot 1.8 m
    on.  Ground whose features are the task's class ends the task; ground that scores above the
    threshold but is nearer another class of the vocabulary (a road for "parking lot") does not."""
    from atlas_flow.harness import Harness
    from atlas_flow.messages import NDArray
    from operators.judge.operator import Judge
    from operators.msgs import RGBD, FeatureMap, Intrinsics, Pose, TaskEmbedding

    rng = np.random.default_rng(4)
    comps = np.linalg.qr(rng.normal(size=(16, 4)))[0].T.astype(np.float32)
    # the task names the first class only; the second (cos 0.58 with the task) is the road
    vocab = np.stack([comps[0], (comps[0] + 1.4 * comps[1]) / np.hypot(1.0, 1.4)]).astype(np.float32)
    task = TaskEmbedding(text="find the parking lot", backend="test", embedding=NDArray.of(comps[0]),
                         negatives=NDArray.of(comps[2:3]), pca_mean=NDArray.of(np.zeros(16, np.float32)),
                         pca_components=NDArray.of(comps), vocabulary=NDArray.of(vocab))
    intr = Intrinsics(fx=CAM.fx, fy=CAM.fy, cx=CAM.cx, cy=CAM.cy, width=320, height=240)
    lot = np.zeros((60, 80, 4), np.float32)
    lot[..., 0] = 1.0
    road = np.zeros((60, 80, 4), np.float32)
    road[..., 0], road[..., 1] = 1.0, 1.0       # cos 0.71 with the task: above 0.6, but nearer "road"
    done = {}
    for name, feats in (("lot", lot), ("road", road)):
        h = Harness(Judge, {"frames": 3, "threshold": 0.6, "mode": "cosine", "ground_memory": True})
        h.feed("task", task)
        for k, x in enumerate([0.0, 0.6, 1.2, 1.8, 1.8, 1.8, 1.8]):
            depth, t, q = _ground_frame(x)
            frame = RGBD(rgb=NDArray.of(np.zeros((240, 320, 3), np.uint8)), depth=NDArray.of(depth),
                         intrinsics=intr, pose=Pose(t=[float(v) for v in t], q=q))
            fm = FeatureMap(features=NDArray.of(feats.astype(np.float16)), dim=4, full_dim=16)
            frame.header.stamp = fm.header.stamp = 1000 + k
            h.feed("rgbd", frame)
            h.feed("features", fm)
        verdicts = h.take("verdict")
        done[name] = [v.done for v in verdicts]
        if name == "lot":
            said = next(v for v in verdicts if v.done)
    assert any(done["lot"]) and not any(done["lot"][:3])       # not before it drove onto what it saw
    assert "standing on it" in said.description
    assert not any(done["road"])
