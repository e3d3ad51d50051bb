"""The transport in real processes: bad samples from outside are dropped and counted (and
the operator keeps running), latched topics reach late and restarted subscribers, and the
input queue policies behave as declared with their drop counters visible in ``_diag``."""
from __future__ import annotations

import json
import time

import msgspec
import zenoh

from atlas_flow.examples import Scalar
from atlas_flow.messages import attachment_for, encode
from runtime_helpers import Launched, Tap, cli, read_jsonl, wait_until, write_graph

WRONG = """nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/20}
  - id: double
    operator: atlas_flow.examples:Scale
    inputs:
      x: {source: counter/value, queue: {policy: fifo, size: 64}}
  - id: sink
    operator: atlas_flow.examples:Collect
    params: {path: SINK}
    inputs: {x: double/y}
"""


def plain_session(port: int) -> zenoh.Session:
    """An outside program: plain zenoh, nothing of atlas_flow."""
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(c)


def test_wrong_type_and_malformed_samples_are_dropped_counted_and_not_fatal(tmp_path):
    sink = tmp_path / "sink.jsonl"
    g, port = write_graph(tmp_path, WRONG.replace("SINK", str(sink)))
    with Launched(g, "--run", "t") as run, Tap(port) as tap:
        pids = tap.node_pids("g", ["counter", "double", "sink"])
        s = plain_session(port)
        try:  # a plain zenoh program sees the run's keys under its namespace run/<run>/
            pub = s.declare_publisher("run/t/atlas/g/counter/value")
            wait_until(lambda: pub.matching_status.matching, 10, "the outside publisher to match double")
            good = encode(Scalar(value=1.0))
            for _ in range(5):
                pub.put(good, attachment=b"some.module:Other#0123456789abcdef")   # another type
            pub.put(good)                                                           # no type at all
            for _ in range(3):
                pub.put(b"\xc1\xc1\xc1", attachment=attachment_for(Scalar))       # not msgpack
            pub.put(msgspec.msgpack.encode({"value": "high"}), attachment=attachment_for(Scalar))  # wrong field type
            for _ in range(2):
                pub.put(good, attachment=b"atlas_flow.examples:Scalar#0000000000000000")  # stale schema
        finally:
            s.close()

        def counts():
            d = tap.latest("atlas/g/double/_diag")
            want = {"x.wrong-type": 6, "x.malformed": 4, "x.schema-mismatch": 2}
            return d if d and all(d.dropped.get(k) == v for k, v in want.items()) else None
        d = wait_until(counts, 10, "the drops in double's diagnostics")
        assert d.pid == pids["double"] and d.errors == 0
        # still the same process, still delivering
        n = len(read_jsonl(sink))
        wait_until(lambda: len(read_jsonl(sink)) > n + 5, 10, "sink to keep receiving")
        later = tap.node_pids("g", ["double"])
        assert later["double"] == pids["double"] and run.proc.poll() is None
        assert {x["pid"] for x in read_jsonl(sink)} == {pids["sink"]}
        assert "exited with" not in run.console()
    # logged, rate-limited: not one warning per dropped sample
    log = (run.run_dir / "logs" / "double.log").read_text()
    warnings = [ln for ln in log.splitlines() if "double.x: dropped a sample" in ln]
    assert 1 <= len(warnings) <= 2, warnings
    assert "wrong-type: got some.module:Other, want atlas_flow.examples:Scalar" in warnings[0]


LATCHED = """nodes:
  - id: task
    operator: atlas_flow.examples:Counter
    params: {start: 42}
    inputs: {tick: timer/ms/600000}      # publishes once, at start, then idles
  - id: listener
    operator: atlas_flow.examples:Collect
    params: {path: OUT, count: 1}
    inputs:
      x: {source: task/value, latched: true}
    restart: {policy: always, max: 2, backoff_s: 0.5}
"""


def test_latched_topic_reaches_late_and_restarted_subscribers(tmp_path):
    out = tmp_path / "listener.jsonl"
    g, port = write_graph(tmp_path, LATCHED.replace("OUT", str(out)))
    with Launched(g) as run:
        # listener exits after its first value and is started again twice, long after the
        # only publication: each time the latched value must be there
        wait_until(lambda: len(read_jsonl(out)) >= 3, 25, "three listener runs")
        lines = read_jsonl(out)
        assert [x["value"] for x in lines] == [42.0] * 3
        assert len({x["pid"] for x in lines}) == 3
        assert "listener exited with 0; restart 2/2" in run.console()
        # each restarted process says what it got back
        log = (run.run_dir / "logs" / "listener.log").read_text()
        assert "restart 1: restored latched input x from task/value" in log
        assert "restart 2: restored latched input x from task/value" in log
        assert "restart 0" not in log
        # and a subscriber from outside, started late, gets it too
        r = cli("echo", "task/value", "--once", "--graph", str(g), "--timeout", "10")
        assert r.returncode == 0, r.stderr
        assert json.loads("\n".join(r.stdout.splitlines()[1:]))["value"] == 42.0
        assert run.proc.poll() is None


POLICY = """nodes:
  - id: burst
    operator: runtime_test_ops:Burst
    params: {count: 20}
    inputs: {tick: timer/ms/700}
  - id: latest
    operator: runtime_test_ops:SlowSink
    params: {path: DIR/latest.jsonl, work_s: 0.02}
    inputs:
      x: {source: burst/value, queue: {policy: latest, size: 1}}
  - id: fifo
    operator: runtime_test_ops:SlowSink
    params: {path: DIR/fifo.jsonl, work_s: 0.02}
    inputs:
      x: {source: burst/value, queue: {policy: fifo, size: 5}}
  - id: block
    operator: runtime_test_ops:SlowSink
    params: {path: DIR/block.jsonl, work_s: 0.02}
    inputs:
      x: {source: burst/value, queue: {policy: block, size: 2}}
"""


def per_burst(path) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for x in read_jsonl(path):
        out.setdefault(int(x["v"]) // 1000, []).append(int(x["v"]) % 1000)
    return out


def test_queue_policies_behave_as_declared(tmp_path):
    g, port = write_graph(tmp_path, POLICY.replace("DIR", str(tmp_path)))
    files = {p: tmp_path / f"{p}.jsonl" for p in ("latest", "fifo", "block")}
    with Launched(g), Tap(port) as tap:
        tap.node_pids("g", ["burst", "latest", "fifo", "block"])
        # a burst is complete once the next one has begun; the first one seen may be partial
        wait_until(lambda: all(len(per_burst(f)) >= 4 for f in files.values()), 20, "four bursts in every sink")
        time.sleep(1.2)  # one more diagnostics period
        bursts = {p: per_burst(f) for p, f in files.items()}
        diag = {p: tap.latest(f"atlas/g/{p}/_diag") for p in files}
    for p, b in bursts.items():
        full = sorted(b)[1:-1]
        assert len(full) >= 2, (p, b)
        for k in full:
            got = b[k]
            assert got == sorted(got), (p, got)                   # never reordered
            if p == "block":
                assert got == list(range(20)), got                # nothing dropped
            elif p == "fifo":
                assert got[-5:] == [15, 16, 17, 18, 19] and len(got) < 20, got   # the newest 5 kept
            else:
                assert got[-1] == 19 and len(got) < 20, got       # only the newest kept
    # the drop counters are visible to anyone on the graph
    assert "x" not in diag["block"].dropped
    assert diag["fifo"].dropped["x"] > 0 and diag["latest"].dropped["x"] > diag["fifo"].dropped["x"]
    for p in files:
        assert diag[p].received["x"] >= 60
