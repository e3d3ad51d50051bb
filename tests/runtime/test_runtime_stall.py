"""Stall detection: the launcher names a node that stopped reporting (its process frozen) and a
steady node gone silent with what it waits for, within seconds, and says when it is over.
The core on a fake clock, then a real graph whose source process is frozen with SIGSTOP."""
from __future__ import annotations

import os
import signal
import time

from atlas_flow.messages import InputStats, NodeStats
from atlas_flow.watchdog import StallWatch

from runtime_helpers import Launched, Tap, wait_until, write_graph


def _stats(node: str, sent: int, received: dict[str, int] | None = None) -> NodeStats:
    ins = {k: InputStats(received=v) for k, v in (received or {}).items()}
    return NodeStats(node=node, sent={"out": sent}, inputs=ins)


def test_watch_names_the_silent_node_and_its_inputs_then_the_recovery():
    w = StallWatch({"src": {"tick": "timer/hz/10"}, "relay": {"x": "src/out"}, "judge": {"q": "relay/out"}},
                   after_s=3.0, steady=3, now=0.0)
    t = 0.0
    for i in range(1, 6):  # both send every second; the judge answers once, at the start
        t = float(i)
        w.report(_stats("src", 10 * i, {"tick": 10 * i}), t)
        w.report(_stats("relay", 10 * i, {"x": 10 * i}), t)
        w.report(_stats("judge", 1, {"q": 10 * i}), t)
        assert w.check(t) == []
    # src freezes (no more stats); relay keeps reporting but receives and sends nothing
    for i in range(6, 9):
        t = float(i)
        w.report(_stats("relay", 50, {"x": 50}), t)
        w.report(_stats("judge", 1, {"q": 50}), t)
        lines = w.check(t)
    assert lines == [
        "stall: src sent no statistics for 3.0 s although its process is alive (stopped, or hung holding the GIL)",
        "stall: relay has sent nothing for 3.0 s; its inputs: x (from src/out, last received 3.0 s ago)",
    ]
    assert w.check(8.5) == []  # once per episode
    # the judge, never steady, is never reported; a node not alive is the supervisor's business
    assert not any("judge" in line for line in lines)
    w.report(_stats("relay", 50, {"x": 50}), 20.0)
    w.report(_stats("judge", 1, {"q": 50}), 20.0)
    assert w.check(20.0, alive={"relay", "judge"}) == []
    w.report(_stats("src", 60, {"tick": 60}), 21.0)
    w.report(_stats("relay", 60, {"x": 60}), 21.0)
    assert w.check(21.0) == ["stall over: src reports again after 16.0 s", "stall over: relay sends again after 16.0 s"]


def test_watch_is_off_at_zero_and_forgets_counters_on_restart():
    w = StallWatch({"a": {}}, after_s=0.0)
    assert w.check(100.0) == []
    w = StallWatch({"a": {}}, after_s=2.0, steady=2, now=0.0)
    for i in range(1, 4):
        w.report(_stats("a", 5 * i), float(i))
    w.restarted("a", 3.5)
    w.report(_stats("a", 1), 4.0)  # a new process counts from zero: not "silent"
    assert w.check(5.0) == []
    assert w.check(6.5) == ["stall: a sent no statistics for 2.5 s although its process is alive "
                            "(stopped, or hung holding the GIL)"]


GRAPH = """stall_warning_s: 2.0
nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/20}
  - id: scale
    operator: atlas_flow.examples:Scale
    inputs: {x: counter/value}
"""


def test_launcher_reports_a_frozen_node_and_the_node_waiting_for_it(tmp_path):
    g, port = write_graph(tmp_path, GRAPH)
    with Launched(g) as run:
        with Tap(port) as tap:
            pid = tap.node_pids("g", ["counter"])["counter"]
        run.descendants()
        time.sleep(4.5)  # a few stats periods: both nodes are steady senders now
        os.kill(pid, signal.SIGSTOP)
        try:
            wait_until(lambda: "stall: scale has sent nothing" in run.console(), 8, "the stall report")
            console = run.console()
            assert "stall: counter sent no statistics" in console
            assert "its inputs: x (from counter/value, last received" in console
        finally:
            os.kill(pid, signal.SIGCONT)
        wait_until(lambda: "stall over: scale sends again" in run.console(), 8, "the recovery report")
