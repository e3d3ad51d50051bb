"""Stall detection: which node went quiet, and what it waits for.

A robot whose software stops moving must hear about it within seconds, with the node to look
at. Every runner reports a :class:`~atlas_flow.messages.NodeStats` once a second (cumulative
``received`` per input and ``sent`` per output); the launcher feeds them to a
:class:`StallWatch`, which reports

- a node **not reporting**: its process is alive but no statistics came for ``after_s`` (the
  process is stopped, or hung with the GIL held: its stats thread cannot run either);
- a node gone **silent**: it had been sending steadily (in each of its last ``steady``
  reports) and has sent nothing for ``after_s`` (or ``slack`` times its usual interval
  between sends, if longer); the report names each of its inputs with its
  source and how long ago it last received anything, which is what it waits for;
- the **recovery** of either, with how long it lasted.

Event-driven nodes (a judge that answers when asked, a mission node) never count as steady,
so their quiet is not reported. Plain code with an injected clock: no zenoh, testable alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .messages import NodeStats


@dataclass
class _Node:
    inputs: dict[str, str]  # input name -> source ("sim/rgbd", "timer/hz/10")
    last_report: float  # when its last stats arrived (or when watching began)
    sent: int = -1  # cumulative total at the last report; -1: none yet
    sent_at: float = 0.0  # when that total last grew
    steady_runs: int = 0  # consecutive reports in which it sent something
    steady: bool = False
    interval: float = 0.0  # running mean of the wall time between reports in which it sent
    received: dict[str, int] = field(default_factory=dict)
    received_at: dict[str, float] = field(default_factory=dict)
    silent_since: float | None = None  # reported silent (sent_at of that episode)
    mute_since: float | None = None  # reported not reporting


class StallWatch:
    """Feed :meth:`report` with each node's statistics and call :meth:`check` now and then;
    both take the caller's monotonic time, and :meth:`check` returns the lines to log."""

    def __init__(
        self,
        nodes: dict[str, dict[str, str]],
        after_s: float = 5.0,
        steady: int = 3,
        now: float = 0.0,
        slack: float = 3.0,
    ):
        self.after_s = after_s
        self.steady = steady
        self.slack = slack
        self.nodes = {n: _Node(inputs=dict(ins), last_report=now, sent_at=now) for n, ins in nodes.items()}

    def restarted(self, node: str, now: float) -> None:
        """A new process of ``node``: its counters start again from zero."""
        ins = self.nodes[node].inputs if node in self.nodes else {}
        self.nodes[node] = _Node(inputs=ins, last_report=now, sent_at=now)

    def report(self, st: NodeStats, now: float) -> None:
        n = self.nodes.get(st.node)
        if n is None:
            return
        n.last_report = now
        total = sum(st.sent.values())
        if n.sent < 0 or total > n.sent:
            if n.sent >= 0:
                n.steady_runs += 1
                n.steady = n.steady or n.steady_runs >= self.steady
                gap = now - n.sent_at
                n.interval = gap if n.interval == 0.0 else 0.8 * n.interval + 0.2 * gap
            n.sent_at = now
        else:
            n.steady_runs = 0
        n.sent = total
        for name, i in st.inputs.items():
            if i.received > n.received.get(name, 0):
                n.received[name] = i.received
                n.received_at[name] = now

    def check(self, now: float, alive: set[str] | None = None) -> list[str]:
        """Lines about what started or stopped being stuck since the last call. ``alive``: the
        nodes whose process is running now (None: all); others are the supervisor's business."""
        if self.after_s <= 0:
            return []
        lines: list[str] = []
        for name, n in self.nodes.items():
            if alive is not None and name not in alive:
                continue
            if n.sent < 0:  # not reported yet: still starting (the supervisor sees a crash)
                continue
            quiet = now - n.last_report
            if n.mute_since is None and quiet >= self.after_s:
                n.mute_since = n.last_report
                lines.append(
                    f"stall: {name} sent no statistics for {quiet:.1f} s although its process is alive "
                    "(stopped, or hung holding the GIL)"
                )
            elif n.mute_since is not None and quiet < self.after_s:
                lines.append(f"stall over: {name} reports again after {n.last_report - n.mute_since:.1f} s")
                n.mute_since = None
            silent = now - n.sent_at
            # a node that sends every few seconds (a mapper's update) gets as many periods' grace
            limit = max(self.after_s, self.slack * n.interval)
            if n.steady and n.silent_since is None and silent >= limit and n.mute_since is None:
                n.silent_since = n.sent_at
                lines.append(f"stall: {name} has sent nothing for {silent:.1f} s; {self._waits(n, now)}")
            elif n.silent_since is not None and n.sent_at > n.silent_since:
                lines.append(f"stall over: {name} sends again after {n.sent_at - n.silent_since:.1f} s")
                n.silent_since = None
        return lines

    @staticmethod
    def _waits(n: _Node, now: float) -> str:
        if not n.inputs:
            return "it has no inputs (its own loop is stuck)"
        parts = []
        for name, src in sorted(n.inputs.items()):
            at = n.received_at.get(name)
            ago = "never received" if at is None else f"last received {now - at:.1f} s ago"
            parts.append(f"{name} (from {src}, {ago})")
        return "its inputs: " + ", ".join(parts)
