"""Graphs launched for real: typed delivery end to end, --set, logs, and the CLI tools that
look at a running graph (topics, echo, hz, pub)."""
from __future__ import annotations

import ast
import json
import re

from runtime_helpers import Launched, Tap, alive, cli, free_port, read_jsonl, wait_until, write_graph

PIPELINE = """nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    params: {start: 1}
    inputs: {tick: timer/hz/50}
  - id: double
    operator: atlas_flow.examples:Scale
    params: {factor: 3}
    inputs: {x: counter/value}
  - id: sink
    operator: atlas_flow.examples:Collect
    params: {count: 15}
    inputs:
      x: {source: double/y, queue: {policy: fifo, size: 16}}
    ends_graph: true
"""


def sink_lines(log_text: str) -> list[dict]:
    """What Collect logged: 'INFO sink: got {...}' lines."""
    return [ast.literal_eval(m.group(1)) for m in re.finditer(r"INFO sink: got (\{.*\})", log_text)]


def test_three_operators_deliver_typed_messages_end_to_end(tmp_path):
    g, port = write_graph(tmp_path, PIPELINE)
    with Launched(g) as run:
        wait_until(lambda: run.descendants() or run.proc.poll() is not None, 10, "the node processes")
        assert run.wait(20) == 0
        console = run.console()
    assert "[atlas-flow] sink finished (exit 0): stopping the graph" in console
    got = sink_lines((run.run_dir / "logs" / "sink.log").read_text())
    assert [g["n"] for g in got] == list(range(1, 16))
    assert {g["type"] for g in got} == {"Scalar"}          # decoded as the type the sample names
    assert len({g["pid"] for g in got}) == 1
    values = [g["value"] for g in got]
    assert all(v % 3 == 0 and v >= 3 for v in values)      # every value went through double
    assert values == sorted(set(values))                   # in order, no duplicates
    # the console shows the same lines, prefixed by the node id
    assert sum(1 for ln in console.splitlines() if ln.startswith("[sink] INFO sink: got {")) == 15
    for node in ("counter", "double", "sink"):
        assert (run.run_dir / "logs" / f"{node}.log").exists()
    assert alive(sorted(run.seen)) == []


def test_set_overrides_params_of_a_run(tmp_path):
    g, _ = write_graph(tmp_path, PIPELINE)
    with Launched(g, "--set", "double.factor=10", "--set", "sink.count=4") as run:
        assert run.wait(20) == 0
    got = sink_lines((run.run_dir / "logs" / "sink.log").read_text())
    assert len(got) == 4 and all(g["value"] % 10 == 0 and g["value"] > 0 for g in got)


def test_bad_set_refuses_to_run(tmp_path):
    g, _ = write_graph(tmp_path, PIPELINE)
    r = cli("run", str(g), "--set", "double.factr=10", "--run-dir", str(tmp_path / "run"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "nodes[1].params.factr: unknown parameter 'factr' of Scale" in r.stderr
    r = cli("run", str(g), "--machine", "nowhere")
    assert r.returncode == 2 and "machine 'nowhere' is not declared" in r.stderr


def test_logs_go_to_runs_run_id_by_default(tmp_path):
    g, _ = write_graph(tmp_path, PIPELINE.replace("count: 15", "count: 2"))
    with Launched(g, run_dir=False, cwd=tmp_path) as run:
        assert run.wait(20) == 0
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert run_dir.name.startswith("g-")
    assert sorted(p.name for p in (run_dir / "logs").iterdir()) == ["counter.log", "double.log", "sink.log"]
    assert len(sink_lines((run_dir / "logs" / "sink.log").read_text())) == 2
    assert f"logs in {'runs/' + run_dir.name}/logs" in run.console()


TOOLS = """nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/20}
  - id: double
    operator: atlas_flow.examples:Scale
    inputs: {x: counter/value}
  - id: sink
    operator: atlas_flow.examples:Collect
    params: {path: PATH}
    inputs: {x: external/value}
"""


def test_cli_tools_on_a_running_graph(tmp_path):
    out = tmp_path / "sink.jsonl"
    g, port = write_graph(tmp_path, TOOLS.replace("PATH", str(out)))
    with Launched(g) as run, Tap(port) as tap:
        tap.node_pids("g", ["counter", "double", "sink"])

        r = cli("topics", "--graph", str(g), "--duration", "1.5")
        assert r.returncode == 0, r.stderr
        rows = {ln.split()[0]: ln.split() for ln in r.stdout.splitlines()}
        assert set(rows) == {"atlas/g/counter/value", "atlas/g/double/y"}      # _diag hidden
        assert rows["atlas/g/counter/value"][1] == "atlas_flow.examples:Scalar"
        assert 10 < float(rows["atlas/g/counter/value"][2]) < 30
        r = cli("topics", "--graph", str(g), "--duration", "1.2", "--all")
        assert "atlas/g/double/_diag" in r.stdout

        r = cli("echo", "double/y", "--once", "--graph", str(g), "--timeout", "10")
        assert r.returncode == 0, r.stderr
        head, *body = r.stdout.splitlines()
        assert head == "--- atlas/g/double/y [atlas_flow.examples:Scalar]"
        msg = json.loads("\n".join(body))
        assert msg["value"] % 2 == 0 and msg["header"]["stamp"] > 0

        r = cli("hz", "counter/value", "--graph", str(g), "--duration", "2.2", "--every", "1", "--window", "2")
        assert r.returncode == 0, r.stderr
        rate = float(re.match(r"counter/value: ([0-9.]+) Hz", r.stdout.splitlines()[-1]).group(1))
        assert 12 < rate < 28

        r = cli("pub", "external/value", "atlas_flow.examples:Scalar", '{"value": 4.5}', "--graph", str(g),
                "--repeat", "3", "--rate", "20")
        assert r.returncode == 0, r.stderr
        wait_until(lambda: len(read_jsonl(out)) >= 3, 10, "the published values")
        assert [(x["value"], x["type"]) for x in read_jsonl(out)] == [(4.5, "Scalar")] * 3

        r = cli("pub", "external/value", "atlas_flow.examples:Nope", "{}", "--graph", str(g))
        assert r.returncode == 2 and "unknown message type" in r.stderr
        assert run.proc.poll() is None


def test_machine_runs_only_its_own_nodes(tmp_path):
    """Two launchers of one graph file on loopback, one per machine, linked by the graph's
    machines section."""
    robot, gpu = free_port(), free_port()
    g = tmp_path / "g.yaml"
    g.write_text(f"""name: g
stop_grace_s: 2.0
machines:
  robot: {{listen: ["tcp/127.0.0.1:{robot}"]}}
  gpu: {{listen: ["tcp/127.0.0.1:{gpu}"], connect: ["tcp/127.0.0.1:{robot}"]}}
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    machine: robot
    inputs: {{tick: timer/hz/20}}
  - id: double
    operator: atlas_flow.examples:Scale
    machine: gpu
    inputs: {{x: counter/value}}
  - id: sink
    operator: atlas_flow.examples:Collect
    machine: gpu
    params: {{count: 5}}
    inputs: {{x: double/y}}
    ends_graph: true
""")
    with Launched(g, "--machine", "robot", run_dir=tmp_path / "robot") as r, \
            Launched(g, "--machine", "gpu", run_dir=tmp_path / "gpu") as gp:
        assert gp.wait(30) == 0                      # values crossed from robot to gpu
        assert r.proc.poll() is None                 # robot's part keeps running on its own
        assert r.stop() == 0
    assert sorted(p.name for p in (tmp_path / "robot" / "logs").iterdir()) == ["counter.log"]
    assert sorted(p.name for p in (tmp_path / "gpu" / "logs").iterdir()) == ["double.log", "sink.log"]
    assert len(sink_lines((tmp_path / "gpu" / "logs" / "sink.log").read_text())) == 5
    assert "graph g on machine gpu: started 2 processes" in gp.console()


def test_a_busy_port_is_one_line_not_a_traceback(tmp_path):
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        g, _ = write_graph(tmp_path, PIPELINE, port=port)
        r = cli("run", str(g), "--run-dir", str(tmp_path / "run"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr + r.stdout
    assert r.stderr.strip().splitlines() == [  # found before any process starts: file, line, field, port
        f"{g}:2:32: network.listen[0]: tcp/127.0.0.1:{port}: port {port} on 127.0.0.1 is already in use "
        "(another run of this graph, or another program) (stop the other run, or choose another port)"]
