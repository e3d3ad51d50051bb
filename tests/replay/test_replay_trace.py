"""Input traces and the replay schedule, without zenoh or processes (atlas_flow.lockstep)."""
from __future__ import annotations

import random

import numpy as np
import pytest

from atlas_flow.lockstep import (InputTrace, NodeTrace, Received, TraceError, TraceSchedule, Tracer, collect_traces,
                                 map_to_recorded, node_seed, seed_rngs)
from atlas_flow.messages import Clock, Header, Tick, decode, encode
from atlas_flow.runner import Inbox


def _msg(stamp: int, seq: int) -> Clock:
    return Clock(header=Header(stamp=stamp, seq=seq))


def test_tracer_lists_handled_inputs_in_order_with_receive_index_and_header():
    batches: list[InputTrace] = []
    t = Tracer(None, "g", "mapper", operator="m:M", params={"a": 1}, max_batch=3, publish=batches.append)
    r1, r2, r3 = (t.arrived("rgbd", _msg(i * 10, i)) for i in (1, 2, 3))
    c1 = t.arrived("__clock__", _msg(5, 1))
    assert (r1.k, r2.k, r3.k, c1.k) == (1, 2, 3, 1)
    # the live run handled rgbd 1, skipped 2 (a "latest" queue), then the clock, then rgbd 3
    assert t.handled("rgbd", r1) is r1.msg
    t.handled("__clock__", c1)
    t.handled("rgbd", r3)                       # third entry: a full batch goes out
    t.handled("tick", Tick(count=1))            # a bare sample (wall timer): k 0
    t.close()
    assert [b.start for b in batches] == [0, 3] and batches[-1].final
    assert batches[0].operator == "m:M" and batches[0].params == '{"a": 1}' and batches[1].operator == ""
    # the batches survive the wire and join into one trace
    tr = collect_traces(("mapper", decode(InputTrace, encode(b))) for b in batches)["mapper"]
    assert tr.entries == [("rgbd", 1), ("__clock__", 1), ("rgbd", 3), ("tick", 0)]
    assert tr.headers[:3] == [(10, 1), (5, 1), (30, 3)]
    assert tr.final and not tr.gap and tr.seed == t.seed and tr.params == {"a": 1}


def test_a_lost_batch_is_a_gap_and_a_restart_starts_a_new_trace():
    a = InputTrace(node="n", inputs=["x"], codes=[0, 0], k=[1, 2], start=0)
    b = InputTrace(node="n", inputs=["x"], codes=[0], k=[5], start=4)
    assert collect_traces([("n", a), ("n", b)])["n"].gap == "entries 2..3 missing"
    again = InputTrace(node="n", inputs=["x"], codes=[0], k=[1], start=0)
    assert collect_traces([("n", a), ("n", again)])["n"].entries == [("x", 1)]
    with pytest.raises(TraceError, match="malformed"):
        collect_traces([("n", InputTrace(node="n", inputs=["x"], codes=[3], k=[1]))])


def test_take_skips_what_the_live_run_skipped():
    inbox = Inbox()
    inbox.add_input("rgbd", "block", 100)
    for k in (1, 2, 3, 4):
        inbox.put("rgbd", Received(k, f"frame{k}"))
    assert Tracer.take(inbox, "rgbd", 3).msg == "frame3"     # 1 and 2 were not handled live
    assert Tracer.take(inbox, "rgbd", 0).msg == "frame4"     # 0: just the next one


def test_schedule_steps_each_node_when_its_sample_exists_and_names_a_stall():
    sources = {"enc": {"rgbd": "g/sim/rgbd", "__clock__": "g/sim/clock"},
               "map": {"features": "g/enc/features", "__clock__": "g/sim/clock"}}
    traces = {"enc": [("__clock__", 1), ("rgbd", 2)], "map": [("features", 1), ("__clock__", 2)]}
    s = TraceSchedule(traces, sources)
    produced = {"g/sim/clock": 1}
    assert s.next_ready(lambda k: produced.get(k, 0)) == ("enc", "__clock__", 1)
    s.advance("enc")
    assert s.next_ready(lambda k: produced.get(k, 0)) is None          # rgbd 2 not published yet
    produced["g/sim/rgbd"] = 2
    assert s.next_ready(lambda k: produced.get(k, 0)) == ("enc", "rgbd", 2)
    s.advance("enc")
    produced["g/enc/features"] = 1
    assert s.next_ready(lambda k: produced.get(k, 0)) == ("map", "features", 1)
    s.advance("map")
    assert not s.done and s.left() == 1
    stalled = s.stalled(lambda k: produced.get(k, 0))
    assert stalled == ["map waits for input __clock__ (sample 2 of g/sim/clock; 1 were sent) at step 2 of 2"]


def test_schedule_rejects_traces_of_another_graph_and_wall_timers():
    with pytest.raises(TraceError, match="map.pose"):
        TraceSchedule({"map": [("pose", 1)]}, {"map": {"rgbd": "k"}})
    with pytest.raises(TraceError, match=r"wall-clock timers\): map.tick"):
        TraceSchedule({"map": [("tick", 0)]}, {"map": {"tick": "timer"}})


def test_entries_on_recorded_inputs_are_found_by_header():
    # live: the node got frames with seq 1..4, the recorder missed seq 1 and seq 3
    tr = NodeTrace("enc", entries=[("rgbd", 1), ("rgbd", 3), ("rgbd", 4), ("clock", 7)],
                   headers=[(0, 1), (20, 3), (30, 4), (5, 9)])
    entries, skipped = map_to_recorded(tr, {"rgbd": [(10, 2), (30, 4)]})
    assert entries == [("rgbd", 2), ("clock", 7)] and skipped == 2


def test_seeds_are_replayed_and_seed_every_generator(monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_SEEDS", '{"mapper": 1234}')
    assert node_seed("mapper") == 1234
    monkeypatch.delenv("ATLAS_FLOW_SEEDS")
    monkeypatch.setenv("ATLAS_FLOW_SEED", "7")
    assert node_seed("mapper") == node_seed("mapper") != node_seed("judge")
    seed_rngs(99)
    a = (random.random(), float(np.random.rand()))
    seed_rngs(99)
    assert (random.random(), float(np.random.rand())) == a
    monkeypatch.setenv("ATLAS_FLOW_SEEDS", "[1]")
    with pytest.raises(ValueError, match="JSON object"):
        node_seed("mapper")
