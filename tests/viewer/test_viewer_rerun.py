"""Viewer: colours, the live operator (harness) and the offline MCAP -> .rrd converter."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.mcapio import McapReader
from atlas_flow.messages import Header, NDArray, decode, resolve_type
from operators.msgs import Odometry, Pose, Verdict
from operators.viewer.convert import convert_mcap
from operators.viewer.operator import Viewer
from operators.viewer.rerun_log import feature_colors, region_relevance, relevance_colors

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MISSION = os.path.join(ROOT, "tests", "data", "viewer_mission.mcap")
RERUN = os.path.join(os.path.dirname(sys.executable), "rerun")


def _verify_rrd(path: str) -> str:
    assert os.path.getsize(path) > 0
    if not os.path.exists(RERUN):
        return ""
    p = subprocess.run([RERUN, "rrd", "verify", path], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    s = subprocess.run([RERUN, "rrd", "stats", path], capture_output=True, text=True, timeout=60)
    return s.stdout + s.stderr


def test_relevance_colours_blue_low_red_high():
    c = relevance_colors(np.array([0.0, 0.5, 1.0, np.nan]))
    assert tuple(c[0]) == (0, 0, 255) and tuple(c[2]) == (255, 0, 0) and tuple(c[3]) == (128, 128, 128)
    assert c[1][0] > 0 and c[1][1] > 200                    # the middle is cyan-yellow
    flat = relevance_colors(np.array([0.3, 0.3]))
    assert (flat[0] == flat[1]).all()
    f = feature_colors(np.array([[0, 0, 0], [1, 2, 4]], np.float32))
    assert tuple(f[0]) == (0, 0, 0) and tuple(f[1]) == (255, 255, 255)


def test_regions_coloured_by_mean_relevance():
    from operators.msgs import RegionNode

    nodes = [RegionNode(id=0, submap_id=0, level=0, score=3.0, mean_score=0.2),
             RegionNode(id=1, submap_id=0, level=1, score=0.9, mean_score=0.9)]
    rel = region_relevance(nodes)
    assert list(rel) == [0.2, 0.9]                       # the parent's summed score would read as most relevant
    c = relevance_colors(rel)
    assert tuple(c[0]) == (0, 0, 255) and tuple(c[1]) == (255, 0, 0)
    legacy = [RegionNode(id=0, submap_id=0, level=1, score=0.1), RegionNode(id=1, submap_id=0, level=1, score=0.7)]
    assert list(region_relevance(legacy)) == [0.1, 0.7]


def test_viewer_operator_saves_an_rrd(tmp_path):
    out = str(tmp_path / "live.rrd")
    h = Harness(Viewer, {"save": out, "max_points": 50})
    for m in McapReader(MISSION).records():
        name = m.topic.rsplit("/", 1)[-1]
        if name in Viewer.inputs:
            h.feed(name, decode(resolve_type(m.channel.type_name), m.data))
    h.feed("odom", Odometry(header=Header(stamp=2_000_000_000), pose=Pose(), x=3.0, y=1.0, theta=0.5))
    h.feed("verdict", Verdict(header=Header(stamp=2_000_000_001), done=False, task="t", description="d"))
    counts = dict(h.op.logger.counts)
    h.close()
    assert counts["rgbd"] == 10 and counts["odom"] == 11 and counts["local_map"] == 4
    assert {"region_graph", "path", "trajectory", "verdict", "local_relevance", "submap"} <= set(counts)
    stats = _verify_rrd(out)
    if stats:
        for entity in ("world/map/gaussians", "world/regions", "world/plan/reference_path", "verdict"):
            assert entity in stats


def test_viewer_needs_somewhere_to_send(tmp_path):
    with pytest.raises(ValueError, match="nothing to do"):
        Harness(Viewer, {"save": ""})


def test_viewer_default_path_is_the_run_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_RUN_DIR", str(tmp_path / "runs" / "r1"))
    h = Harness(Viewer, {})
    h.feed("odom", Odometry(pose=Pose(), x=1.0))
    h.close()
    assert h.op.rrd_path == str(tmp_path / "runs" / "r1" / "viewer.rrd") and os.path.exists(h.op.rrd_path)


def test_gaussians_subsampled_with_colour_and_radius(tmp_path):
    import rerun as rr
    from operators.msgs import LocalMap
    from operators.viewer.rerun_log import RerunLogger

    rec = rr.RecordingStream("test")
    rec.set_sinks(rr.FileSink(str(tmp_path / "g.rrd")))
    lg = RerunLogger(rec, max_points=100)
    n = 1000
    pos = np.random.default_rng(0).random((n, 3)).astype(np.float32)
    lg.set_time(5)
    lg.local_map(LocalMap(positions=NDArray.of(pos), sigma=NDArray.of(np.full(n, 0.02, np.float32)),
                          opacity=NDArray.of(np.ones(n, np.float32)),
                          features=NDArray.of(np.random.default_rng(1).random((n, 24)).astype(np.float16))))
    rec.flush()
    rec.disconnect()
    assert lg.counts["local_map"] == 1
    stats = _verify_rrd(str(tmp_path / "g.rrd"))
    if stats:
        assert "world/map/gaussians" in stats


def test_view_command_converts_a_recording(tmp_path):
    out = str(tmp_path / "mission.rrd")
    p = subprocess.run([sys.executable, "-m", "operators.viewer.cli", "view", MISSION, "-o", out],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "rgbd 10" in p.stdout and "verdict 1" in p.stdout and "0 messages not drawn" in p.stdout
    _verify_rrd(out)
    counts = convert_mcap(MISSION, str(tmp_path / "only_odom.rrd"), topics=["sim/odom"])
    assert counts == {"odom": 10, "skipped": 0}


def _task_space_msg(dim_full: int = 8, dim: int = 4):
    """A task embedding in a small orthonormal PCA space: the task is the first basis axis."""
    from operators.msgs import TaskEmbedding

    comps = np.eye(dim_full, dtype=np.float32)[:dim]
    emb = np.zeros(dim_full, np.float32)
    emb[0] = 1.0
    return TaskEmbedding(header=Header(stamp=1), text="find cushions", backend="test", embedding=NDArray.of(emb),
                         negatives=NDArray.of(np.zeros((0, dim_full), np.float32)),
                         pca_mean=NDArray.of(np.zeros(dim_full, np.float32)), pca_components=NDArray.of(comps))


def test_heat_colours_are_on_a_fixed_scale_and_frontiers_border_unknown():
    from operators.viewer.rerun_log import frontier_cells, heat_colors

    c = heat_colors(np.array([0.0, 0.5, 1.0, 2.0, np.nan]))
    assert tuple(c[0]) == tuple(c[1]) == (0, 0, 255)          # at or below the scale's floor: blue
    assert tuple(c[2]) == tuple(c[3]) == (255, 0, 0)          # at or above its top: red
    assert tuple(c[4]) == (128, 128, 128)
    low_only = heat_colors(np.array([0.55, 0.6]))             # a frame of weak relevance is not stretched to red
    assert low_only[:, 0].max() < 100
    g = np.array([[0, 1, 1, 1],
                  [0, 1, 1, 1],
                  [2, 1, 1, 1]], np.uint8)
    f = frontier_cells(g)
    assert f[1, 1] and f[2, 1] and not f[1, 2] and not f[2, 0]   # occupied is never a frontier
    assert f[0, 3] and f[2, 3]                               # the grid's border is unknown beyond it


def test_viewer_draws_relevance_top_down_map_and_status(tmp_path):
    from operators.msgs import Coverage, FeatureMap, Intrinsics, MissionSummary, RGBD

    out = str(tmp_path / "layout.rrd")
    h = Harness(Viewer, {"save": out})
    h.feed("task", _task_space_msg())
    rgb = np.zeros((24, 32, 3), np.uint8)
    h.feed("rgbd", RGBD(header=Header(stamp=1_000), rgb=NDArray.of(rgb), depth=NDArray.of(np.ones((24, 32), np.float32)),
                        intrinsics=Intrinsics(fx=30, fy=30, cx=16, cy=12, width=32, height=24), pose=Pose()))
    feats = np.zeros((6, 8, 4), np.float16)
    feats[:, :4, 0] = 1.0                                     # left half: the task's direction
    feats[:, 4:, 1] = 1.0                                     # right half: orthogonal to it
    h.feed("features", FeatureMap(header=Header(stamp=2_000), features=NDArray.of(feats), dim=4, full_dim=8))
    grid = np.ones((10, 12), np.uint8)
    grid[:, 8:] = 0
    h.feed("coverage", Coverage(header=Header(stamp=3_000), origin=[-1.0, -1.0], resolution=0.25, grid=NDArray.of(grid)))
    h.feed("odom", Odometry(header=Header(stamp=4_000), pose=Pose(), x=0.0, y=0.0))
    h.feed("odom", Odometry(header=Header(stamp=5_000), pose=Pose(), x=3.0, y=4.0))
    h.feed("summary", MissionSummary(header=Header(stamp=6_000), task="find cushions", success=True, path_length_m=5.0,
                                     shortest_path_m=4.0, sp_pl=0.8))
    logger = h.op.logger
    assert logger.view_relevance == pytest.approx(1.0, abs=1e-3)   # the task's half is fully relevant
    assert logger.distance_m == pytest.approx(5.0)
    assert logger._to_map2d(np.array([[-1.0, -1.0]]))[0].tolist() == [0.0, 10.0]   # world origin cell, north up
    assert "success" in logger.summary and "find cushions" == logger.task_text
    counts = dict(logger.counts)
    h.close()
    assert {"task", "features", "coverage", "summary"} <= set(counts)
    stats = _verify_rrd(out)
    if stats:
        for entity in ("world/camera/image/relevance", "map2d/coverage", "map2d/path", "status", "world/robot/path",
                       "plots/distance_travelled_m"):
            assert entity in stats


def test_view_names_an_rrd_from_another_rerun_version(tmp_path, capsys):
    from operators.viewer.cli import main
    from operators.viewer.screenshot import rrd_version

    out = str(tmp_path / "now.rrd")
    h = Harness(Viewer, {"save": out})
    h.feed("odom", Odometry(header=Header(stamp=1), pose=Pose(), x=1.0))
    h.close()
    import rerun as rr
    assert rrd_version(out) == rr.__version__.split("+")[0].split("-")[0]
    old = tmp_path / "old.rrd"
    data = bytearray(open(out, "rb").read())
    data[5] = 20                                             # minor version 20: an older Rerun wrote it
    old.write_bytes(bytes(data))
    assert main(["view", str(old)]) == 2
    err = capsys.readouterr().err
    assert "written by Rerun 0.20." in err and "convert the run's MCAP again" in err
    (tmp_path / "junk.rrd").write_bytes(b"not a recording")
    assert main(["view", str(tmp_path / "junk.rrd")]) == 2
    assert "not a Rerun recording" in capsys.readouterr().err
