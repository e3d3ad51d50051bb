"""Standalone replay (no graph): what it publishes, with what timing and clock."""
from __future__ import annotations

import os
import threading
import time

import pytest

from atlas_flow.diff import diff_recordings
from atlas_flow.mcapio import McapReader, read_info
from atlas_flow.messages import Clock, decode
from atlas_flow.record import Recorder
from atlas_flow.replay import Player, ReplayOptions, parse_remaps, remap_key
from atlas_flow.transport import Endpoints, open_session

import recplay_helpers as H

CHAIN = os.path.join(H.DATA, "record_chain.mcap")
KILLED = os.path.join(H.DATA, "record_killed.mcap")


@pytest.fixture()
def sessions():
    port = H.free_port()
    a = open_session(Endpoints(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]))
    b = open_session(Endpoints(mode="peer", connect=[f"tcp/127.0.0.1:{port}"]))
    time.sleep(0.3)
    yield a, b
    b.close()
    a.close()


def _replay(a, b, path: str, out: str, **kw) -> tuple:
    rec = Recorder(b, out, prefix="atlas/*", flush_every_s=0.2).start()
    opts = ReplayOptions(**kw)
    player = Player(a, path, opts)
    keys = {remap_key(c.topic, opts.remap) for c in McapReader(path).channels() if player.filter(c.topic)}
    assert not player.matched(sorted(keys) + ([opts.clock_key] if opts.clock_key else []))
    time.sleep(0.2)
    stats = player.run()
    time.sleep(0.4)
    player.close()
    return stats, rec.stop()


def test_record_info_replay_roundtrip_equals_original(sessions, tmp_path):
    a, b = sessions
    out = str(tmp_path / "again.mcap")
    stats, summary = _replay(a, b, CHAIN, out, rate=0.0, clock_key="atlas/recplay/_replay/clock")
    info = read_info(CHAIN)
    assert stats.total == info.messages and summary.lost == 0
    again = read_info(out)
    for topic, s in info.topics.items():
        assert again.topics[topic].count == s.count and again.topics[topic].bytes == s.bytes
    # message by message, byte for byte (the synthesised clock is the only extra topic)
    res = diff_recordings(CHAIN, out, topics=["src/*", "double/*", "mix/*"])
    assert res.same, res.difference and res.difference.line()
    assert sum(res.compared.values()) == info.messages
    # the clock follows the recorded header stamps, never going back
    clock = [decode(Clock, m.data).header.stamp for m in McapReader(out).records() if m.topic.endswith("_replay/clock")]
    stamps = sorted({m.publish_time for m in McapReader(CHAIN).records()})
    assert clock == sorted(clock) and set(clock) <= set(stamps) and clock[-1] == stamps[-1]


def test_rate_scales_recorded_timing(sessions, tmp_path):
    a, b = sessions
    info = read_info(CHAIN)
    stats, _ = _replay(a, b, CHAIN, str(tmp_path / "x.mcap"), rate=4.0, topics=["src/*"])
    span = (info.topics["atlas/recplay/src/odom"].last_ns - info.topics["atlas/recplay/src/odom"].first_ns) / 1e9
    assert span / 4 * 0.9 <= stats.wall_s <= span / 4 + 0.5
    assert stats.published == {"atlas/recplay/src/odom": 40}


def test_start_duration_topics_and_remap(sessions, tmp_path):
    a, b = sessions
    msgs = [m for m in McapReader(CHAIN).records() if m.topic.endswith("src/odom")]
    t0 = min(m.log_time for m in McapReader(CHAIN).records())
    lo, hi = t0 + int(0.2e9), t0 + int(0.5e9)
    want = [m.data for m in msgs if lo <= m.log_time < hi]
    out = str(tmp_path / "w.mcap")
    remap = parse_remaps(["src/odom:camera/odom"], "recplay")
    stats, _ = _replay(a, b, CHAIN, out, rate=0.0, start_s=0.2, duration_s=0.3, topics=["src/odom"], remap=remap)
    got = [m.data for m in McapReader(out).records()]
    assert stats.published == {"atlas/recplay/camera/odom": len(want)}
    assert got == want and 5 < len(want) < len(msgs)
    assert {m.topic for m in McapReader(out).records()} == {"atlas/recplay/camera/odom"}


def test_remap_rules():
    maps = parse_remaps(["sim:camera", "sim/odom:base/odom", "atlas/a/x/y:atlas/b/x/y"], "g", "h")
    assert remap_key("atlas/g/sim/odom", maps) == "atlas/h/base/odom"     # longest match first
    assert remap_key("atlas/g/sim/rgbd", maps) == "atlas/h/camera/rgbd"
    assert remap_key("atlas/a/x/y", maps) == "atlas/b/x/y"
    assert remap_key("atlas/g/simx/rgbd", maps) == "atlas/g/simx/rgbd"    # whole parts only
    with pytest.raises(ValueError):
        parse_remaps(["nocolon"], "g")


def test_replay_of_a_killed_recording_recovers_completed_chunks(sessions, tmp_path):
    a, b = sessions
    out = str(tmp_path / "k.mcap")
    stats, summary = _replay(a, b, KILLED, out, rate=0.0)
    info = read_info(KILLED)
    assert not info.complete and stats.total == info.messages > 50
    assert sum(summary.written.values()) == info.messages


def test_loop_and_stop(sessions, tmp_path):
    a, b = sessions
    stats, _ = _replay(a, b, CHAIN, str(tmp_path / "l.mcap"), rate=0.0, loop=True, max_loops=3, topics=["src/*"])
    assert stats.passes == 3 and stats.total == 3 * 40
    # a looping replay stops when asked
    p = Player(a, CHAIN, ReplayOptions(rate=1.0, loop=True, topics=["src/*"]))
    threading.Timer(0.3, p.stop).start()
    t = time.monotonic()
    p.run()
    assert time.monotonic() - t < 2.0
    p.close()
