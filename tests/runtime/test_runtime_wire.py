"""The split (v2) wire format and the inline hot path in real processes: large arrays arrive
intact as views of the received buffer; bad split samples from outside are dropped and counted;
the recorder stores one msgpack document per message whatever the wire carried; hooks that run
straight from zenoh's callback keep arrival order and never overlap; every runner publishes
NodeStats, and ``atlas-flow top`` shows them."""
from __future__ import annotations

import time

import msgspec
import numpy as np
import zenoh

from atlas_flow.examples import Blob
from atlas_flow.mcapio import McapReader
from atlas_flow.messages import FRAME_SEP, Frame, NDArray, NodeStats, attachment_for, encode, pack
from atlas_flow.record import Recorder
from atlas_flow.transport import Endpoints, TypedPublisher, open_session
from runtime_helpers import Launched, Tap, cli, free_port, read_jsonl, wait_until, write_graph
from test_runtime_transport import plain_session

BIG = """nodes:
  - id: source
    operator: runtime_test_ops:BigSource
    params: {size: 300000}
    inputs: {tick: timer/hz/20}
  - id: check
    operator: runtime_test_ops:BlobCheck
    params: {path: OUT}
    inputs:
      blob: {source: source/blob, queue: {policy: fifo, size: 8}}
"""


def test_large_arrays_arrive_intact_and_bad_split_samples_are_counted(tmp_path):
    out = tmp_path / "check.jsonl"
    g, port = write_graph(tmp_path, BIG.replace("OUT", str(out)))
    with Launched(g, "--run", "t") as run, Tap(port) as tap:
        pids = tap.node_pids("g", ["source", "check"])
        wait_until(lambda: len(read_jsonl(out)) >= 10, 20, "ten checked blobs")
        lines = read_jsonl(out)
        assert all(x["ok"] and x["size"] == 300000 and x["readonly"] for x in lines), lines[:3]
        # an outside program sending damaged split samples: dropped, counted, not fatal
        s = plain_session(port)
        try:
            pub = s.declare_publisher("run/t/atlas/g/source/blob", congestion_control=zenoh.CongestionControl.BLOCK)
            wait_until(lambda: pub.matching_status.matching, 10, "the outside publisher to match check")
            good, att = pack(Blob(data=NDArray.of(np.zeros(40_000, np.uint8))))
            head = attachment_for(Blob) + FRAME_SEP
            frame = msgspec.msgpack.decode(att.split(FRAME_SEP, 1)[1], type=Frame)
            bad_shape = msgspec.msgpack.encode(Frame(frame.version, frame.path, frame.dtype, [40_001], frame.rest))
            bad_version = msgspec.msgpack.encode(Frame(9, frame.path, frame.dtype, frame.shape, frame.rest))
            bad_path = msgspec.msgpack.encode(Frame(frame.version, ["sent_ns"], frame.dtype, frame.shape, frame.rest))
            for a in (head + b"\x93\x01", head + bad_shape, head + bad_version, head + bad_path):
                pub.put(good, attachment=a)
                time.sleep(0.05)
        finally:
            s.close()

        def counts():
            d = tap.latest("atlas/g/check/_diag")
            return d if d and d.dropped.get("blob.malformed") == 4 else None
        d = wait_until(counts, 10, "four malformed split samples in check's diagnostics")
        assert d.pid == pids["check"] and d.errors == 0
        n = len(read_jsonl(out))
        wait_until(lambda: len(read_jsonl(out)) > n + 3, 10, "check to keep receiving")
        assert run.proc.poll() is None
        # outside tools read split topics too
        r = cli("echo", "source/blob", "--once", "--graph", str(g), "--timeout", "10")
        assert r.returncode == 0, r.stderr
        assert '"ndarray": "|u1"' in r.stdout and "300000" in r.stdout, r.stdout[-500:]


def test_recorder_stores_one_msgpack_document_per_split_message(tmp_path):
    port = free_port()
    a = open_session(Endpoints(listen=[f"tcp/127.0.0.1:{port}"]))
    b = open_session(Endpoints(connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        path = str(tmp_path / "r.mcap")
        rec = Recorder(b, path, prefix="atlas/w", patterns=["*"], flush_every_s=0.2).start()
        pub = TypedPublisher(a, "atlas/w/cam/blob", Blob, block=True)
        end = time.monotonic() + 10
        while not pub._pub.matching_status.matching:
            assert time.monotonic() < end, "recorder never subscribed"
            time.sleep(0.02)
        msgs = [Blob(data=NDArray.of(np.full((120, 160, 3), i, np.uint8)), sent_ns=i) for i in range(5)]
        msgs.append(Blob(data=NDArray.of(np.zeros(8, np.uint8)), sent_ns=99))     # small: v1 on the wire
        for m in msgs:
            pub.put(m)
        time.sleep(0.5)
        s = rec.stop()
        assert s.lost == 0
    finally:
        b.close()
        a.close()
    got = list(McapReader(path).records())
    assert [m.data for m in got] == [encode(m) for m in msgs]          # v1 documents, byte for byte
    assert {m.channel.attachment for m in got} == {attachment_for(Blob)}
    assert msgspec.msgpack.decode(got[2].data)["data"][1] == [120, 160, 3]   # readable without atlas_flow


ORDER = """nodes:
  - id: burst
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/ms/2}
  - id: sink
    operator: runtime_test_ops:OrderSink
    params: {path: OUT}
    inputs:
      x: {source: burst/value, queue: {policy: fifo, size: 1000}}
      tick: timer/ms/3
"""

BURSTS = """nodes:
  - id: burst
    operator: runtime_test_ops:Burst
    params: {count: 300}
    inputs: {tick: timer/ms/400}
  - id: sink
    operator: runtime_test_ops:OrderSink
    params: {path: OUT}
    inputs:
      x: {source: burst/value, queue: {policy: latest, size: 1}}
"""


def test_inline_hooks_keep_order_never_overlap_and_show_in_stats(tmp_path):
    out = tmp_path / "order.jsonl"
    g, port = write_graph(tmp_path, ORDER.replace("OUT", str(out)))
    with Launched(g), Tap(port) as tap:
        tap.node_pids("g", ["burst", "sink"])
        tap.keep("atlas/g/sink/_stats", NodeStats)

        def inline_seen():
            rows = [x for x in read_jsonl(out) if x["in"] == "x"]
            return len(rows) >= 800 and any(not x["main"] for x in rows)
        wait_until(inline_seen, 40, "values handled inline (off the main thread)")
        time.sleep(1.2)
        lines = read_jsonl(out)
        st = tap.latest("atlas/g/sink/_stats")
        r = cli("top", "--graph", str(g), "--once", "--timeout", "10")
    xs = [x["v"] for x in lines if x["in"] == "x"]
    assert xs == sorted(xs) and len(set(xs)) == len(xs)      # never reordered, never twice
    assert xs[-1] - xs[0] + 1 == len(xs)                     # fifo: none lost in between
    assert not any(x["overlap"] for x in lines)               # one hook at a time, on either thread
    assert any(x["main"] for x in lines if x["in"] == "tick")  # timer ticks still on the main thread
    assert st is not None and st.node == "sink" and st.rss_bytes > 0 and st.cpu_percent >= 0
    assert st.inputs["x"].received >= 800 and st.inputs["tick"].rate_hz > 10 and st.inputs["x"].rate_hz > 10
    assert 0 <= st.inputs["x"].inline <= st.inputs["x"].handled
    assert st.inputs["tick"].age_ms_p50 >= 0                  # ticks carry a stamp: their age is known
    assert r.returncode == 0, r.stderr
    assert "sink" in r.stdout and "burst" in r.stdout and "rate Hz" in r.stdout


def test_bursts_still_go_by_the_queue_policy(tmp_path):
    """Samples that pile up behind inline hooks would wait in zenoh, in order, and a latest
    input would handle every stale one: the runner sees them come back to back and queues
    that input again, so the policy drops them."""
    out = tmp_path / "order.jsonl"
    g, port = write_graph(tmp_path, BURSTS.replace("OUT", str(out)))
    with Launched(g):
        def bursts():
            rows = [int(x["v"]) for x in read_jsonl(out) if x["in"] == "x"]
            by: dict[int, list[int]] = {}
            for v in rows:
                by.setdefault(v // 1000, []).append(v % 1000)
            return by if len(by) >= 5 else None
        by = wait_until(bursts, 40, "five bursts")
    full = sorted(by)[1:-1]
    for k in full:
        assert by[k] == sorted(by[k]) and by[k][-1] == 299, by[k]   # in order, the newest kept
    assert any(len(by[k]) < 300 for k in full[-2:]), {k: len(by[k]) for k in full}  # stale ones dropped


def test_inline_can_be_turned_off(tmp_path):
    out = tmp_path / "order.jsonl"
    g, port = write_graph(tmp_path, ORDER.replace("OUT", str(out)))
    from runtime_helpers import graph_env

    with Launched(g, env=graph_env(ATLAS_FLOW_INLINE="0")):
        wait_until(lambda: len([x for x in read_jsonl(out) if x["in"] == "x"]) >= 500, 30, "500 values")
    assert all(x["main"] for x in read_jsonl(out))
