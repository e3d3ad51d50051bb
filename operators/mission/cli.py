"""``atlas-flow mission GRAPH`` (run a mission graph, print and save its summary) and
``atlas-flow task PROMPT`` (set or change the task of a running graph)."""
from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time


def _watch_memory(launcher, peak: list[float], stop: threading.Event) -> None:
    """Peak of the summed resident memory of all the graph's processes."""
    import psutil

    while not stop.wait(0.5):
        total = 0
        for c in launcher.children:
            if c.proc is None or c.proc.poll() is not None:
                continue
            try:
                total += psutil.Process(c.proc.pid).memory_info().rss
            except psutil.Error:
                pass
        peak[0] = max(peak[0], total / 2**20)


def cmd_mission(args: argparse.Namespace) -> int:
    import signal

    from atlas_flow.cli import _load_or_report
    from atlas_flow.launcher import Launcher

    from .summary import Summary, format_table

    spec = _load_or_report(args.graph, args.set)
    if spec is None:
        return 2
    env = {"ATLAS_FLOW_TASK": args.task} if args.task else {}
    launcher = Launcher(spec, machine=args.machine, extra_env=env, run_dir=args.run_dir,
                        console=sys.stdout if args.verbose else open(os.devnull, "w"))
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: launcher.stop())
    peak = [0.0]
    stop = threading.Event()
    print(f"[atlas-flow] mission {spec.name}: logs and results in {launcher.run_dir}", flush=True)
    launcher.start()
    threading.Thread(target=_watch_memory, args=(launcher, peak, stop), daemon=True).start()
    code = launcher.wait(args.timeout)
    if code is None:
        print(f"[atlas-flow] mission did not finish within {args.timeout:.0f} s wall time: stopping", flush=True)
        launcher.stop()
        code = launcher.wait()
        code = 1
    stop.set()
    path = os.path.join(launcher.run_dir, "summary.json")
    if not os.path.exists(path):
        print(f"[atlas-flow] no mission summary was written (exit {code}); see {launcher.run_dir}/logs", flush=True)
        return code or 1
    with open(path) as f:
        data = json.load(f)
    data["peak_rss_mb"] = round(peak[0], 1)
    rec = getattr(launcher, "recording_path", None)
    if rec:
        data["recording"] = rec
    rrd = [os.path.join(launcher.run_dir, n) for n in os.listdir(launcher.run_dir) if n.endswith(".rrd")]
    if rrd:
        data["rerun"] = rrd[0]
    with open(path, "w") as f:
        json.dump(data, f, indent=2)
    s = Summary(**{k: v for k, v in data.items() if k in Summary.__dataclass_fields__})
    print("\nATLAS mission summary\n" + format_table(s))
    for k in ("recording", "rerun"):
        if k in data:
            print(f"  {k:<27}  {data[k]}")
    print(f"  {'summary JSON':<27}  {path}", flush=True)
    return 0 if s.success else 3


def cmd_task(args: argparse.Namespace) -> int:
    from atlas_flow.cli import connect_tool
    from atlas_flow.transport import TypedPublisher

    from operators.msgs import TaskPrompt

    session, graph = connect_tool(args)
    pub = TypedPublisher(session, f"atlas/{graph}/external/task", TaskPrompt, latched=True)
    time.sleep(args.wait)
    msg = TaskPrompt(text=args.prompt)
    msg.header.stamp = time.time_ns()
    pub.put(msg)
    time.sleep(args.linger)  # the cache answers late subscribers while we are alive
    pub.undeclare()
    session.close()
    print(f"task set: {args.prompt!r}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("mission", help="run a mission graph and print its summary")
    p.add_argument("graph")
    p.add_argument("--task", help="task prompt (replaces the graph's task list)")
    p.add_argument("--set", "-s", action="append", metavar="NODE.PARAM=VALUE")
    p.add_argument("--machine", "-m")
    p.add_argument("--timeout", type=float, default=900.0, help="wall-clock limit in seconds")
    p.add_argument("--run-dir")
    p.add_argument("--verbose", "-v", action="store_true", help="show the operators' logs")
    p.set_defaults(func=cmd_mission)

    p = sub.add_parser("task", help="set or change the task of a running graph")
    p.add_argument("prompt")
    p.add_argument("--graph", "-g", help="graph file (for its name and network settings)")
    p.add_argument("--connect", "-c", action="append")
    p.add_argument("--name", help="graph name (with --connect)")
    p.add_argument("--machine")
    p.add_argument("--wait", type=float, default=0.5)
    p.add_argument("--linger", type=float, default=2.0)
    p.set_defaults(func=cmd_task)
