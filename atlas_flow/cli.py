"""The ``atlas-flow`` command line.

Runtime commands live here; ATLAS commands (map, query, relevance, collision-radius, task, ...)
are plugins registered through the ``atlas_flow.commands`` entry point group, so this package
never imports ``operators``.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from typing import Any

from .cli_common import connect_tool, load_or_report, tool_args

# The runtime's modules are imported by the commands that need them, not here: ``atlas-flow
# run`` starts the graph's zygote first (see :func:`main`), and every import before that delays it.

__all__ = ["main", "build_parser", "connect_tool"]


# ---------------------------------------------------------------- run / check / schema / graph


def cmd_run(args: argparse.Namespace) -> int:
    from .launcher import LaunchError, run_graph
    from .zygote import prestart_zygote

    prestart_zygote(args.graph, args.machine)  # (main started it already, unless called another way)
    overrides = list(args.set or [])
    # one machine's launcher imports only the operators it runs (a restarted robot launcher
    # must not spend seconds importing torch for the offboard mapper)
    spec = load_or_report(args.graph, overrides, machine=args.machine)
    if spec is None:
        return 2
    if args.machine and args.machine not in spec.file.machines:
        print(
            f"{args.graph}: machine {args.machine!r} is not declared (declared: "
            f"{', '.join(spec.file.machines) or 'none'})",
            file=sys.stderr,
        )
        return 2
    exclude = set(filter(None, (args.exclude or "").split(",")))
    if getattr(args, "record_profile", None):  # read by the launcher (graph.RecordFile.profile_topics)
        import os

        os.environ["ATLAS_FLOW_RECORD_PROFILE"] = args.record_profile
    env = {}
    if getattr(args, "task", None):
        env["ATLAS_FLOW_TASK"] = args.task
    try:
        return run_graph(
            spec,
            machine=args.machine,
            exclude=exclude,
            extra_env=env,
            run_dir=args.run_dir,
            record=not args.no_record,
            run=args.run,
        )
    except (LaunchError, ValueError) as e:
        print(e, file=sys.stderr)
        return 2


def cmd_check(args: argparse.Namespace) -> int:
    spec = load_or_report(args.graph, args.set)
    if spec is None:
        return 1
    n_in = sum(len(n.inputs) for n in spec.nodes)
    machines = f", machines {', '.join(spec.machines)}" if spec.machines else ""

    def n(k: int, what: str) -> str:
        return f"{k} {what}{'' if k == 1 else 's'}"

    print(
        f"{args.graph}: ok — graph {spec.name!r}: {n(len(spec.nodes), 'node')}, {n(n_in, 'input')}, "
        f"clock {spec.clock_mode}{machines}"
    )
    return 0


def cmd_schema(args: argparse.Namespace) -> int:
    from .graph import graph_schema

    print(json.dumps(graph_schema(), indent=2))
    return 0


def mermaid(spec) -> str:
    lines = ["flowchart LR"]
    for n in spec.nodes:
        label = n.operator or " ".join(n.command or [])
        where = f" @{n.machine}" if n.machine else ""
        lines.append(f'  {n.id.replace("-", "_")}["{n.id}{where}<br/><small>{label}</small>"]')
    timers = set()
    for n in spec.nodes:
        for name, i in n.inputs.items():
            dst = n.id.replace("-", "_")
            if i.source.startswith("timer/"):
                t = "t_" + i.source.replace("/", "_").replace(".", "_")
                if t not in timers:
                    timers.add(t)
                    lines.append(f'  {t}(("{i.source}"))')
                lines.append(f"  {t} --> {dst}")
                continue
            src, out = i.node_output
            arrow = "-.->" if (i.latched or i.feedback) else "-->"
            lines.append(f"  {src.replace('-', '_')} {arrow}|{out} → {name}| {dst}")
    return "\n".join(lines)


def cmd_graph(args: argparse.Namespace) -> int:
    spec = load_or_report(args.graph)
    if spec is None:
        return 1
    print(mermaid(spec))
    return 0


# ---------------------------------------------------------------- tools on a running graph


def _topic_key(graph: str, topic: str) -> str:
    return topic if topic.startswith("atlas/") else f"atlas/{graph}/{topic}"


def _decode_sample(sample) -> tuple[str, Any]:
    import msgspec

    from .messages import WireError, decode, parse_attachment, resolve_type
    from .transport import sample_document

    data, att = sample_document(sample)  # one msgpack document, whichever wire version
    name, _h = parse_attachment(att)
    try:
        return name, decode(resolve_type(name), data)
    except (LookupError, msgspec.DecodeError, msgspec.ValidationError, WireError):
        return name or "?", msgspec.msgpack.decode(data)


def _readable(obj: Any, max_items: int = 8) -> Any:
    import msgspec

    from .messages import NDArray

    if isinstance(obj, NDArray):
        a = obj.array()
        out: dict[str, Any] = {"ndarray": obj.dtype, "shape": list(obj.shape)}
        if a.size:
            out.update(min=float(a.min()), max=float(a.max()))
        return out
    if isinstance(obj, msgspec.Struct):
        return {f: _readable(getattr(obj, f), max_items) for f in obj.__struct_fields__}
    if isinstance(obj, (list, tuple)):
        items = [_readable(x, max_items) for x in obj[:max_items]]
        return items + ([f"... {len(obj) - max_items} more"] if len(obj) > max_items else [])
    if isinstance(obj, dict):
        return {str(k): _readable(v, max_items) for k, v in obj.items()}
    if isinstance(obj, (bytes, memoryview)):
        return f"<{len(obj)} bytes>"
    return obj


def cmd_echo(args: argparse.Namespace) -> int:
    session, graph = connect_tool(args)
    done = threading.Event()
    count = [0]

    def cb(sample) -> None:
        if done.is_set():
            return
        name, msg = _decode_sample(sample)
        print(f"--- {sample.key_expr} [{name}]")
        print(json.dumps(_readable(msg), indent=1, default=str))
        sys.stdout.flush()
        count[0] += 1
        if args.once or (args.count and count[0] >= args.count):
            done.set()

    import zenoh.ext as zext

    sub = zext.declare_advanced_subscriber(
        session,
        _topic_key(graph, args.topic),
        cb,
        history=zext.HistoryConfig(detect_late_publishers=True, max_samples=1),
    )
    try:
        done.wait(args.timeout if args.timeout else None)
    except KeyboardInterrupt:
        pass
    sub.undeclare()
    session.close()
    return 0 if count[0] else 1


class _RateMeter:
    def __init__(self) -> None:
        self.stamps: list[float] = []
        self.types: dict[str, str] = {}
        self.lock = threading.Lock()


def cmd_hz(args: argparse.Namespace) -> int:
    session, graph = connect_tool(args)
    stamps: list[float] = []
    lock = threading.Lock()

    def arrived(_sample) -> None:
        with lock:
            stamps.append(time.monotonic())

    sub = session.declare_subscriber(_topic_key(graph, args.topic), arrived)
    end = time.monotonic() + (args.duration or 1e9)
    try:
        while time.monotonic() < end:
            time.sleep(args.every)
            with lock:
                recent = [t for t in stamps if t > time.monotonic() - args.window]
            if len(recent) >= 2:
                span = recent[-1] - recent[0]
                print(f"{args.topic}: {(len(recent) - 1) / span:.2f} Hz over {len(recent)} msgs")
            else:
                print(f"{args.topic}: no messages yet")
            sys.stdout.flush()
    except KeyboardInterrupt:
        pass
    sub.undeclare()
    session.close()
    return 0 if stamps else 1


def cmd_topics(args: argparse.Namespace) -> int:
    from .messages import parse_attachment

    session, graph = connect_tool(args)
    seen: dict[str, list] = {}
    lock = threading.Lock()

    def cb(sample) -> None:
        key = str(sample.key_expr)
        name, _ = parse_attachment(sample.attachment.to_bytes() if sample.attachment else None)
        with lock:
            e = seen.setdefault(key, [name, 0, 0])
            e[1] += 1
            e[2] += len(sample.payload.to_bytes())

    sub = session.declare_subscriber(f"atlas/{graph}/**", cb)
    time.sleep(args.duration)
    sub.undeclare()
    session.close()
    if not seen:
        print("no topics seen (is the graph running, and are --graph/--connect right?)", file=sys.stderr)
        return 1
    width = max(len(k) for k in seen)
    for key in sorted(seen):
        name, n, nbytes = seen[key]
        if key.rsplit("/", 1)[-1].startswith("_") and not args.all:
            continue
        print(f"{key:<{width}}  {name:<40} {n / args.duration:8.2f} Hz  {nbytes / max(n, 1) / 1024:9.1f} KiB/msg")
    return 0


def cmd_pub(args: argparse.Namespace) -> int:
    import msgspec

    from .messages import resolve_type
    from .transport import TypedPublisher

    try:
        typ = resolve_type(args.type)
        msg = msgspec.json.decode(args.json.encode(), type=typ)
    except (LookupError, msgspec.DecodeError, msgspec.ValidationError) as e:
        print(f"pub: {e}", file=sys.stderr)
        return 2
    session, graph = connect_tool(args)
    pub = TypedPublisher(session, _topic_key(graph, args.topic), typ, latched=args.latched)
    time.sleep(args.wait)  # let subscribers match before the first put
    for _ in range(args.repeat):
        msg.header.stamp = time.time_ns()
        pub.put(msg)
        time.sleep(1.0 / args.rate if args.rate else 0)
    if args.latched:
        time.sleep(args.linger)
    pub.undeclare()
    session.close()
    return 0


# ---------------------------------------------------------------- parser


def build_parser(plugins: bool = True) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="atlas-flow", description="Dataflow runtime over zenoh, and the ATLAS navigator.")
    ap.add_argument("--log", default="WARNING", help="log level of the CLI itself")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser("run", help="launch a graph (this machine's nodes)")
    p.add_argument("graph")
    p.add_argument("--machine", "-m")
    p.add_argument("--set", "-s", action="append", metavar="NODE.PARAM=VALUE")
    p.add_argument("--exclude", help="comma-separated node ids not to launch")
    p.add_argument("--task", help="initial task prompt (sets ATLAS_FLOW_TASK for the operators)")
    p.add_argument("--run-dir", help="where logs go (default runs/<run-id>)")
    p.add_argument(
        "--run",
        help="name of the run (its own key space; tools join it with --run): default a new run id, "
        "or the graph's network.run, or for one machine of a split graph the graph's name",
    )
    p.add_argument("--no-record", action="store_true", help="ignore the graph's record section")
    p.add_argument(
        "--record-profile",
        choices=["full", "light"],
        help="record.profile of the graph: full (what replay needs) or light (decisions; long runs)",
    )
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("check", help="validate a graph file")
    p.add_argument("graph")
    p.add_argument("--set", "-s", action="append", metavar="NODE.PARAM=VALUE")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("schema", help="print the JSON Schema of graph files")
    p.set_defaults(func=cmd_schema)

    p = sub.add_parser("graph", help="print a graph as Mermaid text")
    p.add_argument("graph")
    p.set_defaults(func=cmd_graph)

    p = sub.add_parser("topics", help="list live topics with type and rate")
    tool_args(p)
    p.add_argument("--duration", type=float, default=2.0)
    p.add_argument("--all", action="store_true", help="include _diag/_ack topics")
    p.set_defaults(func=cmd_topics)

    p = sub.add_parser("echo", help="print messages of a topic, decoded")
    p.add_argument("topic", help="node/output, or a full zenoh key")
    tool_args(p)
    p.add_argument("--once", action="store_true")
    p.add_argument("--count", type=int)
    p.add_argument("--timeout", type=float)
    p.set_defaults(func=cmd_echo)

    p = sub.add_parser("hz", help="measure the rate of a topic")
    p.add_argument("topic")
    tool_args(p)
    p.add_argument("--window", type=float, default=5.0)
    p.add_argument("--every", type=float, default=1.0)
    p.add_argument("--duration", type=float)
    p.set_defaults(func=cmd_hz)

    p = sub.add_parser("pub", help="publish a message given as JSON")
    p.add_argument("topic")
    p.add_argument("type", help="message type, module:Class (e.g. operators.msgs:Twist)")
    p.add_argument("json", help="message fields as JSON")
    tool_args(p)
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--rate", type=float, default=10.0)
    p.add_argument("--latched", action="store_true")
    p.add_argument("--wait", type=float, default=0.5)
    p.add_argument("--linger", type=float, default=1.0)
    p.set_defaults(func=cmd_pub)

    from .cli_record import register as register_record

    register_record(sub)
    from .top import register as register_top

    register_top(sub)

    eps = []
    if plugins:  # imported only here: importlib.metadata is slow to import, and `run` needs no plugin
        from importlib.metadata import entry_points

        eps = sorted(entry_points(group="atlas_flow.commands"), key=lambda e: e.name)
    for ep in eps:
        try:
            ep.load()(sub)
        except Exception as e:  # a broken plugin must not break the runtime's own commands
            logging.getLogger("atlas.cli").warning("command plugin %s failed to load: %s", ep.name, e)
    return ap


def _command_of(argv: list[str]) -> str | None:
    it = iter(argv)
    for a in it:
        if a == "--log":
            next(it, None)
        elif not a.startswith("-"):
            return a
    return None


def _graph_argument(argv: list[str]) -> tuple[str | None, str | None]:
    """The graph file and ``--machine`` of ``run GRAPH ...`` before argparse sees them (the first
    word after ``run`` that is neither an option nor an option's value; a wrong guess only starts
    a zygote that nobody takes over)."""
    if argv[:1] != ["run"]:
        return None, None
    graph = machine = None
    words = iter(argv[1:])
    for a in words:
        if a in ("--machine", "-m"):
            machine = next(words, None)
        elif a.startswith("--machine="):
            machine = a.partition("=")[2]
        elif a in ("--set", "-s", "--exclude", "--task", "--run-dir", "--record-profile", "--run"):
            next(words, None)
        elif not a.startswith("-") and graph is None:
            graph = a
    return graph, machine


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    graph, machine = _graph_argument(argv)
    if graph is not None:  # first of all: its imports overlap ours, the parse and the checks
        from .zygote import prestart_zygote

        prestart_zygote(graph, machine)
    # the runtime's own commands do not load the ATLAS plugins (their imports, scipy among them,
    # would be most of `atlas-flow run`'s start-up)
    ap = build_parser(plugins=False)
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    if _command_of(argv) not in sub.choices:
        ap = build_parser()
    args = ap.parse_args(argv)
    logging.basicConfig(level=args.log.upper(), format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
