"""Replay of MCAP recordings onto zenoh, optionally in lockstep with a graph.

:class:`Player` publishes the recorded samples (payload and type attachment exactly as they
were on the wire) on their keys, with the recorded timing scaled by ``rate`` (0 = as fast as
possible), and a graph clock (:class:`atlas_flow.messages.Clock`) that follows the recorded
header stamps, so operators on a ``sim`` clock see the recorded time in ``ctx.now()``.

:func:`plan_graph_replay` and :func:`replay_into_graph` replay a recording into a graph of
runners; ``deterministic`` replays drive them through
:class:`atlas_flow.replay_lockstep.Lockstep`.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Iterable

import zenoh

from .lockstep import (
    SEEDS_ENV,
    TRACE_OUTPUT,
    InputTrace,
    NodeTrace,
    TraceError,
    TraceSchedule,
    collect_traces,
    map_to_recorded,
)
from .mcapio import META_RUN, McapReader, header_of, package_version
from .progress import Progress
from .messages import Clock, attachment_for, decode, encode, type_name
from .runner import CLOCK_INPUT
from .record import TopicFilter
from .replay_lockstep import Lockstep, ReplayError
from .transport import put_document

log = logging.getLogger("atlas.replay")

CLOCK_TYPE = type_name(Clock)
REPLAY_CLOCK = "_replay/clock"  # node/output of the synthesised clock when the recording has none
_CLOCK_ATT = attachment_for(Clock)


# ---------------------------------------------------------------- topics and remapping


def parse_remaps(items: Iterable[str], src_graph: str, dst_graph: str | None = None) -> list[tuple[str, str]]:
    """``FROM:TO`` pairs. A side without ``atlas/`` is a topic (``node/output``, or ``node`` for
    all its outputs): FROM of the recorded graph ``src_graph``, TO of ``dst_graph`` (default the
    same). Matching is on whole key parts, longest FROM first."""
    dst_graph = dst_graph or src_graph
    out = []
    for item in items:
        src, sep, dst = item.partition(":")
        if not sep or not src or not dst:
            raise ValueError(f"--remap expects FROM:TO, got {item!r}")
        out.append((_full_key(src, src_graph), _full_key(dst, dst_graph)))
    return sorted(out, key=lambda p: -len(p[0]))


def _full_key(topic: str, graph: str) -> str:
    return topic.rstrip("/") if topic.startswith("atlas/") else f"atlas/{graph}/{topic.strip('/')}"


def remap_key(key: str, remaps: list[tuple[str, str]]) -> str:
    for src, dst in remaps:
        if key == src:
            return dst
        if key.startswith(src + "/"):
            return dst + key[len(src) :]
    return key


def recorded_graph_name(reader: McapReader, keys: Iterable[str] = ()) -> str:
    run = reader.metadata(META_RUN) or {}
    if run.get("graph_name"):
        return run["graph_name"]
    for k in keys:
        parts = k.split("/")
        if len(parts) == 4 and parts[0] == "atlas":
            return parts[1]
    return ""


# ---------------------------------------------------------------- the player


@dataclass
class ReplayOptions:
    rate: float = 1.0  # 0: as fast as possible
    loop: bool = False
    start_s: float = 0.0  # from the first recorded message
    duration_s: float | None = None
    topics: list[str] | None = None  # patterns over node/output (or full keys)
    remap: list[tuple[str, str]] = field(default_factory=list)
    clock_key: str | None = None  # publish a synthesised Clock here (None: do not)
    latched: set[str] = field(default_factory=set)  # output keys to publish latched
    progress: bool = False
    max_loops: int | None = None  # with loop: stop after this many passes


@dataclass
class ReplayStats:
    published: dict[str, int] = field(default_factory=dict)
    clock_samples: int = 0
    passes: int = 0
    wall_s: float = 0.0
    recorded_s: float = 0.0
    max_lag_s: float = 0.0
    truncated: str = ""  # why reading stopped before the end (a recorder that was killed)

    @property
    def total(self) -> int:
        return sum(self.published.values())

    def line(self) -> str:
        lag = f", max lag {self.max_lag_s * 1e3:.0f} ms" if self.max_lag_s > 0.001 else ""
        return (
            f"replayed {self.total} messages on {len(self.published)} topics "
            f"({self.recorded_s:.1f} s recorded) in {self.wall_s:.1f} s"
            f"{f', {self.clock_samples} clock samples' if self.clock_samples else ''}{lag}"
        )


class Player:
    """Publishes a recording on ``session``: the samples ``opts.topics`` selects (patterns over
    ``node/output`` of any recorded graph; ``_diag``/``_ack`` only when named), remapped, in
    file order (= the order the recorder received them)."""

    def __init__(
        self, session: Any, path: str, opts: ReplayOptions | None = None, *, lockstep: Lockstep | None = None
    ) -> None:
        self.session = session
        self.path = path
        self.opts = opts or ReplayOptions()
        self.lockstep = lockstep
        self._pubs: dict[str, Any] = {}
        self._last_clock = -1
        self._stop = threading.Event()
        self.filter = TopicFilter("atlas/*", self.opts.topics or ["*"])
        self.stats = ReplayStats()

    def stop(self) -> None:
        self._stop.set()

    def _publisher(self, key: str) -> Any:
        pub = self._pubs.get(key)
        if pub is None:
            if key in self.opts.latched:
                import zenoh.ext as zext

                pub = zext.declare_advanced_publisher(
                    self.session,
                    key,
                    cache=zext.CacheConfig(max_samples=1),
                    publisher_detection=True,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                )
            else:
                pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._pubs[key] = pub
        return pub

    def _publish_clock(self, stamp: int) -> None:
        if self.opts.clock_key is None or stamp <= self._last_clock:
            return
        self._last_clock = stamp
        c = Clock()
        c.header.stamp = stamp
        c.header.seq = self.stats.clock_samples + 1
        self._publisher(self.opts.clock_key).put(encode(c), attachment=_CLOCK_ATT)
        self.stats.clock_samples += 1
        if self.lockstep is not None:
            self.lockstep.note_published(self.opts.clock_key)
            self.lockstep.settle()

    def matched(self, keys: Iterable[str], timeout_s: float = 5.0) -> list[str]:
        """Declare publishers for ``keys`` and wait until each has a subscriber; returns the
        keys still unmatched at the timeout."""
        pending = [k for k in keys]
        for k in pending:
            self._publisher(k)
        end = time.monotonic() + timeout_s
        while pending and time.monotonic() < end:
            pending = [k for k in pending if not self._is_matched(self._pubs[k])]
            if pending:
                time.sleep(0.02)
        return pending

    @staticmethod
    def _is_matched(pub: Any) -> bool:
        try:
            return bool(pub.matching_status.matching)
        except AttributeError:  # advanced publisher: no matching status; assume yes
            return True

    def run(self) -> ReplayStats:
        o = self.opts
        reader = McapReader(self.path)
        rng = reader.time_range()
        if rng is None:
            raise ReplayError(f"{self.path}: no readable messages")
        t_first, t_last = rng
        start_ns = t_first + int(o.start_s * 1e9)
        end_ns = start_ns + int(o.duration_s * 1e9) if o.duration_s is not None else None
        span_s = ((min(end_ns, t_last + 1) if end_ns else t_last) - start_ns) / 1e9
        # recorded seconds replayed; on a terminal by default (atlas-flow replay --progress / --no-progress)
        progress = Progress(max(1, round(span_s)), "replay", unit="s") if o.progress else None
        wall_begin = time.monotonic()
        passes = 0
        while not self._stop.is_set():
            passes += 1
            reader = McapReader(self.path)
            wall0: float | None = None
            lt0 = start_ns
            n = 0
            for m in reader.records(start_ns=start_ns, end_ns=end_ns):
                if self._stop.is_set():
                    break
                if not self.filter(m.channel.topic):
                    continue
                if wall0 is None:
                    if self.lockstep is None and m.channel.type_name != CLOCK_TYPE and self._last_clock < 0:
                        # the clock goes out first and alone: a runner whose clock sample and first
                        # input race each other would otherwise handle that input at time 0
                        self._publish_clock(m.publish_time)
                        time.sleep(0.1)
                    wall0 = time.monotonic()
                    lt0 = m.log_time
                if o.rate > 0:
                    due = wall0 + (m.log_time - lt0) / 1e9 / o.rate
                    delay = due - time.monotonic()
                    if delay > 0:
                        if self._stop.wait(delay):
                            break
                    else:
                        self.stats.max_lag_s = max(self.stats.max_lag_s, -delay)
                key = remap_key(m.channel.topic, o.remap)
                is_clock = m.channel.type_name == CLOCK_TYPE
                if not is_clock:
                    self._publish_clock(m.publish_time)
                put_document(self._publisher(key), m.data, m.channel.attachment)  # live wire format
                self.stats.published[key] = self.stats.published.get(key, 0) + 1
                n += 1
                if self.lockstep is not None:
                    self.lockstep.note_published(key)
                    self.lockstep.settle()
                if progress is not None:
                    progress.set(round((m.log_time - start_ns) / 1e9), f"{self.stats.total} msgs")
            self.stats.recorded_s = max(self.stats.recorded_s, span_s)
            if reader.state.stop_reason and not reader.state.complete:
                log.info("%s: replayed up to %s", self.path, reader.state.stop_reason)
                self.stats.truncated = reader.state.stop_reason
            if not o.loop or n == 0 or (o.max_loops is not None and passes >= o.max_loops):
                break
        if progress is not None:
            progress.set(progress.total or 0, f"{self.stats.total} msgs")
            progress.close()
        self.stats.passes = passes
        self.stats.wall_s = time.monotonic() - wall_begin
        return self.stats

    def close(self) -> None:
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self._pubs.clear()


# ---------------------------------------------------------------- replaying into a graph


@dataclass
class GraphReplayPlan:
    """What :func:`replay_into_graph` will do; built by :func:`plan_graph_replay`."""

    graph: str
    recorded_graph: str
    replaced: list[str]
    topics: list[str]
    remap: list[tuple[str, str]]
    clock_key: str | None
    clock_override: str | None  # set the launched graph's clock to sim from this source
    consumers: dict[str, list[tuple[str, str]]]  # runner -> (input, key) it receives
    optional: set[str]  # command nodes: in lockstep only if they speak it
    latched: set[str]
    warnings: list[str] = field(default_factory=list)
    schedule: TraceSchedule | None = None  # deterministic: each node's recorded input order
    seeds: dict[str, int] = field(default_factory=dict)
    not_launched: list[str] = field(default_factory=list)  # nodes that did not run in the recorded run


def load_traces(path: str, graph: str | None = None) -> dict[str, NodeTrace]:
    """The recorded input traces (``*/_trace``) of a recording, per node."""
    reader = McapReader(path)
    keys = {
        c.topic
        for c in reader.channels()
        if c.topic.endswith("/" + TRACE_OUTPUT) and (graph is None or c.topic.split("/")[1] == graph)
    }
    if not keys:
        return {}
    batches = []
    for m in reader.messages(topics=keys):
        try:
            b = decode(InputTrace, m.data)
        except Exception:  # another type on a _trace key, or a damaged one
            continue
        batches.append((m.topic.split("/")[2], b))
    return collect_traces(batches)


def _expected_types(spec: Any) -> dict[str, tuple[str, str]]:
    """``node/output`` -> (type name, schema hash) of this version's operators."""
    from .messages import resolve_type, schema_hash

    out: dict[str, tuple[str, str]] = {}
    for n in spec.nodes:
        for o, tn in n.output_types.items():
            try:
                out[f"{n.id}/{o}"] = (tn, schema_hash(resolve_type(tn)))
            except LookupError:
                out[f"{n.id}/{o}"] = (tn, "")
    return out


def _channel_types(channels: Iterable[Any]) -> dict[str, tuple[str, str]]:
    return {
        "/".join(c.topic.split("/")[2:]): (c.type_name, c.metadata.get("atlas.schema_hash", ""))
        for c in channels
        if not c.topic.endswith("/" + TRACE_OUTPUT)
    }


def _recorded_headers(path: str, keys: set[str]) -> dict[str, list[tuple[int, int]]]:
    """(stamp, seq) of every recorded sample of ``keys``, in file order."""
    out: dict[str, list[tuple[int, int]]] = {k: [] for k in keys}
    if not keys:
        return out
    for m in McapReader(path).messages(topics=keys):
        h = header_of(m.data)
        out[m.topic].append((h.stamp, h.seq) if h is not None else (0, 0))
    return out


def plan_graph_replay(
    path: str,
    spec: Any,
    replace: Iterable[str] = (),
    *,
    topics: list[str] | None = None,
    remap: Iterable[str] = (),
    clock: bool = True,
    deterministic: bool = False,
    recorded_params: bool = False,
) -> GraphReplayPlan:
    from .replay_check import GraphShape, missing_outputs, recorded_patterns
    from .transport import topic_key

    replaced = [r for r in replace if r]
    ids = {n.id for n in spec.nodes}
    unknown = [r for r in replaced if r not in ids]
    if unknown:
        raise ReplayError(
            f"--replace: no node {', '.join(map(repr, unknown))} in {spec.path} (nodes: {', '.join(sorted(ids))})"
        )
    reader = McapReader(path)
    try:
        reader.time_range()  # loads the metadata records
        channels = reader.channels()
    except Exception as e:
        raise ReplayError(f"{path}: cannot read: {e}") from None
    rec_graph = recorded_graph_name(reader, [c.topic for c in channels]) or spec.name
    pats = list(topics) if topics else ([f"{r}/*" for r in replaced] + ["external/*"] if replaced else ["*"])
    maps = parse_remaps(remap, rec_graph, spec.name)
    if rec_graph != spec.name:
        maps.append((f"atlas/{rec_graph}", f"atlas/{spec.name}"))
    flt = TopicFilter("atlas/*", pats)
    selected = [c for c in channels if flt(c.topic)]
    warnings: list[str] = []
    if not selected:
        warnings.append(
            f"no recorded topic matches {' '.join(pats)} "
            f"(recorded: {', '.join(sorted({c.topic for c in channels})) or 'none'})"
        )
    out_keys = {remap_key(c.topic, maps): c for c in selected}
    # recorded messages of another type or schema than this version's would all be dropped
    from .replay_check import graph_mismatches as _mismatch

    errors, _ = _mismatch(
        GraphShape.of_spec(spec),
        recorded_operators={},
        recorded_params={},
        channel_types=_channel_types(selected),
        expected_types=_expected_types(spec),
    )
    if errors:
        raise ReplayError(
            f"{path} does not fit {spec.path}: {errors[0]}"
            + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else "")
        )

    # a replaced node stands in only with what the others read of it (the clock can be derived)
    shape = GraphShape.of_spec(spec)
    covered = recorded_patterns(reader.metadata(META_RUN))
    for r in replaced:
        miss = missing_outputs(shape, r, [remap_key(c.topic, maps) for c in channels], covered)
        if clock and spec.clock_source in miss:
            miss.pop(spec.clock_source)
        if miss:
            raise ReplayError(
                f"the recording lacks {', '.join(sorted(miss))} (outputs of {r} read by "
                f"{', '.join(sorted({x for v in miss.values() for x in v}))}): it cannot stand in "
                f"for {r} (record them: the graph's full record profile; `atlas-flow info` lists what a "
                "recording can replace)"
            )

    clock_key = override = None
    if spec.clock_mode == "sim" and spec.clock_source:
        src_node = spec.clock_source.partition("/")[0]
        ck = topic_key(spec.name, *spec.clock_source.split("/", 1))
        if src_node in replaced or src_node not in ids:
            if not (ck in out_keys and out_keys[ck].type_name == CLOCK_TYPE) and clock:
                clock_key = ck  # its recording is missing: derive the clock from the stamps
                warnings.append(f"{spec.clock_source} is not in the recording: the clock follows the recorded stamps")
        else:
            warnings.append(
                f"the graph clock comes from {spec.clock_source}, which is not replaced: "
                "operators follow that live clock, not the recording"
            )
    elif clock:
        override = REPLAY_CLOCK
        clock_key = topic_key(spec.name, *REPLAY_CLOCK.split("/", 1))

    clock_in = clock_key or (
        topic_key(spec.name, *spec.clock_source.split("/", 1))
        if spec.clock_mode == "sim" and spec.clock_source
        else None
    )
    consumers: dict[str, list[tuple[str, str]]] = {}
    latched: set[str] = set()
    for n in spec.nodes:
        if n.id in replaced:
            latched.update(topic_key(spec.name, n.id, o) for o in n.latched_outputs)
            continue
        ins = [(i.name, topic_key(spec.name, *i.node_output)) for i in n.inputs.values() if i.timer_period_ns is None]
        if clock_in:
            ins.append((CLOCK_INPUT, clock_in))
        consumers[n.id] = ins
    plan = GraphReplayPlan(
        graph=spec.name,
        recorded_graph=rec_graph,
        replaced=replaced,
        topics=pats,
        remap=maps,
        clock_key=clock_key,
        clock_override=override,
        consumers=consumers,
        optional={n.id for n in spec.nodes if n.operator is None},
        latched=latched,
        warnings=warnings,
    )
    if deterministic:
        _plan_traces(path, spec, plan, channels, reader, recorded_params)
    return plan


def _plan_traces(
    path: str, spec: Any, plan: GraphReplayPlan, channels: list, reader: McapReader, recorded_params: bool = False
) -> None:
    """Deterministic replay of a recording with input traces: replay each node's recorded order."""
    from .replay_check import GraphShape, graph_mismatches

    try:
        traces = load_traces(path, plan.recorded_graph)
    except TraceError as e:
        raise ReplayError(f"{path}: {e}") from None
    if not traces:
        plan.warnings.append(
            "the recording has no input traces (*/_trace): the replay is repeatable but feeds "
            "inputs in recorded arrival order, not in the order each node handled them live"
        )
        return
    runners = [n for n in plan.consumers if n not in plan.optional]
    plan.not_launched = sorted(n for n in runners if n not in traces)
    if plan.not_launched:
        plan.warnings.append(
            f"not launching {', '.join(plan.not_launched)}: no input trace of "
            f"{'it' if len(plan.not_launched) == 1 else 'them'} in the recording "
            "(they did not run, or handled nothing, in the recorded run)"
        )
    gaps = [f"{n} ({t.gap})" for n, t in sorted(traces.items()) if t.gap and n in plan.consumers]
    if gaps:
        raise ReplayError(f"{path}: input traces with lost batches: {', '.join(gaps)}")
    # another graph or version?
    ops = {n: t.operator for n, t in traces.items()}
    expected = _expected_types(spec)
    rec = _channel_types(channels)
    run = reader.metadata(META_RUN) or {}
    errors, warns = graph_mismatches(
        GraphShape.of_spec(spec),
        recorded_operators=ops,
        recorded_params={n: t.params for n, t in traces.items() if n in plan.consumers and t.operator},
        channel_types=rec,
        expected_types=expected,
        recorded_version=run.get("version", ""),
        version=package_version(),
    )
    if errors:
        raise ReplayError(
            f"{path} does not fit {spec.path}: {errors[0]}"
            + (f" (and {len(errors) - 1} more: {'; '.join(errors[1:3])})" if len(errors) > 1 else "")
        )
    if recorded_params:  # run every traced node with the parameters it had in the recorded run
        used = []
        for n in spec.nodes:
            t = traces.get(n.id)
            if t is not None and t.operator and n.id in plan.consumers and t.params != n.params:
                n.params = dict(t.params)
                used.append(n.id)
        warns = [w for w in warns if not w.startswith("node ")]
        if used:
            warns.append(f"--recorded-params: {', '.join(used)} run with the parameters of the recorded run")
    plan.warnings.extend(warns)
    for n in plan.not_launched:
        plan.consumers.pop(n, None)
    sources = {n: dict(ins) for n, ins in plan.consumers.items()}
    flt = TopicFilter("atlas/*", plan.topics)
    replayed = {remap_key(c.topic, plan.remap): c.topic for c in channels if flt(c.topic)}
    if plan.clock_key:
        replayed.pop(plan.clock_key, None)  # a synthesised clock: counted, not looked up
    heads = _recorded_headers(path, {replayed[k] for ins in sources.values() for k in ins.values() if k in replayed})
    traced: dict[str, list[tuple[str, int]]] = {}
    skipped: list[str] = []
    for n in plan.consumers:
        if n not in traces:
            continue
        rec_in = {name: heads[replayed[key]] for name, key in sources[n].items() if key in replayed}
        traced[n], left_out = map_to_recorded(traces[n], rec_in)
        if left_out:
            skipped.append(f"{n} {left_out}")
    if skipped:
        plan.warnings.append(
            "inputs handled live that the recording does not hold (the recorder joined after "
            f"them) are skipped: {', '.join(skipped)}"
        )
    try:
        plan.schedule = TraceSchedule(traced, sources)
    except TraceError as e:
        raise ReplayError(f"{path} does not fit {spec.path}: {e}") from None
    plan.seeds = {n: traces[n].seed for n in traced}


def replay_into_graph(
    path: str,
    spec: Any,
    opts: ReplayOptions,
    plan: GraphReplayPlan,
    *,
    deterministic: bool = False,
    record_path: str | None = None,
    ready_timeout_s: float = 30.0,
    step_timeout_s: float = 300.0,
    linger_s: float = 1.0,
    run_dir: str | None = None,
    console: Any = None,
    record_topics: list[str] | None = None,
) -> tuple[ReplayStats, Any]:
    """Launch ``spec`` without the replaced nodes, replay the recording into it, stop it.
    Returns (replay stats, recorder summary or None). Raises :class:`ReplayError` when the
    lockstep stalls or the graph produced nothing."""
    import copy
    import json

    from .graph import endpoints_for
    from .launcher import Launcher
    from .record import Recorder, eager, run_metadata
    from .transport import open_session

    spec = copy.copy(spec)
    if plan.clock_override:
        spec.clock_mode, spec.clock_source = "sim", plan.clock_override
    if deterministic:
        # the replay decides when the graph ends (at the end of the recording, or of the traces)
        spec.nodes = [copy.copy(n) for n in spec.nodes]
        for n in spec.nodes:
            n.ends_graph = False
    opts.topics, opts.remap, opts.clock_key = plan.topics, plan.remap, plan.clock_key
    opts.latched = set(opts.latched) | plan.latched
    env = {"ATLAS_FLOW_LOCKSTEP": "1"} if deterministic else {}
    env["ATLAS_FLOW_REPLAY"] = path
    env["ATLAS_FLOW_LOSSLESS"] = "1"  # a replay runs on this machine only: record it without holes
    if plan.seeds:
        env[SEEDS_ENV] = json.dumps(plan.seeds)
    launcher = Launcher(
        spec,
        exclude=frozenset(plan.replaced) | set(plan.not_launched),
        extra_env=env,
        run_dir=run_dir,
        console=console,
        record=False,
    )
    session = open_session(eager(endpoints_for(spec, role="tool")))
    recorder = None
    lockstep = None
    supervisor = None
    player = None
    if record_topics is None:
        rec = spec.file.record
        record_topics = rec.profile_topics("full") if rec is not None else ["*", "*/" + TRACE_OUTPUT]
    try:
        if record_path:
            recorder = Recorder(
                session,
                record_path,
                prefix=f"atlas/{spec.name}",
                patterns=record_topics,
                metadata=run_metadata(
                    graph_name=spec.name,
                    graph_path=spec.path,
                    graph_text=spec.source_text,
                    prefix=f"atlas/{spec.name}",
                    patterns=record_topics,
                    compression="zstd",
                ),
            )
            recorder.start()
        lockstep = Lockstep(
            session,
            spec.name,
            plan.consumers,
            watchers=[(recorder.filter, recorder.counts)] if (recorder and deterministic) else None,
            timeout_s=step_timeout_s,
            optional=plan.optional,
            schedule=plan.schedule if deterministic else None,
            exited=lambda: {
                c.node.id: (c.exit_codes[-1] if c.exit_codes else -1)
                for c in list(launcher.children)
                if c.state in ("done", "failed")
            },
        )
        player = Player(session, path, opts, lockstep=lockstep if deterministic else None)
        launcher.start()
        supervisor = threading.Thread(target=launcher.wait, daemon=True, name="launcher")
        supervisor.start()
        lockstep.wait_ready(ready_timeout_s, lockstep=deterministic)
        fed = {k for ins in plan.consumers.values() for _, k in ins}
        waiting = player.matched(
            sorted(fed & _replayed_keys(path, plan)) + ([plan.clock_key] if plan.clock_key else [])
        )
        if waiting:
            log.warning("no subscriber yet on %s", ", ".join(waiting))
        time.sleep(0.2)  # subscriber declarations travel to every peer, not only to us

        def watch() -> None:
            while supervisor.is_alive() and not player._stop.is_set():
                time.sleep(0.1)
            if launcher.exit_code is not None:
                player.stop()

        threading.Thread(target=watch, daemon=True, name="graph-watch").start()
        stats = player.run()
        if deterministic:
            lockstep.drain()
            lockstep.finish()
        else:
            time.sleep(linger_s)  # let the graph work through what it has received
        summary = recorder.stop() if recorder else None
        produced = lockstep.sent_total()
        if summary is not None:
            replayed = set(stats.published)
            produced = max(produced, sum(c for k, c in summary.written.items() if k not in replayed))
        if stats.total == 0:
            raise ReplayError(f"nothing was replayed from {path} (topics {' '.join(plan.topics)})")
        if produced == 0 and plan.consumers:
            raise ReplayError(
                f"the replay produced nothing: {stats.total} recorded messages went in, no node of "
                f"{spec.name} sent a message ({', '.join(sorted(plan.consumers))}; see their logs "
                f"in {launcher.run_dir}/logs)"
            )
        return stats, summary
    finally:
        if supervisor is not None and supervisor.is_alive():
            launcher.stop()
            supervisor.join(timeout=spec.file.stop_grace_s + 10)
        else:
            launcher.__exit__(None, None, None)  # never supervised: shut its children down here
        if recorder is not None:
            recorder.stop()
        if lockstep is not None:
            lockstep.close()
        if player is not None:
            player.close()
        try:
            session.close()
        except Exception:
            pass


def _replayed_keys(path: str, plan: GraphReplayPlan) -> set[str]:
    flt = TopicFilter("atlas/*", plan.topics)
    return {remap_key(c.topic, plan.remap) for c in McapReader(path).channels() if flt(c.topic)}
