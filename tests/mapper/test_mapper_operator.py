"""Mapper operator through the harness: sync, outputs, offload summaries, corrections, maps."""
import numpy as np
import pytest
import torch

from atlas_flow.harness import Harness
from atlas_flow.messages import Header, NDArray, Tick
from mapper_synth import camera, pose, render
from operators.mapper.geometry import matrix_to_tq
from operators.mapper.operator import Mapper
from operators.mapper.store import read_index
from operators.msgs import RGBD, FeatureMap, Intrinsics, Pose, PoseCorrection, TaskEmbedding

torch.set_num_threads(1)
CAM = camera(64, 48)
SEC = 10**9


def frame(T, stamp):
    rgb, depth, _, feats = render(T, CAM)
    t, q = matrix_to_tq(T)
    msg = RGBD(header=Header(stamp=stamp, frame_id="camera"), rgb=NDArray.of(rgb), depth=NDArray.of(depth),
               intrinsics=Intrinsics(fx=CAM.fx, fy=CAM.fy, cx=CAM.cx, cy=CAM.cy, width=CAM.width, height=CAM.height),
               pose=Pose(t=t, q=q))
    fm = FeatureMap(header=Header(stamp=stamp), features=NDArray.of(feats[::2, ::2].astype(np.float16)), dim=24, full_dim=384)
    return msg, fm


def params(**kw):
    base = {"width": 64, "height": 48, "iterations": 3, "max_depth": 8.0, "coverage_resolution": 0.5}
    return base | kw




def test_tick_maps_latest_synced_frame():
    h = Harness(Mapper, params(features="required"))
    f1, fm1 = frame(pose(-2.0, 0.0, 0.0), 1 * SEC)
    f2, fm2 = frame(pose(-2.0, 0.0, 0.2), 2 * SEC)
    h.feed("rgbd", f1, at_ns=SEC)
    h.feed("features", fm1, at_ns=SEC)
    h.feed("rgbd", f2, at_ns=2 * SEC)                   # its features have not arrived yet
    h.feed("tick", Tick(), at_ns=2 * SEC + 1)
    lm = h.take("local_map")
    assert len(lm) == 1 and lm[0].header.stamp == 1 * SEC
    pos, feats = lm[0].positions.array(), lm[0].features.array()
    assert pos.shape[1] == 3 and feats.shape == (pos.shape[0], 24) and feats.dtype == np.float16
    assert lm[0].colors.array().dtype == np.uint8 and lm[0].submap_ids == [0]
    # features were fitted: the box's Gaussians carry the box feature
    from mapper_synth import BOX, FEATS
    inbox = np.all((pos > BOX[0] - 0.03) & (pos < BOX[1] + 0.03), axis=1) & (pos[:, 2] > 0.1) & (pos[:, 2] < 0.95)
    assert inbox.sum() > 10
    assert np.abs(feats[inbox].astype(np.float32) - FEATS[5]).mean() < 0.05
    st = h.take("map_stats")[0]
    assert st.num_gaussians == pos.shape[0] and st.submaps_total == 1 and st.update_s > 0
    cov = h.take("coverage")[0]
    g = cov.grid.array()
    assert (g == 1).sum() > 5 and (g == 2).sum() > 5
    # the box (x 1.5..2.5, |y| < 0.5) is occupied, the floor in front of the camera is free
    cell = lambda x, y: g[int((y - cov.origin[1]) / cov.resolution), int((x - cov.origin[0]) / cov.resolution)]  # noqa: E731
    assert cell(1.6, 0.0) == 2 and cell(0.0, 0.0) == 1
    h.feed("tick", Tick(), at_ns=3 * SEC)               # nothing new: no second update
    assert not h.take("local_map")
    h.feed("features", fm2, at_ns=3 * SEC)              # the owed tick: mapped on arrival
    assert [m.header.stamp for m in h.take("local_map")] == [2 * SEC]
    h.feed("tick", Tick(), at_ns=3 * SEC + 1)
    h.feed("features", fm2, at_ns=3 * SEC + 2)          # owed once only, nothing new anyway
    assert not h.take("local_map")
    h.close()


def test_without_features_input_maps_colour_and_depth():
    h = Harness(Mapper, params())                        # features: auto, none ever arrive
    f, _ = frame(pose(-2.0, 0.0, 0.0), SEC)
    h.feed("rgbd", f, at_ns=SEC)
    h.feed("tick", Tick(), at_ns=SEC + 1)
    lm = h.take("local_map")[0]
    assert lm.positions.shape[0] > 100 and not lm.features.array().any()
    h.close()


def test_offload_sends_summary_and_correction_moves_anchors(tmp_path):
    h = Harness(Mapper, params(submap_radius=1.0, local_radius=2.5, summary_every=0, summary_samples=50,
                               host_budget_mb=0.0, disk_dir=str(tmp_path / "cache")))
    xs = [-3.0, -1.5, 0.0, 1.5]
    for i, x in enumerate(xs):
        f, fm = frame(pose(x, 0.0, 0.0), (i + 1) * SEC)
        h.feed("rgbd", f, at_ns=(i + 1) * SEC)
        h.feed("features", fm, at_ns=(i + 1) * SEC)
        h.feed("tick", Tick(), at_ns=(i + 1) * SEC + 1)
    summ = h.take("submap_summary")
    assert [s.submap_id for s in summ] == [0, 1]           # left R_map at x = 0 and x = 1.5
    s0 = summ[0]
    assert s0.positions.shape == [50, 3] and s0.features.shape == [50, 24] and s0.num_gaussians >= 50
    assert np.allclose(s0.anchor.t, [-3.0, 0.0, 1.0], atol=1e-6)
    st = h.take("map_stats")[-1]
    assert st.submaps_total == 4 and st.submaps_disk == 2 and st.submaps_local == 2
    # loop closure: everything estimated since stamp 3 s shifts by +0.5 m in y
    delta = Pose(t=[0.0, 0.5, 0.0], q=[0.0, 0.0, 0.0, 1.0])
    h.feed("pose_correction", PoseCorrection(since_stamp=3 * SEC, delta=delta), at_ns=5 * SEC)
    subs = h.op.mapper.store.submaps
    assert np.allclose(subs[1].anchor[:3, 3], [-1.5, 0.0, 1.0]) and np.allclose(subs[2].anchor[:3, 3], [0.0, 0.5, 1.0])
    h.close()


def test_save_on_exit_and_start_from_saved_map(tmp_path):
    out = tmp_path / "map"
    h = Harness(Mapper, params(save_map_on_exit=str(out)))
    rng = np.random.default_rng(0)
    comps = np.linalg.qr(rng.normal(size=(384, 24)))[0].T.astype(np.float32)
    emb = rng.normal(size=384).astype(np.float32)
    task = TaskEmbedding(text="red box", backend="test", embedding=NDArray.of(emb / np.linalg.norm(emb)),
                         negatives=NDArray.of(np.eye(384, dtype=np.float32)[:2]), pca_mean=NDArray.of(np.zeros(384, np.float32)),
                         pca_components=NDArray.of(comps))
    h.feed("task", task)
    f, fm = frame(pose(-2.0, 0.0, 0.0), SEC)
    h.feed("rgbd", f, at_ns=SEC)
    h.feed("features", fm, at_ns=SEC)
    h.feed("tick", Tick(), at_ns=SEC + 1)
    n = h.take("map_stats")[0].num_gaussians
    h.close()
    idx = read_index(out)
    assert idx["meta"]["task"]["text"] == "red box" and idx["meta"]["camera"]["width"] == 64
    assert sum(s["count"] for s in idx["submaps"]) == n
    h2 = Harness(Mapper, params(load_map=str(out)))
    f, fm = frame(pose(-2.0, 0.0, 0.1), 2 * SEC)
    h2.feed("rgbd", f, at_ns=2 * SEC)
    h2.feed("features", fm, at_ns=2 * SEC)
    h2.feed("tick", Tick(), at_ns=2 * SEC + 1)
    st = h2.take("map_stats")[0]
    assert st.submaps_total == 1 and st.num_gaussians >= 0.9 * n      # the saved map was reused
    assert h2.take("coverage")[0].grid.array().any()
    sent = h2.take("submap_summary")                                    # the clusterer learns the loaded map
    assert [m.submap_id for m in sent][:1] == [idx["submaps"][0]["id"]] and sent[0].num_gaussians > 0
    h2.feed("tick", Tick(), at_ns=3 * SEC)
    assert not h2.take("submap_summary")                                # once
    # a correction since the start moves what this run mapped, never the loaded map (its stamps
    # are another run's clock; it is the frame corrections align to)
    f, fm = frame(pose(4.0, 0.0, 0.0), 4 * SEC)
    h2.feed("rgbd", f, at_ns=4 * SEC)
    h2.feed("features", fm, at_ns=4 * SEC)
    h2.feed("tick", Tick(), at_ns=4 * SEC + 1)
    subs = h2.op.mapper.store.submaps
    loaded, new = idx["submaps"][0]["id"], max(subs)
    assert new != loaded and subs[loaded].fixed and not subs[new].fixed
    before = {i: s.anchor[:3, 3].copy() for i, s in subs.items()}
    delta = Pose(t=[0.0, 0.5, 0.0], q=[0.0, 0.0, 0.0, 1.0])
    h2.feed("pose_correction", PoseCorrection(since_stamp=0, delta=delta), at_ns=5 * SEC)
    assert np.allclose(subs[loaded].anchor[:3, 3], before[loaded])
    assert np.allclose(subs[new].anchor[:3, 3], before[new] + [0.0, 0.5, 0.0])
    h2.close()


def test_bad_params_are_reported():
    with pytest.raises(ValueError, match="features must be one of"):
        Harness(Mapper, params(features="sometimes"))


def test_correction_applies_to_buffered_frames():
    h = Harness(Mapper, params(features="none"))
    f, _ = frame(pose(-2.0, 0.0, 0.0), 5 * SEC)
    h.feed("rgbd", f, at_ns=5 * SEC)
    h.feed("pose_correction", PoseCorrection(since_stamp=4 * SEC, delta=Pose(t=[0.0, 0.0, 0.25])), at_ns=5 * SEC)
    h.feed("tick", Tick(), at_ns=5 * SEC + 1)
    kfs = h.op.mapper.store.submaps[0].keyframes
    assert np.allclose(kfs[-1][1][:3, 3], [-2.0, 0.0, 1.25])
    h.close()
