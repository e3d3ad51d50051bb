"""Honest sensing models: VIO-like drift (magnitude per distance), loop closures on revisits only,
stereo-like depth (noise grows with range², holes on low texture, at edges and out of range)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from operators.sim.depth_noise import StereoDepthParams, depth_std, stereo_depth
from operators.sim.kinematics import unicycle_step
from operators.sim.odometry import DriftingOdometry, DriftParams, _compose, _inverse

NO_CLOSURES = DriftParams(loop_closure_prob=0.0)


def drive(odo: DriftingOdometry, v: float, w: float, seconds: float, pose, dt: float = 0.01, t0_ns: int = 0):
    """Drive the truth and the estimate together; returns the true pose, time and closures."""
    x, y, th = pose
    t_ns = t0_ns
    closures = []
    for _ in range(int(round(seconds / dt))):
        odo.step(v, w, dt)
        x, y, th = unicycle_step(x, y, th, v, w, dt)
        t_ns += int(dt * 1e9)
        c = odo.maybe_close(t_ns, x, y, th)
        if c is not None:
            closures.append(c)
    return (x, y, th), t_ns, closures


def test_translation_drift_is_about_one_percent_of_the_distance():
    errs, yaws = [], []
    for seed in range(24):
        odo = DriftingOdometry(0.0, 0.0, 0.0, NO_CLOSURES, seed)
        (x, y, th), _, _ = drive(odo, 0.5, 0.0, 200.0, (0.0, 0.0, 0.0))      # 100 m straight
        errs.append(math.hypot(odo.x - x, odo.y - y) / 100.0)
        yaws.append(abs(odo.theta - th))
    mean = float(np.mean(errs))
    assert 0.004 < mean < 0.025, f"mean drift {mean:.2%} of the distance"
    assert max(errs) < 0.06
    # slow yaw drift: a few degrees over 200 s of driving at most
    assert np.degrees(np.mean(yaws)) < 3.0 and np.degrees(np.mean(yaws)) > 0.05


def test_standing_still_does_not_drift():
    odo = DriftingOdometry(1.0, 2.0, 0.5, NO_CLOSURES, 3)
    drive(odo, 0.0, 0.0, 30.0, (1.0, 2.0, 0.5))
    assert (odo.x, odo.y, odo.theta) == (1.0, 2.0, 0.5)


def test_drift_grows_with_distance_not_time():
    short, long = [], []
    for seed in range(16):
        a = DriftingOdometry(0.0, 0.0, 0.0, NO_CLOSURES, seed)
        (x, y, _), _, _ = drive(a, 0.5, 0.0, 40.0, (0.0, 0.0, 0.0))
        short.append(math.hypot(a.x - x, a.y - y))
        b = DriftingOdometry(0.0, 0.0, 0.0, NO_CLOSURES, seed)
        (x, y, _), _, _ = drive(b, 0.5, 0.0, 160.0, (0.0, 0.0, 0.0))
        long.append(math.hypot(b.x - x, b.y - y))
    assert np.mean(long) > 3.0 * np.mean(short)


def test_no_loop_closure_without_a_revisit():
    odo = DriftingOdometry(0.0, 0.0, 0.0, DriftParams(loop_closure_prob=1.0), 1)
    _, _, closures = drive(odo, 0.5, 0.0, 120.0, (0.0, 0.0, 0.0))     # 60 m straight on: never back
    assert closures == []


def test_a_revisit_brings_a_correction_back_to_the_old_error():
    # big drift, so the correction is visible; circles of radius 1 m (6.3 m a lap)
    p = DriftParams(v_scale_std=0.05, w_bias_std=0.02, loop_closure_prob=1.0, loop_min_travel_m=5.0,
                    loop_radius_m=0.5)
    odo = DriftingOdometry(0.0, 0.0, 0.0, p, 2)
    pose, t_ns, closures = drive(odo, 0.5, 0.5, 9.0, (0.0, 0.0, 0.0))   # 4.5 m: not far enough yet
    assert closures == []
    drifted = math.hypot(odo.x - pose[0], odo.y - pose[1])
    assert drifted > 0.01
    closures = []
    for _ in range(400):                                                # on, back to the start
        pose, t_ns, closures = drive(odo, 0.5, 0.5, 0.01, pose, t0_ns=t_ns)
        if closures:
            break
    assert len(closures) == 1
    c = closures[0]
    assert c.since_ns == 0                       # the place revisited: the start, seen at t = 0
    # at the start the estimate had no error: the closure puts the estimate back on the truth
    assert (odo.x, odo.y, odo.theta) == pytest.approx(pose, abs=1e-9)
    _, _, more = drive(odo, 0.5, 0.5, 2.0, pose, t0_ns=t_ns)
    assert more == []                            # one try per place spacing, no closure storm


def test_passing_an_earlier_runs_places_relocalises_into_its_frame(tmp_path):
    from operators.sim.checkpoint import CheckpointError, load_places, save_places

    drifty = DriftParams(v_scale_std=0.05, w_bias_std=0.002, loop_closure_prob=1.0)
    build = DriftingOdometry(0.0, 0.0, 0.0, drifty, 3)
    drive(build, 0.5, 0.0, 80.0, (0.0, 0.0, 0.0))                     # 40 m east, places every 2 m
    world = {"world": "outdoor", "seed": 2, "scale": 1.0}
    save_places(tmp_path / "places.json", build.places, world)
    prior = load_places(tmp_path / "places.json", world)
    assert [p.est for p in prior] == [p.est for p in build.places]
    with pytest.raises(CheckpointError, match="this sim runs"):
        load_places(tmp_path / "places.json", world | {"seed": 3})

    def along(prior_places):                  # a second run (another drift) along the same line
        odo = DriftingOdometry(0.0, 0.0, 0.0, drifty, 4)
        odo.prior = prior_places
        pose, _, corrections = drive(odo, 0.5, 0.0, 70.0, (0.0, 0.0, 0.0))
        return odo, pose, corrections

    alone, pose, none = along([])
    assert none == []                          # no revisit of its own
    odo, pose, corrections = along(prior)
    assert odo.relocalisations == len(corrections) > 10 and odo.closures == 0
    assert corrections[1].since_ns == corrections[0].stamp_ns   # each moves what came after the last
    # at 35 m this run's estimate has the error the build run's had there: it agrees with its map
    at = min(prior, key=lambda p: abs(p.true[0] - pose[0]))
    e = _compose(at.est, _inverse(at.true))
    theirs = _compose(e, pose)
    assert math.hypot(odo.x - theirs[0], odo.y - theirs[1]) < 0.15
    assert math.hypot(alone.x - theirs[0], alone.y - theirs[1]) > 0.5   # left alone, it drifts its own way


def test_stereo_noise_grows_with_the_square_of_range():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)      # textured everywhere
    p = StereoDepthParams(edge_px=0)
    fx = 138.6
    stds = []
    for z in (1.0, 2.0, 4.0):
        depth = np.full((120, 160), z, np.float32)
        out = stereo_depth(depth, rgb, fx, 10.0, p, np.random.default_rng(1))
        ok = out > 0
        assert ok.mean() > 0.95
        stds.append(float(np.std(out[ok] - z)))
        assert stds[-1] == pytest.approx(depth_std(z, fx, p), rel=0.15)
    assert stds[1] / stds[0] == pytest.approx(4.0, rel=0.15)
    assert stds[2] / stds[0] == pytest.approx(16.0, rel=0.15)


def test_stereo_holes_on_low_texture_at_edges_and_out_of_range():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    rgb[:, :40] = 128                                            # a plain wall on the left
    depth = np.full((120, 160), 2.0, np.float32)
    depth[:, 100:] = 3.0                                         # a depth edge at column 100
    depth[:10, :] = 7.0                                          # beyond the 5 m range ...
    depth[10:20, :] = 0.2                                        # ... and too close for stereo
    p = StereoDepthParams()
    out = stereo_depth(depth, rgb, 138.6, 5.0, p, np.random.default_rng(1))
    assert (out[:20] == 0).all()
    assert (out[30:, :30] == 0).all()                           # no texture, no depth
    assert (out[30:, 99:101] == 0).all()                         # holes either side of the edge
    mid = out[30:, 50:90]
    assert (mid > 0).mean() > 0.95 and (mid[mid > 0] <= 5.0).all()


def test_bad_sensing_params_are_rejected():
    with pytest.raises(ValueError, match="baseline_m"):
        StereoDepthParams(baseline_m=0.0).check()
    with pytest.raises(ValueError, match="loop_closure_prob"):
        DriftingOdometry(0.0, 0.0, 0.0, DriftParams(loop_closure_prob=1.5), 0)
    with pytest.raises(ValueError, match="differ in size"):
        stereo_depth(np.ones((4, 4), np.float32), np.zeros((5, 4, 3), np.uint8), 100.0, 5.0,
                     StereoDepthParams(), np.random.default_rng(0))
