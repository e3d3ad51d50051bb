"""Reference implementation of the *gated* lockstep protocol on top of ``atlas_flow.runner``
(proposed for the runtime's runner; used by the deterministic-replay tests as a command node).

In lockstep a gated runner (1) announces itself with ``Ack(last_input="__ready__")`` every
0.2 s until its first step, (2) handles an input only when told by a
``atlas_flow.replay.Step`` on ``atlas/<graph>/<node>/_step`` — the next sample of exactly that
input, waiting for it to arrive if needed — and acks it as before.

The operator class comes from ``RECPLAY_OPERATOR`` (command nodes carry no operator field).
"""
from __future__ import annotations

import json
import logging
import os
import queue
import signal
import sys
import threading
import traceback

from atlas_flow import runner as rt
from atlas_flow.messages import Ack
from atlas_flow.replay import READY, Step
from atlas_flow.transport import DropCounter, subscribe_typed, topic_key


class GatedRunner(rt.Runner):
    def open(self) -> None:
        super().open()
        self.steps: queue.Queue = queue.Queue()
        self._stepped = threading.Event()
        self._subs.append(subscribe_typed(self.session, topic_key(self.graph, self.node_id, "_step"), Step,
                                          lambda m, _s: self.steps.put(m), DropCounter(f"{self.node_id}.step")))
        # announce as soon as the inputs are subscribed (steps queue up while setup() runs)
        threading.Thread(target=self._announce, daemon=True, name="ready").start()

    def _announce(self) -> None:
        while not self._stepped.is_set() and not self.stop_event.is_set():
            self._ack_pub.put(Ack(node=self.node_id, received=0, sent=dict(self.sent), last_input=READY))
            self.stop_event.wait(0.2)

    def _take(self, name: str):
        """The oldest pending sample of input ``name`` (waits for it)."""
        ib = self.inbox
        with ib._cv:
            while not ib.closed:
                q = ib._queues[name]
                if q:
                    _, msg = q.popleft()
                    ib._cv.notify_all()
                    return msg
                ib._cv.wait(0.2)
        return None

    def run(self) -> int:
        self.open()
        ctx = rt.RunnerContext(self)
        self.op = self.op_cls(ctx, self.params)
        threading.Thread(target=self._diag_loop, daemon=True, name="diag").start()
        try:
            self.op.setup()
            while not self.stop_event.is_set():
                try:
                    step = self.steps.get(timeout=0.2)
                except queue.Empty:
                    continue
                self._stepped.set()
                msg = self._take(step.input)
                if msg is None:
                    break
                self._handle(step.input, msg)
        except Exception:
            self.errors += 1
            self.log.error("operator failed:\n%s", traceback.format_exc())
            self.exit_code = 1
        finally:
            self.stop_event.set()
            try:
                self.op.teardown()
            except Exception:
                self.exit_code = self.exit_code or 1
            try:
                self.session.close()
            except Exception:
                pass
        return self.exit_code


def main() -> None:
    rt.set_parent_death_signal()
    cfg = json.loads(os.environ["ATLAS_FLOW_NODE"])
    cfg["node"]["operator"] = os.environ["RECPLAY_OPERATOR"]
    logging.basicConfig(level="INFO", stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    r = GatedRunner(cfg) if cfg.get("lockstep") else rt.Runner(cfg)
    signal.signal(signal.SIGINT, lambda *_: r.stop())
    signal.signal(signal.SIGTERM, lambda *_: r.stop())
    code = r.run()
    sys.stdout.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
