"""Rendering: identical first frames, labels that agree with the geometry, depth, culling."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from operators.sim.classes import CLASS_ID
from operators.sim.core import SimConfig, SimCore
from operators.sim.geometry import camera_pose
from operators.sim.groundtruth import view_pose
from operators.common.camera import PinholeCamera
from operators.sim.render import Renderer
from operators.sim.world import generate

W, H = 160, 120


@pytest.fixture(scope="module")
def indoor():
    return generate("indoor", 2, scale=0.4)


@pytest.fixture(scope="module")
def outdoor():
    return generate("outdoor", 1, scale=0.35)


@pytest.fixture(scope="module")
def indoor_renderer(indoor):
    r = Renderer(indoor, W, H)
    yield r
    r.close()


def _views(world):
    poses = [world.start]
    for cls in ("cushion", "couch", "plant", "minivan", "pier entrance", "bench"):
        p = view_pose(world, cls, 2.5)
        if p is not None:
            poses.append(p)
    return poses


def test_same_seed_gives_identical_first_frames():
    frames = []
    for _ in range(2):
        core = SimCore(generate("indoor", 7, scale=0.4), SimConfig(width=W, height=H))
        f = core.step().frames[0].frame
        frames.append(f)
        core.close()
    a, b = frames
    assert np.array_equal(a.rgb, b.rgb)
    assert np.array_equal(a.depth, b.depth)
    assert np.array_equal(a.labels, b.labels) and np.array_equal(a.instances, b.instances)
    assert a.rgb.std() > 5  # a real image, not a blank buffer


def _signed_distance(m, d, g: int, p: np.ndarray) -> float:
    """Signed distance from world point p to MuJoCo geom g (exact for box, cylinder, sphere;
    a first-order estimate for ellipsoids)."""
    local = d.geom_xmat[g].reshape(3, 3).T @ (p - d.geom_xpos[g])
    s = m.geom_size[g]
    t = m.geom_type[g]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        q = np.abs(local) - s
        return float(np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0.0))
    if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        q = np.array([np.hypot(local[0], local[1]) - s[0], abs(local[2]) - s[1]])
        return float(np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0.0))
    if t == mujoco.mjtGeom.mjGEOM_SPHERE:
        return float(np.linalg.norm(local) - s[0])
    if t == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        k = np.linalg.norm(local / s[:3])
        return float((k - 1.0) * s[:3].min())
    raise AssertionError(f"unexpected geom type {t}")


@pytest.mark.parametrize("which", ["indoor", "outdoor"])
def test_a_pixels_depth_lies_on_its_labelled_geom(which, indoor, outdoor, indoor_renderer):
    world = indoor if which == "indoor" else outdoor
    r = indoor_renderer if which == "indoor" else Renderer(outdoor, W, H)
    try:
        k = r.intrinsics
        rng = np.random.default_rng(0)
        checked, on_surface = 0, 0
        for pose in _views(world):
            R, t = camera_pose(pose[0], pose[1], pose[2], 0.8, math.radians(10), 0.15)
            f = r.render(R, t)
            # lookup tables: labels and instances are the class / instance of the hit geom
            hit = f.geom_ids >= 0
            assert np.array_equal(f.labels[hit], world.geom_class[f.geom_ids[hit]])
            assert np.array_equal(f.instances[hit], world.geom_instance[f.geom_ids[hit]])
            assert (f.labels[~hit] == CLASS_ID["sky"]).all()
            vs, us = np.nonzero(f.depth > 0)
            pick = rng.choice(len(vs), size=min(150, len(vs)), replace=False)
            for v, u in zip(vs[pick], us[pick]):
                z = float(f.depth[v, u])
                pc = np.array([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z])
                pw = R @ pc + t
                sd = _signed_distance(r.model, r.data, int(f.geom_ids[v, u]), pw)
                checked += 1
                on_surface += abs(sd) < 0.01 + 0.002 * z
        assert checked > 500
        assert on_surface / checked > 0.99, (on_surface, checked)
    finally:
        if r is not indoor_renderer:
            r.close()


def test_depth_is_metric_clipped_and_zero_on_sky(outdoor):
    with Renderer(outdoor, W, H, max_depth=5.0) as r:
        R, t = camera_pose(*outdoor.start[:2], outdoor.start[2], 0.8, math.radians(10), 0.15)
        f = r.render(R, t)
    assert f.depth.dtype == np.float32 and f.rgb.dtype == np.uint8
    assert f.depth.max() <= 5.0 and f.depth.min() >= 0.0
    sky = f.labels == CLASS_ID["sky"]
    assert sky.any() and (f.depth[sky] == 0).all()
    # flat ground straight ahead: the bottom row's depth matches the pinhole geometry
    k = r.intrinsics
    v = H - 1
    pitch = math.radians(10) + math.atan((v - k.cy) / k.fy)
    row = f.depth[v, W // 2 - 5:W // 2 + 5]
    # camera 0.8 m above z=0 (pavement top is 0.03 m): z_cam = h / sin(angle) * cos(angle - pitch0)
    h = 0.8 - 0.03
    expected = h / math.sin(pitch) * math.cos(pitch - math.radians(10))
    assert np.allclose(row, expected, rtol=0.03), (row, expected)


def test_culling_keeps_everything_near(outdoor):
    with Renderer(outdoor, W, H, cull=True) as rc, Renderer(outdoor, W, H, cull=False) as rn:
        for pose in _views(outdoor):
            R, t = camera_pose(pose[0], pose[1], pose[2], 0.8, math.radians(10), 0.15)
            a, b = rc.render(R, t), rn.render(R, t)
            near = (a.depth > 0) | (b.depth > 0)
            assert np.array_equal(a.labels[near], b.labels[near])
            assert np.allclose(a.depth[near], b.depth[near], atol=1e-4)
            assert a.drawn_geoms < b.drawn_geoms


def test_intrinsics_from_fovy():
    k = PinholeCamera.from_fovy(320, 240, 60.0)
    assert k.fx == pytest.approx(120 / math.tan(math.radians(30)))
    assert k.fy == k.fx and k.cx == 159.5 and k.cy == 119.5
    assert math.degrees(k.hfov) == pytest.approx(2 * math.degrees(math.atan(160 / k.fx)))
    with pytest.raises(ValueError):
        Renderer(generate("indoor", 0, scale=0.4), 4, 4)
