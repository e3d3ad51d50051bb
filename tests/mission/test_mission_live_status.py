"""The live status line of ``atlas-flow mission``: its core, and the topics it finds in a graph."""
from __future__ import annotations

import os

import numpy as np

from atlas_flow.messages import Header, NDArray
from operators.mission.live import StatusBoard, watched_topics
from operators.msgs import Odometry, Path, Pose, TaskPrompt, Verdict

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_status_line_reads_sim_time_distance_plan_and_verdict():
    b = StatusBoard(wall_start=100.0)
    b.update("task", TaskPrompt(header=Header(stamp=0), text="find cushions"))
    b.update("odom", Odometry(header=Header(stamp=1_000_000_000), pose=Pose(), x=0.0, y=0.0))
    b.update("odom", Odometry(header=Header(stamp=10_000_000_000), pose=Pose(), x=3.0, y=4.0))
    b.update("plan", Path(header=Header(stamp=9_000_000_000), points=NDArray.of(np.array([[0, 0, 0], [2, 1, 0]], np.float32)),
                          status="explore", utility=0.25))
    b.update("verdict", Verdict(header=Header(stamp=10_000_000_000), done=False, score=0.61))
    line = b.line(wall_now=120.0)
    assert "'find cushions'" in line
    assert "sim   10.0 s" in line and "wall    20 s" in line and "RTF 0.50" in line
    assert "travelled   5.0 m" in line
    assert "plan explore → (2.0, 1.0) utility 0.25" in line and "verdict not yet 0.61" in line


def test_wall_clock_stamps_are_not_sim_time():
    b = StatusBoard(wall_start=0.0)
    b.update("odom", Odometry(header=Header(stamp=1_700_000_000_000_000_000), pose=Pose()))
    assert b.sim_s == 0.0


def test_watched_topics_are_found_by_type():
    from atlas_flow.graph import load_graph

    spec = load_graph(os.path.join(ROOT, "graphs", "sim_indoor.yaml"))
    topics = watched_topics(spec)
    assert topics == {"atlas/sim-indoor/sim/odom": "odom", "atlas/sim-indoor/judge/verdict": "verdict",
                      "atlas/sim-indoor/mission/task": "task", "atlas/sim-indoor/global_planner/reference_path": "plan"}
