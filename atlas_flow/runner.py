"""Runs ONE operator in this process: ``python -m atlas_flow.runner`` with the node's spec in
the ``ATLAS_FLOW_NODE`` environment variable (JSON, written by the launcher).

Threads: zenoh callbacks decode samples and put them in the :class:`Inbox`; the main thread
takes them out in arrival order and calls the operator's hooks one at a time. An exception in
a hook ends the process with exit code 1, so the launcher's restart policy applies.

No hand-off on the hot path: when a sample of a ``latest``/``fifo`` input arrives while
nothing is queued and no hook is running, the zenoh callback runs the hook itself (one hook
at a time still: both paths hold the hook lock, and the main thread takes queued samples out
under it, so arrival order is kept). Only inputs whose hooks have proven short take this path
(a moving average of the hook's wall time under ``ATLAS_FLOW_INLINE_MAX_MS``, default 5 ms,
measured over its first calls on the main thread and kept up since; one call 20 times that long
sends an input back to the queue): a long hook must not hold zenoh's receive thread.
And an input whose samples queue up inside zenoh while its hooks run inline (the next one
arrives as soon as a hook returns, ``INLINE_BURST`` times in a row) goes back to the queue, so
that its policy (``latest`` drops the stale ones) decides what a burst leaves, not zenoh. An input
sent back qualifies again after a hold (``INLINE_HOLD_S``, four times longer at each loss) and a
new warm-up, and after ``INLINE_LOSSES`` losses stays queued for good. ``ATLAS_FLOW_INLINE=0`` turns it off; deterministic (lockstep) runs and nodes
with latched outputs (whose puts may block) never use it.
"""

from __future__ import annotations

import gc
import json
import logging
import os
import queue
import signal
import sys
import threading
import time
import traceback
from collections import deque
from typing import Any, Callable

from .lockstep import Received, Tracer, recording_lossless
from .messages import Ack, Clock, Diagnostics, Message, NodeStats, Step, Tick, type_name
from .operator import RESTART_ENV, Context, Operator
from .stats import HookMeter, startup_mark
from .zygote import set_parent_death_signal
from .transport import DropCounter, Endpoints, TypedPublisher, open_session, rx_started, subscribe_typed, topic_key

# A graph runs many processes on few cores: idle OpenMP workers (torch's intra-op pool) must sleep,
# not spin for milliseconds after every parallel region. libgomp reads this when torch loads it,
# which is after this module (and in the zygote before it imports the operators).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

CLOCK_INPUT = "__clock__"
INLINE_WARMUP = 5  # calls of an input on the main thread before its hook may run inline
# samples of an input that arrive back to back (queued in zenoh while its inline hook ran) before it
# goes back to the queue. Not 2 or 3: a hook whose own put returns after the peer already
# answered (a ping-pong, a fast control loop) sees a sample queued now and then, not a backlog.
INLINE_BURST = 8
# An input sent back to the queue (a burst, or one hook 20x too long) qualifies again after a hold
# (INLINE_HOLD_S, x4 at each further loss) and a new warm-up; after INLINE_LOSSES losses, never.
# On a loaded machine one preempted 20-us hook takes 100+ ms of wall time, and a ping-pong under
# load meets the burst rule now and then: measured, 3 of 3 benchmark runs at load 7-8 lost the
# inline path of one of their two nodes for good, which then paid a thread hand-off per sample.
INLINE_HOLD_S = 0.05
INLINE_LOSSES = 6
READY = "__ready__"  # Ack.last_input of a lockstep runner that is subscribed and waiting for steps


class Inbox:
    """Per-input queues with a policy each, served to one consumer in arrival order."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._queues: dict[str, deque] = {}
        self._policy: dict[str, tuple[str, int]] = {}
        self._arrival = 0
        self.dropped: dict[str, int] = {}
        self.received: dict[str, int] = {}
        self.closed = False

    def add_input(self, name: str, policy: str = "latest", size: int = 1) -> None:
        self._queues[name] = deque()
        self._policy[name] = (policy, max(1, size))
        self.dropped.setdefault(name, 0)
        self.received.setdefault(name, 0)

    def put(self, name: str, msg: Any) -> None:
        policy, size = self._policy[name]
        with self._cv:
            q = self._queues[name]
            self.received[name] += 1
            if policy == "block":
                while len(q) >= size and not self.closed:
                    self._cv.wait(0.1)
            elif len(q) >= size:
                q.popleft()
                self.dropped[name] += 1
            self._arrival += 1
            q.append((self._arrival, msg))
            self._cv.notify_all()

    def empty(self) -> bool:
        return not any(self._queues.values())

    def count(self, name: str) -> None:
        """A sample of ``name`` handled without passing through the queue (inline)."""
        with self._cv:
            self.received[name] += 1

    def wait_ready(self, timeout: float) -> bool:
        """Until a sample is queued (True) or ``timeout``/close (False)."""
        with self._cv:
            if not self.closed and not any(self._queues.values()):
                self._cv.wait(timeout)
            return not self.closed and any(self._queues.values())

    def get(self, timeout: float) -> tuple[str, Any] | None:
        with self._cv:
            deadline = time.monotonic() + timeout
            while not self.closed:
                best = None
                for name, q in self._queues.items():
                    if q and (best is None or q[0][0] < self._queues[best][0][0]):
                        best = name
                if best is not None:
                    _, msg = self._queues[best].popleft()
                    self._cv.notify_all()
                    return best, msg
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(left)
            return None

    def take(self, name: str) -> Any | None:
        """The oldest pending sample of input ``name``, waiting for it (gated lockstep)."""
        with self._cv:
            while not self.closed:
                q = self._queues[name]
                if q:
                    _, msg = q.popleft()
                    self._cv.notify_all()
                    return msg
                self._cv.wait(0.2)
            return None

    def close(self) -> None:
        with self._cv:
            self.closed = True
            self._cv.notify_all()


class Timers:
    """The built-in timer sources. On the wall clock a thread feeds ticks into the inbox; on a
    sim/replay clock ticks are due when the graph clock passes them (deterministic)."""

    def __init__(self, periods: dict[str, int]) -> None:
        self.periods = periods
        self.next: dict[str, int] = {}
        self.count: dict[str, int] = {n: 0 for n in periods}

    def due(self, now: int) -> list[tuple[str, int]]:
        out = []
        for name, period in self.periods.items():
            nxt = self.next.get(name)
            if nxt is None:
                self.next[name] = now + period
                out.append((name, now))
            elif now >= nxt:
                out.append((name, now))
                self.next[name] = nxt + period * max(1, (now - nxt) // period + 1)
        return out

    def tick(self, name: str, stamp: int) -> Tick:
        self.count[name] += 1
        msg = Tick(count=self.count[name])
        msg.header.stamp = stamp
        msg.header.seq = self.count[name]
        return msg


class RunnerContext(Context):
    def __init__(self, runner: "Runner") -> None:
        self._r = runner
        self.node_id = runner.node_id
        self.graph = runner.graph
        self.log = logging.getLogger(self.node_id)

    def now(self) -> int:
        return self._r.now()

    def send(self, output: str, msg: Message) -> None:
        self._r.publish(output, msg)

    def stopping(self) -> bool:
        return self._r.stop_event.is_set()

    def request_stop(self, code: int = 0) -> None:
        self._r.exit_code = code
        self._r.stop()


class Runner:
    def __init__(self, cfg: dict) -> None:
        self.cfg = cfg
        self.graph: str = cfg["graph"]
        node = cfg["node"]
        self.node_id: str = node["id"]
        self.stop_event = threading.Event()
        self.exit_code = 0
        self.lockstep = bool(cfg.get("lockstep"))
        self.clock_mode = cfg.get("clock_mode", "wall")
        self.clock_source = cfg.get("clock_source")
        self._sim_now = 0
        # the node that publishes the graph clock keeps wall-clock timers (it cannot wait for
        # its own clock) and its ctx.now() is the last clock value it published
        src_node, _, clock_output = (self.clock_source or "").partition("/")
        self.clock_output: str = clock_output
        self.is_clock_source = self.clock_mode == "sim" and src_node == node["id"]
        self.inbox = Inbox()
        self.sent: dict[str, int] = {}
        self.errors = 0
        self.handled = 0
        self.setup_done = False  # the operator's setup() has returned (a stop before that exits at once)
        self.pubs: dict[str, TypedPublisher] = {}
        self.drops: dict[str, DropCounter] = {}
        self._subs: list[Any] = []
        self.log = logging.getLogger(self.node_id)
        self.meter = HookMeter()
        self._hook_lock = threading.Lock()
        self._inline: dict[str, bool] = {}  # input -> its hook may run in the zenoh callback
        self._calls: dict[str, int] = {}  # input -> calls so far (-1: too slow ever to run inline)
        self._avg_s: dict[str, float] = {}  # input -> moving average of its hook's wall time
        self._inline_end: dict[str, float] = {}  # input -> when its last inline hook returned
        self._back_to_back: dict[str, int] = {}  # input -> arrivals right after an inline hook, in a row
        self._losses: dict[str, int] = {}  # input -> times it was sent back to the queue
        self._hold: dict[str, float] = {}  # input -> perf_counter() before which it stays queued
        self._inline_max_s = float(os.environ.get("ATLAS_FLOW_INLINE_MAX_MS", "5")) / 1e3
        self._inline_failure: str | None = None

        from .graph import _import_operator

        self.op_cls: type[Operator] = _import_operator(node["operator"])
        self.params = self.op_cls.parse_params(node.get("params") or {})
        self.inputs: dict[str, dict] = node.get("inputs", {})
        self.latched_outputs = set(node.get("latched_outputs", []))
        # a hook run from zenoh's callback must not block in a put: latched outputs (and
        # lockstep runs) publish with congestion control BLOCK, so those nodes always queue
        self._inline_ok = (
            os.environ.get("ATLAS_FLOW_INLINE", "1") != "0" and not self.lockstep and not self.latched_outputs
        )
        periods = {}
        for name, inp in self.inputs.items():
            if inp["source"].startswith("timer/"):
                kind, val = inp["source"].split("/")[1:]
                periods[name] = int(1e9 / float(val)) if kind == "hz" else int(float(val) * 1e6)
        self.timers = Timers(periods)

    # ---- clock
    def now(self) -> int:
        return time.time_ns() if self.clock_mode == "wall" else self._sim_now

    # ---- transport
    def publish(self, output: str, msg: Message) -> None:
        pub = self.pubs.get(output)
        if pub is None:
            raise KeyError(f"{self.node_id}: no output {output!r}")
        if not isinstance(msg, pub.msg_type):
            raise TypeError(f"{self.node_id}.{output}: expected {type_name(pub.msg_type)}, got {type(msg).__name__}")
        # counted before the put so that a _diag report never lags what subscribers received
        self.sent[output] = self.sent.get(output, 0) + 1
        pub.put(msg)
        if self.is_clock_source and output == self.clock_output:
            self._sim_now = max(self._sim_now, msg.header.stamp)

    def open(self) -> None:
        ep = Endpoints.from_json(json.dumps(self.cfg["endpoints"]))
        self.session = open_session(ep)
        for out, typ in self.op_cls.outputs.items():
            self.pubs[out] = TypedPublisher(
                self.session,
                topic_key(self.graph, self.node_id, out),
                typ,
                latched=out in self.latched_outputs,
                block=self.lockstep or recording_lossless(),
            )
            self.sent[out] = 0
        self._diag_pub = TypedPublisher(self.session, topic_key(self.graph, self.node_id, "_diag"), Diagnostics)
        self._stats_pub = TypedPublisher(self.session, topic_key(self.graph, self.node_id, "_stats"), NodeStats)
        self.trace = Tracer(
            self.session,
            self.graph,
            self.node_id,
            operator=self.cfg["node"]["operator"],
            params=self.cfg["node"].get("params"),
        )  # input order + RNG seed, for replay
        self.trace.seed_rngs()
        self._ack_pub = (
            TypedPublisher(self.session, topic_key(self.graph, self.node_id, "_ack"), Ack, block=True)
            if self.lockstep
            else None
        )
        # a restarted node gets its latched inputs again: the log says so as each arrives
        self.restart_count = int(os.environ.get(RESTART_ENV, "0") or 0)
        self._latched_unseen = (
            {n: i["source"] for n, i in self.inputs.items() if i.get("latched")} if self.restart_count else {}
        )
        for name, inp in self.inputs.items():
            policy, size = inp.get("policy", "latest"), inp.get("size", 1)
            if self.lockstep:  # deterministic replay: nothing may be dropped or reordered
                policy, size = "block", 1 << 20
            self.inbox.add_input(name, policy, size)
            self._inline[name] = False
            if self._inline_ok and policy in ("latest", "fifo"):
                self._calls[name] = 0  # eligible, once its hook has shown to be short
            if name in self.timers.periods:
                continue
            typ = self.op_cls.inputs.get(name)
            if typ is None:
                raise KeyError(f"{self.op_cls.__name__} has no input {name!r}")
            node, _, out = inp["source"].partition("/")
            drops = self.drops[name] = DropCounter(f"{self.node_id}.{name}", self.log)
            self._subs.append(
                subscribe_typed(
                    self.session,
                    topic_key(self.graph, node, out),
                    None if typ is Message else typ,
                    self._receiver(name),
                    drops,
                    latched=inp.get("latched", False),
                )
            )
        if self.lockstep:
            self.steps: queue.Queue = queue.Queue()
            self._stepped = threading.Event()
            self._subs.append(
                subscribe_typed(
                    self.session,
                    topic_key(self.graph, self.node_id, "_step"),
                    Step,
                    lambda m, _s: self.steps.put(m),
                    DropCounter(f"{self.node_id}.step"),
                )
            )
        if self.clock_mode == "sim" and self.clock_source and not self.is_clock_source:
            node, _, out = self.clock_source.partition("/")
            self.inbox.add_input(CLOCK_INPUT, "block" if self.lockstep else "latest", 1 << 20 if self.lockstep else 1)
            self.drops[CLOCK_INPUT] = DropCounter(f"{self.node_id}.clock", self.log)
            self._subs.append(
                subscribe_typed(
                    self.session,
                    topic_key(self.graph, node, out),
                    Clock,
                    lambda msg, _s: self.inbox.put(CLOCK_INPUT, self.trace.arrived(CLOCK_INPUT, msg)),
                    self.drops[CLOCK_INPUT],
                )
            )

    def _receiver(self, name: str) -> Callable[[Any, Any], None]:
        """What subscribe_typed calls for each decoded sample of input ``name``."""

        def receive(msg: Any, _sample: Any) -> None:
            self._arrive(name, self.trace.arrived(name, msg))

        return receive

    def diagnostics(self) -> Diagnostics:
        dropped = {n: c for n, c in self.inbox.dropped.items() if c}
        for n, d in self.drops.items():
            for reason, c in d.counts.items():
                dropped[f"{n}.{reason}"] = c
        diag = Diagnostics(
            node=self.node_id,
            pid=os.getpid(),
            received=dict(self.inbox.received),
            dropped=dropped,
            sent=dict(self.sent),
            errors=self.errors,
        )
        diag.header.stamp = self.now()
        return diag

    def node_stats(self) -> NodeStats:
        dropped = dict(self.inbox.dropped)
        for n, d in self.drops.items():
            dropped[n] = dropped.get(n, 0) + d.total
        st = self.meter.report(self.node_id, dict(self.inbox.received), dropped, dict(self.sent))
        st.header.stamp = self.now()
        return st

    def _diag_loop(self) -> None:
        ppid = os.getppid()
        while not self.stop_event.wait(1.0):
            try:
                self._diag_pub.put(self.diagnostics())
                self._stats_pub.put(self.node_stats())
            except Exception:  # session closing
                pass
            if os.getppid() != ppid:  # launcher gone: no orphans
                self.log.warning("launcher exited; stopping")
                self.stop()

    def _wall_timer_loop(self) -> None:
        while not self.stop_event.is_set():
            now = time.time_ns()
            for name, stamp in self.timers.due(now):
                self.inbox.put(name, self.timers.tick(name, stamp))
            nxt = min(self.timers.next.values(), default=now + int(1e8))
            self.stop_event.wait(max(0.0, (nxt - time.time_ns()) / 1e9))

    # ---- lifecycle
    def stop(self) -> None:
        self.stop_event.set()
        self.inbox.close()

    def _arrive(self, name: str, msg: Any) -> None:
        """A decoded sample of input ``name`` (zenoh's callback thread): run its hook right here
        when that keeps the order and the one-hook-at-a-time rule, else queue it."""
        if self._inline[name]:
            end = self._inline_end.get(name)
            if end is not None and (rx_started() or time.perf_counter()) - end < 50e-6:  # queued in zenoh
                k = self._back_to_back[name] = self._back_to_back.get(name, 0) + 1
                if k >= INLINE_BURST:
                    self._lose_inline(name)
            else:
                self._back_to_back[name] = 0
        if self._inline[name] and self._hook_lock.acquire(blocking=False):
            try:
                if self.inbox.empty() and not self.stop_event.is_set():
                    self.inbox.count(name)
                    try:
                        self._call(name, msg, inline=True)
                    except Exception:
                        self.errors += 1
                        self._inline_failure = traceback.format_exc()
                        self.exit_code = 1
                        self.stop()
                    self._inline_end[name] = time.perf_counter()
                    return
            finally:
                self._hook_lock.release()
        self.inbox.put(name, msg)

    def _call(self, name: str, msg: Any, inline: bool = False) -> None:
        """One hook call, timed; an input's first calls decide whether it may run inline."""
        if not self.handled:
            startup_mark(f"node {self.node_id}: first input ({name})")
        if name in self._latched_unseen:
            self.log.info(
                "restart %d: restored latched input %s from %s",
                self.restart_count,
                name,
                self._latched_unseen.pop(name),
            )
        inner = msg.msg if isinstance(msg, Received) else msg
        stamp = getattr(getattr(inner, "header", None), "stamp", 0)
        age = self.now() - stamp if isinstance(stamp, int) and stamp > 0 else None
        t0 = time.perf_counter()
        try:
            self._handle(name, msg)
        finally:
            dt = time.perf_counter() - t0
            self.meter.record(name, dt, age, inline)
            n = self._calls.get(name)
            if n is not None and n >= 0:
                avg = self._avg_s[name] = dt if n == 0 else 0.8 * self._avg_s[name] + 0.2 * dt
                if dt > 20 * self._inline_max_s:
                    self._lose_inline(name)  # a long hook: through the queue
                elif t0 >= self._hold.get(name, 0.0):  # held: the warm-up starts after the hold
                    self._calls[name] = n + 1
                    self._inline[name] = n + 1 >= INLINE_WARMUP and avg <= self._inline_max_s

    def _lose_inline(self, name: str) -> None:
        """Input ``name`` goes back to the queue: for a hold and a new warm-up, or for good."""
        self._inline[name] = False
        k = self._losses[name] = self._losses.get(name, 0) + 1
        self._back_to_back[name] = 0
        if k >= INLINE_LOSSES:
            self._calls[name] = -1
        else:
            self._calls[name] = 0
            self._hold[name] = time.perf_counter() + INLINE_HOLD_S * 4 ** (k - 1)

    def _handle(self, name: str, msg: Any) -> None:
        msg = self.trace.handled(name, msg)
        if name == CLOCK_INPUT:
            self._sim_now = max(self._sim_now, msg.header.stamp)
            for tname, stamp in self.timers.due(self._sim_now):
                self.op.on_input(tname, self.timers.tick(tname, stamp))
        else:
            self.op.on_input(name, msg)
        self.handled += 1
        if self._ack_pub is not None:
            self._ack_pub.put(Ack(node=self.node_id, received=self.handled, sent=dict(self.sent), last_input=name))

    def _announce_ready(self) -> None:
        while not self._stepped.is_set() and not self.stop_event.is_set():
            self._ack_pub.put(Ack(node=self.node_id, received=0, sent=dict(self.sent), last_input=READY))
            self.stop_event.wait(0.2)

    def _run_gated(self) -> None:
        """Deterministic replay: handle exactly the input each Step names, in the order the
        replayer sends them, so a node with several inputs sees them in recorded order."""
        threading.Thread(target=self._announce_ready, daemon=True, name="ready").start()
        while not self.stop_event.is_set():
            try:
                step = self.steps.get(timeout=0.2)
            except queue.Empty:
                continue
            self._stepped.set()
            msg = self.trace.take(self.inbox, step.input, step.k)
            if msg is None:
                return
            self._call(step.input, msg)

    def run(self) -> int:
        startup_mark(f"node {self.node_id}: runner")
        self.open()
        startup_mark(f"node {self.node_id}: session open, subscribed")
        ctx = RunnerContext(self)
        self.op = self.op_cls(ctx, self.params)
        threading.Thread(target=self._diag_loop, daemon=True, name="diag").start()
        try:
            self.op.setup()
            self.setup_done = True
            startup_mark(f"node {self.node_id}: setup done")
            try:  # "up" at once, not at the next diagnostics period (a restart's time is measured by it)
                self._diag_pub.put(self.diagnostics())
            except Exception:
                pass
            if self.timers.periods and (self.clock_mode == "wall" or self.is_clock_source):
                threading.Thread(target=self._wall_timer_loop, daemon=True, name="timers").start()
            if self.lockstep:
                self._run_gated()
            while not self.stop_event.is_set():
                if not self.inbox.wait_ready(0.2):
                    continue
                with self._hook_lock:  # taken out under the lock: an inline hook cannot overtake it
                    item = self.inbox.get(0.0)
                    if item is not None:
                        self._call(*item)
            if self._inline_failure:
                self.log.error("operator failed:\n%s", self._inline_failure)
        except Exception:
            self.errors += 1
            self.log.error("operator failed:\n%s", traceback.format_exc())
            self.exit_code = 1
        finally:
            self.stop_event.set()
            try:
                self.op.teardown()
            except Exception:
                self.log.error("teardown failed:\n%s", traceback.format_exc())
                self.exit_code = self.exit_code or 1
            try:
                self._diag_pub.put(self.diagnostics())
                self._stats_pub.put(self.node_stats())
                self.trace.close()
                self.session.close()
            except Exception:
                pass
        return self.exit_code


# ---------------------------------------------------------------- zygote


def serve_zygote(fd: int, modules: list[str], excluded: frozenset[str] = frozenset()) -> int:
    """Fork operator processes on request from one interpreter that has already imported the
    runtime and the graph's operator modules: a node then starts in milliseconds instead of
    paying for a fresh interpreter and its imports, most of a graph's start-up.

    A module whose import starts threads of its own (a Python thread, or a native one that
    names itself, like a Rust async runtime's) is not fork-safe: those threads would be missing
    in the nodes, with their locks held and their runtime broken. The zygote then starts over
    without it (``excluded``), and the nodes of that module are started as fresh processes.
    Unnamed native threads are the thread pools of BLAS/OpenMP, which handle fork themselves.

    Protocol on the SOCK_SEQPACKET socket ``fd`` (the launcher holds the other end):
    launcher -> zygote ``{"env": {...}, "cwd": ..., "module": ...}`` with one fd, the node's
    stdout/stderr; zygote -> launcher ``{"ready": true}`` once, then ``{"pid": N}`` per request
    in order (``null``: start this one as a fresh process), and ``{"exit": N, "code": C}`` when
    a node ends (C as ``Popen.returncode``). End of file from the launcher ends the zygote; its
    nodes die with it (PR_SET_PDEATHSIG), as it dies with the launcher."""
    import importlib
    import socket

    set_parent_death_signal()
    from .stats import startup_mark

    startup_mark("zygote: interpreter up")
    before = _own_threads()
    for m in ["atlas_flow.graph", *_expand_modules(modules)]:
        if m in excluded:
            continue
        try:
            importlib.import_module(m)
        except Exception:  # reported by the node itself, in its log, when it starts
            pass
        if _own_threads() != before:
            os.set_inheritable(fd, True)
            os.execv(
                sys.executable,
                [
                    sys.executable,
                    "-m",
                    "atlas_flow.runner",
                    "--zygote",
                    str(fd),
                    ",".join(sorted(excluded | {m})),
                    *modules,
                ],
            )
    startup_mark("zygote: modules imported")
    gc.freeze()  # keep the collector of each node off these pages: fewer copy-on-write faults
    sock = socket.socket(fileno=fd)
    try:
        _zygote_loop(sock, excluded)
    except (BrokenPipeError, ConnectionResetError):  # the launcher is gone
        pass
    return 0


def _expand_modules(modules: list[str]) -> list[str]:
    """``@graph=PATH`` stands for the operator modules of the forkable nodes of that graph file
    (read without validating it: a zygote started while the launcher still parses the graph);
    with ``@machine=NAME`` only those of that machine's nodes (a node without ``machine`` runs on
    the first declared machine)."""
    machine = next((m[len("@machine=") :] for m in modules if m.startswith("@machine=")), None)
    out: list[str] = []
    for m in modules:
        if m.startswith("@machine="):
            continue
        if not m.startswith("@graph="):
            out.append(m)
            continue
        try:
            import yaml

            with open(m[len("@graph=") :], encoding="utf-8") as f:
                doc = yaml.safe_load(f)
            declared = list(doc.get("machines") or {}) if isinstance(doc, dict) else []
            for n in (doc.get("nodes") or []) if isinstance(doc, dict) else []:
                if not (isinstance(n, dict) and n.get("operator") and not n.get("command") and not n.get("env")):
                    continue
                if machine is None or (n.get("machine") or (declared[0] if declared else None)) == machine:
                    out.append(str(n["operator"]).partition(":")[0])
        except Exception:  # an unreadable graph: the launcher reports it; nodes then import for themselves
            pass
    return list(dict.fromkeys(out))


def _own_threads() -> list[str]:
    """Names of this process's threads other than unnamed native ones (see serve_zygote)."""

    def comm(path: str) -> str:
        try:
            with open(path) as f:
                return f.read().strip()
        except OSError:  # a thread that has just ended
            return ""

    main_name = comm("/proc/self/comm")
    names = [comm(f"/proc/self/task/{t}/comm") for t in os.listdir("/proc/self/task")]
    return sorted(n for n in names if n and n != main_name) + [t.name for t in threading.enumerate()]


def _zygote_loop(sock: Any, excluded: frozenset[str]) -> None:
    import select
    import socket

    sock.send(b'{"ready": true}')
    poll = select.poll()
    poll.register(sock, select.POLLIN)
    nodes: dict[int, int] = {}  # pidfd -> pid
    while True:
        for ready, _ in poll.poll():
            if ready == sock.fileno():
                msg, fds, _, _ = socket.recv_fds(sock, 1 << 20, 1)
                if not msg:
                    return
                req = json.loads(msg)
                me = os.getpid()
                try:
                    pid = -1 if req.get("module") in excluded else os.fork()
                except OSError:
                    pid = -1
                if pid == 0:
                    _become_node(me, sock, list(nodes), req, fds)
                for f in fds:
                    os.close(f)
                if pid < 0:  # the launcher starts this node as a fresh process instead
                    sock.send(b'{"pid": null}')
                    continue
                pidfd = os.pidfd_open(pid)
                nodes[pidfd] = pid
                poll.register(pidfd, select.POLLIN)
                sock.send(json.dumps({"pid": pid}).encode())
            else:
                pid = nodes.pop(ready)
                poll.unregister(ready)
                os.close(ready)
                _, status = os.waitpid(pid, 0)
                sock.send(json.dumps({"exit": pid, "code": os.waitstatus_to_exitcode(status)}).encode())


def _become_node(zygote: int, sock: Any, inherited: list[int], req: dict, fds: list[int]) -> None:
    """In a child forked by the zygote: become a fresh operator process, then run it."""
    try:
        os.setpgrp()
        set_parent_death_signal()
        if os.getppid() != zygote:  # the zygote died before the line above
            os._exit(1)
        sock.close()
        for f in inherited:
            os.close(f)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(fds[0], 1)
        os.dup2(fds[0], 2)
        os.close(null)
        os.close(fds[0])
        os.chdir(req["cwd"])
        os.environ.clear()
        os.environ.update(req["env"])
        if "numpy" in sys.modules:  # siblings must not share the global RNG state (random reseeds itself)
            sys.modules["numpy"].random.seed()
        main()
    except BaseException:
        traceback.print_exc()
    os._exit(1)


def main() -> int:
    set_parent_death_signal()
    cfg = json.loads(os.environ["ATLAS_FLOW_NODE"])
    logging.basicConfig(
        level=os.environ.get("ATLAS_FLOW_LOG", "INFO"), stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s"
    )
    runner = Runner(cfg)
    signals = [0]

    def on_signal(signum: int, _frame: Any) -> None:
        # a node still in setup has nothing to save, and a second signal means the graceful stop
        # took too long: either way, go now (a slow setup, e.g. loading a model, would otherwise
        # hold the launcher's stop for its whole grace period)
        signals[0] += 1
        if not runner.setup_done or signals[0] > 1:
            os._exit(128 + signum)
        runner.stop()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    code = runner.run()
    logging.shutdown()
    sys.stdout.flush()
    os._exit(code)  # zenoh's threads must not keep a stopped operator alive


if __name__ == "__main__":
    if len(sys.argv) > 3 and sys.argv[1] == "--zygote":  # --zygote FD EXCLUDED,MODULES MODULE...
        os._exit(serve_zygote(int(sys.argv[2]), sys.argv[4:], frozenset(filter(None, sys.argv[3].split(",")))))
    main()
