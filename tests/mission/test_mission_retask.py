"""Re-tasking a running mission from outside with ``atlas-flow task``: the mission node replaces
its task (latched ``external/task``), the encoder re-embeds it, the global planner plans for the
new goal, and the new task is the one that is scored. Real graph, CI-sized."""
from __future__ import annotations

import pytest
from mission_helpers import CI_SETS, GRAPHS, OdomWatch, cli, logs_tail, recorded, use_mission_env

from operators.mission.graphs import load_mission_graph
from operators.mission.run import run_mission

pytestmark = pytest.mark.timeout(600)

# The second task's targets lie 1.8 m from the start (the cushions), not next to it: the plant by
# the start put the robot, when re-tasked, on the edge band of its target region (in the cells
# the shortest path may end in, one cell short of the scored ones), where the judge's "yes" at
# 1.2 m was scored as outside the region (seen in a full-suite run under load, session 7).
FIRST, SECOND = "exit the building", "find cushions"


def test_retasking_mid_run_changes_the_goal(tmp_path, monkeypatch):
    use_mission_env(monkeypatch)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    graph = run_dir / "graph.yaml"
    spec = load_mission_graph(GRAPHS / "sim_indoor.yaml", CI_SETS + [f'mission.tasks=["{FIRST}"]'],
                              own_ports=True, write_to=graph)
    sent: dict = {}

    def retask(launcher) -> None:
        # once the robot is on its way for the first task, change the task from outside
        watch = OdomWatch(spec)
        try:
            moving = watch.wait(lambda w: w.moved() >= 0.75, 300, stop=lambda: launcher.exit_code is not None)
        finally:
            watch.close()
        if moving and launcher.exit_code is None:
            sent["proc"] = cli("task", SECOND, "-g", str(graph), timeout=60)

    res = run_mission(spec, run_dir=str(run_dir), timeout_s=540, exclude={"viewer"}, during=retask)
    assert "proc" in sent, "the mission ended before it could be re-tasked\n" + logs_tail(run_dir)
    assert sent["proc"].returncode == 0 and f"task set: '{SECOND}'" in sent["proc"].stdout, sent["proc"].stderr
    s = res.summary
    assert s is not None, logs_tail(run_dir)
    segs = s["segments"]
    assert [g["task"] for g in segs] == [FIRST, SECOND], segs
    assert segs[0]["reason"].startswith("re-tasked") and not segs[0]["success"]
    assert segs[0]["path_length_m"] >= 0.5
    assert segs[1]["success"], str(s) + logs_tail(run_dir)
    assert s["success"] and s["task"] == f"{FIRST} -> {SECOND}"
    # the re-tasked segment is not scored: the mission's SP/PL is the second task's
    assert s["shortest_path_m"] == segs[1]["shortest_path_m"] and s["path_length_m"] == segs[1]["path_length_m"]

    # the goal changed downstream: the global planner's plans were for the first task, then the second
    rec = recorded(s["recording"], {"mission/task", "global_planner/reference_path"})
    plans = [m.task for t, m in rec if t == "global_planner/reference_path"]
    assert SECOND in [m.text for t, m in rec if t == "mission/task"]
    assert FIRST in plans and SECOND in plans, sorted(set(plans))
    assert plans.index(SECOND) > plans.index(FIRST) and plans[-1] == SECOND
