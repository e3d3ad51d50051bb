"""Killing the mapper with SIGKILL in the middle of a mission: the launcher restarts it (its
restart policy in graphs/sim_indoor.yaml), the restarted mapper resumes from its checkpoint in the
run directory (the map of a few seconds before) and maps on, and the mission still succeeds.
Real graph, CI-sized."""
from __future__ import annotations

import os
import signal

import pytest
from mission_helpers import CI_SETS, GRAPHS, OdomWatch, logs_tail, recorded, use_mission_env

from operators.mission.graphs import load_mission_graph
from operators.mission.run import run_mission

pytestmark = pytest.mark.timeout(600)


def test_mapper_sigkilled_mid_mission_is_restarted_and_the_mission_succeeds(tmp_path, monkeypatch):
    use_mission_env(monkeypatch)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    spec = load_mission_graph(GRAPHS / "sim_indoor.yaml", CI_SETS, own_ports=True, write_to=run_dir / "graph.yaml")
    killed: dict = {}

    def kill_mapper(launcher) -> None:
        running = lambda: launcher.exit_code is None  # noqa: E731
        watch = OdomWatch(spec)
        try:   # mid-mission: the robot is under way, the mapper has mapped for a while
            watch.wait(lambda w: w.moved() >= 0.5 and w.stamp_s >= 12.0, 300, stop=lambda: not running())
        finally:
            watch.close()
        mapper = next(c for c in launcher.children if c.node.id == "mapper")
        if running() and mapper.proc is not None and mapper.proc.poll() is None:
            killed["pid"] = mapper.proc.pid
            os.kill(mapper.proc.pid, signal.SIGKILL)

    res = run_mission(spec, run_dir=str(run_dir), timeout_s=540, exclude={"viewer"}, during=kill_mapper)
    assert "pid" in killed, "the mission ended before the mapper could be killed\n" + logs_tail(run_dir)
    mapper = next(c for c in res.launcher.children if c.node.id == "mapper")
    assert mapper.restarts == 1 and mapper.exit_codes[0] == -signal.SIGKILL, (mapper.restarts, mapper.exit_codes)
    s = res.summary
    assert s is not None, logs_tail(run_dir)
    assert s["success"], str(s) + logs_tail(run_dir)
    assert s["collisions"] == 0

    # the restart is visible in the mapper's statistics: a new process (its sequence numbers start
    # again) whose first update already holds the checkpointed map, and which then maps on
    stats = [m for _, m in recorded(s["recording"], {"mapper/map_stats"})]
    restart = [i for i in range(1, len(stats)) if stats[i].header.seq < stats[i - 1].header.seq]
    assert len(restart) == 1, [m.header.seq for m in stats]
    after = stats[restart[0]:]
    before = stats[restart[0] - 1]
    assert after[0].num_gaussians >= 0.5 * before.num_gaussians, [m.num_gaussians for m in stats]
    assert after[0].submaps_total >= before.submaps_total - 1, [m.submaps_total for m in stats]
    assert len(after) >= 3 and after[-1].num_gaussians >= after[0].num_gaussians, [m.num_gaussians for m in after]
    log = (run_dir / "logs" / "mapper.log").read_text()
    assert "restored from checkpoint" in log, log[-2000:]
