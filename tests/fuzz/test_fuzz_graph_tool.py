"""tools/fuzz_graph.py against a running graph: 10,000 bad samples on every input key, from
an outside plain zenoh session; no operator may crash and the drop counters must account
for every bad sample. Also the tool's own parts: its samples are all bad by the runner's
rules, and its oracle agrees with the real subscriber path."""
from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time

import fuzz_graph as fz  # tools/ is on sys.path (conftest.py)
import msgspec
import pytest
import yaml

from atlas_flow.graph_network import free_port
from atlas_flow.messages import Tick, attachment_for
from operators.msgs import EStop, Odometry, TaskEmbedding, Twist

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _graph(tmp: str, port: int) -> dict:
    ops = "tests.network.ops"
    return {
        "name": "fuzzme",
        "network": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{port}"]},
        "nodes": [
            {"id": "sensor", "operator": f"{ops}:Sensor", "inputs": {"tick": "timer/hz/20"}},
            {"id": "planner", "operator": f"{ops}:Planner", "inputs": {"odom": "sensor/odom"}},
            {"id": "driver", "operator": "operators.driver.operator:Driver",
             "inputs": {"cmd_in": "planner/cmd", "estop": "external/estop", "tick": "timer/hz/50"}},
            {"id": "rtap", "operator": f"{ops}:RobotTap", "params": {"path": os.path.join(tmp, "rtap.jsonl")},
             "inputs": {"cmd": "planner/cmd", "cmd_vel": "driver/cmd_vel", "odom": "sensor/odom"}},
        ],
        "stop_grace_s": 2.0,
    }


@pytest.mark.timeout(120)
def test_fuzz_running_graph_10000_per_input(tmp_path):
    tmp = str(tmp_path)
    graph = os.path.join(tmp, "g.yaml")
    with open(graph, "w") as f:
        yaml.safe_dump(_graph(tmp, free_port()), f)
    env = dict(os.environ, PYTHONPATH=REPO)
    log = open(os.path.join(tmp, "launch.log"), "w")
    launcher = subprocess.Popen([sys.executable, "-m", "atlas_flow.cli", "run", graph, "--run-dir", os.path.join(tmp, "run")],
                                cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        report_path = os.path.join(tmp, "report.json")
        r = subprocess.run([sys.executable, os.path.join(REPO, "tools", "fuzz_graph.py"), graph,
                            "--samples", "10000", "--json", report_path, "--wait", "30"],
                           cwd=REPO, env=env, capture_output=True, text=True, timeout=100)
        assert launcher.poll() is None, open(os.path.join(tmp, "launch.log")).read()[-3000:]
    finally:
        launcher.send_signal(2)
        try:
            launcher.wait(15)
        except subprocess.TimeoutExpired:
            launcher.kill()
            launcher.wait(5)
        log.close()
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    rep = json.load(open(report_path))
    keys = {"atlas/fuzzme/sensor/odom", "atlas/fuzzme/planner/cmd", "atlas/fuzzme/external/estop",
            "atlas/fuzzme/driver/cmd_vel"}
    assert set(rep["keys"]) == keys and all(k["sent"] == 10000 for k in rep["keys"].values())
    consumers = {(c["node"], c["input"]) for c in rep["consumers"]}
    assert consumers == {("planner", "odom"), ("driver", "cmd_in"), ("driver", "estop"), ("rtap", "cmd"),
                         ("rtap", "cmd_vel"), ("rtap", "odom")}
    # every bad sample counted once by every consumer of its key, none of them crashed
    assert rep["counted_total"] == rep["expected_total"] == 60000
    assert all(c["counted"] == c["sent"] for c in rep["consumers"])
    assert rep["crashes"] == 0
    assert all(len(n["pids_seen"]) == 1 and n["alive"] and n["errors_after"] == 0 for n in rep["nodes"].values())
    launch_log = open(os.path.join(tmp, "launch.log")).read()
    assert "exited with" not in launch_log.replace("exited with 0", "")
    # and the graph kept working through it: the driver kept ticking
    rows = [json.loads(x) for x in open(os.path.join(tmp, "rtap.jsonl"))]
    assert sum(1 for x in rows if x["input"] == "cmd_vel") > 100


@pytest.mark.parametrize("cls", [Twist, Odometry, EStop, TaskEmbedding, Tick])
def test_every_generated_sample_is_bad(cls):
    rng = random.Random(7)
    samples, by_kind = fz.make_samples(cls, 400, rng, max_size=64 << 10)
    assert len(samples) == 400 and sum(by_kind.values()) == 400
    for payload, att, kind in samples:
        assert fz.verdict(cls, payload, att) is not None, kind
    if fz.has_arrays(cls):
        assert by_kind.get("bad-array", 0) > 0
    assert set(by_kind) - {"schema"} <= set(fz.KINDS)


@pytest.mark.parametrize("cls", [Twist, Odometry, TaskEmbedding])
def test_valid_payloads_pass_the_oracle(cls):
    rng = random.Random(3)
    for _ in range(200):
        payload, _ = fz.valid_payload(cls, rng)
        assert fz.verdict(cls, payload, attachment_for(cls)) is None


def test_oracle_agrees_with_the_runner_subscriber():
    """The reasons the real subscriber (atlas_flow.transport.subscribe_typed) counts are the
    oracle's, sample by sample, over a zenoh session on loopback."""
    import zenoh

    from atlas_flow.transport import DropCounter, Endpoints, open_session, subscribe_typed

    port = free_port()
    sub_s = open_session(Endpoints(listen=[f"tcp/127.0.0.1:{port}"]))
    pub_s = open_session(Endpoints(connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        drops = DropCounter("test")
        got: list = []
        subscribe_typed(sub_s, "fz/twist", Twist, lambda m, _s: got.append(m), drops)
        rng = random.Random(11)
        samples, _ = fz.make_samples(Twist, 300, rng, max_size=32 << 10)
        good = [(fz.valid_payload(Twist, rng)[0], attachment_for(Twist), "good") for _ in range(20)]
        pub = pub_s.declare_publisher("fz/twist", congestion_control=zenoh.CongestionControl.BLOCK)
        time.sleep(0.5)
        want: dict[str, int] = {}
        for payload, att, _kind in samples + good:
            v = fz.verdict(Twist, payload, att)
            if v is not None:
                want[v] = want.get(v, 0) + 1
            pub.put(payload, attachment=att) if att is not None else pub.put(payload)
        deadline = time.monotonic() + 10
        while drops.total + len(got) < len(samples) + len(good) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert dict(drops.counts) == want
        assert len(got) == len(good) and all(isinstance(m, Twist) for m in got)
    finally:
        pub_s.close()
        sub_s.close()


def test_targets_cover_external_sources_and_skip_timers(tmp_path):
    from atlas_flow.graph import parse_graph

    g = _graph(str(tmp_path), 7999)
    spec = parse_graph(yaml.safe_dump(g), str(tmp_path / "g.yaml"))
    targets = {t.key: t for t in fz.targets_of(spec)}
    assert set(targets) == {"atlas/fuzzme/sensor/odom", "atlas/fuzzme/planner/cmd", "atlas/fuzzme/external/estop",
                            "atlas/fuzzme/driver/cmd_vel"}
    assert targets["atlas/fuzzme/external/estop"].type == "operators.msgs:EStop"
    assert sorted((c.node, c.input) for c in targets["atlas/fuzzme/planner/cmd"].consumers) == \
        [("driver", "cmd_in"), ("rtap", "cmd")]
    assert msgspec.json.decode(msgspec.json.encode(fz.KINDS)) == fz.KINDS
