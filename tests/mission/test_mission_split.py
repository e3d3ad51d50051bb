"""graphs/split_robot_gpu.yaml as two launchers on one box, as on two machines: ``atlas-flow run
--machine robot`` (sim, driver, local planner) and ``atlas-flow mission --machine gpu`` (encoder,
mapper, clusterer, global planner, judge, mission). They meet over zenoh on loopback, the mission
succeeds, and its end stops the robot's launcher too. The task comes from ``--task`` at start
(not the graph's "find cushions"). CI-sized."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from mission_helpers import CI_SETS, GRAPHS, REPO, logs_tail, mission_env

from atlas_flow.graph import load_graph
from operators.mission.graphs import fresh_ports

pytestmark = pytest.mark.timeout(600)


def test_split_graph_runs_as_two_launchers(tmp_path):
    graph = tmp_path / "split.yaml"
    graph.write_text(fresh_ports((GRAPHS / "split_robot_gpu.yaml").read_text())[0])
    spec = load_graph(graph)
    where = {n.id: n.machine for n in spec.nodes}
    assert {k for k, m in where.items() if m == "robot"} == {"sim", "driver", "local_planner", "end"}
    assert {"encoder", "mapper", "clusterer", "global_planner", "judge"} <= {k for k, m in where.items() if m == "gpu"}

    sets = [a for s in CI_SETS for a in ("--set", s)]
    robot_dir, gpu_dir = tmp_path / "robot", tmp_path / "gpu"
    base = [sys.executable, "-m", "atlas_flow.cli"]
    robot_console = open(tmp_path / "robot.out", "w")
    robot = subprocess.Popen(base + ["run", str(graph), "--machine", "robot", "--run-dir", str(robot_dir), "--no-record",
                                     *sets], env=mission_env(), cwd=REPO, stdout=robot_console,
                             stderr=subprocess.STDOUT, text=True)
    try:
        gpu = subprocess.run(base + ["mission", str(graph), "--machine", "gpu", "--run-dir", str(gpu_dir),
                                     "--exclude", "viewer", "--timeout", "500", "--task", "find plants", *sets],
                             env=mission_env(), cwd=REPO, capture_output=True, text=True, timeout=560)
        robot.wait(timeout=60)   # ended by its `end` node, not by us
    finally:
        if robot.poll() is None:
            robot.terminate()
            robot.wait(30)
        robot_console.close()
    robot_out = (tmp_path / "robot.out").read_text(errors="replace")
    logs = gpu.stdout[-3000:] + "\n" + logs_tail(gpu_dir) + "\n" + logs_tail(robot_dir)
    s = json.loads((gpu_dir / "summary.json").read_text())
    assert gpu.returncode == 0 and s["success"], logs
    assert "ATLAS mission summary" in gpu.stdout
    assert robot.returncode == 0, robot_out[-3000:]
    assert "end finished (exit 0): stopping the graph" in robot_out, robot_out[-3000:]
    # each machine ran only its own nodes
    assert {p.stem for p in (robot_dir / "logs").glob("*.log")} == {"sim", "driver", "local_planner", "end"}
    assert {"sim", "driver", "local_planner"}.isdisjoint(p.stem for p in (gpu_dir / "logs").glob("*.log"))
    assert s["task"] == "find plants" and s["collisions"] == 0 and s["gaussians"] > 1000
