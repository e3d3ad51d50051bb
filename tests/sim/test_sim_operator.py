"""The Sim operator through the harness: sim time, rates, messages, drift, parameters."""
from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import Tick
from operators.msgs import Twist
from operators.sim.classes import CLASSES
from operators.common.geometry import quat_to_matrix as matrix_from_quat
from operators.sim.geometry import camera_pose
from operators.sim.kinematics import unicycle_step
from operators.sim.operator import Sim
from operators.sim.world import generate

SMALL = {"world": "indoor", "scale": 0.4, "seed": 3, "width": 64, "height": 48, "drive": "tick"}


def run(params: dict, ticks: int, cmd: tuple[float, float] | None = None) -> Harness:
    h = Harness(Sim, {**SMALL, **params})
    if cmd is not None:
        h.feed("cmd_vel", Twist(v=cmd[0], w=cmd[1]))
    for i in range(ticks):
        h.feed("tick", Tick(count=i))
    return h


def test_rates_and_clock_follow_sim_time():
    h = run({"camera_hz": 10, "odom_hz": 50, "physics_hz": 100, "tick_hz": 20}, ticks=20)
    try:
        clock = [m.header.stamp for m in h.outputs["clock"]]
        assert clock == [50_000_000 * (i + 1) for i in range(20)]
        frames = h.outputs["rgbd"]
        assert [f.header.stamp for f in frames] == [100_000_000 * i for i in range(10)]
        odom = h.outputs["odom"]
        assert [o.header.stamp for o in odom] == [20_000_000 * i for i in range(50)]
        f = frames[0]
        assert f.rgb.array().shape == (48, 64, 3) and f.rgb.array().dtype == np.uint8
        assert f.depth.array().dtype == np.float32 and f.depth.array().max() <= 5.0
        assert f.labels.array().shape == (48, 64) and f.instances.array().dtype == np.int32
        assert f.classes == list(CLASSES) and all(g.classes == list(CLASSES) for g in frames)
        assert f.intrinsics.width == 64 and f.intrinsics.cx == 31.5
    finally:
        h.close()


def test_real_time_factor_scales_sim_time_per_tick():
    h = run({"tick_hz": 20, "real_time_factor": 2.5}, ticks=8)
    try:
        assert h.outputs["clock"][-1].header.stamp == 1_000_000_000
    finally:
        h.close()


def test_cmd_vel_drives_the_exact_unicycle_and_rgbd_pose_is_the_camera():
    h = run({"tick_hz": 10, "physics_hz": 100, "odom_hz": 100, "camera_hz": 10}, ticks=10, cmd=(0.4, 0.3))
    try:
        w = h.op.world
        x, y, th = w.start
        for _ in range(100):
            x, y, th = unicycle_step(x, y, th, 0.4, 0.3, 0.01)
        h.feed("tick", Tick(count=99))   # the sample at t = 1 s is published on the next tick
        last = [o for o in h.outputs["odom"] if o.header.stamp == 1_000_000_000][0]
        assert (last.true_x, last.true_y, last.true_theta) == pytest.approx((x, y, th), abs=1e-9)
        assert (last.x, last.y, last.theta) == pytest.approx((x, y, th), abs=1e-9)   # no drift
        assert last.v == pytest.approx(0.4) and last.w == pytest.approx(0.3)
        f = [m for m in h.outputs["rgbd"] if m.header.stamp == 1_000_000_000][0]
        R, t = camera_pose(x, y, th, 0.8, math.radians(10), 0.15)
        assert np.allclose(f.pose.t, t, atol=1e-9)
        assert np.allclose(matrix_from_quat(f.pose.q), R, atol=1e-9)
    finally:
        h.close()


def test_drift_and_loop_closures():
    # circles of radius 0.5 m (3.1 m a lap): a revisit of the start after 2 m of travel closes the loop
    h = run({"drift": True, "loop_closure_prob": 1.0, "loop_radius_m": 0.4, "loop_min_travel_m": 2.0,
             "drift_w_bias_std": 0.05, "drift_v_scale_std": 0.05, "camera_hz": 2}, ticks=240, cmd=(0.3, 0.6))
    try:
        corr = h.outputs["pose_correction"]
        assert len(corr) >= 1
        c0 = corr[0]
        assert c0.since_stamp == 0                       # the place revisited: the start
        assert 8 * 10**9 < c0.header.stamp < 11 * 10**9  # about one lap in
        odom = h.outputs["odom"]
        drifted = [o for o in odom if 0 < o.header.stamp < c0.header.stamp]
        assert max(math.hypot(o.x - o.true_x, o.y - o.true_y) for o in drifted) > 1e-2
        # right after the closure the estimate is back on the truth (the start had no error)
        at = [o for o in odom if o.header.stamp >= c0.header.stamp][0]
        assert math.hypot(at.x - at.true_x, at.y - at.true_y) < 0.01
        # and the correction maps the drifted estimate onto the corrected one
        before = [o for o in odom if o.header.stamp < c0.header.stamp][-1]
        R = matrix_from_quat(c0.delta.q)
        moved = R[:2, :2] @ np.array([before.x, before.y]) + np.array(c0.delta.t[:2])
        assert np.allclose(moved, [before.true_x, before.true_y], atol=0.03)
    finally:
        h.close()


def test_stereo_depth_switch():
    clean = run({"camera_hz": 10}, ticks=2)
    noisy = run({"camera_hz": 10, "stereo_depth": True}, ticks=2)
    try:
        a = clean.outputs["rgbd"][0].depth.array()
        b = noisy.outputs["rgbd"][0].depth.array()
        assert a.shape == b.shape
        assert (b > 0).sum() < (a > 0).sum()              # holes
        both = (a > 0) & (b > 0)
        assert both.any() and not np.array_equal(a[both], b[both])   # noise
        assert np.abs(a[both] - b[both]).max() < 1.0
    finally:
        clean.close()
        noisy.close()


def test_max_sim_s_stops_and_explicit_start():
    h = run({"max_sim_s": 0.5, "tick_hz": 10}, ticks=5)
    try:
        assert h.ctx.stop_code == 0
    finally:
        h.close()
    x, y, _ = generate(SMALL["world"], SMALL["seed"], SMALL["scale"]).start
    h = Harness(Sim, {**SMALL, "start": [x + 0.3, y, 1.0]})
    h.feed("tick", Tick())
    assert h.outputs["odom"][0].true_x == x + 0.3 and h.outputs["odom"][0].true_theta == 1.0
    h.close()


def test_collisions_are_published():
    x, y, _ = generate(SMALL["world"], SMALL["seed"], SMALL["scale"]).start
    h = Harness(Sim, {**SMALL, "tick_hz": 10, "start": [x, y, math.pi], "camera_hz": 1})
    h.feed("cmd_vel", Twist(v=0.8, w=0.0))     # west along the corridor, into its end wall
    for i in range(100):
        h.feed("tick", Tick(count=i))
    try:
        hits = h.outputs["collisions"]
        assert len(hits) == 1 and hits[0].count == 1 and hits[0].what in ("wall", "plant")
        assert hits[0].x == pytest.approx(h.outputs["odom"][-1].true_x)
        assert hits[0].x < x - 0.5
        assert h.outputs["odom"][-1].v == 0.0
    finally:
        h.close()


def test_bad_parameters():
    with pytest.raises(ValueError):
        Harness(Sim, {**SMALL, "world": "moon"})
    with pytest.raises(ValueError):
        Harness(Sim, {**SMALL, "start": [-100.0, 0.0, 0.0]})
    with pytest.raises(ValueError):
        Harness(Sim, {**SMALL, "start": "somewhere"})
    with pytest.raises(msgspec.ValidationError):
        Harness(Sim, {**SMALL, "colour": "red"})


def test_wall_drive_paces_sim_time_by_the_real_time_factor():
    import time

    h = Harness(Sim, {**SMALL, "drive": "wall", "tick_hz": 20, "real_time_factor": 2.0, "camera_hz": 2})
    t0 = time.monotonic()
    time.sleep(1.0)
    h.close()
    wall = time.monotonic() - t0
    sim_s = h.outputs["clock"][-1].header.stamp / 1e9
    assert 1.0 <= sim_s <= 2.0 * wall + 0.2
    stamps = [m.header.stamp for m in h.outputs["clock"]]
    assert stamps == sorted(stamps) and stamps[0] == 100_000_000


def test_wall_drive_waits_for_the_paced_input():
    import time

    from operators.msgs import MapStats

    h = Harness(Sim, {**SMALL, "drive": "wall", "tick_hz": 20, "real_time_factor": 4.0, "camera_hz": 2,
                      "pace_lead_s": 1.0})
    try:
        time.sleep(1.0)                                   # nothing paced yet: at most the lead
        held = h.op.core.t_ns / 1e9
        assert 0.9 <= held <= 1.3, held
        time.sleep(0.3)
        assert h.op.core.t_ns / 1e9 == held               # ... and there it stays
        h.feed("pace", MapStats(header=msgspec.structs.replace(MapStats().header, stamp=2_000_000_000)))
        time.sleep(1.0)
        moved = h.op.core.t_ns / 1e9
        assert 2.9 <= moved <= 3.3, moved                 # caught up to 2 s + the lead, no further
        assert h.op.pace_waits_s > 0.5
    finally:
        h.close()
    # a pace source that falls silent is waited for pace_timeout_s, then the sim runs free
    h = Harness(Sim, {**SMALL, "drive": "wall", "tick_hz": 20, "real_time_factor": 4.0, "camera_hz": 2,
                      "pace_lead_s": 0.5, "pace_timeout_s": 0.5})
    try:
        time.sleep(1.5)
        assert h.op.core.t_ns / 1e9 > 2.0 and h.op._pace_lost
        h.feed("pace", MapStats(header=msgspec.structs.replace(MapStats().header, stamp=h.op.core.t_ns)))
        assert not h.op._pace_lost
    finally:
        h.close()
    with pytest.raises(ValueError):
        Harness(Sim, {**SMALL, "pace_lead_s": -1.0})


def test_a_runs_places_are_saved_at_the_end_and_a_later_run_relocalises_against_them(tmp_path):
    places = tmp_path / "places.json"
    h = run({"drift": True, "render": False, "tick_hz": 10, "save_places": str(places)}, ticks=60, cmd=(0.5, 0.0))
    h.close()                                          # 3 m driven: the start and a place every 2 m
    later = Harness(Sim, {**SMALL, "drift": True, "render": False, "prior_places": str(places)})
    try:
        assert [p.true for p in later.op.core.odo.prior][:1] == [later.op.core.odo.places[0].true]
        assert len(later.op.core.odo.prior) >= 2
    finally:
        later.close()
    with pytest.raises(Exception, match="this sim runs"):        # another world's places are refused
        Harness(Sim, {**SMALL, "seed": 4, "drift": True, "render": False, "prior_places": str(places)})
