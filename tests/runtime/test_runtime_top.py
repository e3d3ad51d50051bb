"""``atlas-flow top``'s plain parts: the hook meter, averaging reports over a run, CPU shares,
and the report of a recording (node stats when recorded, per-topic rates and ages on the
recorded graph clock)."""
from __future__ import annotations

import time

import pytest

from atlas_flow.examples import Scalar
from atlas_flow.mcapio import McapSink
from atlas_flow.messages import Clock, Header, InputStats, NodeStats, attachment_for, encode
from atlas_flow.stats import HookMeter
from atlas_flow.top import average, cpu_shares, recording_report, render, render_topics
from runtime_helpers import cli


def test_hook_meter_reports_and_resets():
    m = HookMeter()
    for age in (5_000_000, 1_000_000, 3_000_000):
        m.record("rgbd", 0.010, age)
    m.record("tick", 0.001, None, inline=True)
    time.sleep(0.05)
    st = m.report("enc", received={"rgbd": 3, "tick": 1, "idle": 0}, dropped={"rgbd": 2}, sent={"features": 3})
    r = st.inputs["rgbd"]
    assert (r.handled, r.received, r.dropped) == (3, 3, 2)
    assert r.hook_ms_mean == pytest.approx(10.0) and r.hook_ms_max == pytest.approx(10.0)
    assert r.age_ms_p50 == pytest.approx(3.0) and r.age_ms_max == pytest.approx(5.0)
    assert 0 < r.busy < 1 and r.rate_hz > 0
    assert st.inputs["tick"].inline == 1 and st.inputs["tick"].age_ms_p50 == -1.0
    assert st.inputs["idle"].handled == 0 and st.rss_bytes > 0 and st.sent == {"features": 3}
    again = m.report("enc", received={"rgbd": 3}, dropped={}, sent={})
    assert again.inputs["rgbd"].handled == 0 and again.inputs["rgbd"].rate_hz == 0.0   # a new period


def _stats(node: str, cpu: float, period: float = 1.0, rate: float = 5.0, rss: int = 100 << 20) -> NodeStats:
    return NodeStats(node=node, pid=1, period_s=period, cpu_percent=cpu, rss_bytes=rss, threads=3,
                     inputs={"x": InputStats(received=10, rate_hz=rate, handled=5, hook_ms_mean=2.0,
                                             hook_ms_max=4.0, busy=0.01, age_ms_p50=7.0, age_ms_max=9.0)})


def test_average_and_shares():
    a = average([_stats("a", 50.0, 1.0, rate=2.0), _stats("a", 100.0, 3.0, rate=6.0, rss=300 << 20)])
    assert a.cpu_percent == pytest.approx(87.5) and a.period_s == pytest.approx(4.0)
    assert a.rss_bytes == 300 << 20 and a.inputs["x"].rate_hz == pytest.approx(5.0)
    assert a.inputs["x"].handled == 10 and a.inputs["x"].hook_ms_max == 4.0
    shares = cpu_shares([_stats("a", 150.0), _stats("b", 50.0)])
    assert shares == {"a": pytest.approx(0.75), "b": pytest.approx(0.25)}
    text = render([_stats("b", 50.0), _stats("a", 150.0)])
    lines = text.splitlines()
    assert lines[0].startswith("2 nodes") and lines[2].startswith("a ") and lines[3].startswith("b ")


def test_recording_report(tmp_path):
    path = tmp_path / "r.mcap"
    sink = McapSink(path)
    t0 = 1_000_000_000
    for i in range(11):       # 10 Hz sim clock, and a topic whose messages are 200 ms old
        now = t0 + i * 100_000_000
        sink.write("atlas/g/sim/clock", encode(Clock(header=Header(stamp=now))), attachment_for(Clock), log_time=i)
        sink.write("atlas/g/cam/x", encode(Scalar(value=i, header=Header(stamp=now - 200_000_000))),
                   attachment_for(Scalar), log_time=i * 100_000_000 + 1)
    for cpu in (10.0, 30.0, 50.0):
        sink.write("atlas/g/cam/_stats", encode(_stats("cam", cpu)), attachment_for(NodeStats), log_time=20)
    sink.close()
    nodes, topics, on_clock = recording_report(str(path))
    assert on_clock and [n.node for n in nodes] == ["cam"]
    assert nodes[0].cpu_percent == pytest.approx(40.0)          # the first report (start-up) left out
    x = next(t for t in topics if t.topic == "atlas/g/cam/x")
    assert x.count == 11 and all(d == pytest.approx(200.0) for d in x.delays_ms)
    assert "10.00" in render_topics(topics, on_clock)           # 10 messages per second
    r = cli("top", str(path))
    assert r.returncode == 0 and "cam" in r.stdout and "CPU shares" in r.stdout, r.stderr
    bad = cli("top", str(tmp_path / "missing.mcap"))
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
