"""What a recording can stand in for, graph/version mismatches, diff tolerance, record profiles
(no processes)."""
from __future__ import annotations

import pytest

from atlas_flow.diff import first_difference, _Tol
from atlas_flow.graph import GraphError, parse_graph
from atlas_flow.messages import NDArray
from atlas_flow.replay_check import (GraphShape, graph_mismatches, missing_outputs, recorded_patterns,
                                     replace_candidates)

GRAPH = """
name: g
nodes:
  - id: sim
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/10}
  - id: enc
    operator: atlas_flow.examples:Scale
    inputs: {x: sim/value}
record:
  path: out.mcap
  profile: light
  topics: ["sim/*", "*/_trace"]
  light: [enc/*]
"""


def _shape() -> GraphShape:
    g = GraphShape.of_text("""
name: g
clock: {mode: sim, source: sim/clock}
nodes:
  - {id: sim, operator: s:S, inputs: {cmd: driver/cmd}}
  - {id: enc, operator: e:E, inputs: {rgbd: sim/rgbd, task: {source: mission/task, latched: true}}}
  - {id: mission, operator: m:M, inputs: {odom: sim/odom, hit: sim/collisions}}
  - {id: driver, operator: d:D, inputs: {cmd_in: enc/features}}
""")
    assert g is not None
    return g


def test_a_node_is_a_replace_candidate_when_all_it_feeds_others_is_recorded():
    g = _shape()
    assert sorted(g.consumed_outputs("sim")) == ["sim/clock", "sim/collisions", "sim/odom", "sim/rgbd"]
    keys = ["atlas/g/sim/rgbd", "atlas/g/sim/odom", "atlas/g/sim/clock", "atlas/g/mission/task"]
    cands = {c.node: c for c in replace_candidates(g, keys)}
    assert not cands["sim"].ok and cands["sim"].missing == ["sim/collisions"]
    assert cands["mission"].ok and not cands["enc"].ok
    # told to record sim/* but no collisions in the file: there were none in that run
    covered = recorded_patterns({"topics": "sim/*,*/_trace"})
    assert covered("sim/collisions") and not covered("enc/features") and covered("mapper/_trace")
    assert missing_outputs(g, "sim", keys, covered) == {}
    assert {c.node for c in replace_candidates(g, keys, covered) if c.ok} == {"sim", "mission"}


def test_another_graph_or_version_is_named():
    g = _shape()
    errors, warnings = graph_mismatches(
        g, recorded_operators={"enc": "e:Other"}, recorded_params={"enc": {"dim": 12, "old": 1}},
        channel_types={"enc/features": ("msgs:Features", "aaa"), "sim/odom": ("msgs:Odom", "bbb")},
        expected_types={"enc/features": ("msgs:Features", "ccc"), "sim/odom": ("msgs:Pose", "bbb")},
        recorded_version="0.1.0", version="0.2.0")
    assert errors == ["node enc: recorded with operator e:Other, the graph has e:E",
                      "enc/features: msgs:Features has another schema in the recording (aaa) than in this version (ccc)",
                      "sim/odom: recorded as msgs:Odom, this graph's sim sends msgs:Pose"]
    assert not any("node enc" in w for w in warnings)     # only one side sets them: another version's defaults
    assert any("recorded by atlas-flow 0.1.0, replaying with 0.2.0" in w for w in warnings)
    _, warnings = graph_mismatches(g, recorded_operators={}, recorded_params={"enc": {"dim": 12, "pca": {"k": 2}}},
                                   channel_types={}, expected_types={})
    g.params["enc"] = {"dim": 24, "pca": {"k": 2}}
    _, warnings = graph_mismatches(g, recorded_operators={}, recorded_params={"enc": {"dim": 12, "pca": {"k": 3}}},
                                   channel_types={}, expected_types={})
    assert warnings == ["node enc runs with other params than recorded (dim: recorded 12, graph 24; pca.k: recorded 3, "
                        "graph 2); pass --set enc.PARAM=VALUE to replay what was recorded"]


def test_diff_tolerance_on_floats_and_float_arrays():
    tol = _Tol(1e-3)
    assert first_difference({"x": 1.0, "a": NDArray.of([1.0, 2.0])}, {"x": 1.0005, "a": NDArray.of([1.0, 2.0009])},
                            tol=tol) is None
    assert 0.0008 < tol.seen < 0.001
    d = first_difference({"a": NDArray.of([1.0, 2.0])}, {"a": NDArray.of([1.0, 2.1])}, tol=_Tol(1e-3))
    assert d == ("a[1]", "2.0", "2.1")
    assert first_difference({"n": 1}, {"n": 2}, tol=_Tol(5.0)) == ("n", "1", "2")   # ints are exact
    with pytest.raises(ValueError, match="tolerance"):
        _Tol(-1)


def test_record_profiles(monkeypatch):
    spec = parse_graph(GRAPH, "g.yaml")
    rec = spec.file.record
    assert rec.profile == "light" and rec.profile_topics() == ["enc/*"]
    assert rec.profile_topics("full") == ["sim/*", "*/_trace"]
    monkeypatch.setenv("ATLAS_FLOW_RECORD_PROFILE", "full")
    assert rec.profile_topics() == ["sim/*", "*/_trace"]
    monkeypatch.setenv("ATLAS_FLOW_RECORD_PROFILE", "huge")
    with pytest.raises(ValueError, match="one of full, light"):
        rec.profile_topics()
    with pytest.raises(GraphError) as e:
        parse_graph(GRAPH.replace("profile: light", "profile: fast"), "g.yaml")
    assert e.value.problems == ["g.yaml:12:12: record.profile: invalid enum value 'fast' (one of: full, light)"]


def test_the_launcher_records_the_chosen_profile(tmp_path, monkeypatch):
    from atlas_flow.launcher import Launcher

    spec = parse_graph(GRAPH.replace("path: out.mcap", f"path: {tmp_path}/out.mcap"), str(tmp_path / "g.yaml"))
    def recorder_topics(env: str | None) -> list[str]:
        if env:
            monkeypatch.setenv("ATLAS_FLOW_RECORD_PROFILE", env)
        launcher = Launcher(spec, run_dir=str(tmp_path / "run"))
        launcher._build()
        argv = next(c.argv for c in launcher.children if c.node.id == "_recorder")
        nodes = [c for c in launcher.children if c.node.id != "_recorder"]
        assert all(c.env.get("ATLAS_FLOW_RECORDING") == "1" for c in nodes)   # nodes wait for the recorder
        assert all(c.env.get("ATLAS_FLOW_LOSSLESS") == "1" for c in nodes)    # one machine: no drops
        return argv[argv.index("--compression") + 2:]
    assert recorder_topics(None) == ["enc/*"]                     # the graph says light
    assert recorder_topics("full") == ["sim/*", "*/_trace"]      # atlas-flow run --record-profile full
