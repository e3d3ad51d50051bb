"""The main job replayed: a short ATLAS mission (graphs/sim_indoor.yaml, small world, a few sim
seconds, every operator its own process) is recorded by the graph's own ``record:`` section,
then replayed twice with ``--replace sim --deterministic``. Both replays must equal each other
and reproduce the recorded decisions exactly: the verdicts, local goals, reference paths,
trajectories, velocity commands, region graphs, map statistics and the mission summary (wall
time fields aside). The two replays run at the same time, each on zenoh ports of its own."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from atlas_flow.diff import diff_recordings
from atlas_flow.mcapio import read_info

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "mission"))
from mission_helpers import logs_tail, mission_env  # noqa: E402

from operators.mission.graphs import fresh_ports  # noqa: E402

pytestmark = pytest.mark.timeout(600)

SETS = ["sim.width=160", "sim.height=120", "sim.real_time_factor=1.0", "mapper.iterations=3",
        "encoder.threads=1", "mission.timeout_s=12"]
DECISIONS = ["judge/verdict", "global_planner/*", "local_planner/*", "driver/cmd_vel", "clusterer/region_graph",
             "mapper/map_stats", "mission/*", "encoder/task_embedding"]
WALL_FIELDS = ["wall_s", "update_s"]    # wall-clock durations: the only fields allowed to differ


def _cli(*args: str, cwd: Path) -> subprocess.Popen:
    env = mission_env()
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return subprocess.Popen([sys.executable, "-m", "atlas_flow.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env, cwd=cwd)


def _sets() -> list[str]:
    return [a for s in SETS for a in ("--set", s)]


def test_a_recorded_mission_replays_to_the_same_decisions_twice(tmp_path):
    text = (REPO / "graphs" / "sim_indoor.yaml").read_text()
    graph = tmp_path / "mission.yaml"
    graph.write_text(fresh_ports(text)[0])
    run = tmp_path / "run"
    p = _cli("mission", str(graph), *_sets(), "--exclude", "viewer", "--run-dir", str(run), "--timeout", "300",
             cwd=tmp_path)
    out, _ = p.communicate(timeout=400)
    recording = run / "mission.mcap"
    assert (run / "summary.json").exists() and recording.exists(), out + logs_tail(run)
    info = read_info(recording)
    assert info.complete and info.stats and info.stats["lost_total"] == "0", info.stats
    assert any(t.endswith("/_trace") for t in info.topics) and f"atlas/{'sim-indoor'}/sim/rgbd" in info.topics

    # two replays at once, each on its own ports
    procs, outs = [], []
    for name in ("a", "b"):
        g = tmp_path / f"replay-{name}.yaml"
        g.write_text(fresh_ports(text)[0])
        procs.append(_cli("replay", str(recording), "--graph", str(g), "--replace", "sim", "--deterministic",
                          "--record", str(tmp_path / f"{name}.mcap"), *_sets(), "--no-progress",
                          "--run-dir", str(tmp_path / f"run-{name}"), cwd=tmp_path))
    for name, p in zip("ab", procs):
        o, _ = p.communicate(timeout=400)
        outs.append(o)
        assert p.returncode == 0, f"replay {name} exited {p.returncode}:\n{o}" + logs_tail(tmp_path / f"run-{name}")
        assert "traced inputs handled in recorded order" in o, o
    a, b = str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")

    # the recorded decisions, exactly (wall-clock durations aside)
    res = diff_recordings(str(recording), a, topics=DECISIONS, ignore=WALL_FIELDS)
    assert res.same, res.difference.line() + "\n" + outs[0]
    counts = {t.split("/", 2)[2]: s.count for t, s in info.topics.items()}
    for topic in ("global_planner/local_goal", "local_planner/trajectory", "driver/cmd_vel", "mission/summary",
                  "mapper/map_stats"):
        assert res.compared.get(topic, 0) == counts.get(topic, 0) > 0, (topic, res.compared, counts)
    assert res.compared.get("judge/verdict", 0) == counts.get("judge/verdict", 0)
    # both replays equal each other on everything they recorded
    res2 = diff_recordings(a, b, ignore=WALL_FIELDS)
    assert res2.same, res2.difference.line()
    assert sum(res2.compared.values()) >= sum(res.compared.values())
    # the same mission summary
    live = json.loads((run / "summary.json").read_text())
    again = json.loads((tmp_path / "run-a" / "summary.json").read_text())
    for k in ("task", "success", "reason", "path_length_m", "shortest_path_m", "sp_pl", "collisions", "sim_s",
              "gaussians", "submaps"):
        assert again.get(k) == live.get(k), (k, again.get(k), live.get(k))
