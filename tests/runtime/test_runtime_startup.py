"""Start-up: the zygote started before the graph is parsed reads its operator modules from the
graph file, and the start-up trace names every phase of every node."""
from __future__ import annotations

import pytest

from atlas_flow.graph import GraphError
from atlas_flow.runner import _expand_modules
from runtime_helpers import Launched, graph_env, read_jsonl, wait_until, write_graph

GRAPH = """nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/ms/20}
  - id: b
    operator: runtime_test_ops:SlowSink
    params: {path: OUT, work_s: 0.0}
    inputs: {x: a/value}
  - id: c
    operator: atlas_flow.examples:Collect
    params: {path: FIRST, count: 1}
    inputs: {x: a/value}
  - id: own-env
    operator: runtime_test_ops:EnvProbe
    env: {SOME_VAR: "1"}
    params: {path: PROBE}
    inputs: {tick: timer/hz/1}
  - id: cmd
    command: [sleep, "30"]
"""


def test_graph_modules_for_an_early_zygote(tmp_path):
    g, _ = write_graph(tmp_path, GRAPH)
    mods = _expand_modules(["x.y", f"@graph={g}"])
    assert mods == ["x.y", "atlas_flow.examples", "runtime_test_ops"]   # forkable nodes only, once each
    assert _expand_modules([f"@graph={tmp_path / 'missing.yaml'}"]) == []
    (tmp_path / "bad.yaml").write_text("nodes: [1, {operator: 3}, :::")
    assert _expand_modules([f"@graph={tmp_path / 'bad.yaml'}"]) == []


def test_startup_trace_names_every_phase(tmp_path):
    first = tmp_path / "first.jsonl"
    trace = tmp_path / "trace.txt"
    body = GRAPH.replace("OUT", str(tmp_path / "b.jsonl")).replace("FIRST", str(first)) \
                .replace("PROBE", str(tmp_path / "probe.jsonl"))
    g, _ = write_graph(tmp_path, body)
    with Launched(g, env=graph_env(ATLAS_FLOW_STARTUP_TRACE=str(trace))):
        wait_until(lambda: read_jsonl(first) and read_jsonl(tmp_path / "probe.jsonl"), 30, "every node's first input")
        wait_until(lambda: "node b: first input" in trace.read_text(), 10, "b's first input in the trace")
    marks = [line.split(" ", 2)[2] for line in trace.read_text().splitlines()]
    for what in ("launcher: start", "launcher: session open", "zygote: interpreter up", "zygote: modules imported",
                 "launcher: all nodes spawned"):
        assert what in marks, (what, marks)
    for node in ("a", "b", "c", "own-env"):
        for phase in ("runner", "session open, subscribed", "setup done"):
            assert f"node {node}: {phase}" in marks, (node, phase, marks)
    assert any(m.startswith("node a: first input (tick)") for m in marks)
    t = {line.split(" ", 2)[2]: int(line.split(" ", 1)[0]) for line in reversed(trace.read_text().splitlines())}
    assert t["launcher: start"] <= t["node a: runner"] <= t["node a: setup done"]


SPLIT = """machines:
  robot: {}
  gpu: {}
nodes:
  - id: a
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/ms/20}
  - id: b
    operator: runtime_test_ops:SlowSink
    machine: gpu
    params: {path: OUT, work_s: 0.0}
    inputs: {x: a/value}
"""


def test_one_machines_launcher_imports_only_its_operators(tmp_path):
    """A machine's zygote and its graph check import only what that machine runs (a node without
    ``machine`` runs on the first declared one), so a restarted robot launcher does not import
    the offboard machine's torch."""
    from atlas_flow.cli import _graph_argument
    from atlas_flow.graph import load_graph

    g, _ = write_graph(tmp_path, SPLIT)
    assert _expand_modules([f"@graph={g}", "@machine=robot"]) == ["atlas_flow.examples"]
    assert _expand_modules([f"@graph={g}", "@machine=gpu"]) == ["runtime_test_ops"]
    assert _expand_modules([f"@graph={g}"]) == ["atlas_flow.examples", "runtime_test_ops"]
    robot = load_graph(g, machine="robot")
    assert robot.node("a").output_types and not robot.node("b").input_types   # b's class not imported
    whole = load_graph(g)
    assert whole.node("b").input_types
    # an error in the robot's own node is still found by the robot's launcher
    (tmp_path / "bad").mkdir()
    bad, _ = write_graph(tmp_path / "bad", SPLIT.replace("timer/ms/20}", "timer/ms/20}\n    params: {nope: 1}"))
    with pytest.raises(GraphError, match="nope"):
        load_graph(bad, machine="robot")
    assert _graph_argument(["run", "--set", "a.x=1", str(g), "-m", "robot"]) == (str(g), "robot")
    assert _graph_argument(["run", str(g), "--machine=gpu"]) == (str(g), "gpu")
    assert _graph_argument(["check", str(g)]) == (None, None)
