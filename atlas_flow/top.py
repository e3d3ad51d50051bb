"""``atlas-flow top``: where a graph's time goes, per node and input.

    atlas-flow top -g GRAPH.yaml [--once] [--interval S] [--duration S]   # live
    atlas-flow top RUN.mcap                                             # from a recording

Live, it reads the :class:`~atlas_flow.messages.NodeStats` every runner publishes once a
second on ``atlas/<graph>/<node>/_stats``: per node CPU % (100 = one core, all threads of the
process), resident memory, threads; per input the receive rate, drops (queue overflow + bad
samples), the share of wall time its hook took (``busy``), hook time, and the age of each
message when its hook started (graph clock minus ``header.stamp``): for a camera frame, and for
what downstream nodes stamp with the frame's stamp, that is the end-to-end latency from the
frame to that use.

From a recording it shows the same table averaged over the run when the recording holds the
``*/_stats`` topics (record them with ``--private`` or the pattern ``*/_stats``), and in any case
per topic: count, rate, size, and the age of its messages when recorded (the recorded graph
clock minus ``header.stamp``; without a recorded clock, receive time minus stamp).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Iterable

from .cli_common import connect_tool, tool_args
from .mcapio import TopicStats
from .messages import InputStats, NodeStats

STATS_OUTPUT = "_stats"


# ---------------------------------------------------------------- the table (plain code)


def _ms(v: float) -> str:
    return "-" if v < 0 else (f"{v:.0f}" if v >= 100 else f"{v:.1f}")


def render(stats: Iterable[NodeStats], now_s: float | None = None, seen_s: dict[str, float] | None = None) -> str:
    """The table of one report per node, the busiest node first."""
    rows = sorted(stats, key=lambda s: -s.cpu_percent)
    total_cpu = sum(s.cpu_percent for s in rows)
    total_rss = sum(s.rss_bytes for s in rows)
    out = [
        f"{len(rows)} nodes   CPU {total_cpu:.0f} %   RSS {total_rss / 2**20:.0f} MB",
        f"{'node':<16} {'pid':>7} {'cpu%':>6} {'rss MB':>7} {'thr':>4}  {'input':<16} {'rate Hz':>8} "
        f"{'drops':>6} {'busy%':>6} {'hook ms':>8} {'max':>7} {'age ms':>8} {'max':>7}",
    ]
    for s in rows:
        stale = ""
        if now_s is not None and seen_s is not None and now_s - seen_s.get(s.node, now_s) > 3.0:
            stale = "  (no report for %.0f s)" % (now_s - seen_s[s.node])
        head = f"{s.node:<16} {s.pid:>7} {s.cpu_percent:>6.1f} {s.rss_bytes / 2**20:>7.0f} {s.threads:>4}"
        inputs = sorted(s.inputs.items(), key=lambda kv: -kv[1].busy)
        if not inputs:
            out.append(head + "  (no inputs)" + stale)
        for i, (name, st) in enumerate(inputs):
            pre = head if i == 0 else " " * len(head)
            out.append(
                f"{pre}  {name[:16]:<16} {st.rate_hz:>8.1f} {st.dropped:>6} {100 * st.busy:>6.1f} "
                f"{_ms(st.hook_ms_mean):>8} {_ms(st.hook_ms_max):>7} {_ms(st.age_ms_p50):>8} "
                f"{_ms(st.age_ms_max):>7}" + (stale if i == 0 else "")
            )
    return "\n".join(out)


def average(reports: list[NodeStats]) -> NodeStats:
    """One node's reports over a run as one: CPU and rates averaged over the covered time,
    peak RSS, cumulative counters from the last report, worst hook and age maxima."""
    last = reports[-1]
    span = sum(r.period_s for r in reports) or 1e-9
    avg = NodeStats(
        node=last.node,
        pid=last.pid,
        period_s=span,
        threads=max(r.threads for r in reports),
        cpu_percent=sum(r.cpu_percent * r.period_s for r in reports) / span,
        rss_bytes=max(r.rss_bytes for r in reports),
        sent=dict(last.sent),
    )
    names = sorted({n for r in reports for n in r.inputs})
    for n in names:
        per = [(r.period_s, r.inputs[n]) for r in reports if n in r.inputs]
        handled = sum(st.handled for _, st in per)
        ages = [st.age_ms_p50 for _, st in per if st.age_ms_p50 >= 0]
        avg.inputs[n] = InputStats(
            received=per[-1][1].received,
            dropped=per[-1][1].dropped,
            rate_hz=sum(st.rate_hz * p for p, st in per) / span,
            handled=handled,
            inline=sum(st.inline for _, st in per),
            hook_ms_mean=sum(st.hook_ms_mean * st.handled for _, st in per) / handled if handled else 0.0,
            hook_ms_max=max(st.hook_ms_max for _, st in per),
            busy=sum(st.busy * p for p, st in per) / span,
            age_ms_p50=sorted(ages)[len(ages) // 2] if ages else -1.0,
            age_ms_max=max((st.age_ms_max for _, st in per), default=-1.0),
        )
    return avg


def cpu_shares(stats: Iterable[NodeStats]) -> dict[str, float]:
    """Each node's share of the graph's CPU time (sums to 1)."""
    stats = list(stats)
    total = sum(s.cpu_percent * s.period_s for s in stats)
    return {s.node: (s.cpu_percent * s.period_s / total if total else 0.0) for s in stats}


# ---------------------------------------------------------------- live


class LiveStats:
    """The latest NodeStats of every node of a running graph (and all of them, for averages)."""

    def __init__(self, session: Any, graph: str) -> None:
        from .transport import DropCounter, subscribe_typed, topic_key

        self.latest: dict[str, NodeStats] = {}
        self.history: dict[str, list[NodeStats]] = defaultdict(list)
        self.seen_s: dict[str, float] = {}
        self._lock = threading.Lock()
        self._sub = subscribe_typed(
            session, topic_key(graph, "*", STATS_OUTPUT), NodeStats, self._on, DropCounter("top")
        )

    def _on(self, st: NodeStats, _sample: Any) -> None:
        with self._lock:
            self.latest[st.node] = st
            self.history[st.node].append(st)
            self.seen_s[st.node] = time.monotonic()

    def snapshot(self) -> tuple[list[NodeStats], dict[str, float]]:
        with self._lock:
            return list(self.latest.values()), dict(self.seen_s)

    def averages(self, skip_first: int = 1) -> list[NodeStats]:
        """Per node, the average of its reports (leaving out the first ``skip_first``: start-up)."""
        with self._lock:
            hist = {n: list(h) for n, h in self.history.items()}
        return [average(h[skip_first:] if len(h) > skip_first else h) for h in hist.values()]

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:
            pass


def cmd_top_live(args: argparse.Namespace) -> int:
    session, graph = connect_tool(args)
    live = LiveStats(session, graph)
    end = time.monotonic() + args.duration if args.duration else None
    try:
        if args.once:
            deadline = time.monotonic() + (args.timeout or 5.0)
            while not live.latest and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(min(1.2, max(0.0, deadline - time.monotonic())))  # one period: every node
            stats, seen = live.snapshot()
            if not stats:
                print(
                    f"no node stats from graph {graph!r} (is it running, and are --graph/--connect right?)",
                    file=sys.stderr,
                )
                return 1
            print(render(stats, time.monotonic(), seen))
            return 0
        while end is None or time.monotonic() < end:
            time.sleep(args.interval)
            stats, seen = live.snapshot()
            screen = render(stats, time.monotonic(), seen) if stats else f"waiting for node stats of {graph!r} ..."
            if sys.stdout.isatty():
                sys.stdout.write("\x1b[H\x1b[2J")
            print(time.strftime("%H:%M:%S"), f"graph {graph}", flush=False)
            print(screen, flush=True)
        if args.duration:
            print("\naverage over the run:")
            print(render(live.averages()))
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        live.close()
        session.close()


# ---------------------------------------------------------------- from a recording


@dataclass
class TopicLine(TopicStats):
    """A recording's topic with the delays of its messages."""

    delays_ms: list[float] = field(default_factory=list)  # receive time - stamp
    ages_ms: list[float] = field(default_factory=list)  # recorded graph clock - stamp


def recording_report(path: str) -> tuple[list[NodeStats], list[TopicLine], bool]:
    """(per node averaged stats, per topic lines, whether ages are on a recorded graph clock).
    A message's age is the graph clock (the latest recorded ``Clock`` sample) minus its
    ``header.stamp`` when the recording has a clock topic, else its receive time minus stamp."""
    from .mcapio import McapReader, header_of
    from .messages import Clock, decode, type_name

    clock_type = type_name(Clock)
    clock_now: int | None = None
    per_node: dict[str, list[NodeStats]] = defaultdict(list)
    topics: dict[str, TopicLine] = {}
    for m in McapReader(path).records():
        if m.topic.endswith("/" + STATS_OUTPUT):
            try:
                st = decode(NodeStats, m.data)
            except Exception:
                continue
            per_node[st.node].append(st)
            continue
        h = header_of(m.data)
        if m.channel.type_name == clock_type and h is not None:
            clock_now = max(clock_now or 0, h.stamp)
        t = topics.get(m.topic)
        if t is None:
            t = topics[m.topic] = TopicLine(m.topic, m.channel.type_name)
        t.add(m)
        if h is not None and h.stamp > 0 and len(t.delays_ms) < 100_000 and m.channel.type_name != clock_type:
            t.delays_ms.append((m.log_time - h.stamp) / 1e6)
            if clock_now is not None:
                t.ages_ms.append((clock_now - h.stamp) / 1e6)
    if clock_now is not None:
        for t in topics.values():
            t.delays_ms = t.ages_ms
    nodes = [average(r[1:] if len(r) > 1 else r) for r in per_node.values()]
    return nodes, sorted(topics.values(), key=lambda t: t.topic), clock_now is not None


def render_topics(lines: list[TopicLine], on_clock: bool = False) -> str:
    what = "age ms p50" if on_clock else "stamp->rx ms p50"
    out = [f"{'topic':<44} {'count':>7} {'rate Hz':>8} {'KB/msg':>8} {what:>17} {'max':>9}"]
    for t in lines:
        d = sorted(t.delays_ms)
        p50 = f"{d[len(d) // 2]:.1f}" if d else "-"
        mx = f"{d[-1]:.1f}" if d else "-"
        out.append(
            f"{t.topic[-44:]:<44} {t.count:>7} {t.rate_hz:>8.2f} {t.bytes / max(t.count, 1) / 1024:>8.1f} {p50:>17} {mx:>9}"
        )
    return "\n".join(out)


def cmd_top_recording(args: argparse.Namespace) -> int:
    import os

    if not os.path.exists(args.recording):
        print(f"{args.recording}: no such file", file=sys.stderr)
        return 2
    try:
        nodes, lines, on_clock = recording_report(args.recording)
    except Exception as e:  # not an MCAP file, truncated beyond repair: one line
        print(f"{args.recording}: cannot read: {e}", file=sys.stderr)
        return 2
    if nodes:
        print("per node, averaged over the recording:")
        print(render(nodes))
        shares = cpu_shares(nodes)
        print(
            "CPU shares: " + ", ".join(f"{n} {100 * v:.0f} %" for n, v in sorted(shares.items(), key=lambda kv: -kv[1]))
        )
        print()
    else:
        print(
            "(no */_stats topics in this recording: per node CPU needs them; record with --private or "
            "the pattern '*/_stats')\n"
        )
    print(render_topics(lines, on_clock))
    if on_clock:
        print("(age: the recorded graph clock when the message was recorded, minus its header.stamp)")
    return 0


def cmd_top(args: argparse.Namespace) -> int:
    if args.recording:
        return cmd_top_recording(args)
    if not (args.graph or args.connect):
        print(
            "atlas-flow top: give a graph (-g GRAPH.yaml), --connect ENDPOINT, or a recording (RUN.mcap)",
            file=sys.stderr,
        )
        return 2
    return cmd_top_live(args)


def register(sub: Any) -> None:
    p = sub.add_parser("top", help="per node CPU, memory, input rates, drops, latency (live or from a recording)")
    p.add_argument("recording", nargs="?", help="an MCAP recording instead of a live graph")
    tool_args(p)
    p.add_argument("--interval", type=float, default=1.0, help="seconds between screens")
    p.add_argument("--duration", type=float, help="stop after this many seconds (then print the averages)")
    p.add_argument("--once", action="store_true", help="print one table and exit")
    p.add_argument("--timeout", type=float, help="with --once: how long to wait for the first reports")
    p.set_defaults(func=cmd_top)
