"""`atlas-flow check` on the fixture corpus, `schema`, `graph`, and --set problems.

Each ``graphs/invalid-*.yaml`` ends with ``# expect: FILE:LINE:COL: ...`` lines: the exact
output expected from ``atlas-flow check`` (FILE stands for the path given on the command line).
"""
from __future__ import annotations

import json
import re

import pytest

from atlas_flow.cli import main, mermaid
from atlas_flow.graph import GraphError, load_graph
from runtime_helpers import GRAPHS, cli

VALID = sorted(GRAPHS.glob("valid-*.yaml"))
INVALID = sorted(GRAPHS.glob("invalid-*.yaml"))
LINE = re.compile(r"^FILE:\d+:\d+: [^:]+: .+$")


def expected(path) -> list[str]:
    return [ln[len("# expect: "):] for ln in path.read_text().splitlines() if ln.startswith("# expect: ")]


def test_corpus_is_there():
    assert len(VALID) >= 5 and len(INVALID) >= 30
    for p in INVALID:
        exp = expected(p)
        assert exp, f"{p.name} has no '# expect:' lines"
        assert all(LINE.match(e) for e in exp), exp


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.stem)
def test_invalid_graph_reports_exact_problems(path, capsys):
    rc = main(["check", str(path)])
    out, err = capsys.readouterr()
    assert rc == 1
    assert out == ""
    lines = err.splitlines()
    exp = [e.replace("FILE", str(path), 1) for e in expected(path)]
    n = len(exp)
    assert lines == exp + [f"{path}: {n} problem{'s' if n != 1 else ''}"]


@pytest.mark.parametrize("path", VALID, ids=lambda p: p.stem)
def test_valid_graph_passes_with_one_line(path, capsys):
    rc = main(["check", str(path)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert err == ""
    spec = load_graph(path)
    assert out.splitlines() == [out.strip()]
    assert out.startswith(f"{path}: ok — graph {spec.name!r}: {len(spec.nodes)} node")


def test_problems_come_in_file_order(capsys):
    path = GRAPHS / "invalid-many.yaml"
    main(["check", str(path)])
    pos = [tuple(map(int, ln[len(str(path)) + 1:].split(":")[:2])) for ln in capsys.readouterr().err.splitlines()[:-1]]
    assert len(pos) == 6 and pos == sorted(pos)


@pytest.mark.parametrize("name", ["invalid-yaml-syntax", "invalid-operator-import-error", "invalid-many",
                                  "invalid-empty", "invalid-timer"])
def test_check_as_a_command_never_shows_a_traceback(name):
    path = GRAPHS / f"{name}.yaml"
    r = cli("check", str(path))
    assert r.returncode == 1
    assert "Traceback" not in r.stderr + r.stdout
    assert r.stderr.splitlines()[:-1] == [e.replace("FILE", str(path), 1) for e in expected(path)]


def test_check_missing_file():
    r = cli("check", "/nonexistent/graph.yaml")
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.splitlines()[0] == "/nonexistent/graph.yaml:1:1: (file): cannot read: No such file or directory"


@pytest.mark.parametrize("sets,problem", [
    (["nope.factor=1"], "--set nope.factor=1: no node 'nope' (nodes: counter, double, sink)"),
    (["double"], "--set double: expected node.param=value"),
    (["double.facter=3"], "nodes[1].params.facter: unknown parameter 'facter' of Scale (parameters: crash_after, factor)"),
    (["double.factor=lots"], "nodes[1].params.factor: expected float, got str"),
])
def test_set_problems(sets, problem, capsys):
    path = GRAPHS / "valid-machines.yaml"
    argv = ["check", str(path)]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and err[0].endswith(problem), err


def test_set_overrides_params_with_yaml_values():
    spec = load_graph(GRAPHS / "valid-full.yaml", ["double.factor=7", "counter.limit=3", "sink.count=0x10"])
    assert spec.node("double").params["factor"] == 7.0
    assert spec.node("counter").params == {"start": 1.0, "step": 0.5, "limit": 3}
    assert spec.node("sink").params["count"] == 16
    # a nested key creates the nested mapping; Collect has no such parameter, so it is reported
    with pytest.raises(GraphError) as e:
        load_graph(GRAPHS / "valid-full.yaml", ["sink.deep.er=1"])
    assert e.value.problems[0].endswith("nodes[6].params.deep: unknown parameter 'deep' of Collect (parameters: count, path)")


def test_check_reads_the_params_schema_of_each_operator():
    spec = load_graph(GRAPHS / "valid-full.yaml")
    # defaults are filled in, types normalised: what the runner will get
    assert spec.node("double").params == {"factor": 2.0, "crash_after": 0}
    assert spec.node("double").output_types == {"y": "atlas_flow.examples:Scalar"}
    assert spec.node("counter").latched_outputs == []
    assert spec.node("tool").outputs == ["anything"]


def test_latched_input_makes_the_output_latched():
    spec = load_graph(GRAPHS / "valid-latched-cycle.yaml")
    assert spec.node("b").latched_outputs == ["y"]
    assert spec.node("a").latched_outputs == []


def test_schema_prints_the_json_schema_of_graph_files(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    top = schema["$defs"][schema["$ref"].rsplit("/", 1)[-1]]
    assert set(top["required"]) == {"name", "nodes"}
    assert {"nodes", "network", "machines", "clock", "record", "stop_grace_s"} <= set(top["properties"])
    node = schema["$defs"]["NodeFile"]
    assert {"id", "operator", "command", "inputs", "outputs", "restart", "required", "machine"} <= set(node["properties"])
    assert schema["$defs"]["QueueSpec"]["properties"]["policy"]["enum"] == ["block", "fifo", "latest"]


def test_graph_prints_mermaid(capsys):
    path = GRAPHS / "valid-full.yaml"
    assert main(["graph", str(path)]) == 0
    out = capsys.readouterr().out
    assert out == mermaid(load_graph(path)) + "\n"
    lines = out.splitlines()
    assert lines[0] == "flowchart LR"
    assert '  counter["counter<br/><small>atlas_flow.examples:Counter</small>"]' in lines
    assert "  counter -->|value → x| double" in lines
    assert "  feedback -.->|y → b| sum" in lines          # feedback edge drawn dotted
    assert '  t_timer_hz_20(("timer/hz/20"))' in lines and "  t_timer_hz_20 --> counter" in lines


def test_graph_on_a_bad_file_reports_like_check(capsys):
    path = GRAPHS / "invalid-cycle.yaml"
    assert main(["graph", str(path)]) == 1
    assert capsys.readouterr().err.splitlines()[0] == expected(path)[0].replace("FILE", str(path), 1)
