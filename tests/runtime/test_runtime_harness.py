"""Operators under the in-process Harness, and the runner's input queues and timers."""
from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from atlas_flow.examples import Blob, Collect, Counter, Ping, Pong, Scalar, Scale, Sum
from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray, Tick
from atlas_flow.runner import Inbox, Timers


def test_counter_counts_ticks_and_stops_at_its_limit():
    h = Harness(Counter, {"start": 10, "step": 2.5, "limit": 3})
    for k in range(3):
        h.feed("tick", Tick(count=k), at_ns=1000 * k)
    vals = h.take("value")
    assert [v.value for v in vals] == [10.0, 12.5, 15.0]
    assert [v.header.stamp for v in vals] == [0, 1000, 2000]   # stamped on the graph clock
    assert [v.header.seq for v in vals] == [1, 2, 3]
    assert h.ctx.stop_code is None
    h.feed("tick", Tick())
    assert h.ctx.stop_code == 0 and h.take("value") == []


def test_scale_keeps_the_input_stamp_and_crashes_on_purpose():
    h = Harness(Scale, {"factor": -3})
    h.set_time(99)
    h.feed("x", Scalar(value=2.0, header=Scalar().header.__class__(stamp=42)))
    (y,) = h.take("y")
    assert y.value == -6.0 and y.header.stamp == 42
    h = Harness(Scale, {"crash_after": 2})
    h.feed("x", Scalar(value=1.0))
    with pytest.raises(RuntimeError, match="crashing on purpose at input 2"):
        h.feed("x", Scalar(value=1.0))


def test_sum_waits_for_both_inputs():
    h = Harness(Sum)
    h.feed("a", Scalar(value=1.0))
    assert h.take("sum") == []
    h.feed("b", Scalar(value=2.0))
    h.feed("a", Scalar(value=5.0))
    assert [s.value for s in h.take("sum")] == [3.0, 7.0]


def test_collect_writes_lines_and_stops_after_count(tmp_path):
    path = tmp_path / "out.jsonl"
    # roundtrip=False: the harness would decode an any-type (Message) input as a bare Message,
    # while the runner decodes it as the type the sample names
    h = Harness(Collect, {"path": str(path), "count": 2}, roundtrip=False)
    h.feed("x", Scalar(value=1.5), at_ns=7)
    assert h.ctx.stop_code is None
    h.feed("x", Tick(count=3))
    assert h.ctx.stop_code == 0
    h.close()
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    assert [(ln["n"], ln["value"], ln["type"]) for ln in lines] == [(1, 1.5, "Scalar"), (2, None, "Tick")]
    assert lines[0]["now"] == 7


def test_pong_echoes_blobs_bit_exact():
    h = Harness(Pong)
    data = np.arange(1000, dtype=np.uint16).reshape(10, 100)
    h.feed("ping", Blob(data=NDArray.of(data), sent_ns=5))
    (out,) = h.take("pong")
    assert out.sent_ns == 5 and np.array_equal(out.data.array(), data)


def test_ping_measures_round_trips_against_pong(tmp_path):
    """Ping and Pong wired by hand through two harnesses, as the launcher would wire them."""
    out = tmp_path / "rtt.json"
    ping = Harness(Ping, {"sizes": [64, 4096], "rounds": 5, "warmup": 2, "out": str(out)})
    pong = Harness(Pong)
    ping.feed("tick", Tick())
    for _ in range(2 * 7):
        (p,) = ping.take("ping")
        pong.feed("ping", p)
        ping.feed("pong", pong.take("pong")[0])
    assert ping.ctx.stop_code == 0
    res = json.loads(out.read_text())
    assert sorted(res) == ["4096", "64"] and all(len(v) == 5 and min(v) > 0 for v in res.values())


def test_ping_resends_a_ping_lost_before_pong_was_up(tmp_path):
    ping = Harness(Ping, {"sizes": [64], "rounds": 1, "warmup": 0, "out": str(tmp_path / "r.json")})
    ping.feed("tick", Tick())
    first = ping.take("ping")
    assert len(first) == 1
    ping.feed("tick", Tick())          # no pong came: the next tick sends it again
    (again,) = ping.take("ping")
    ping.feed("pong", first[0])        # a late answer to the lost attempt is ignored
    assert ping.ctx.stop_code is None
    ping.feed("pong", again)
    assert ping.ctx.stop_code == 0


def test_unknown_input_and_output_are_errors():
    h = Harness(Scale)
    with pytest.raises(KeyError, match="no input 'y'"):
        h.feed("y", Scalar())
    with pytest.raises(KeyError, match="no output 'z'"):
        h.op.send("z", Scalar())


# ---------------------------------------------------------------- input queues of the runner

def fill(inbox: Inbox, name: str, n: int) -> None:
    for i in range(n):
        inbox.put(name, i)


def drain(inbox: Inbox) -> list[tuple[str, int]]:
    out = []
    while (item := inbox.get(0.01)) is not None:
        out.append(item)
    return out


def test_latest_keeps_only_the_newest():
    ib = Inbox()
    ib.add_input("x", "latest", 1)
    fill(ib, "x", 10)
    assert drain(ib) == [("x", 9)]
    assert ib.received["x"] == 10 and ib.dropped["x"] == 9


def test_fifo_drops_the_oldest_and_counts():
    ib = Inbox()
    ib.add_input("x", "fifo", 4)
    fill(ib, "x", 10)
    assert drain(ib) == [("x", i) for i in range(6, 10)]
    assert ib.dropped["x"] == 6


def test_block_makes_the_producer_wait_and_drops_nothing():
    ib = Inbox()
    ib.add_input("x", "block", 2)
    done = threading.Event()
    t = threading.Thread(target=lambda: (fill(ib, "x", 6), done.set()))
    t.start()
    time.sleep(0.2)
    assert not done.is_set()                 # blocked on the third sample
    got = []
    while len(got) < 6:
        item = ib.get(1.0)
        assert item is not None
        got.append(item[1])
    t.join(2)
    assert done.is_set() and got == list(range(6)) and ib.dropped["x"] == 0


def test_inputs_are_served_in_arrival_order_across_queues():
    ib = Inbox()
    ib.add_input("a", "fifo", 10)
    ib.add_input("b", "fifo", 10)
    for name, v in [("a", 1), ("b", 2), ("a", 3), ("b", 4), ("b", 5)]:
        ib.put(name, v)
    assert drain(ib) == [("a", 1), ("b", 2), ("a", 3), ("b", 4), ("b", 5)]


def test_closing_the_inbox_releases_a_blocked_producer():
    ib = Inbox()
    ib.add_input("x", "block", 1)
    t = threading.Thread(target=fill, args=(ib, "x", 3))
    t.start()
    time.sleep(0.1)
    ib.close()
    t.join(2)
    assert not t.is_alive() and ib.get(0.01) is None


def test_timers_fire_on_the_graph_clock():
    tm = Timers({"fast": 10, "slow": 25})
    assert tm.due(0) == [("fast", 0), ("slow", 0)]
    assert tm.due(9) == []
    assert tm.due(10) == [("fast", 10)]
    assert tm.due(27) == [("fast", 27), ("slow", 27)]   # late: one tick, the next on the period grid
    assert tm.next == {"fast": 30, "slow": 50}
    t = tm.tick("fast", 27)
    assert (t.count, t.header.stamp, t.header.seq) == (1, 27, 1)
