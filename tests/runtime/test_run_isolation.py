"""Isolated runs: two runs of one graph on one machine, linked by zenoh, never hear each other;
CLI tools find the one live run or take --run; a taken listen port fails before any operator
starts. Real launchers, real runners, real zenoh on loopback."""
from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from atlas_flow.graph import GraphError, check_listen_free, load_graph, parse_graph
from atlas_flow.transport import check_run_name, run_namespace, strip_run
from runtime_helpers import Launched, cli, free_port, read_jsonl, wait_until

NODES = """nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    params: {{start: {start}}}
    inputs: {{tick: timer/hz/20}}
  - id: collect
    operator: atlas_flow.examples:Collect
    params: {{path: {out}}}
    inputs: {{x: counter/value}}
"""


def _graph(path: Path, network: str, start: int, out: Path, extra: str = "") -> Path:
    """The same graph ``iso`` (same name, same nodes); only its network and counter start differ."""
    path.write_text(f"name: iso\nnetwork: {network}\nstop_grace_s: 2.0\n{extra}" + NODES.format(start=start, out=out))
    return path


def _values(path: Path) -> list[float]:
    return [r["value"] for r in read_jsonl(path)]


def test_two_runs_of_one_graph_side_by_side(tmp_path):
    pa, pb = free_port(), free_port()
    out_a, out_b = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    ga = _graph(tmp_path / "a.yaml", f"{{listen: [tcp/127.0.0.1:{pa}]}}", 1000, out_a)
    # run B links to run A's port: one zenoh network, so only the run key spaces keep them apart
    rec_b = tmp_path / "b.mcap"
    gb = _graph(
        tmp_path / "b.yaml",
        f"{{listen: [tcp/127.0.0.1:{pb}], connect: [tcp/127.0.0.1:{pa}]}}",
        2000,
        out_b,
        extra=f"record: {{path: {rec_b}}}\n",
    )
    with Launched(ga, run_dir=tmp_path / "run-a") as a, Launched(gb, "--run", "iso-b", run_dir=tmp_path / "run-b") as b:
        wait_until(lambda: len(_values(out_a)) >= 20 and len(_values(out_b)) >= 20, 60, "both runs counting")
        assert "run iso-b" in b.console()
        run_a = next(line.rsplit("run ", 1)[1].strip() for line in a.console().splitlines() if "; run " in line)
        assert run_a.startswith("iso-") and run_a != "iso-b"

        # A tool reaching both runs does not guess: it names them and asks for --run
        both = ["-c", f"tcp/127.0.0.1:{pa}", "-c", f"tcp/127.0.0.1:{pb}"]
        p = cli("topics", "-g", str(ga), *both, "--duration", "1", timeout=60)
        assert p.returncode == 2, p.stdout + p.stderr
        assert "2 live runs of graph iso" in p.stderr and "iso-b" in p.stderr and run_a in p.stderr
        assert "--run" in p.stderr

        # --run joins one of them: topic names as inside the run, values of that run only
        p = cli("echo", "counter/value", "-g", str(gb), "--run", "iso-b", "--once", "--timeout", "20", timeout=60)
        assert p.returncode == 0, p.stdout + p.stderr
        assert "--- atlas/iso/counter/value" in p.stdout
        assert json.loads(p.stdout.split("]\n", 1)[1])["value"] >= 2000
        p = cli("hz", "counter/value", "-g", str(ga), "--run", run_a, "--duration", "2.5", "--every", "1", timeout=60)
        assert p.returncode == 0 and " Hz over " in p.stdout, p.stdout + p.stderr
        p = cli("topics", "-g", str(ga), "--run", run_a, "--duration", "1.5", timeout=60)
        assert p.returncode == 0 and "atlas/iso/counter/value" in p.stdout, p.stdout + p.stderr

        assert b.stop() == 0
        # with B gone, A is the one live run: found without --run
        p = cli("echo", "counter/value", "-g", str(ga), "--once", "--timeout", "20", timeout=60)
        assert p.returncode == 0, p.stdout + p.stderr
        assert 1000 <= json.loads(p.stdout.split("]\n", 1)[1])["value"] < 2000
        assert a.stop() == 0

    va, vb = _values(out_a), _values(out_b)
    assert va and vb
    assert all(1000 <= v < 2000 for v in va), "run A heard run B"
    assert all(v >= 2000 for v in vb), "run B heard run A"
    # run B's recorder was in run B: the topics keep their names, and hold B's samples only
    from atlas_flow.examples import Scalar
    from atlas_flow.messages import decode
    from atlas_flow.mcapio import McapReader

    assert "appears" not in (tmp_path / "run-b" / "logs" / "_recorder.log").read_text()  # told its run
    rec = [decode(Scalar, m.data).value for m in McapReader(rec_b).messages(topics={"atlas/iso/counter/value"})]
    assert len(rec) >= 20 and all(v >= 2000 for v in rec)

    # nothing live any more: a clear line, not a hang
    p = cli("echo", "counter/value", "-c", f"tcp/127.0.0.1:{pa}", "--name", "iso", "--run-wait", "1", timeout=60)
    assert p.returncode == 2 and "no live run of graph iso" in p.stderr, p.stdout + p.stderr


def test_taken_listen_port_fails_before_any_operator_starts(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        out = tmp_path / "c.jsonl"
        g = _graph(tmp_path / "c.yaml", f"{{mode: peer, listen: [tcp/127.0.0.1:{port}]}}", 0, out)
        problems = check_listen_free(load_graph(str(g)))
        assert len(problems) == 1
        assert problems[0].startswith(f"{g}:2:")  # file and line of the endpoint
        assert f"network.listen[0]: tcp/127.0.0.1:{port}: port {port} on 127.0.0.1 is already in use" in problems[0]
        p = cli("run", str(g), "--run-dir", str(tmp_path / "run"), timeout=60)
        assert p.returncode == 2
        assert f"network.listen[0]: tcp/127.0.0.1:{port}: port {port} on 127.0.0.1 is already in use" in p.stderr
        assert "Traceback" not in p.stderr
        assert not out.exists() and not (tmp_path / "run" / "logs").exists()
    # the port is free again: no problem
    assert check_listen_free(load_graph(str(g))) == []


def test_run_names_and_keys():
    assert run_namespace("iso-b") == "run/iso-b"
    assert strip_run("run/iso-b/atlas/iso/counter/value") == ("iso-b", "atlas/iso/counter/value")
    assert strip_run("atlas/iso/counter/value") == (None, "atlas/iso/counter/value")
    for bad in ["", "a/b", "a*", "x y", "$x"]:
        with pytest.raises(ValueError, match="run name"):
            check_run_name(bad)
    text = "name: g\nnetwork: {run: a/b}\nnodes: []\n"
    with pytest.raises(GraphError) as e:
        parse_graph(text, "g.yaml")
    assert e.value.problems[0].startswith("g.yaml:2:") and "network.run: run name 'a/b'" in e.value.problems[0]
    # a split graph's machines meet in one run named after the graph unless the file names it
    split = """name: sp
machines: {robot: {}, gpu: {}}
nodes:
  - {id: a, operator: "atlas_flow.examples:Counter", machine: robot, inputs: {tick: timer/hz/1}}
  - {id: b, operator: "atlas_flow.examples:Collect", machine: gpu, inputs: {x: a/value}}
"""
    from atlas_flow.graph import endpoints_for

    assert endpoints_for(parse_graph(split, "sp.yaml"), "robot", "launcher").namespace == "run/sp"
    named = split.replace("machines:", "network: {run: r1}\nmachines:")
    assert endpoints_for(parse_graph(named, "sp.yaml"), "gpu", "node").namespace == "run/r1"


def test_one_graph_file_twice_with_auto_ports(tmp_path):
    """``listen: [tcp/127.0.0.1:auto]``: the same file runs twice; each launch says its port."""
    out = tmp_path / "both.jsonl"
    g = _graph(tmp_path / "auto.yaml", "{listen: [tcp/127.0.0.1:auto]}", 1000, out)
    with Launched(g, run_dir=tmp_path / "r1") as one, Launched(g, run_dir=tmp_path / "r2") as two:
        wait_until(lambda: "listening on" in one.console() and "listening on" in two.console(), 60, "both launched")
        eps = [
            next(ln.split("listening on ", 1)[1].split(" ", 1)[0] for ln in x.console().splitlines() if "listening" in ln)
            for x in (one, two)
        ]
        assert eps[0] != eps[1] and all(e.startswith("tcp/127.0.0.1:") for e in eps)
        wait_until(lambda: len({r["pid"] for r in read_jsonl(out)}) == 2, 60, "both collectors writing")
        # the file names no port: the tool asks for the one the launcher printed
        p = cli("echo", "counter/value", "-g", str(g), "--once", timeout=60)
        assert p.returncode == 2 and "listen: auto" in p.stderr and "--connect" in p.stderr, p.stdout + p.stderr
        p = cli("echo", "counter/value", "-g", str(g), "-c", eps[1], "--once", "--timeout", "20", timeout=60)
        assert p.returncode == 0 and "--- atlas/iso/counter/value" in p.stdout, p.stdout + p.stderr
        assert one.stop() == 0 and two.stop() == 0
    with pytest.raises(GraphError, match=r"network\.connect\[0\]: tcp/127\.0\.0\.1:auto: port 'auto' works only in"):
        parse_graph("name: g\nnetwork: {connect: [tcp/127.0.0.1:auto]}\nnodes: []\n", "g.yaml")
