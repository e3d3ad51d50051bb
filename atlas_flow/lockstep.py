"""Input traces: what makes a live run replayable in the order it actually happened.

In a live run the order in which a node handles its inputs depends on thread and process
timing (a slow mapper, a ``latest`` queue dropping frames, a timer firing between two
samples), so replaying the recorded sensor stream in "recorded order" does not give the
recorded decisions. Each runner therefore writes down, in order, every input it handled as
``(input name, k)``, where ``k`` is that sample's receive index on that input (1 = the first
sample the node received there; the samples it skipped are simply not listed), and publishes
the list in batches on ``atlas/<graph>/<node>/_trace`` (an :class:`InputTrace` message, a
private topic the mission graphs record). It also seeds the process's random generators from
a seed it publishes with the trace, so an operator that draws numbers draws the same ones
when replayed.

Replay (:class:`TraceSchedule`, driven by :class:`atlas_flow.replay_lockstep.Lockstep`) steps every
node through exactly its recorded list: node N handles sample k of input I as soon as the
producer of I has sent k samples (the recording for replaced nodes, the other replayed nodes
otherwise), discarding the samples N skipped live. A node's outputs are a function of its
input sequence (with the same clock and seed), so the replay reproduces what each node did,
whatever order the scheduler happens to step the nodes in.

No zenoh in :class:`TraceSchedule`; :class:`Tracer` is the runner-side part.
"""

from __future__ import annotations

import json
import os
import random
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import AbstractSet, Any, Callable, Iterable, cast

from .messages import Message

TRACE_OUTPUT = "_trace"
SEEDS_ENV = "ATLAS_FLOW_SEEDS"  # JSON {node id: seed}: replay gives each node its recorded seed
SEED_ENV = "ATLAS_FLOW_SEED"  # one integer: every node's seed derives from it (reproducible live runs)
LOSSLESS_ENV = "ATLAS_FLOW_LOSSLESS"  # "1" (set by the launcher): publish with congestion control BLOCK
RECORDING_ENV = "ATLAS_FLOW_RECORDING"  # "1" (set by the launcher): a recorder runs; wait until it hears us


class InputTrace(Message, kw_only=True):
    """A batch of one node's handled inputs, in order. Entry i is ``(inputs[codes[i]], k[i])``;
    ``start`` is the index of entry 0 in the node's whole trace (a gap means a lost batch).
    ``k`` 0 marks a sample that did not come through a subscription (a wall-clock timer tick):
    such a trace cannot be replayed in order. ``first``: stamp and seq of the first sample
    received per input (to line up a node that subscribed after its producer began)."""

    node: str = ""
    seed: int = 0
    inputs: list[str] = []
    codes: list[int] = []
    k: list[int] = []
    stamp: list[int] = []  # header stamp and seq of each handled sample (which recorded sample it was)
    seq: list[int] = []
    start: int = 0
    first: dict[str, list[int]] = {}
    final: bool = False
    operator: str = ""  # the first batch names the operator and its effective params (JSON)
    params: str = ""


class Received:
    """A sample in a runner's inbox with its receive index on its input."""

    __slots__ = ("k", "msg")

    def __init__(self, k: int, msg: Any) -> None:
        self.k = k
        self.msg = msg


def node_seed(node: str) -> int:
    """This node's RNG seed: the replayed one (``ATLAS_FLOW_SEEDS``), one derived from
    ``ATLAS_FLOW_SEED``, or a fresh random one (recorded in the trace either way)."""
    seeds = os.environ.get(SEEDS_ENV)
    if seeds:
        try:
            v = json.loads(seeds).get(node)
        except (ValueError, AttributeError):
            raise ValueError(f"{SEEDS_ENV} must be a JSON object {{node: seed}}, got {seeds[:60]!r}") from None
        if v is not None:
            return int(v) & 0xFFFFFFFF
    base = os.environ.get(SEED_ENV)
    if base:
        import zlib

        return (int(base) * 1_000_003 + zlib.crc32(node.encode())) & 0xFFFFFFFF
    return int.from_bytes(os.urandom(4), "little")


def recording_lossless() -> bool:
    """Publish with blocking congestion control: a recorder runs beside a graph that is all on
    one machine (the launcher sets ``ATLAS_FLOW_LOSSLESS``). Dropping a sample on a congested
    link to the recorder (a loaded machine) would leave a hole in the recording that no replay
    can fill: a node that handled that frame live could not be replayed. Blocking slows the
    publisher instead. A graph split over machines keeps dropping: there a blocked put would
    wait on the radio link."""
    return os.environ.get(LOSSLESS_ENV) == "1"


def wait_for_recorder(session: Any, key: str, timeout_s: float = 10.0) -> bool:
    """Until a subscriber (the graph's recorder, started first by the launcher) hears ``key``.
    A node's first samples otherwise go out before its link to the recorder is up, and a
    recording that misses a node's first inputs or trace batch cannot be replayed in order.
    Every output of the node is then heard too: the recorder subscribes to the whole graph."""
    import logging

    probe = session.declare_publisher(key)
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end:
            try:
                if probe.matching_status.matching:
                    return True
            except AttributeError:  # a zenoh without matching status: cannot tell
                return True
            time.sleep(0.01)
    finally:
        probe.undeclare()
    logging.getLogger("atlas.lockstep").warning(
        "no recorder heard %s after %.0f s: the recording may miss this node's first samples", key, timeout_s
    )
    return False


def seed_rngs(seed: int) -> None:
    """Seed Python's, numpy's and (if loaded) torch's global generators."""
    random.seed(seed)
    np = sys.modules.get("numpy")
    if np is not None:
        np.random.seed(seed)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.manual_seed(seed)


class Tracer:
    """Runner side: counts arrivals per input (:meth:`arrived`, on zenoh's threads), notes
    each handled input (:meth:`handled`, on the operator thread) and publishes the batches."""

    def __init__(
        self,
        session: Any,
        graph: str,
        node: str,
        *,
        operator: str = "",
        params: Any = None,
        every_s: float = 0.5,
        max_batch: int = 512,
        publish: Callable[[InputTrace], None] | None = None,
    ) -> None:
        self.node = node
        self.operator = operator
        self.params = json.dumps(params or {}, sort_keys=True, default=str)
        self.seed = node_seed(node)
        self.every_s = every_s
        self.max_batch = max_batch
        self._rx: dict[str, int] = {}
        self._first: dict[str, list[int]] = {}
        self._lock = threading.Lock()
        self._names: dict[str, int] = {}
        self._codes: list[int] = []
        self._k: list[int] = []
        self._stamp: list[int] = []
        self._seq: list[int] = []
        self._start = 0
        self._last = time.monotonic()
        if publish is None:
            from .transport import TypedPublisher, topic_key

            key = topic_key(graph, node, TRACE_OUTPUT)
            pub = TypedPublisher(session, key, InputTrace, block=recording_lossless())
            publish = pub.put
            if os.environ.get(RECORDING_ENV) == "1":
                wait_for_recorder(session, key)
        self._publish = publish

    def seed_rngs(self) -> None:
        seed_rngs(self.seed)

    def arrived(self, name: str, msg: Any) -> Received:
        with self._lock:
            k = self._rx[name] = self._rx.get(name, 0) + 1
            if k == 1:
                h = getattr(msg, "header", None)
                self._first[name] = [int(getattr(h, "stamp", 0)), int(getattr(h, "seq", 0))]
        return Received(k, msg)

    def handled(self, name: str, item: Any) -> Any:
        """Note ``item`` (a :class:`Received`, or a bare timer tick) as handled; returns the message."""
        k, msg = (item.k, item.msg) if isinstance(item, Received) else (0, item)
        code = self._names.get(name)
        if code is None:
            code = self._names[name] = len(self._names)
        self._codes.append(code)
        self._k.append(k)
        h = getattr(msg, "header", None)
        self._stamp.append(int(getattr(h, "stamp", 0) or 0))
        self._seq.append(int(getattr(h, "seq", 0) or 0))
        if len(self._codes) >= self.max_batch or time.monotonic() - self._last >= self.every_s:
            self.flush()
        return msg

    def flush(self, final: bool = False) -> None:
        self._last = time.monotonic()
        if not self._codes and not final:
            return
        with self._lock:
            first = dict(self._first)
        t = InputTrace(
            node=self.node,
            seed=self.seed,
            inputs=list(self._names),
            codes=self._codes,
            k=self._k,
            stamp=self._stamp,
            seq=self._seq,
            start=self._start,
            first=first,
            final=final,
            **cast(dict[str, Any], {"operator": self.operator, "params": self.params} if self._start == 0 else {}),
        )
        self._start += len(self._codes)
        self._codes, self._k, self._stamp, self._seq = [], [], [], []
        try:
            self._publish(t)
        except Exception:  # session closing
            pass

    def close(self) -> None:
        self.flush(final=True)

    @staticmethod
    def take(inbox: Any, name: str, k: int) -> Any:
        """Gated replay: the sample of input ``name`` with receive index ``k`` (0: the next one),
        discarding the earlier ones (the live run skipped them). None once the inbox closes."""
        while True:
            item = inbox.take(name)
            if item is None:
                return None
            if k <= 0 or not isinstance(item, Received) or item.k >= k:
                return item


# ---------------------------------------------------------------- replay side (no zenoh)


@dataclass
class NodeTrace:
    node: str
    seed: int = 0
    entries: list[tuple[str, int]] = field(default_factory=list)  # (input, k)
    headers: list[tuple[int, int]] = field(default_factory=list)  # (stamp, seq) of each entry's sample
    first: dict[str, list[int]] = field(default_factory=dict)
    final: bool = False  # the node's last batch (sent at its teardown) is there
    gap: str = ""  # a batch is missing: what is missing
    operator: str = ""
    params: dict = field(default_factory=dict)


class TraceError(ValueError):
    pass


def collect_traces(messages: Iterable[tuple[str, InputTrace]]) -> dict[str, NodeTrace]:
    """Join the recorded batches ``(node, batch)`` (in recorded order) into one trace per node.
    A restarted node starts again at ``start`` 0: only its last life is kept (a replay of a
    restarted node is a replay of its last process)."""
    out: dict[str, NodeTrace] = {}
    for node, b in messages:
        if (
            len(b.codes) != len(b.k)
            or len(b.stamp) != len(b.seq)
            or (b.stamp and len(b.stamp) != len(b.k))
            or any(c < 0 or c >= len(b.inputs) for c in b.codes)
        ):
            raise TraceError(f"trace of {node}: malformed batch at entry {b.start}")
        t = out.get(node)
        if t is None or (b.start == 0 and t.entries):
            t = out[node] = NodeTrace(node, seed=b.seed)
        if b.start == 0:
            t.operator = b.operator
            try:
                t.params = json.loads(b.params) if b.params else {}
            except ValueError:
                t.params = {}
        if b.start != len(t.entries) and not t.gap:
            t.gap = f"entries {len(t.entries)}..{b.start - 1} missing"
        t.entries.extend((b.inputs[c], k) for c, k in zip(b.codes, b.k))
        t.headers.extend(zip(b.stamp, b.seq) if b.stamp else [(0, 0)] * len(b.k))
        t.first.update(b.first)
        t.final = t.final or b.final
    return out


class TraceSchedule:
    """Which node may handle its next recorded input now.

    ``traces``: node -> [(input, k)]; ``sources``: node -> {input: key of its producer}.
    ``offsets``: key -> samples the producer had sent before the node's first one (default 0),
    per (node, input). :meth:`next_ready` takes ``produced(key)`` (samples sent so far)."""

    def __init__(
        self,
        traces: dict[str, list[tuple[str, int]]],
        sources: dict[str, dict[str, str]],
        offsets: dict[tuple[str, str], int] | None = None,
    ) -> None:
        unknown = sorted({f"{n}.{i}" for n, es in traces.items() for i, _ in es if i not in sources.get(n, {})})
        if unknown:
            raise TraceError(
                f"the recorded traces name inputs this graph does not have: {', '.join(unknown[:6])}"
                + (" ..." if len(unknown) > 6 else "")
                + " (a recording of another graph or version?)"
            )
        timers = sorted({f"{n}.{i}" for n, es in traces.items() for i, k in es if k <= 0})
        if timers:
            raise TraceError(
                f"inputs handled outside any subscription (wall-clock timers): {', '.join(timers[:6])}; "
                "only graphs on a sim clock replay in recorded order"
            )
        self.traces = traces
        self.sources = sources
        self.offsets = dict(offsets or {})
        self.pos = {n: 0 for n in traces}
        self.steps = 0

    def head(self, node: str) -> tuple[str, int] | None:
        es, i = self.traces[node], self.pos[node]
        return es[i] if i < len(es) else None

    def need(self, node: str) -> tuple[str, str, int] | None:
        """(input, producer key, samples the producer must have sent) for the node's next entry."""
        h = self.head(node)
        if h is None:
            return None
        name, k = h
        return name, self.sources[node][name], k + self.offsets.get((node, name), 0)

    def next_ready(self, produced: Callable[[str], int]) -> tuple[str, str, int] | None:
        """(node, input, k) of an entry whose sample exists; None if none can go now."""
        for n in sorted(self.traces):
            need = self.need(n)
            if need is not None and produced(need[1]) >= need[2]:
                return n, need[0], self.head(n)[1]  # type: ignore[index]
        return None

    def ready(self, produced: Callable[[str], int], busy: AbstractSet[str] = frozenset()) -> list[tuple[str, str, int]]:
        """(node, input, k) of every node not in ``busy`` whose next sample exists."""
        out = []
        for n in sorted(self.traces):
            if n in busy:
                continue
            need = self.need(n)
            if need is not None and produced(need[1]) >= need[2]:
                out.append((n, need[0], self.head(n)[1]))  # type: ignore[index]
        return out

    def advance(self, node: str) -> None:
        self.pos[node] += 1
        self.steps += 1

    @property
    def done(self) -> bool:
        return all(self.pos[n] >= len(es) for n, es in self.traces.items())

    def left(self) -> int:
        return sum(len(es) - self.pos[n] for n, es in self.traces.items())

    def stalled(self, produced: Callable[[str], int]) -> list[str]:
        """One phrase per node that still has entries: what it waits for."""
        out = []
        for n in sorted(self.traces):
            need = self.need(n)
            if need is None:
                continue
            name, key, want = need
            out.append(
                f"{n} waits for input {name} (sample {want} of {key}; {produced(key)} were sent) "
                f"at step {self.pos[n] + 1} of {len(self.traces[n])}"
            )
        return out


def map_to_recorded(trace: NodeTrace, recorded: dict[str, list[tuple[int, int]]]) -> tuple[list[tuple[str, int]], int]:
    """Re-number the entries of inputs fed from the recording: ``k`` becomes the position
    (1-based) of that sample among the recorded samples of its input, found by its header,
    so that samples the recorder missed (a node that heard the producer before the recorder
    did) do not shift the rest. ``recorded``: input -> recorded headers in file order. An entry
    whose sample is not in the recording is left out; returns (entries, how many were left out)."""
    pos: dict[str, int] = {}
    index: dict[str, dict[tuple[int, int], list[int]]] = {}
    out: list[tuple[str, int]] = []
    skipped = 0
    for (name, k), hdr in zip(trace.entries, trace.headers):
        heads = recorded.get(name)
        if heads is None:
            out.append((name, k))
            continue
        idx = index.get(name)
        if idx is None:
            idx = index[name] = {}
            for i, h in enumerate(heads, 1):
                idx.setdefault(h, []).append(i)
        cands = [i for i in idx.get(hdr, ()) if i > pos.get(name, 0)]
        if not cands:
            skipped += 1
            continue
        pos[name] = cands[0]
        out.append((name, cands[0]))
    return out, skipped
