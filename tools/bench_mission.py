#!/usr/bin/env python3
"""Mission benchmark: does the default mission keep up with real time, and where does its time go?

    .venv/bin/python tools/bench_mission.py [--graph graphs/sim_indoor.yaml] [--set NODE.PARAM=V ...]
                                            [--timeout 600] [--json OUT]

Runs the mission graph once, headless (no viewer), on zenoh ports of its own (as
``tools/eval_nav.py`` does), and listens to it while it runs:

- ``real_time_factor``: sim seconds per wall second over the mission, from the first to the
  last graph-clock sample (the sim's ``clock`` topic) this tool heard, so start-up (imports,
  model loading) is left out; ``real_time_factor_with_startup`` is the mission's sim time over
  the whole wall time of the command. The sim paces itself: its ``real_time_factor`` param is
  the most it allows (it also slows down when the mapper falls behind, ``pace_lead_s``), so the
  measured factor is read against that ceiling (``sim_pace_limit``).
- per node, from the ``_stats`` every runner publishes once a second (as ``atlas-flow top``
  shows them), averaged over the run after the first report: CPU % and its share of the graph's
  CPU time (``cpu_share``), peak RSS, and per input the rate, the busy share of wall time, hook
  time and message age; the recorder (not an operator) by its process CPU time.

The numbers are measured on this machine with whatever else runs on it; the load average
is printed and stored beside them.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


class ClockWatch:
    """First and last graph-clock sample heard: (wall s, sim ns)."""

    def __init__(self) -> None:
        self.first: tuple[float, int] | None = None
        self.last: tuple[float, int] | None = None
        self._lock = threading.Lock()

    def on_clock(self, msg, _sample) -> None:
        now = time.monotonic()
        with self._lock:
            if self.first is None:
                self.first = (now, msg.header.stamp)
            self.last = (now, msg.header.stamp)

    def factor(self) -> tuple[float, float, float]:
        """(sim s / wall s, sim s, wall s) between the first and the last sample."""
        with self._lock:
            if self.first is None or self.last is None or self.last[0] <= self.first[0]:
                return float("nan"), 0.0, 0.0
            wall = self.last[0] - self.first[0]
            sim = (self.last[1] - self.first[1]) / 1e9
            return sim / wall, sim, wall


def _process_cpu(pid: int) -> float | None:
    import psutil

    try:
        t = psutil.Process(pid).cpu_times()
        return t.user + t.system
    except Exception:
        return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--graph", default="graphs/sim_indoor.yaml", help="the mission graph (default: the default mission)")
    ap.add_argument("--set", "-s", action="append", default=[], metavar="NODE.PARAM=VALUE")
    ap.add_argument("--timeout", type=float, default=900.0, help="wall seconds before the mission is stopped")
    ap.add_argument("--run-dir", help="where the run goes (default: a temporary folder)")
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--verbose", action="store_true", help="show the graph's console")
    args = ap.parse_args(argv)

    from atlas_flow.graph import GraphError, endpoints_for
    from atlas_flow.messages import Clock
    from atlas_flow.top import LiveStats, cpu_shares, render
    from atlas_flow.transport import DropCounter, open_session, subscribe_typed, topic_key
    from operators.mission.bench import viewer_nodes
    from operators.mission.graphs import load_mission_graph
    from operators.mission.run import run_mission

    graph = ROOT / args.graph if not os.path.isabs(args.graph) else Path(args.graph)
    if not graph.exists():
        print(f"bench_mission: {graph}: no such graph file", file=sys.stderr)
        return 2
    tmp = None if args.run_dir else tempfile.TemporaryDirectory(prefix="bench-mission-")
    run_dir = Path(args.run_dir or tmp.name)  # type: ignore[union-attr]
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        spec = load_mission_graph(graph, args.set, own_ports=True, write_to=run_dir / "graph.yaml")
    except GraphError as e:
        for p in e.problems:
            print(p, file=sys.stderr)
        return 2
    sim = next((n for n in spec.nodes if n.id == spec.clock_source.partition("/")[0]), None) if spec.clock_source else None
    pace_limit = float((sim.params or {}).get("real_time_factor", float("nan"))) if sim else float("nan")
    load0 = os.getloadavg()
    print(f"bench_mission: {graph.relative_to(ROOT) if graph.is_relative_to(ROOT) else graph}, "
          f"{os.cpu_count()} CPUs, load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}", flush=True)

    session = open_session(endpoints_for(spec, None, role="tool"))
    live = LiveStats(session, spec.name)
    clock = ClockWatch()
    sub = None
    if spec.clock_source:
        node, _, out = spec.clock_source.partition("/")
        sub = subscribe_typed(session, topic_key(spec.name, node, out), Clock, clock.on_clock, DropCounter("clock"))
    recorder_cpu: list[float] = []

    def during(launcher) -> None:  # the recorder's CPU time, sampled while it runs
        while launcher.exit_code is None:
            for c in list(launcher.children):
                if c.node.id == "_recorder" and c.proc is not None:
                    v = _process_cpu(c.proc.pid)
                    if v is not None:
                        recorder_cpu[:] = [v]
            time.sleep(1.0)

    t0 = time.monotonic()
    res = run_mission(spec, run_dir=str(run_dir), timeout_s=args.timeout, exclude=viewer_nodes(spec),
                      console=sys.stdout if args.verbose else None, during=during)
    wall = time.monotonic() - t0
    load1 = os.getloadavg()
    rtf, sim_s, span_s = clock.factor()
    nodes = live.averages()
    if sub is not None:
        sub.undeclare()
    live.close()
    session.close()

    summary = res.summary or {}
    mission_sim_s = float(summary.get("sim_s", float("nan")))
    shares = cpu_shares(nodes)
    cpu_s = {s.node: s.cpu_percent / 100 * s.period_s for s in nodes}
    if recorder_cpu:
        cpu_s["_recorder"] = recorder_cpu[0]
    total_cpu_s = sum(cpu_s.values())
    print()
    print(render(nodes) if nodes else "(no node stats heard)")
    print("\nCPU time per node (share of the graph's CPU time, recorder included):")
    for n, v in sorted(cpu_s.items(), key=lambda kv: -kv[1]):
        print(f"  {n:<16} {v:8.1f} s   {100 * v / total_cpu_s if total_cpu_s else 0:5.1f} %")
    print(f"  {'total':<16} {total_cpu_s:8.1f} s over {span_s:.1f} s of mission wall time "
          f"= {total_cpu_s / span_s if span_s else float('nan'):.2f} cores busy on average")
    print(f"\nmission: exit {res.code}, success {summary.get('success')}, {mission_sim_s:.1f} s of sim time, "
          f"wall {wall:.1f} s (with start-up and shutdown)")
    print(f"real_time_factor {rtf:.2f} (sim {sim_s:.1f} s over wall {span_s:.1f} s, from the first to the last "
          f"clock sample); the sim's own pace limit (sim.real_time_factor) is {pace_limit:g}")
    print(f"load average at the end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "graph": str(args.graph),
            "sets": args.set,
            "real_time_factor": rtf,
            "real_time_factor_with_startup": mission_sim_s / wall if wall else None,
            "sim_pace_limit": pace_limit,
            "sim_s": sim_s,
            "wall_s_between_clock_samples": span_s,
            "wall_s_total": wall,
            "cpu_share": {n: (v / total_cpu_s if total_cpu_s else 0.0) for n, v in cpu_s.items()},
            "cpu_share_operators": shares,
            "cpu_s": cpu_s,
            "nodes": {s.node: {"cpu_percent": s.cpu_percent, "rss_mb": s.rss_bytes / 2**20,
                               "inputs": {k: {"rate_hz": v.rate_hz, "busy": v.busy, "hook_ms_mean": v.hook_ms_mean,
                                              "hook_ms_max": v.hook_ms_max, "age_ms_p50": v.age_ms_p50,
                                              "age_ms_max": v.age_ms_max, "dropped": v.dropped}
                                          for k, v in s.inputs.items()}} for s in nodes},
            "mission": {k: summary.get(k) for k in ("success", "reason", "sim_s", "sp_pl", "collisions")},
            "exit_code": res.code,
            "cpus": os.cpu_count(),
            "load_average": load0,
            "load_average_end": load1,
        }, indent=2))
    if tmp is not None:
        tmp.cleanup()
    return 0 if res.code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
