"""A whole ATLAS mission in a small simulated building, through ``atlas-flow mission``: every
operator of graphs/sim_indoor.yaml as its own process over zenoh (nothing mocked), CI-sized
(see mission_helpers.CI_SETS). The task must succeed, and the summary must be printed and
written as JSON next to the run's MCAP and .rrd."""
from __future__ import annotations

import argparse
import json
import math

import pytest
from mission_helpers import CI_SETS, GRAPHS, VIEWER_SETS, logs_tail, use_mission_env

from operators.mission.cli import cmd_mission
from operators.mission.graphs import fresh_ports

pytestmark = pytest.mark.timeout(600)


def test_small_world_mission_succeeds_and_writes_its_summary(tmp_path, monkeypatch, capsys):
    use_mission_env(monkeypatch)
    monkeypatch.chdir(tmp_path)      # the graph records to runs/{run}/: keep it in tmp_path
    graph = tmp_path / "sim_indoor.yaml"
    graph.write_text(fresh_ports((GRAPHS / "sim_indoor.yaml").read_text())[0])
    run_dir = tmp_path / "run"
    # CI_SETS carry the oracle sensing preset: this test is about the pipeline (mission_helpers)
    args = argparse.Namespace(graph=str(graph), task=None, set=CI_SETS + VIEWER_SETS, preset=None, no_status=False,
                              machine=None, timeout=540.0,
                              run_dir=str(run_dir), verbose=False, exclude=None, no_record=False)
    code = cmd_mission(args)
    out = capsys.readouterr().out
    assert (run_dir / "summary.json").exists(), out + logs_tail(run_dir)
    s = json.loads((run_dir / "summary.json").read_text())
    assert code == 0 and s["success"], json.dumps(s, indent=1) + logs_tail(run_dir)

    # the printed table has every number of the summary
    assert "ATLAS mission summary" in out
    for label in ("path length PL", "shortest path SP", "SP/PL", "collisions", "wall time", "sim time",
                  "Gaussians", "submaps", "peak memory"):
        assert label in out, out
    # ... and so does the JSON, with the recording and the Rerun file beside it
    assert s["task"] == "find cushions" and s["collisions"] == 0
    assert s["path_length_m"] > 0 and math.isfinite(s["shortest_path_m"]) and s["shortest_path_m"] > 0
    assert 0 < s["sp_pl"] <= 1 and math.isclose(s["sp_pl"], min(1.0, s["shortest_path_m"] / s["path_length_m"]))
    assert s["distance_to_target_m"] <= 2.5
    assert s["gaussians"] > 1000 and s["submaps"] >= 1
    assert s["peak_rss_mb"] > 100 and s["wall_s"] > 0 and s["sim_s"] > 0
    assert s["recording"] == str(run_dir / "mission.mcap") and (run_dir / "mission.mcap").stat().st_size > 0
    assert s["rerun"] == str(run_dir / "viewer.rrd") and (run_dir / "viewer.rrd").stat().st_size > 0
