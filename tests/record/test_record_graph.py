"""Replay into a real graph (launcher + runners): --replace, the recorded clock, lockstep."""
from __future__ import annotations

import os

import pytest

from atlas_flow.diff import diff_recordings
from atlas_flow.graph import load_graph
from atlas_flow.mcapio import McapReader, read_info
from atlas_flow.messages import decode
from atlas_flow.replay import ReplayOptions, plan_graph_replay, replay_into_graph
from operators.msgs import Odometry, Twist

import recplay_helpers as H

CHAIN = os.path.join(H.DATA, "record_chain.mcap")
SIM = os.path.join(H.DATA, "record_sim_clock.mcap")


@pytest.fixture(autouse=True)
def _env(monkeypatch):
    monkeypatch.setenv("PYTHONPATH", H.child_env()["PYTHONPATH"])
    monkeypatch.setenv("ATLAS_FLOW_LOG", "WARNING")


def _graph(tmp_path, **kw) -> str:
    return H.write(str(tmp_path / "g.yaml"), H.chain_graph("recplay", H.free_port(), **kw))


def _run(tmp_path, recording, graph, out, *, deterministic, replace=("src",), rate=0.0, overrides=None):
    spec = load_graph(graph, overrides)
    plan = plan_graph_replay(recording, spec, replace)
    stats, rec = replay_into_graph(recording, spec, ReplayOptions(rate=rate), plan, deterministic=deterministic,
                                   record_path=out, run_dir=str(tmp_path / "run"), linger_s=0.5,
                                   console=open(os.devnull, "w"), step_timeout_s=20)
    return plan, stats, rec


def _by_topic(path: str, suffix: str, typ):
    return [decode(typ, m.data) for m in McapReader(path).records() if m.topic.endswith(suffix)]


def test_replace_drives_downstream_on_the_recorded_clock(tmp_path):
    out = str(tmp_path / "out.mcap")
    plan, stats, rec = _run(tmp_path, CHAIN, _graph(tmp_path), out, deterministic=False, rate=1.0)
    assert plan.topics == ["src/*", "external/*"] and plan.clock_key == "atlas/recplay/_replay/clock"
    assert stats.published == {"atlas/recplay/src/odom": 40} and rec.lost == 0
    odom = _by_topic(CHAIN, "src/odom", Odometry)
    twist = _by_topic(out, "double/twist", Twist)
    assert len(twist) == 40                                       # the live node handled every replayed sample
    assert [t.v for t in twist] == [2 * o.x for o in odom]
    lo, hi = odom[0].header.stamp, odom[-1].header.stamp
    # ctx.now() followed the replayed clock (recorded stamps), not the wall clock of today
    outside = [(i, t.header.stamp - lo) for i, t in enumerate(twist) if not lo <= t.header.stamp <= hi]
    assert not outside, outside
    assert all(abs(t.w * 1e9 - t.header.stamp) < 1e3 for t in twist)


def test_deterministic_twice_identical_changed_operator_differs(tmp_path):
    """Gated lockstep in the runner: a node merging two paths from one sample still sees
    the same input order every time."""
    g = _graph(tmp_path)
    a, b, c = (str(tmp_path / f"{n}.mcap") for n in "abc")
    _, sa, ra = _run(tmp_path, CHAIN, g, a, deterministic=True)
    _, sb, rb = _run(tmp_path, CHAIN, g, b, deterministic=True)
    assert sa.total == sb.total == 40 and ra.lost == rb.lost == 0
    res = diff_recordings(a, b)
    assert res.same, res.difference.line()
    assert res.compared["mix/mixed"] == 80 and res.compared["double/twist"] == 40
    mixed = _by_topic(a, "mix/mixed", Odometry)
    # in lockstep the odometry reaches mix before double's reaction to it, every time
    assert [(m.x, m.y) for m in mixed[:4]] == [(1.0, -1.0), (1.0, 2.0), (2.0, 2.0), (2.0, 4.0)]
    twist = _by_topic(a, "double/twist", Twist)
    odom = _by_topic(CHAIN, "src/odom", Odometry)
    assert [t.header.stamp for t in twist] == [o.header.stamp for o in odom]   # exactly the recorded clock
    # the same replay through a changed operator: diff names the topic, index and field
    H.write(g.replace("g.yaml", "g3.yaml"), open(g).read().replace("factor: 2.0", "factor: 3.0"))
    _run(tmp_path, CHAIN, g.replace("g.yaml", "g3.yaml"), c, deterministic=True)
    d = diff_recordings(a, c).difference
    assert d is not None and (d.topic, d.field) in {("double/twist", "v"), ("mix/mixed", "y")}
    assert d.index in (0, 1)


def test_deterministic_with_the_runtime_runner_on_a_sim_clock(tmp_path):
    """The runtime's own runner (cascade lockstep) on a chain without merges, fed the recorded sim clock."""
    g = _graph(tmp_path, clock="sim", mix=False)
    a, b = str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap")
    plan, sa, _ = _run(tmp_path, SIM, g, a, deterministic=True, replace=("src", "clk"))
    assert plan.clock_key is None                  # the recording has the clock: it is replayed as is
    _run(tmp_path, SIM, g, b, deterministic=True, replace=("src", "clk"))
    assert diff_recordings(a, b, topics=["double/*"]).same
    twist = _by_topic(a, "double/twist", Twist)
    odom = _by_topic(SIM, "src/odom", Odometry)
    assert [t.v for t in twist] == [2 * o.x for o in odom]
    # now() when double handled odom k = the last recorded clock sample before it
    assert all(0 < t.w * 1e9 <= 2e9 for t in twist)
    assert [t.w for t in twist] == sorted(t.w for t in twist)


def test_graph_record_section_records_the_run(tmp_path):
    """`record:` in the graph file: the launcher runs `atlas-flow record --graph ...` beside
    the operators and stops it last."""
    text = H.chain_graph("recplay", H.free_port(), limit=40, delay_s=1.5)
    text += f"record: {{path: '{tmp_path}/{{name}}-{{stamp}}.mcap', topics: ['src/*', 'double/*'], compression: lz4}}\n"
    g = H.write(str(tmp_path / "g.yaml"), text)
    from atlas_flow.launcher import Launcher

    with open(os.devnull, "w") as devnull:
        launcher = Launcher(load_graph(g), run_dir=str(tmp_path / "run"), console=devnull)
        launcher.start()
        assert launcher.wait(60) == 0
    path = launcher.recording_path
    info_topics = {t: s.count for t, s in read_info(path).topics.items()}
    assert info_topics["atlas/recplay/src/odom"] == 40
    assert info_topics["atlas/recplay/double/twist"] >= 38 and set(info_topics) == {
        "atlas/recplay/src/odom", "atlas/recplay/double/twist"}
    r = McapReader(path)
    list(r.records())
    assert r.state.complete and r.metadata("atlas-flow")["graph_text"] == text
