"""The deterministic-replay coordinator (the player's side of lockstep).

:class:`Lockstep` makes a replay deterministic: after each published sample it waits until
every downstream runner has acknowledged every sample it must receive, including the samples
other runners sent in reaction (the whole cascade), before the next one goes out. Runners in
lockstep (``ATLAS_FLOW_LOCKSTEP=1``) publish :class:`atlas_flow.messages.Ack` after each input.
The runner side (input traces, seeds, the recorded schedule) is :mod:`atlas_flow.lockstep`;
:mod:`atlas_flow.replay` plans a replay and drives this coordinator.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import zenoh

from .lockstep import TraceSchedule
from .messages import Ack, Diagnostics, Step, attachment_for, decode, encode
from .runner import READY

log = logging.getLogger("atlas.replay")


class ReplayError(RuntimeError):
    pass


_STEP_ATT = attachment_for(Step)


@dataclass
class _NodeState:
    inputs: list[tuple[str, str]]  # (input name, key) it consumes, the clock included
    received: int = 0
    sent: dict[str, int] = field(default_factory=dict)  # key -> count
    seen: bool = False
    gated: bool = False
    steps: int = 0
    diag_sent: int = 0  # samples sent, from its last _diag (also outside lockstep)


class Lockstep:
    """Deterministic replay against runners started with ``ATLAS_FLOW_LOCKSTEP=1``.

    Two protocols, picked by what the runners announce:

    - *gated* (runners that publish ``Ack(last_input="__ready__")`` and obey :class:`Step`):
      the player is the scheduler. Every sample — recorded, or sent by a node in reaction — is
      an event in one FIFO; for each event the consumers are told, one at a time in node order,
      to handle exactly that input, and their acks tell which samples they sent in turn. Every
      node sees the same inputs in the same order with the same clock, whatever the graph shape.
    - *cascade* (runners that only ack): after each sample, wait until every runner has handled
      all samples it must receive (counted from the graph's edges and the acks' sent counts).
      Deterministic when no node merges two paths that start at the same sample; a warning says
      so otherwise.

    ``consumers``: node id -> [(input name, key)]. ``watchers``: non-runner consumers (an
    in-process recorder) as (wants(key), counts() -> {key: received}); waited for at the end.
    """

    def __init__(
        self,
        session: Any,
        graph: str,
        consumers: dict[str, list[tuple[str, str]]],
        *,
        watchers: list[tuple[Callable[[str], bool], Callable[[], dict[str, int]]]] | None = None,
        timeout_s: float = 30.0,
        optional: Iterable[str] = (),
        schedule: TraceSchedule | None = None,
        exited: Callable[[], dict[str, int]] | None = None,
    ) -> None:
        self.session = session
        self.exited = exited  # node -> exit code of runners that are gone (from the launcher)
        self.schedule = schedule  # replay each node's recorded input order (see lockstep.py)
        self.graph = graph
        self.nodes = {n: _NodeState(list(ins)) for n, ins in consumers.items()}
        self.optional = set(optional)
        self.watchers = list(watchers or [])
        self.timeout_s = timeout_s
        self.published: dict[str, int] = {}
        self.gated = False
        self.steps = 0
        self._events: deque[str] = deque()
        self._by_key: dict[str, list[tuple[str, str]]] = {}
        self._step_pubs: dict[str, Any] = {}
        self._cv = threading.Condition()
        self._subs = [
            session.declare_subscriber(f"atlas/{graph}/*/_ack", self._on_ack),
            session.declare_subscriber(f"atlas/{graph}/*/_diag", self._on_diag),
        ]

    def notify(self) -> None:
        with self._cv:
            self._cv.notify_all()

    def _on_ack(self, sample: Any) -> None:
        try:
            a = decode(Ack, sample.payload.to_bytes())
        except Exception:  # not an Ack: ignore
            return
        with self._cv:
            st = self.nodes.get(a.node)
            if st is not None:
                st.seen = True
                if a.last_input == READY:
                    st.gated = True
                elif a.received >= st.received:
                    st.received = a.received
                    st.sent = {f"atlas/{self.graph}/{a.node}/{o}": c for o, c in a.sent.items()}
            self._cv.notify_all()

    def _on_diag(self, sample: Any) -> None:
        try:
            d = decode(Diagnostics, sample.payload.to_bytes())
        except Exception:
            return
        with self._cv:
            st = self.nodes.get(d.node)
            if st is not None:
                st.diag_sent = max(st.diag_sent, sum(d.sent.values()))
                if not st.seen:
                    st.seen = True
                    self._cv.notify_all()

    def wait_ready(self, timeout_s: float = 30.0, lockstep: bool = True) -> None:
        """Until every runner has shown up (a ready ack, or its first _diag — sent once its inputs
        are subscribed), then (``lockstep``) pick the protocol."""
        end = time.monotonic() + timeout_s
        grace_end: float | None = None  # optional (command) nodes get a few seconds more, not all
        with self._cv:
            while True:
                missing = [n for n, st in self.nodes.items() if not st.seen]
                if not missing:
                    break
                now = time.monotonic()
                if set(missing) <= self.optional:
                    grace_end = grace_end or now + 5.0
                    if now >= grace_end:
                        log.warning(
                            "lockstep: no ack or _diag from %s (command nodes that do not speak "
                            "atlas-flow?); not waiting for them",
                            ", ".join(sorted(missing)),
                        )
                        for n in missing:
                            del self.nodes[n]
                        break
                elif now >= end:
                    raise ReplayError(
                        f"lockstep: no sign of life from {', '.join(sorted(missing))} "
                        f"after {timeout_s:.0f} s (did they start? see their logs)"
                    )
                self._cv.wait(0.1)
            if not lockstep:
                return
            # A gated runner announces itself (every 0.2 s) once its set-up is done, which takes
            # a model-loading encoder a minute on a loaded machine: wait for the operator nodes
            # until the timeout (choosing the cascade protocol while they load deadlocks: they
            # wait for steps that never come); command nodes get a moment.
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and not all(
                st.gated for n, st in self.nodes.items() if n not in self.optional
            ):
                self._cv.wait(0.05)
            end = time.monotonic() + (3.0 if any(st.gated for st in self.nodes.values()) else 1.0)
            while not all(st.gated for st in self.nodes.values()) and time.monotonic() < end:
                self._cv.wait(0.05)
            self.gated = bool(self.nodes) and all(st.gated for st in self.nodes.values())
            if self.schedule is not None and not self.gated:
                raise ReplayError(
                    "lockstep: "
                    + ", ".join(sorted(n for n, st in self.nodes.items() if not st.gated))
                    + f" did not announce gated steps within {timeout_s:.0f} s (still in set-up? raise "
                    "--ready-timeout; or runners of another atlas-flow version)"
                )
            for n in sorted(self.nodes):
                for name, key in self.nodes[n].inputs:
                    self._by_key.setdefault(key, []).append((n, name))
        if not self.gated and self.nodes:
            merges = self._merge_nodes()
            if merges:
                log.warning(
                    "runners do not take lockstep steps: inputs of %s can arrive in either order "
                    "(they merge paths from one sample), so outputs may differ between runs",
                    ", ".join(merges),
                )

    def _merge_nodes(self) -> list[str]:
        """Nodes fed by two inputs that can both descend from one sample."""
        producers = {f"atlas/{self.graph}/{n}/": n for n in self.nodes}

        def node_of(key: str) -> str | None:
            return next((n for p, n in producers.items() if key.startswith(p)), None)

        ups: dict[str, set[str]] = {}

        def upstream(n: str, seen: frozenset = frozenset()) -> set[str]:
            if n in ups:
                return ups[n]
            out: set[str] = set()
            for _, key in self.nodes[n].inputs:
                out.add(key)
                m = node_of(key)
                if m is not None and m not in seen:
                    out |= upstream(m, seen | {n})
            ups[n] = out
            return out

        merges = []
        for n, st in self.nodes.items():
            sets = []
            for _, key in st.inputs:
                m = node_of(key)
                sets.append({key} | (upstream(m) if m else set()))
            if any(sets[i] & sets[j] for i in range(len(sets)) for j in range(i + 1, len(sets))):
                merges.append(n)
        return sorted(merges)

    def note_published(self, key: str) -> None:
        with self._cv:
            self.published[key] = self.published.get(key, 0) + 1
            if self.schedule is None:
                self._events.append(key)

    # ---- cascade protocol
    def _count(self, key: str) -> int:
        return self.published.get(key, 0) + sum(st.sent.get(key, 0) for st in self.nodes.values())

    def _pending_nodes(self) -> list[str]:
        out = []
        for n, st in self.nodes.items():
            want = sum(self._count(k) for _, k in st.inputs)
            if st.received < want:
                out.append(f"{n} (handled {st.received} of {want})")
        return out

    def _pending_watchers(self) -> list[str]:
        out = []
        keys = set(self.published)
        for st in self.nodes.values():
            keys.update(st.sent)
        for wants, counts in self.watchers:
            got = counts()
            for k in sorted(keys):
                if wants(k) and got.get(k, 0) < self._count(k):
                    out.append(f"recorder ({k}: {got.get(k, 0)} of {self._count(k)})")
        return out

    def _wait(self, pending: Callable[[], list[str]], what: str, poll: float = 0.5, ok_exit: bool = False) -> None:
        """Until ``pending()`` is empty. A node that exits meanwhile fails the replay at once,
        unless ``ok_exit`` and it ended cleanly (a mission node that finished its tasks)."""
        end = time.monotonic() + self.timeout_s
        with self._cv:
            while True:
                p = pending()
                if not p:
                    return
                gone = self.exited() if self.exited is not None else {}
                dead = sorted(n for n in gone if any(x.startswith(n + " ") for x in p))
                if dead and ok_exit and all(gone[n] == 0 for n in dead):
                    return
                if dead:
                    raise ReplayError(
                        f"lockstep: {', '.join(f'{n} exited (code {gone[n]})' for n in dead)} while "
                        f"waiting for {'; '.join(p)} ({what}; see its log)"
                    )
                left = end - time.monotonic()
                if left <= 0:
                    raise ReplayError(
                        f"lockstep: still waiting after {self.timeout_s:.0f} s for {'; '.join(p)} "
                        f"({what}; a node dropped a sample — wrong type or schema? — or died: "
                        "see its log)"
                    )
                self._cv.wait(min(left, poll))

    # ---- gated protocol
    def _step(self, node: str, name: str, k: int = 0) -> None:
        st = self.nodes[node]
        if self.exited is not None and self.exited().get(node) == 0:
            return  # it ended cleanly (recorded arrival order: it may end before the recording does)
        pub = self._step_pubs.get(node)
        if pub is None:
            pub = self._step_pubs[node] = self.session.declare_publisher(
                f"atlas/{self.graph}/{node}/_step", congestion_control=zenoh.CongestionControl.BLOCK
            )
        with self._cv:
            before = dict(st.sent)
            want = st.received + 1
            st.steps += 1
            msg = Step(node=node, input=name, count=st.steps, k=k)
        pub.put(encode(msg), attachment=_STEP_ATT)
        self._wait(
            lambda: [] if st.received >= want else [f"{node} to handle {name} (step {st.steps})"],
            "gated step",
            poll=0.5,
            ok_exit=True,
        )
        if self.schedule is not None:
            return
        with self._cv:
            for key in sorted(st.sent):
                for _ in range(st.sent[key] - before.get(key, 0)):
                    self._events.append(key)

    def settle(self) -> None:
        """Block until everything published so far, and all it caused, has been handled."""
        self.steps += 1
        if self.schedule is not None:
            self._settle_trace()
            return
        if not self.gated:
            self._wait(self._pending_nodes, "cascade")
            return
        while True:
            with self._cv:
                if not self._events:
                    return
                key = self._events.popleft()
            for node, name in self._by_key.get(key, ()):
                self._step(node, name)

    def _send_step(self, node: str, name: str, k: int) -> int:
        """Tell ``node`` to handle sample ``k`` of ``name``; returns the count it acks when done."""
        st = self.nodes[node]
        pub = self._step_pubs.get(node)
        if pub is None:
            pub = self._step_pubs[node] = self.session.declare_publisher(
                f"atlas/{self.graph}/{node}/_step", congestion_control=zenoh.CongestionControl.BLOCK
            )
        with self._cv:
            want = st.received + 1
            st.steps += 1
            msg = Step(node=node, input=name, count=st.steps, k=k)
        pub.put(encode(msg), attachment=_STEP_ATT)
        return want

    def _settle_trace(self) -> None:
        """Step every node whose next recorded input exists, several nodes at once (each node
        one step at a time, in its own recorded order: what a node computes depends only on its
        own inputs, not on when the others run), until no node can go on."""
        inflight: dict[str, tuple[int, str]] = {}  # node -> (ack count when done, what it does)
        last = time.monotonic()
        while True:
            with self._cv:
                ready = self.schedule.ready(self._count, busy=set(inflight))
            for node, name, k in ready:
                inflight[node] = (
                    self._send_step(node, name, k),
                    f"{node} to handle {name} (step {self.nodes[node].steps})",
                )
                self.schedule.advance(node)
            if not inflight:
                return
            with self._cv:
                while True:
                    done = [n for n, (want, _) in inflight.items() if self.nodes[n].received >= want]
                    if done:
                        break
                    gone = self.exited() if self.exited is not None else {}
                    dead = sorted(n for n in inflight if n in gone)
                    if dead:
                        raise ReplayError(
                            f"lockstep: {', '.join(f'{n} exited (code {gone[n]})' for n in dead)} "
                            f"while waiting for {'; '.join(inflight[n][1] for n in dead)} (see its log)"
                        )
                    if time.monotonic() - last > self.timeout_s:
                        raise ReplayError(
                            f"lockstep: still waiting after {self.timeout_s:.0f} s for "
                            f"{'; '.join(w for _, w in inflight.values())} (a node dropped a sample — "
                            "wrong type or schema? — or hangs: see its log)"
                        )
                    self._cv.wait(0.5)
            last = time.monotonic()
            for n in done:
                del inflight[n]

    def drain(self) -> None:
        """After the last recorded sample: run what is left; by trace, every node must have
        come to the end of its recorded inputs, else the replay stalled (names who waits for what)."""
        self.settle()
        if self.schedule is not None and not self.schedule.done:
            with self._cv:
                stalled = self.schedule.stalled(self._count)
            raise ReplayError(
                f"lockstep stalled after {self.schedule.steps} steps, {self.schedule.left()} recorded "
                f"inputs not handled: {stalled[0]}"
                + (f" (and {len(stalled) - 1} more nodes)" if len(stalled) > 1 else "")
            )

    def sent_total(self) -> int:
        """Samples the replayed nodes have published (from their acks)."""
        with self._cv:
            return sum(max(sum(st.sent.values()), st.diag_sent) for st in self.nodes.values())

    def finish(self) -> None:
        """Wait for the watchers (the recorder) to have received everything."""
        self._wait(self._pending_watchers, "recorder", poll=0.01)

    def close(self) -> None:
        for s in list(self._subs) + list(self._step_pubs.values()):
            try:
                s.undeclare()
            except Exception:
                pass
