"""``atlas-flow mission GRAPH`` (run a mission graph, print and save its summary) and
``atlas-flow task PROMPT`` (set or change the task of a running graph)."""
from __future__ import annotations

import argparse
import sys
import threading
import time


def cmd_mission(args: argparse.Namespace) -> int:
    from atlas_flow.cli_common import load_or_report

    from .run import run_mission
    from .summary import Summary, format_table

    from .graphs import preset_overrides

    try:
        sets = preset_overrides(getattr(args, "preset", None)) + list(args.set or [])
    except ValueError as e:
        print(f"[atlas-flow] --preset: {e}", file=sys.stderr)
        return 2
    spec = load_or_report(args.graph, sets)
    if spec is None:
        return 2

    status_stop = threading.Event()
    status: list[threading.Thread] = []

    def announce(launcher) -> None:
        print(f"[atlas-flow] mission {spec.name}: logs and results in {launcher.run_dir}", flush=True)
        if not getattr(args, "no_status", False) and not args.verbose:
            from .live import watch
            t = threading.Thread(target=watch, args=(spec, status_stop), kwargs={"machine": args.machine,
                                 "out": sys.stdout}, daemon=True, name="status")
            t.start()
            status.append(t)

    exclude = {n for n in (getattr(args, "exclude", None) or "").split(",") if n}
    unknown = exclude - {n.id for n in spec.nodes}
    if unknown:
        print(f"[atlas-flow] --exclude: no node {', '.join(sorted(unknown))} in {args.graph}", file=sys.stderr)
        return 2
    res = run_mission(spec, task=args.task, machine=args.machine, run_dir=args.run_dir, timeout_s=args.timeout,
                      console=sys.stdout if args.verbose else None, handle_signals=True, during=announce,
                      exclude=exclude, record=not getattr(args, "no_record", False))
    status_stop.set()
    for t in status:
        t.join(timeout=5.0)
    if res.timed_out:
        print(f"[atlas-flow] mission did not finish within {args.timeout:.0f} s wall time: stopped", flush=True)
    data = res.summary
    if data is None:
        print(f"[atlas-flow] no mission summary was written (exit {res.code}); see {res.run_dir}/logs", flush=True)
        return res.code or 1
    s = Summary(**{k: v for k, v in data.items() if k in Summary.__dataclass_fields__})
    files = [(k, data[k]) for k in ("recording", "rerun") if k in data] + [("summary JSON", data["summary_json"])]
    print("\nATLAS mission summary\n" + format_table(s, files), flush=True)
    return 3 if getattr(args, "require_success", False) and not s.success else 0


def cmd_task(args: argparse.Namespace) -> int:
    from atlas_flow.cli_common import connect_tool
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
    p.add_argument("--preset", help="sensing preset: oracle (ground-truth poses, clean depth, sim labels) "
                                    "or honest (the graph as it is)")
    p.add_argument("--machine", "-m")
    p.add_argument("--timeout", type=float, default=900.0, help="wall-clock limit in seconds")
    p.add_argument("--run-dir", help="logs, recording and summary.json go here (default runs/<run-id>)")
    p.add_argument("--exclude", help="comma-separated node ids not to launch (e.g. viewer: headless)")
    p.add_argument("--no-record", action="store_true", help="ignore the graph's record section")
    p.add_argument("--verbose", "-v", action="store_true", help="show the operators' logs")
    p.add_argument("--no-status", action="store_true", help="no live status line while the mission runs")
    p.add_argument("--require-success", action="store_true",
                   help="exit 3 when the task was not achieved (default: 0 once the mission ran and wrote its summary)")
    p.set_defaults(func=cmd_mission)

    p = sub.add_parser("task", help="set or change the task of a running graph")
    p.add_argument("prompt")
    p.add_argument("--graph", "-g", help="graph file (for its name and network settings)")
    p.add_argument("--connect", "-c", action="append")
    p.add_argument("--name", help="graph name (with --connect)")
    p.add_argument("--machine")
    p.add_argument("--run", help="the run to re-task (default: the graph's one live run)")
    p.add_argument("--run-wait", type=float, default=5.0, help="seconds to wait for a live run to appear")
    p.add_argument("--wait", type=float, default=0.5)
    p.add_argument("--linger", type=float, default=2.0)
    p.set_defaults(func=cmd_task)
