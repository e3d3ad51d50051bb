"""The inline path's bookkeeping (atlas_flow.runner): an input sent back to the queue (a burst,
or one hook far too long, as a preempted hook on a loaded machine is) qualifies again after a
hold and a new warm-up, and after INLINE_LOSSES losses never again. In-process, no zenoh."""

from __future__ import annotations

import time

from atlas_flow import runner as R


class _Trace:
    def handled(self, name, msg):
        return msg


class _Op:
    def on_input(self, name, msg):
        pass


def make_runner() -> R.Runner:
    r = R.Runner({"graph": "g", "node": {"id": "n", "operator": "atlas_flow.examples:Pong", "inputs": {}}})
    r.op, r.trace, r._latched_unseen, r._ack_pub = _Op(), _Trace(), {}, None
    r._inline["ping"], r._calls["ping"] = False, 0  # eligible, as open() makes a latest/fifo input
    return r


def warm(r: R.Runner) -> None:
    for _ in range(R.INLINE_WARMUP):
        r._call("ping", object())


def test_an_input_sent_back_to_the_queue_qualifies_again_after_its_hold():
    r = make_runner()
    warm(r)
    assert r._inline["ping"]
    r._lose_inline("ping")  # e.g. INLINE_BURST arrivals back to back
    assert not r._inline["ping"]
    warm(r)  # within the hold: these calls do not count
    assert not r._inline["ping"]
    time.sleep(R.INLINE_HOLD_S * 1.5)
    warm(r)
    assert r._inline["ping"]


def test_a_long_hook_loses_the_inline_path_and_repeated_losses_end_it():
    r = make_runner()
    warm(r)
    r._inline_max_s = 0.0005
    r.op.on_input = lambda name, msg: time.sleep(0.02)  # 40x the limit
    r._call("ping", object())
    assert not r._inline["ping"] and r._losses["ping"] == 1
    for _ in range(R.INLINE_LOSSES - 1):
        r._lose_inline("ping")
    assert r._calls["ping"] == -1
    r.op.on_input = lambda name, msg: None
    r._hold.clear()
    warm(r)
    assert not r._inline["ping"]  # for good
