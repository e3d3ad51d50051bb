"""``atlas-flow record | info | replay | diff``: argparse wiring for the recorder and player.

``register(sub)`` adds the subcommands to an ``argparse`` subparsers action; each sets
``func(args) -> exit code``. Run standalone as ``python -m atlas_flow.cli_record ...``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
import time
from typing import Any

log = logging.getLogger("atlas.record")

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"  # where `atlas-flow run` listens unless the graph says otherwise


# ---------------------------------------------------------------- shared helpers


def _load_graph(path: str, overrides: list[str] | None = None, import_operators: bool = True):
    """The graph spec; exit 2 after printing its problems (as ``atlas-flow check`` does)."""
    from .cli_common import load_or_report

    spec = load_or_report(path, overrides, import_operators)
    if spec is None:
        raise SystemExit(2)
    return spec


def _session_and_prefix(args: argparse.Namespace, stop: threading.Event | None = None) -> tuple[Any, str, Any]:
    """(zenoh session, key prefix ``atlas/<graph>``, graph spec or None). The session is in the
    key space of ``--run``; with ``--graph`` and no ``--run``, of the graph's one live run,
    waited for until it appears (or ``stop``); else the bare ``atlas/...`` keys."""
    from .graph import endpoints_for
    from .transport import Endpoints, open_session, run_namespace

    spec = None
    run = getattr(args, "run", None)
    if args.graph:
        # the recorder (started first by the launcher, which waits for it) needs the topics, not
        # the operators: importing them all took 20-30 s on a loaded 2-core machine
        spec = _load_graph(args.graph, import_operators=False)
        ep = endpoints_for(spec, args.machine, role="tool", connect=args.connect or None)
        prefix = f"atlas/{spec.name}"
    else:  # like the other tools: a graph on this machine's default endpoint
        ep = Endpoints(mode="peer", connect=list(args.connect or [DEFAULT_CONNECT]))
        prefix = args.prefix or (f"atlas/{args.name}" if args.name else "atlas/*")
    if getattr(args, "prefix", None):
        prefix = args.prefix.rstrip("/")
    if not prefix.startswith("atlas/"):
        raise SystemExit(f"--prefix must look like atlas/<graph>, got {prefix!r}")
    from .record import eager

    try:
        if run == "-" or (run is None and spec is None):
            ep.namespace = None
        elif run is not None:
            ep.namespace = run_namespace(run)
        else:
            ep.namespace = run_namespace(_wait_for_run(ep, spec.name, args, stop))
    except ValueError as e:
        raise SystemExit(f"record: {e}") from None
    return open_session(eager(ep)), prefix, spec


def _wait_for_run(ep: Any, graph: str, args: argparse.Namespace, stop: threading.Event | None) -> str:
    """The run of ``graph`` to record, once one is live (a recorder may start before its graph)."""
    import dataclasses

    from .transport import live_runs, open_session

    if not args.quiet:
        print(f"recording atlas/{graph} once a run of it appears (or give --run NAME)", flush=True)
    session = open_session(dataclasses.replace(ep, namespace=None))
    end = time.monotonic() + args.duration if args.duration else None
    try:
        while True:
            runs = live_runs(session, graph, timeout_s=0.3)
            if len(runs) == 1:
                run = next(iter(runs))
                print(f"record: recording run {run} of graph {graph}", file=sys.stderr, flush=True)
                return run
            if len(runs) > 1:
                raise SystemExit(
                    f"record: {len(runs)} live runs of graph {graph}: {', '.join(sorted(runs))}; pick one with --run NAME"
                )
            if (stop is not None and stop.is_set()) or (end is not None and time.monotonic() >= end):
                raise SystemExit(f"record: no run of graph {graph} appeared; nothing recorded")
            time.sleep(0.05)
    finally:
        session.close()


def _fmt_ns(ns: int) -> str:
    if ns > 10**17:  # looks like a wall-clock time
        return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(ns / 1e9)) + f".{(ns // 1_000_000) % 1000:03d}"
    return f"{ns / 1e9:.3f} s"


def _fmt_bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} GB"


def _install_stop(stop: threading.Event) -> None:
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: stop.set())


# ---------------------------------------------------------------- record


def _unfinished_mcap(path: str) -> bool:
    """A non-empty file without MCAP's closing magic: a recorder was killed while writing it."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() == 0:
                return False
            f.seek(max(0, f.tell() - 8))
            return f.read() != b"\x89MCAP0\r\n"
    except OSError:
        return False


def continuation_path(path: str) -> str:
    """The next free name of a recording series: run.mcap -> run.1.mcap, run.2.mcap, ..."""
    stem, ext = os.path.splitext(path)
    n = 1
    while os.path.exists(f"{stem}.{n}{ext}"):
        n += 1
    return f"{stem}.{n}{ext}"


def cmd_record(args: argparse.Namespace) -> int:
    from .record import Recorder, run_metadata

    stop = threading.Event()
    _install_stop(stop)
    session, prefix, spec = _session_and_prefix(args, stop)
    try:
        patterns = args.topics or (
            spec.file.record.profile_topics(args.profile) if spec is not None and spec.file.record else ["*"]
        )
    except ValueError as e:
        print(f"record: {e}", file=sys.stderr)
        return 2
    compression = args.compression or (
        spec.file.record.compression if spec is not None and spec.file.record else "zstd"
    )
    out = args.output
    if not out:
        template = spec.file.record.path if spec is not None and spec.file.record else "runs/{name}-{stamp}.mcap"
        out = template.format(
            name=spec.name if spec else prefix.split("/")[1].replace("*", "all"),
            stamp=time.strftime("%Y%m%d-%H%M%S"),
            run="",
            machine=args.machine or "all",
        )
    if _unfinished_mcap(out):
        # a recorder restarted after a crash (the launcher's restart policy): keep what the killed
        # one wrote, readable to its last chunk, and go on in the next file of the series
        nxt = continuation_path(out)
        print(f"record: {out} was left unfinished by an earlier recorder; continuing in {nxt}", file=sys.stderr)
        out = nxt
    meta = run_metadata(
        graph_name=spec.name if spec else (prefix.split("/")[1] if "*" not in prefix else ""),
        graph_path=os.path.abspath(spec.path) if spec else "",
        graph_text=spec.source_text if spec else "",
        prefix=prefix,
        patterns=patterns,
        compression=compression,
    )
    rec = Recorder(
        session,
        out,
        prefix=prefix,
        patterns=patterns,
        private=args.private,
        compression=compression,
        chunk_size=int(args.chunk_mb * (1 << 20)),
        flush_every_s=args.flush_s,
        max_queue_bytes=int(args.queue_mb * (1 << 20)),
        metadata=meta,
    )
    rec.start()
    if not args.quiet:
        print(f"recording {prefix}/{{{','.join(patterns)}}} -> {out} ({compression}); Ctrl-C to stop", flush=True)
    stop.wait(args.duration if args.duration else None)
    summary = rec.stop()
    try:
        session.close()
    except Exception:
        pass
    print(summary.line(), flush=True)
    if rec.error is not None:
        print(f"record: writing failed: {rec.error!r}", file=sys.stderr)
        return 1
    return 0


# ---------------------------------------------------------------- info


def format_info(info: Any) -> str:
    lines = []
    state = "complete" if info.complete else f"NO SUMMARY ({info.stop_reason}); scanned the readable part"
    lines.append(f"file:      {info.path} ({_fmt_bytes(info.file_size)}, {state})")
    run = info.run or {}
    if run:
        g = run.get("graph_name") or "?"
        where = f" ({run['graph_path']})" if run.get("graph_path") else ""
        lines.append(
            f"graph:     {g}{where}; recorded by atlas-flow {run.get('version', '?')}"
            f"{', started ' + run['start_time'] if run.get('start_time') else ''}"
        )
    if info.messages:
        lines.append(f"start:     {_fmt_ns(info.start_ns)}")
        lines.append(f"end:       {_fmt_ns(info.end_ns)}")
        lines.append(f"duration:  {info.duration_s:.3f} s")
        if abs(info.first_publish_ns - info.start_ns) > 500_000_000:
            lines.append(
                f"clock:     {_fmt_ns(info.first_publish_ns)} .. {_fmt_ns(info.last_publish_ns)} (header stamps)"
            )
    lines.append(f"messages:  {info.messages} in {info.chunks} chunks")
    if info.stats:
        lost = info.stats.get("lost_total", "0")
        detail = ""
        if lost not in ("0", ""):
            detail = (
                f" (queue full: {info.stats.get('lost_queue_full')}; vs publishers: {info.stats.get('lost_upstream')})"
            )
        lines.append(f"lost:      {lost}{detail}")
    else:
        lines.append("lost:      unknown (the recorder did not close the file)")
    if info.topics:
        w = max(len(t) for t in info.topics)
        tw = max(len(s.type_name) for s in info.topics.values())
        lines.append(f"{'topic':<{w}}  {'type':<{tw}}  {'count':>7}  {'rate':>9}  {'bytes':>9}")
        for t in sorted(info.topics):
            s = info.topics[t]
            lines.append(f"{t:<{w}}  {s.type_name:<{tw}}  {s.count:>7}  {s.rate_hz:>6.1f} Hz  {_fmt_bytes(s.bytes):>9}")
    return "\n".join(lines)


def cmd_info(args: argparse.Namespace) -> int:
    from .mcapio import McapFormatError, read_info

    try:
        info = read_info(args.file)
    except (OSError, McapFormatError) as e:
        print(f"info: {e}", file=sys.stderr)
        return 2
    cands = _candidates(info, args.graph)
    if args.json:
        d = info.to_dict()
        if cands is not None:
            d["replace_candidates"] = {c.node: {"ok": c.ok, "missing": c.missing} for c in cands}
        print(json.dumps(d, indent=1))
    else:
        print(format_info(info))
        if not info.complete:
            print(
                f"warning:   the recorder did not close this file ({info.stop_reason}): replay reads it up to "
                "its last complete chunk"
            )
        if cands is not None:
            ok = [c.node for c in cands if c.ok]
            print(f"--replace: {', '.join(ok) if ok else 'none'} (nodes whose every consumed output is recorded)")
            for c in cands:
                if not c.ok:
                    print(f"  not {c.node}: lacks {', '.join(c.missing)}")
        if args.graph_text and info.run and info.run.get("graph_text"):
            print("--- graph file")
            print(info.run["graph_text"])
    return 0


def _candidates(info: Any, graph_path: str | None) -> Any:
    """Which nodes of the recorded graph (or of ``graph_path``) the recording can stand in for."""
    from .replay_check import GraphShape, recorded_patterns, replace_candidates

    if graph_path:
        shape = GraphShape.of_spec(_load_graph(graph_path))
    elif info.run and info.run.get("graph_text"):
        shape = GraphShape.of_text(info.run["graph_text"])
    else:
        return None
    return None if shape is None else replace_candidates(shape, info.topics, recorded_patterns(info.run))


# ---------------------------------------------------------------- replay


def cmd_replay(args: argparse.Namespace) -> int:
    """``atlas-flow replay``. Ends the process itself (``os._exit``) once the result is printed:
    a finished replay once aborted in the interpreter's shutdown (zenoh's native threads,
    "FATAL: exception not rethrown", exit 134), which would turn a good replay into a failure."""
    code = _replay(args)
    sys.stdout.flush()
    sys.stderr.flush()
    logging.shutdown()
    os._exit(code)


def _replay(args: argparse.Namespace) -> int:
    from .mcapio import McapFormatError, McapReader
    from .replay import (
        CLOCK_TYPE,
        REPLAY_CLOCK,
        Player,
        ReplayError,
        ReplayOptions,
        parse_remaps,
        plan_graph_replay,
        recorded_graph_name,
        replay_into_graph,
    )
    from .launcher import LaunchError
    from .record import TopicFilter

    if not os.path.exists(args.file):
        print(f"replay: no such file {args.file}", file=sys.stderr)
        return 2
    rate = args.rate if args.rate is not None else (0.0 if args.deterministic else 1.0)
    opts = ReplayOptions(
        rate=rate,
        loop=args.loop,
        start_s=args.start,
        duration_s=args.duration,
        progress=args.progress if args.progress is not None else sys.stderr.isatty(),
    )
    replace = [r for item in (args.replace or []) for r in item.split(",") if r]
    topics = [t for item in (args.topics or []) for t in item.split(",") if t] or None
    if args.deterministic and args.loop:
        print("replay: --deterministic and --loop do not go together", file=sys.stderr)
        return 2
    try:
        if args.graph:
            spec = _load_graph(args.graph, args.set)
            if args.run and args.run != "-":
                from .transport import check_run_name

                spec.run = check_run_name(args.run)  # the launcher and the replay's session join it
            plan = plan_graph_replay(
                args.file,
                spec,
                replace,
                topics=topics,
                remap=args.remap or [],
                clock=not args.no_clock,
                deterministic=args.deterministic,
                recorded_params=args.recorded_params,
            )
            for w in plan.warnings:
                print(f"replay: warning: {w}", file=sys.stderr)
            stats, rec = replay_into_graph(
                args.file,
                spec,
                opts,
                plan,
                deterministic=args.deterministic,
                record_path=args.record,
                step_timeout_s=args.step_timeout,
                linger_s=args.linger,
                run_dir=args.run_dir,
                ready_timeout_s=args.ready_timeout,
            )
            _warn_truncated(args.file, stats)
            print(
                stats.line()
                + (
                    f"; {plan.schedule.steps} traced inputs handled in recorded order"
                    if plan.schedule is not None
                    else ""
                ),
                flush=True,
            )
            if rec is not None:
                print(rec.line(), flush=True)
            return 0
        if replace or args.deterministic:
            print("replay: --replace and --deterministic need --graph G.yaml", file=sys.stderr)
            return 2
        from .transport import Endpoints, open_session, run_namespace

        reader = McapReader(args.file)
        channels = reader.channels()
        graph = recorded_graph_name(reader, [c.topic for c in channels]) or "replay"
        opts.topics = topics
        opts.remap = parse_remaps(args.remap or [], graph)
        flt = TopicFilter("atlas/*", topics or ["*"])
        has_clock = any(c.type_name == CLOCK_TYPE and flt(c.topic) for c in channels)
        if not args.no_clock and not has_clock:
            opts.clock_key = f"atlas/{graph}/{REPLAY_CLOCK}"
        from .record import eager

        connect = list(args.connect or ([] if args.listen else [DEFAULT_CONNECT]))
        ns = run_namespace(args.run) if args.run and args.run != "-" else None
        session = open_session(
            eager(Endpoints(mode="peer", connect=connect, listen=list(args.listen or []), namespace=ns))
        )
        player = Player(session, args.file, opts)
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, lambda *_: player.stop())
        if args.wait:
            time.sleep(args.wait)  # let subscribers find us
        stats = player.run()
        player.close()
        session.close()
        _warn_truncated(args.file, stats)
        print(stats.line(), flush=True)
        return 0
    except ReplayError as e:
        print(f"replay: {e}", file=sys.stderr)
        return 1
    except (McapFormatError, OSError) as e:  # first: McapFormatError is a ValueError
        print(f"replay: {args.file}: {e}", file=sys.stderr)
        return 2
    except (LaunchError, ValueError) as e:
        print(f"replay: {e}", file=sys.stderr)
        return 2


def _warn_truncated(path: str, stats: Any) -> None:
    if getattr(stats, "truncated", ""):
        print(
            f"replay: warning: {path} is cut off ({stats.truncated}): replayed up to its last complete chunk",
            file=sys.stderr,
        )


# ---------------------------------------------------------------- diff


def cmd_diff(args: argparse.Namespace) -> int:
    from .diff import diff_recordings
    from .mcapio import McapFormatError

    topics = [t for item in (args.topics or []) for t in item.split(",") if t] or None
    try:
        res = diff_recordings(args.a, args.b, topics=topics, ignore=args.ignore or [], tolerance=args.tolerance)
    except (OSError, McapFormatError) as e:
        print(f"diff: {e}", file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"diff: {e}", file=sys.stderr)
        return 2
    n = sum(res.compared.values())
    if res.difference is not None:
        print(f"differ: {res.difference.line()} (after {n} equal messages)")
        return 1
    if n == 0:
        print("diff: no messages to compare (check --topics)", file=sys.stderr)
        return 2
    per = ", ".join(f"{t} {c}" for t, c in sorted(res.compared.items()))
    if res.within_tolerance:
        print(
            f"equal within tolerance {args.tolerance:g}: {n} messages on {len(res.compared)} topics "
            f"({res.within_tolerance} differ by at most {res.max_abs:.3g}; {per})"
        )
    else:
        print(f"identical: {n} messages on {len(res.compared)} topics ({per})")
    return 0


# ---------------------------------------------------------------- argparse


def register(sub: Any) -> None:
    p = sub.add_parser("record", help="record topics of a running graph to MCAP")
    p.add_argument(
        "topics",
        nargs="*",
        metavar="TOPIC_PATTERN",
        help="node/output globs (default: the graph's record.topics, else all); _diag/_ack only when named",
    )
    p.add_argument(
        "-o", "--output", help="output .mcap (default: the graph's record.path, else runs/{name}-{stamp}.mcap)"
    )
    p.add_argument("--graph", "-g", help="graph file: its name and network settings")
    p.add_argument("--machine", "-m", help="use this machine's endpoints of the graph")
    p.add_argument(
        "--connect", "-c", action="append", help=f"zenoh endpoint to connect to (repeatable; default {DEFAULT_CONNECT})"
    )
    p.add_argument("--prefix", help="key prefix to record under (default atlas/<graph>)")
    p.add_argument("--name", help="graph name (with --connect; same as --prefix atlas/NAME)")
    p.add_argument("--compression", choices=["zstd", "lz4", "none"], help="chunk compression (default zstd)")
    p.add_argument("--chunk-mb", type=float, default=4.0, help="close a chunk at this size (MB)")
    p.add_argument("--flush-s", type=float, default=1.0, help="close a chunk at least this often (s)")
    p.add_argument("--queue-mb", type=float, default=128.0, help="memory for samples waiting to be written")
    p.add_argument("--private", action="store_true", help="also record _diag/_ack topics")
    p.add_argument(
        "--profile",
        choices=["full", "light"],
        help="with --graph and no topics: the graph's record profile (default its record.profile)",
    )
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--quiet", "-q", action="store_true")
    p.add_argument(
        "--run",
        help="the run to record ('-': the bare atlas/... keys); default with --graph: its one live run, "
        "waited for; without --graph: the bare keys",
    )
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("info", help="summarise an MCAP recording (also a cut-off one)")
    p.add_argument("file")
    p.add_argument("--json", action="store_true")
    p.add_argument("--graph-text", action="store_true", help="print the recorded graph file too")
    p.add_argument("--graph", "-g", help="list --replace candidates of this graph (default: the recorded graph)")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("replay", help="publish a recording (optionally into a graph in place of nodes)")
    p.add_argument("file")
    p.add_argument("--graph", "-g", help="launch this graph (without the --replace nodes) on the recording")
    p.add_argument(
        "--replace", action="append", metavar="NODE[,NODE]", help="nodes whose recorded outputs stand in for them"
    )
    p.add_argument(
        "--set",
        "-s",
        action="append",
        metavar="NODE.PARAM=VALUE",
        help="with --graph: parameter overrides (as the recorded run had them)",
    )
    p.add_argument(
        "--recorded-params",
        action="store_true",
        help="--deterministic: run each node with the parameters recorded in its trace, not the graph's",
    )
    p.add_argument(
        "--rate", type=float, help="speed factor (default 1; 0 = as fast as possible; with --deterministic default 0)"
    )
    p.add_argument("--loop", action="store_true")
    p.add_argument("--start", type=float, default=0.0, metavar="SECONDS", help="skip this much of the recording")
    p.add_argument("--duration", type=float, metavar="SECONDS", help="replay only this much")
    p.add_argument("--topics", nargs="+", metavar="PATTERN", help="node/output globs to replay")
    p.add_argument("--remap", action="append", metavar="FROM:TO", help="publish topic FROM as TO (node/output or node)")
    p.add_argument(
        "--deterministic",
        action="store_true",
        help="lockstep: one sample at a time, each downstream cascade finished before the next",
    )
    p.add_argument("--record", metavar="OUT.mcap", help="with --graph: record the graph's topics while replaying")
    p.add_argument("--no-clock", action="store_true", help="do not publish a clock")
    p.add_argument(
        "--connect",
        "-c",
        action="append",
        help=f"without --graph: zenoh endpoint to connect to (default {DEFAULT_CONNECT} unless --listen)",
    )
    p.add_argument("--listen", "-l", action="append", help="without --graph: zenoh endpoint to listen on")
    p.add_argument("--wait", type=float, default=1.0, help="without --graph: seconds to let subscribers match first")
    p.add_argument(
        "--linger", type=float, default=1.0, help="with --graph: seconds the graph keeps running after the end"
    )
    p.add_argument(
        "--step-timeout",
        type=float,
        default=300.0,
        help="--deterministic: max seconds for one step of a live node (a node that exits fails at once)",
    )
    p.add_argument("--ready-timeout", type=float, default=90.0, help="with --graph: max seconds for the nodes' set-up")
    p.add_argument("--run-dir", help="with --graph: where the graph's logs go (default runs/<run-id>)")
    p.add_argument(
        "--run",
        help="the run to publish into (without --graph; default: the bare atlas/... keys) or to "
        "launch the graph as (with --graph; default: a new run)",
    )
    prog = p.add_mutually_exclusive_group()
    prog.add_argument(
        "--progress", dest="progress", action="store_true", default=None, help="progress bar (default: on a terminal)"
    )
    prog.add_argument("--no-progress", dest="progress", action="store_false")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("diff", help="compare two recordings message by message (exit 1 on a difference)")
    p.add_argument("a")
    p.add_argument("b")
    p.add_argument("--topics", nargs="+", metavar="PATTERN", help="node/output globs to compare (default all)")
    p.add_argument("--ignore", action="append", metavar="FIELD", help="field path glob to ignore (e.g. header.stamp)")
    p.add_argument(
        "--tolerance",
        type=float,
        default=0.0,
        metavar="ABS",
        help="floats (and float arrays) equal when they differ by at most ABS (default 0: exact)",
    )
    p.set_defaults(func=cmd_diff)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="atlas-flow")
    ap.add_argument("--log", default="WARNING")
    sub = ap.add_subparsers(dest="command", required=True)
    register(sub)
    args = ap.parse_args(argv)
    logging.basicConfig(level=args.log.upper(), format="%(levelname)s %(name)s: %(message)s")
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
