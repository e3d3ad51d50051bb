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


# ---- runtime plots, evaluation-only distance, progress

def _write_sim_recording(path, xy, *, graph_text: str, prompt: str = "find cushions", stats: bool = True) -> None:
    """A small recording of a 'sim run': true positions along ``xy``, the task, node stats."""
    from atlas_flow.mcapio import META_RUN, McapSink
    from atlas_flow.messages import NodeStats, attachment_for, encode
    from operators.msgs import TaskPrompt

    sink = McapSink(path)
    sink.add_metadata(META_RUN, {"graph_name": "g", "graph_text": graph_text})
    sink.write("atlas/g/mission/task", encode(TaskPrompt(header=Header(stamp=1), text=prompt)),
               attachment_for(TaskPrompt), log_time=1)
    for i, (x, y) in enumerate(xy):
        stamp = (i + 1) * 500_000_000
        odom = Odometry(header=Header(stamp=stamp), pose=Pose(), x=x + 0.3, y=y, true_x=x, true_y=y)   # drifted estimate
        sink.write("atlas/g/sim/odom", encode(odom), attachment_for(Odometry), log_time=stamp + 1)
        if stats:
            st = NodeStats(header=Header(stamp=stamp), node="mapper", cpu_percent=50.0 + i, period_s=1.0)
            sink.write("atlas/g/mapper/_stats", encode(st), attachment_for(NodeStats), log_time=stamp + 2)
    sink.close()


SIM_GRAPH = """name: g
nodes:
  - id: sim
    operator: operators.sim.operator:Sim
    params: {world: indoor, seed: 0, scale: 0.4}
"""


def test_view_plots_node_cpu_and_the_evaluation_only_distance_to_target(tmp_path):
    from operators.sim import groundtruth as gt

    gtd = gt.TargetDistance("indoor", 0, 0.4)
    world = gtd.world
    path = gt.shortest_path(world, world.start[:2], gt.targets_for("find cushions"))
    pts = np.asarray(path.points)[:, :2]
    xy = [(float(p[0]), float(p[1])) for p in pts[np.linspace(0, len(pts) - 1, 8).astype(int)]]
    rec = tmp_path / "run" / "mission.mcap"
    rec.parent.mkdir()
    _write_sim_recording(str(rec), xy, graph_text=SIM_GRAPH)
    notes: list[str] = []
    counts = convert_mcap(str(rec), str(tmp_path / "run.rrd"), notes=notes)
    assert counts["node_stats"] == 8 and counts["odom"] == 8
    assert counts["eval_distance"] == 8                         # one per 0.5 s of sim time (>= 0.25 s apart)
    assert notes == ["distance to target: evaluation only (ground truth of the indoor seed 0 scale 0.4 world "
                     "from the recorded graph)"]
    gtd.set_task("find cushions")
    d = [gtd(x, y) for x, y in xy]
    assert d[-1] < d[0] and d[-1] < 2.0                        # the ground-truth path ends near a cushion
    stats = _verify_rrd(str(tmp_path / "run.rrd"))
    if stats:
        assert "plots/cpu/mapper" in stats and "plots/eval/distance_to_target" in stats

    # the sim's own log line (what it really ran with, --set overrides included) wins over the graph file
    other = tmp_path / "other" / "mission.mcap"
    (other.parent / "logs").mkdir(parents=True)
    (other.parent / "logs" / "sim.log").write_text(
        "INFO sim: sim world {'kind': 'indoor', 'seed': 0, 'scale': 0.4, 'geoms': 10}\n")
    _write_sim_recording(str(other), xy, graph_text=SIM_GRAPH.replace("world: indoor", "world: outdoor"))
    notes = []
    assert convert_mcap(str(other), str(tmp_path / "other.rrd"), notes=notes)["eval_distance"] == 8
    assert notes[0].endswith("indoor seed 0 scale 0.4 world from logs/sim.log)")

    # a world the true path does not fit (it runs through occupied cells) is not plotted
    rr_, cc_ = np.nonzero(world.occupancy)
    spec = world.grid
    walls = [(float(spec.origin[0] + (c + 0.5) * spec.resolution), float(spec.origin[1] + (r + 0.5) * spec.resolution))
             for r, c in zip(rr_[::max(1, len(rr_) // 8)][:8], cc_[::max(1, len(cc_) // 8)][:8])]
    bad = tmp_path / "bad.mcap"
    _write_sim_recording(str(bad), walls, graph_text=SIM_GRAPH)
    notes = []
    assert "eval_distance" not in convert_mcap(str(bad), str(tmp_path / "bad.rrd"), notes=notes)
    assert len(notes) == 1 and notes[0].startswith("distance to target: not shown (the true path does not fit the "
                                                   "indoor seed 0 scale 0.4 world from the recorded graph")


def test_view_without_ground_truth_still_opens_with_a_note(tmp_path, capsys):
    from operators.viewer.cli import main

    out = tmp_path / "m.rrd"
    assert main(["view", MISSION, "-o", str(out)]) == 0        # the CI recording: no true positions, no _stats
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == "distance to target: not shown (no ground-truth positions in this recording)"
    _verify_rrd(str(out))
    rec = tmp_path / "nograph.mcap"
    _write_sim_recording(str(rec), [(1.0, 1.0), (1.5, 1.0)], graph_text="", stats=False)
    notes: list[str] = []
    counts = convert_mcap(str(rec), str(tmp_path / "n.rrd"), notes=notes)
    assert "eval_distance" not in counts and counts["odom"] == 2
    assert notes == ["distance to target: not shown (no simulator world in this recording or beside it)"]


def test_sim_world_from_log_and_graph():
    from operators.sim.groundtruth import sim_world_from_graph, sim_world_from_log

    line = ("INFO sim: sim world {'kind': 'indoor', 'seed': 6, 'scale': 1.0, 'geoms': 963, "
            "'building_m': (49.1, 20.2)}")
    assert sim_world_from_log("INFO other: hi\n" + line) == {"kind": "indoor", "seed": 6, "scale": 1.0}
    assert sim_world_from_log("INFO sim: no world here") is None
    g = "name: g\nx: &w {world: outdoor, seed: 4}\nnodes:\n  - id: s\n    operator: operators.sim.operator:Sim\n" \
        "    params: {<<: *w, scale: 0.5}\n"
    assert sim_world_from_graph(g) == {"kind": "outdoor", "seed": 4, "scale": 0.5}
    assert sim_world_from_graph("nodes: [{id: a, operator: x:Y}]") is None
    assert sim_world_from_graph(":\n  - [") is None


def test_progress_bar_on_a_terminal_and_lines_in_a_log():
    import io

    from atlas_flow.progress import Progress, progress

    tty = io.StringIO()
    with Progress(4, "fit PCA", unit="frames", stream=tty, tty=True) as bar:
        bar.update(note="a")
        bar.set(2)
    out = tty.getvalue()
    assert out.startswith("\r\x1b[2Kfit PCA  [" + "#" * 6 + "-" * 18 + "]   25%  1/4 frames  ")
    assert out.endswith("\n") and "]   50%  2/4 frames" in out.rsplit("\r", 1)[-1]

    log = io.StringIO()
    assert list(progress(range(5), "eval", stream=log, every_s=3600)) == [0, 1, 2, 3, 4]
    lines = log.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("[eval] 1/5 ") and lines[1].startswith("[eval] 5/5 (100%), 0:00 elapsed, ")
    assert "\r" not in log.getvalue()
    unknown = io.StringIO()
    Progress(None, "scan", stream=unknown).close()
    assert unknown.getvalue().startswith("[scan] 0, ")


def test_live_viewer_plots_every_nodes_cpu_from_its_stats(tmp_path):
    """A real graph (launcher, runners, zenoh): the viewer hears every runner's _stats itself."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    rrd = tmp_path / "live.rrd"
    graph = tmp_path / "g.yaml"
    graph.write_text(f"""name: viewer-stats-{port}
network: {{mode: peer, listen: [tcp/127.0.0.1:{port}]}}
stop_grace_s: 3.0
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    params: {{limit: 50}}
    inputs: {{tick: timer/hz/10}}
    ends_graph: true
  - id: viewer
    operator: operators.viewer.operator:Viewer
    params: {{save: "{rrd}"}}
    inputs:
      odom: external/odom
""")
    p = subprocess.run([sys.executable, "-m", "atlas_flow.cli", "run", str(graph), "--run-dir", str(tmp_path / "run")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    stats = _verify_rrd(str(rrd))
    if stats:
        assert "plots/cpu/counter" in stats and "plots/cpu/viewer" in stats, stats
