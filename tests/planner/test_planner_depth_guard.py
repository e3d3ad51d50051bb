"""The local planner's depth guard: thin things the map does not hold (a pole, a door leaf seen
edge-on) are avoided from the camera's depth alone. Depth images are ray-cast here against
exact shapes (a vertical cylinder, a box) over a floor plane."""
import math

import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray
from operators.common.geometry import matrix_to_quat
from operators.msgs import RGBD, Intrinsics, LocalGoal, LocalMap, Pose
from operators.planner.collision import CollisionModel, GaussianIndex
from operators.planner.depth_guard import DepthGuardConfig, DepthObstacles
from operators.planner.local_operator import LocalPlanner
from planner_msgs import odom

NS = 1_000_000_000
W, H, F = 320, 240, 277.0
CAM_Z = 0.5
# camera looking along world +x: camera x (right) = world -y, y (down) = world -z, z (forward) = world +x
R_WC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _rays(x0, y0, yaw):
    u, v = np.meshgrid(np.arange(W) + 0.0, np.arange(H) + 0.0)
    d_cam = np.stack([(u - W / 2) / F, (v - H / 2) / F, np.ones_like(u)], -1)       # z = 1: depth = t
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = Rz @ R_WC
    return np.array([x0, y0, CAM_Z]), d_cam @ R.T, R


def render(shapes, x0=0.0, y0=0.0, yaw=0.0, max_depth=5.0):
    """Depth (z in the camera frame, 0 = nothing within max_depth) of the floor and the shapes:
    ("cyl", cx, cy, radius, height) or ("box", x0, x1, y0, y1, height)."""
    o, d, R = _rays(x0, y0, yaw)
    t = np.full(d.shape[:2], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        floor = -o[2] / d[..., 2]
        t = np.where((floor > 0), np.minimum(t, floor), t)
        for sh in shapes:
            if sh[0] == "cyl":
                _, cx, cy, r, hgt = sh
                ox, oy = o[0] - cx, o[1] - cy
                a = d[..., 0] ** 2 + d[..., 1] ** 2
                b = 2 * (ox * d[..., 0] + oy * d[..., 1])
                c = ox * ox + oy * oy - r * r
                disc = b * b - 4 * a * c
                hit = (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a)
                z = o[2] + hit * d[..., 2]
                ok = (disc >= 0) & (hit > 0) & (z >= 0) & (z <= hgt)
                t = np.where(ok, np.minimum(t, hit), t)
            else:
                _, bx0, bx1, by0, by1, hgt = sh
                lo = (np.array([bx0, by0, 0.0]) - o) / d
                hi = (np.array([bx1, by1, hgt]) - o) / d
                tmin = np.nanmax(np.minimum(lo, hi), -1)
                tmax = np.nanmin(np.maximum(lo, hi), -1)
                ok = (tmax >= tmin) & (tmin > 0)
                t = np.where(ok, np.minimum(t, tmin), t)
    depth = np.where(np.isfinite(t) & (t <= max_depth), t, 0.0).astype(np.float32)   # ray z-component is 1
    return depth, Pose(t=[float(o[0]), float(o[1]), float(o[2])], q=matrix_to_quat(R))


INTR = Intrinsics(fx=F, fy=F, cx=W / 2, cy=H / 2, width=W, height=H)
POLE = ("cyl", 1.5, 0.0, 0.03, 1.2)                          # a 6 cm pole 1.5 m ahead
LEAF = ("box", 1.2, 2.0, -0.02, 0.02, 2.0)                   # a door leaf 4 cm thick, edge towards the robot


def _cells(shapes, **kw):
    g = DepthObstacles(DepthGuardConfig(**kw))
    depth, pose = render(shapes)
    return g.add(0.0, depth, INTR, pose), g


def test_a_thin_pole_becomes_obstacle_points_and_the_floor_does_not():
    cells, _ = _cells([POLE])
    assert len(cells) > 0
    d = np.hypot(cells[:, 0] - 1.5, cells[:, 1])
    assert d.max() < 0.06 + 0.05                             # every point is on the pole (within a cell)
    floor_only, _ = _cells([])
    assert len(floor_only) == 0
    model = CollisionModel(r0=0.1, c=1.5, delta=1e-3, r_star=1.0)
    index = GaussianIndex(cells, np.full(len(cells), 0.03), model)
    assert not index.safe(np.array([[1.5, 0.0], [1.2, 0.0]])).any()
    assert index.safe(np.array([[1.5, 0.8], [0.5, 0.0]])).all()


def test_a_door_leaf_seen_edge_on_is_an_obstacle():
    cells, _ = _cells([LEAF])
    assert len(cells) > 0
    assert np.hypot(cells[:, 0] - 1.2, cells[:, 1]).min() < 0.06   # its near edge is seen
    assert (np.abs(cells[:, 1]) < 0.08).all()


def test_isolated_speckles_are_no_obstacle_and_old_frames_are_forgotten():
    depth, pose = render([])
    noisy = depth.copy()
    k = np.arange(12)
    noisy[40 + 4 * (k % 3), 16 + 24 * k] = 0.6 + 0.15 * k     # single wrong pixels, far apart, in the upper half
    g = DepthObstacles(DepthGuardConfig(min_hits=2))
    assert len(g.add(0.0, noisy, INTR, pose)) == 0
    pole_depth, _ = render([POLE])
    g.add(1.0, pole_depth, INTR, pose)
    assert len(g.points(2.0)) > 0 and len(g.points(1.0 + 3.01)) == 0


def test_bad_depth_guard_settings_are_refused():
    with pytest.raises(ValueError):
        DepthGuardConfig(stride=0)
    with pytest.raises(ValueError):
        DepthGuardConfig(z_min=1.0, z_max=0.5)


def _far_wall_map():
    """A map that knows only a wall 6 m ahead (the pole is not in it)."""
    y = np.linspace(-3, 3, 61)
    pts = np.stack([np.full_like(y, 6.0), y, np.full_like(y, 0.5)], 1)
    n = len(pts)
    return LocalMap(positions=NDArray.of(pts.astype(np.float32)), sigma=NDArray.of(np.full(n, 0.03, np.float32)),
                    opacity=NDArray.of(np.ones(n, np.float32)), features=NDArray.of(np.zeros((n, 2), np.float16)))


@pytest.mark.parametrize("shape", [POLE, LEAF], ids=["pole", "door-leaf"])
def test_the_local_planner_reroutes_around_what_only_depth_shows(shape):
    h = Harness(LocalPlanner, {})
    h.feed("odom", odom(0.0, 0.0))
    h.feed("local_map", _far_wall_map())
    h.feed("local_goal", LocalGoal(x=3.0, y=0.0, status="ok"))
    straight = h.take("trajectory")[-1].states.array()
    assert np.abs(straight[:, 1]).max() < 0.1                # the map is empty: straight through the thing
    depth, pose = render([shape])
    h.feed("rgbd", RGBD(rgb=NDArray.of(np.zeros((H, W, 3), np.uint8)), depth=NDArray.of(depth), intrinsics=INTR,
                        pose=pose), at_ns=NS // 5)
    assert h.op.depth_stops == 1
    tr = h.take("trajectory")[-1]
    st = tr.states.array()
    cells = h.op.depth.points(0.2)
    model = CollisionModel(r0=0.1, c=1.5, delta=1e-3, r_star=1.0)
    seen = GaussianIndex(cells, np.full(len(cells), 0.03), model)
    assert seen.safe(st[:, :2]).all()                        # the new plan keeps its distance ...
    assert tr.status in ("ok", "blocked")
    if tr.status == "ok":
        assert np.abs(st[:, 1]).max() > 0.2                  # ... by going round


def test_the_guard_can_be_switched_off():
    h = Harness(LocalPlanner, {"depth_guard": False})
    h.feed("odom", odom(0.0, 0.0))
    h.feed("local_map", _far_wall_map())
    h.feed("local_goal", LocalGoal(x=3.0, y=0.0, status="ok"))
    depth, pose = render([POLE])
    h.feed("rgbd", RGBD(rgb=NDArray.of(np.zeros((H, W, 3), np.uint8)), depth=NDArray.of(depth), intrinsics=INTR,
                        pose=pose), at_ns=NS // 5)
    assert h.op.depth is None and h.op.depth_stops == 0
