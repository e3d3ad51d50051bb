"""Graph files: YAML -> validated spec.

``load_graph(path)`` parses and checks a graph file and returns a :class:`GraphSpec`, or raises
:class:`GraphError` whose ``problems`` are lines of the form
``FILE:LINE:COL: path.to.field: what is wrong (what would be right)``.

Checks: YAML syntax, unknown keys and wrong types (per node, so several problems are reported
at once), duplicate ids, operators that cannot be imported, params against the operator's own
Params struct, inputs and outputs the operator does not declare, dangling ``node/output``
sources, timer sources, producer/consumer message type mismatches, undeclared machines, and
cycles that no latched or feedback edge breaks.
"""

from __future__ import annotations

import importlib
import os
import re
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

import msgspec
import yaml

from .messages import Message, Tick, type_name

# ---------------------------------------------------------------- the file format


class QueueSpec(msgspec.Struct, forbid_unknown_fields=True):
    """How an input buffers samples the operator has not handled yet."""

    policy: Literal["latest", "fifo", "block"] = "latest"
    size: int = 1


class InputSpec(msgspec.Struct, forbid_unknown_fields=True):
    source: str
    queue: QueueSpec | None = None
    latched: bool = False  # receive the last value after a late start / restart
    feedback: bool = False  # this edge closes a control loop (allowed in a cycle)


class RestartSpec(msgspec.Struct, forbid_unknown_fields=True):
    policy: Literal["never", "on-failure", "always"] = "on-failure"
    max: int = 3
    backoff_s: float = 0.5


class NodeFile(msgspec.Struct, forbid_unknown_fields=True):
    id: str
    operator: str | None = None  # "package.module:Class"
    command: list[str] | None = None  # any program (gets ATLAS_FLOW_* env vars)
    machine: str | None = None
    description: str = ""
    params: dict[str, Any] = {}
    inputs: dict[str, str | InputSpec] = {}
    outputs: list[str] = []
    restart: RestartSpec = msgspec.field(default_factory=RestartSpec)
    required: bool = False  # failing for good stops the graph (non-zero exit)
    ends_graph: bool = False  # exiting with code 0 stops the graph (exit 0)
    env: dict[str, str] = {}


class TlsSpec(msgspec.Struct, forbid_unknown_fields=True):
    """TLS of the zenoh links (``tls/HOST:PORT`` endpoints). Under ``machines.NAME.tls`` only the
    keys given override ``network.tls`` (typically: the CA in ``network``, each machine's own
    certificate and key under its machine). Relative paths are relative to the graph file."""

    root_ca_certificate: str | None = None
    certificate: str | None = None  # this machine's certificate (listen and connect)
    private_key: str | None = None
    mutual: bool | None = None  # require client certificates (mTLS); default true
    verify_name_on_connect: bool | None = None  # default true


class NetworkFile(msgspec.Struct, forbid_unknown_fields=True):
    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = msgspec.field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = []
    multicast: bool = False
    tls: TlsSpec | None = None
    access_control: dict[str, Any] | None = None  # zenoh's access_control section, as is
    zenoh: dict[str, Any] = {}  # raw zenoh config keys ("a/b": value)
    # the run every machine of this graph joins (its key space run/<run>/atlas/...); None: each
    # launch of the whole graph is its own run, the machines of a split graph join run <name>
    run: str | None = None


class MachineFile(msgspec.Struct, forbid_unknown_fields=True):
    listen: list[str] | None = None
    connect: list[str] | None = None
    tls: TlsSpec | None = None
    access_control: dict[str, Any] | None = None
    description: str = ""


class ClockFile(msgspec.Struct, forbid_unknown_fields=True):
    mode: Literal["wall", "sim"] = "wall"
    source: str | None = None  # "node/output" publishing atlas_flow.messages:Clock


RECORD_PROFILES = ("full", "light")
RECORD_PROFILE_ENV = "ATLAS_FLOW_RECORD_PROFILE"  # overrides record.profile (atlas-flow run --record-profile)


class RecordFile(msgspec.Struct, forbid_unknown_fields=True):
    path: str = "runs/{name}-{stamp}.mcap"
    topics: list[str] = msgspec.field(default_factory=lambda: ["*"])  # the full profile
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    profile: Literal["full", "light"] = "full"
    light: list[str] | None = None  # topics of the light profile (default: the full ones)

    def profile_topics(self, profile: str | None = None) -> list[str]:
        """The topics of ``profile`` (default: $ATLAS_FLOW_RECORD_PROFILE, else ``profile``)."""
        p = profile or os.environ.get(RECORD_PROFILE_ENV) or self.profile
        if p not in RECORD_PROFILES:
            raise ValueError(f"record profile must be one of {', '.join(RECORD_PROFILES)}, got {p!r}")
        return list(self.light if p == "light" and self.light is not None else self.topics)


class GraphFile(msgspec.Struct, forbid_unknown_fields=True):
    """The top level of a graph file."""

    name: str
    nodes: list[NodeFile]
    description: str = ""
    network: NetworkFile = msgspec.field(default_factory=NetworkFile)
    machines: dict[str, MachineFile] = {}
    clock: Literal["wall", "sim"] | ClockFile = "wall"
    record: RecordFile | None = None
    stop_grace_s: float = 3.0


# ---------------------------------------------------------------- the resolved spec

TIMER_RE = re.compile(r"^timer/(hz|ms)/([0-9]+(?:\.[0-9]+)?)$")
ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")
EXTERNAL = "external"  # sources "external/NAME": key atlas/<graph>/external/NAME, fed from outside


@dataclass
class Input:
    name: str
    source: str
    policy: str = "latest"
    size: int = 1
    latched: bool = False
    feedback: bool = False

    @property
    def timer_period_ns(self) -> int | None:
        m = TIMER_RE.match(self.source)
        if not m:
            return None
        v = float(m.group(2))
        if v <= 0:
            return None
        return int(1e9 / v) if m.group(1) == "hz" else int(v * 1e6)

    @property
    def node_output(self) -> tuple[str, str]:
        node, _, out = self.source.partition("/")
        return node, out


@dataclass
class NodeSpec:
    id: str
    operator: str | None
    command: list[str] | None
    machine: str | None
    params: dict
    inputs: dict[str, Input]
    outputs: list[str]
    restart: RestartSpec
    required: bool
    ends_graph: bool
    env: dict[str, str]
    latched_outputs: list[str] = field(default_factory=list)
    output_types: dict[str, str] = field(default_factory=dict)  # output -> type name
    input_types: dict[str, str] = field(default_factory=dict)


@dataclass
class GraphSpec:
    name: str
    path: str
    source_text: str
    file: GraphFile
    nodes: list[NodeSpec]
    clock_mode: str
    clock_source: str | None
    # the run this process works in (set by the launcher, by a tool that joined one, or on the
    # first endpoints_for): every endpoint of this spec opens in that run's key space
    run: str | None = None

    def node(self, node_id: str) -> NodeSpec:
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    @property
    def machines(self) -> list[str]:
        return list(self.file.machines)

    def nodes_on(self, machine: str | None) -> list[NodeSpec]:
        if machine is None:
            return list(self.nodes)
        return [n for n in self.nodes if n.machine == machine]

    def consumers(self, source: str) -> list[tuple[str, str]]:
        """(node id, input name) pairs that read ``source`` ("node/output")."""
        return [(n.id, i.name) for n in self.nodes for i in n.inputs.values() if i.source == source]


class GraphError(Exception):
    def __init__(self, problems: list[str]) -> None:
        super().__init__("\n".join(problems))
        self.problems = problems


# ---------------------------------------------------------------- YAML positions

PathT = tuple[Any, ...]


def _marks(node: yaml.Node, path: PathT, out: dict[PathT, tuple[int, int]], keys: dict[PathT, tuple[int, int]]) -> None:
    out[path] = (node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            kp = path + (k.value,)
            keys[kp] = (k.start_mark.line + 1, k.start_mark.column + 1)
            _marks(v, kp, out, keys)
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            _marks(v, path + (i,), out, keys)


class _Positions:
    def __init__(self, root: yaml.Node | None) -> None:
        self.values: dict[PathT, tuple[int, int]] = {}
        self.keys: dict[PathT, tuple[int, int]] = {}
        if root is not None:
            _marks(root, (), self.values, self.keys)

    def at(self, path: PathT, key: bool = False) -> tuple[int, int]:
        table = self.keys if key else self.values
        p = tuple(path)
        while p:
            if p in table:
                return table[p]
            if p in self.values:
                return self.values[p]
            p = p[:-1]
        return self.values.get((), (1, 1))


_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_\-/]+$")


def _fmt_path(path: PathT) -> str:
    s = ""
    for p in path:
        if isinstance(p, int):
            s += f"[{p}]"
        elif not _PLAIN_KEY.match(str(p)):  # odd keys (spaces, control characters) quoted, one line
            s += f"[{str(p)!r}]"
        else:
            s += f".{p}" if s else str(p)
    return s or "(top level)"


_MSGSPEC_PATH = re.compile(r" - at `\$(.*)`$")


def _parse_msgspec_path(msg: str) -> tuple[str, PathT]:
    m = _MSGSPEC_PATH.search(msg)
    if not m:
        return msg, ()
    text = msg[: m.start()]
    path: list[Any] = []
    for tok in re.findall(r"\.([^.\[]+)|\[(\d+)\]", m.group(1)):
        path.append(tok[0] if tok[0] else int(tok[1]))
    return text, tuple(path)


class _Checker:
    def __init__(self, file: str, text: str) -> None:
        self.file = file
        self.text = text
        self.problems: list[str] = []
        self.pos = _Positions(None)

    def ordered(self) -> list[str]:
        """Problems in file order (those without a position, e.g. from --set, first)."""

        def pos(p: str) -> tuple[int, int]:
            m = re.match(r"(\d+):(\d+): ", p[len(self.file) + 1 :]) if p.startswith(self.file + ":") else None
            return (int(m.group(1)), int(m.group(2))) if m else (0, 0)

        return sorted(self.problems, key=pos)

    def add(self, path: PathT, what: str, hint: str = "", key: bool = False) -> None:
        line, col = self.pos.at(path, key=key)
        tail = f" ({hint})" if hint else ""
        self.problems.append(f"{self.file}:{line}:{col}: {_fmt_path(path)}: {what}{tail}")

    def convert(
        self, raw: Any, typ: type, path: PathT, unknown: str = "unknown key {key!r}", allowed: str = "allowed: "
    ) -> Any:
        """``raw`` as ``typ``, adding one problem per bad field. Structs (also inside dicts) are
        checked field by field: msgspec alone stops at the first error and names dict entries
        ``[...]``, which would lose the other problems and their positions. A bad field takes
        its default, so that the checks across nodes still run on the rest (a node with a typo
        in ``restart`` still exists for its consumers); None if a required field is bad."""
        if not _is_struct(typ):
            r = self._convert_leaf(raw, typ, path)
            return None if r is _BAD else r
        if not isinstance(raw, dict):
            self.add(path, f"expected a mapping, got {_kind(raw)}", "keys: " + ", ".join(_field_names(typ)))
            return None
        fields = {f.encode_name: f for f in msgspec.structs.fields(typ)}
        strict = getattr(typ, "__struct_config__").forbid_unknown_fields
        out: dict[str, Any] = {}
        for k, v in raw.items():  # in file order, so problems come out in file order
            if k in fields:
                cv = self._convert_field(v, fields[k].type, path + (k,))
                if cv is not _BAD:
                    out[k] = cv
            elif strict:
                names = ", ".join(sorted(fields))
                self.add(path + (k,), unknown.format(key=k), allowed + names if names else "it takes none", key=True)
        missing = [n for n, f in fields.items() if f.required and n not in out]
        for name in missing:
            if name not in raw:
                self.add(path, f"missing required key {name!r}", f"add '{name}:'")
        if missing:
            return None
        try:
            return msgspec.convert(out, typ, strict=False)
        except msgspec.ValidationError as e:  # constraints across fields (__post_init__)
            self.add(path, _friendly(str(e)))
            return None

    def _convert_field(self, v: Any, t: Any, path: PathT) -> Any:
        args = typing.get_args(t)
        if typing.get_origin(t) is dict and isinstance(v, dict) and len(args) == 2:
            vt = args[1]
            if _is_struct(vt) or any(_is_struct(a) for a in typing.get_args(vt)):
                out = {k: self._convert_field(item, vt, path + (k,)) for k, item in v.items()}
                return {k: x for k, x in out.items() if x is not _BAD}
        structs = [a for a in args if _is_struct(a)] if typing.get_origin(t) in (typing.Union, types.UnionType) else []
        if _is_struct(t) or (structs and isinstance(v, dict)):
            cv = self.convert(v, t if _is_struct(t) else structs[0], path)
            return _BAD if cv is None else cv
        return self._convert_leaf(v, t, path)

    def _convert_leaf(self, raw: Any, typ: Any, path: PathT) -> Any:
        try:
            return msgspec.convert(raw, typ, strict=False)
        except msgspec.ValidationError as e:
            text, sub = _parse_msgspec_path(str(e))
            self.add(path + sub, _friendly(text), _hint(typ))
            return _BAD


_BAD = object()  # a value that failed validation (None may be a valid value)


def _is_struct(t: Any) -> bool:
    return isinstance(t, type) and issubclass(t, msgspec.Struct)


def _field_names(t: type) -> list[str]:
    return [f.encode_name for f in msgspec.structs.fields(t)]


def _kind(v: Any) -> str:
    return {
        dict: "a mapping",
        list: "a list",
        str: "a string",
        bool: "a boolean",
        int: "a number",
        float: "a number",
        type(None): "nothing",
    }.get(type(v), type(v).__name__)


def _friendly(text: str) -> str:
    """msgspec's message, without markup: 'Expected `int`, got `str`' -> 'expected int, got str'."""
    text = text.replace("`", "").replace("object", "mapping").replace("array", "list")
    return text[:1].lower() + text[1:]


def _hint(t: Any) -> str:
    """What a right value of type ``t`` looks like."""
    parts = []
    for a in typing.get_args(t) if typing.get_origin(t) in (typing.Union, types.UnionType) else (t,):
        if typing.get_origin(a) is Literal:
            parts.append("one of: " + ", ".join(map(str, typing.get_args(a))))
        elif _is_struct(a):
            parts.append("a mapping with keys: " + ", ".join(_field_names(a)))
        elif a is type(None):
            continue
        elif a is str and any(_is_struct(b) for b in typing.get_args(t)):
            parts.append("a string")
    return "; or ".join(parts)


def _import_operator(ref: str) -> type:
    mod, _, cls = ref.partition(":")
    if not mod or not cls:
        raise ImportError(f"expected 'package.module:Class', got {ref!r}")
    obj: Any = importlib.import_module(mod)
    for part in cls.split("."):
        obj = getattr(obj, part)
    return obj


def _type_label(t: type) -> str:
    return type_name(t)


# ---------------------------------------------------------------- load and check


def load_graph(path: str | os.PathLike, overrides: list[str] | None = None, import_operators: bool = True) -> GraphSpec:
    """Parse and validate a graph file. ``overrides`` are ``node.param=value`` strings
    (value parsed as YAML; dots go into nested params: ``mapper.pca.dim=12``)."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise GraphError([f"{path}:1:1: (file): cannot read: {e.strerror}"]) from None
    return parse_graph(text, path, overrides, import_operators)


def parse_graph(
    text: str, path: str = "<graph>", overrides: list[str] | None = None, import_operators: bool = True
) -> GraphSpec:
    ck = _Checker(path, text)
    try:
        root = yaml.compose(text)
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line, col = (mark.line + 1, mark.column + 1) if mark else (1, 1)
        problem = getattr(e, "problem", None) or str(e)
        raise GraphError([f"{path}:{line}:{col}: (yaml): {problem} (check indentation and quoting)"]) from None
    ck.pos = _Positions(root)
    if not isinstance(raw, dict):
        what = "the file is empty" if raw is None else f"expected a mapping, got {_kind(raw)}"
        raise GraphError(
            [
                f"{path}:1:1: (top level): {what} (a graph is a mapping with keys name, nodes, ...; see `atlas-flow schema`)"
            ]
        )

    # top level without nodes first, then node by node so that several problems show at once
    raw_nodes = raw.get("nodes")
    top = {k: v for k, v in raw.items() if k != "nodes"}
    top["nodes"] = []
    gf: GraphFile | None = ck.convert(top, GraphFile, ())
    if raw_nodes is None:
        ck.add((), "missing required key 'nodes'", "a list of nodes")
        raw_nodes = []
    if not isinstance(raw_nodes, list):
        ck.add(("nodes",), "expected a list of nodes")
        raw_nodes = []
    nodes_f: list[tuple[int, NodeFile]] = []
    for i, rn in enumerate(raw_nodes):
        nf = ck.convert(rn, NodeFile, ("nodes", i))
        if nf is not None:
            nodes_f.append((i, nf))
    if gf is None:
        raise GraphError(ck.ordered())
    gf.nodes = [n for _, n in nodes_f]

    _apply_overrides(ck, nodes_f, overrides or [])
    specs = _check_nodes(ck, gf, nodes_f, import_operators)
    clock_mode, clock_source = _check_clock(ck, gf, specs)
    conns = [(("network", "connect", i), c) for i, c in enumerate(gf.network.connect)] + [
        (("machines", n, "connect", i), c) for n, m in gf.machines.items() for i, c in enumerate(m.connect or [])
    ]
    for where, ep_text in conns:
        if ep_text.split("#", 1)[0].endswith(":" + AUTO_PORT):
            ck.add(
                where,
                f"{ep_text}: port 'auto' works only in listen",
                "connect needs the port the other side listens on",
            )
    if gf.network.run is not None:
        from .transport import check_run_name

        try:
            check_run_name(gf.network.run)
        except ValueError as e:
            ck.add(("network", "run"), str(e))
    if ck.problems:
        raise GraphError(ck.ordered())
    return GraphSpec(
        name=gf.name,
        path=path,
        source_text=text,
        file=gf,
        nodes=specs,
        clock_mode=clock_mode,
        clock_source=clock_source,
    )


def _apply_overrides(ck: _Checker, nodes_f: list[tuple[int, NodeFile]], overrides: list[str]) -> None:
    by_id = {n.id: n for _, n in nodes_f}
    for ov in overrides:
        key, eq, value = ov.partition("=")
        node_id, _, param = key.partition(".")
        if not eq or not param:
            ck.problems.append(f"--set {ov}: expected node.param=value")
            continue
        if node_id not in by_id:
            ck.problems.append(f"--set {ov}: no node {node_id!r} (nodes: {', '.join(sorted(by_id))})")
            continue
        try:
            val = yaml.safe_load(value)
        except yaml.YAMLError:
            val = value
        d = by_id[node_id].params = dict(by_id[node_id].params)
        parts = param.split(".")
        for p in parts[:-1]:
            d[p] = dict(d.get(p) or {})
            d = d[p]
        d[parts[-1]] = val


def _check_nodes(
    ck: _Checker, gf: GraphFile, nodes_f: list[tuple[int, NodeFile]], import_operators: bool
) -> list[NodeSpec]:
    seen: dict[str, int] = {}
    classes: dict[str, type | None] = {}
    specs: list[NodeSpec] = []
    machines = list(gf.machines)
    for i, nf in nodes_f:
        p = ("nodes", i)
        if not ID_RE.match(nf.id) or nf.id in ("timer", EXTERNAL):
            ck.add(
                p + ("id",),
                f"invalid node id {nf.id!r}",
                "letters, digits, '_' and '-', starting with a letter; not 'timer' or 'external'",
            )
        if nf.id in seen:
            ck.add(p + ("id",), f"duplicate node id {nf.id!r}", f"first defined at nodes[{seen[nf.id]}]")
        seen.setdefault(nf.id, i)
        if (nf.operator is None) == (nf.command is None):
            ck.add(p, "a node needs exactly one of 'operator' or 'command'", "operator: package.module:Class")
        machine = nf.machine
        if machine is not None and machine not in gf.machines:
            ck.add(
                p + ("machine",),
                f"machine {machine!r} is not declared",
                "declared: " + ", ".join(machines) if machines else "add it under 'machines:'",
            )
        if machine is None and machines:
            machine = machines[0]
        cls: Any = None  # the operator class (duck-typed: Params, inputs, outputs)
        if nf.operator is not None and not re.match(r"^[\w.]+:[\w.]+$", nf.operator):
            ck.add(
                p + ("operator",),
                f"operator {nf.operator!r} is not of the form package.module:Class",
                "e.g. atlas_flow.examples:Counter",
            )
        elif nf.operator is not None and import_operators:
            try:
                cls = _import_operator(nf.operator)
                from .operator import Operator

                if not (isinstance(cls, type) and issubclass(cls, Operator)):
                    ck.add(
                        p + ("operator",),
                        f"{nf.operator} is not an Operator subclass",
                        "an operator class derives from atlas_flow.operator:Operator",
                    )
                    cls = None
            except Exception as e:  # any import-time failure is the user's problem to see, not a traceback
                ck.add(
                    p + ("operator",),
                    f"cannot import operator {nf.operator!r}: {type(e).__name__}: {e}",
                    "expected 'package.module:Class' importable from this environment",
                )
        classes[nf.id] = cls
        params = dict(nf.params)
        if cls is not None:
            params_struct = ck.convert(
                params,
                cls.Params,
                p + ("params",),
                unknown=f"unknown parameter {{key!r}} of {cls.__name__}",
                allowed="parameters: ",
            )
            if params_struct is not None:
                params = msgspec.to_builtins(params_struct)
        inputs: dict[str, Input] = {}
        for name, src in nf.inputs.items():
            if isinstance(src, str):
                inp = Input(name=name, source=src)
            else:
                q = src.queue or QueueSpec()
                inp = Input(
                    name=name,
                    source=src.source,
                    policy=q.policy,
                    size=q.size,
                    latched=src.latched,
                    feedback=src.feedback,
                )
                if q.size < 1:
                    ck.add(p + ("inputs", name, "queue", "size"), f"queue size must be >= 1, got {q.size}")
            if cls is not None and cls.inputs and name not in cls.inputs:
                ck.add(
                    p + ("inputs", name),
                    f"{cls.__name__} has no input {name!r}",
                    "inputs: " + ", ".join(sorted(cls.inputs)),
                    key=True,
                )
            inputs[name] = inp
        outputs = list(nf.outputs)
        if cls is not None:
            for j, o in enumerate(outputs):
                if o not in cls.outputs:
                    ck.add(
                        p + ("outputs", j),
                        f"{cls.__name__} does not declare output {o!r}",
                        "outputs: " + ", ".join(sorted(cls.outputs)),
                    )
            outputs = list(cls.outputs)
        spec = NodeSpec(
            id=nf.id,
            operator=nf.operator,
            command=nf.command,
            machine=machine,
            params=params,
            inputs=inputs,
            outputs=outputs,
            restart=nf.restart,
            required=nf.required,
            ends_graph=nf.ends_graph,
            env=dict(nf.env),
        )
        if cls is not None:
            spec.output_types = {o: _type_label(t) for o, t in cls.outputs.items()}
            spec.input_types = {n: _type_label(t) for n, t in cls.inputs.items()}
            spec.latched_outputs = sorted(getattr(cls, "latched", ()) or ())
        specs.append(spec)

    by_id = {s.id: s for s in specs}
    index = {nf.id: i for i, nf in nodes_f}
    for s in specs:
        p = ("nodes", index[s.id])
        for name, inp in s.inputs.items():
            ip = p + ("inputs", name)
            if inp.source.startswith("timer/"):
                if inp.timer_period_ns is None or inp.timer_period_ns <= 0:
                    ck.add(ip, f"bad timer source {inp.source!r}", "timer/hz/N or timer/ms/N with N > 0")
                elif s.input_types.get(name) not in (None, type_name(Tick), type_name(Message)):
                    ck.add(
                        ip,
                        f"a timer delivers {type_name(Tick)} but input {name!r} expects {s.input_types[name]}",
                        "connect a node output of that type",
                    )
                continue
            node, out = inp.node_output
            if node == EXTERNAL:  # published from outside the graph (CLI, another program)
                if not ID_RE.match(out):
                    ck.add(ip, f"bad external source {inp.source!r}", "external/NAME")
                continue
            if not node or not out or "/" in out:
                ck.add(ip, f"bad source {inp.source!r}", "node/output, external/NAME or timer/hz/N")
                continue
            prod = by_id.get(node)
            if prod is None:
                ck.add(ip, f"source {inp.source!r} names no node {node!r}", "nodes: " + ", ".join(sorted(by_id)))
                continue
            if out not in prod.outputs and (prod.outputs or prod.operator):
                ck.add(
                    ip,
                    f"node {node!r} has no output {out!r}",
                    "outputs: " + ", ".join(prod.outputs) if prod.outputs else "it declares no outputs",
                )
                continue
            want = s.input_types.get(name)
            got = prod.output_types.get(out)
            if want and got and want != got and want != type_name(Message):
                same = [f"{q.id}/{o}" for q in specs for o, t in q.output_types.items() if t == want]
                ck.add(
                    ip,
                    f"type mismatch: {inp.source} publishes {got} but input {name!r} expects {want}",
                    "outputs of that type: " + ", ".join(same) if same else "no output in this graph publishes it",
                )
            if inp.latched and out not in prod.latched_outputs:
                prod.latched_outputs.append(out)
    if len(seen) == len(specs):  # with duplicate ids the edges are ambiguous
        _check_cycles(ck, specs, index)
    return specs


def _check_cycles(ck: _Checker, specs: list[NodeSpec], index: dict[str, int]) -> None:
    edges: dict[str, set[str]] = {s.id: set() for s in specs}
    for s in specs:
        for inp in s.inputs.values():
            if inp.source.startswith("timer/") or inp.latched or inp.feedback:
                continue
            node, _ = inp.node_output
            if node in edges:
                edges[node].add(s.id)
    color: dict[str, int] = {}
    stack: list[str] = []

    def visit(u: str) -> list[str] | None:
        color[u] = 1
        stack.append(u)
        for v in sorted(edges[u]):
            if color.get(v) == 1:
                return stack[stack.index(v) :] + [v]
            if not color.get(v):
                c = visit(v)
                if c:
                    return c
        stack.pop()
        color[u] = 2
        return None

    for s in specs:
        if not color.get(s.id):
            cyc = visit(s.id)
            if cyc:
                ck.add(
                    ("nodes", index[cyc[1]], "inputs"),
                    "cycle without a latched or feedback edge: " + " -> ".join(cyc),
                    "mark one input on the loop 'latched: true' or 'feedback: true'",
                )
                return


def _check_clock(ck: _Checker, gf: GraphFile, specs: list[NodeSpec]) -> tuple[str, str | None]:
    from .messages import Clock

    c = gf.clock
    mode, source = (c, None) if isinstance(c, str) else (c.mode, c.source)
    if mode == "wall":
        return mode, None
    clock_name = type_name(Clock)
    if source is None:
        cands = [f"{s.id}/{o}" for s in specs for o, t in s.output_types.items() if t == clock_name]
        if len(cands) != 1:
            ck.add(
                ("clock",),
                f"a sim clock needs one source publishing {clock_name}",
                "clock: {mode: sim, source: node/output}" + (f"; candidates: {', '.join(cands)}" if cands else ""),
            )
            return mode, None
        source = cands[0]
    node, _, out = source.partition("/")
    prod = next((s for s in specs if s.id == node), None)
    if prod is None or (prod.outputs and out not in prod.outputs):
        ck.add(("clock", "source"), f"clock source {source!r} is not an output of any node")
    return mode, source


def graph_schema() -> dict:
    return msgspec.json.schema(GraphFile)


# ---------------------------------------------------------------- network endpoints per process


def _local(ep: str) -> str:
    """An endpoint a process on the same machine can connect to (0.0.0.0 -> 127.0.0.1)."""
    proto, _, addr = ep.partition("/")
    host, _, port = addr.rpartition(":")
    if host in ("0.0.0.0", "[::]", ""):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def _ephemeral(ep: str) -> str:
    proto, _, addr = ep.partition("/")
    host, _, _ = addr.rpartition(":")
    return f"{proto}/{host}:0"


def _tls_config(net: TlsSpec | None, machine: TlsSpec | None = None, base_dir: str = "") -> dict | None:
    """zenoh's ``transport/link/tls`` keys from the network's TLS settings overridden by the
    machine's. Raises ``ValueError`` when the merged settings cannot work."""
    if net is None and machine is None:
        return None

    def pick(name: str) -> Any:
        v = getattr(machine, name, None) if machine is not None else None
        return v if v is not None else getattr(net, name, None)

    def path(p: str | None) -> str | None:
        return p if p is None or os.path.isabs(p) else os.path.normpath(os.path.join(base_dir, p))

    ca, cert, key = path(pick("root_ca_certificate")), path(pick("certificate")), path(pick("private_key"))
    mutual = pick("mutual") is not False
    if ca is None:
        raise ValueError("tls: root_ca_certificate is not set (network.tls or machines.NAME.tls)")
    if (cert is None) != (key is None):
        raise ValueError("tls: certificate and private_key go together")
    if mutual and cert is None:
        raise ValueError("tls: mutual TLS needs this machine's certificate and private_key")
    out: dict[str, Any] = {
        "root_ca_certificate": ca,
        "enable_mtls": mutual,
        "verify_name_on_connect": pick("verify_name_on_connect") is not False,
    }
    if cert and key:
        out.update(listen_certificate=cert, listen_private_key=key, connect_certificate=cert, connect_private_key=key)
    return out


def make_run_id(name: str) -> str:
    """A new run id: graph name, start time, launcher pid (also the run directory's name)."""
    import time

    return f"{name}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"


def run_of(spec: GraphSpec, machine: str | None = None) -> str:
    """The run of ``spec`` in this process, chosen on first use: the graph file's
    ``network.run``; for one machine of a split graph the graph's name (so that the machines
    meet); else a new run id."""
    if spec.run is None:
        split = machine is not None and len({n.machine for n in spec.nodes}) > 1
        spec.run = spec.file.network.run or (spec.name if split else make_run_id(spec.name))
    return spec.run


def join_run(
    spec: GraphSpec,
    machine: str | None = None,
    connect: list[str] | None = None,
    run: str | None = None,
    wait_s: float = 5.0,
) -> str:
    """For a tool of a graph that runs elsewhere: make ``spec``'s endpoints open in run ``run``,
    or in the one live run of the graph they reach. Raises ``transport.RunNotFound`` (none or
    several; the message says which) or ValueError (a bad name)."""
    from .transport import check_run_name, find_run

    if run is None:
        run = find_run(endpoints_for(spec, machine, role="tool", connect=connect), spec.name, wait_s)
    spec.run = check_run_name(run)
    return run


def _listen_of(spec: GraphSpec, machine: str | None) -> tuple[list[str], tuple[str, ...]]:
    """The listen endpoints this machine's launcher uses (the list itself) and their field."""
    m = spec.file.machines.get(machine) if machine else None
    if m is not None and m.listen is not None and machine:
        return m.listen, ("machines", machine, "listen")
    return spec.file.network.listen, ("network", "listen")


AUTO_PORT = "auto"


def resolve_auto_ports(spec: GraphSpec, machine: str | None = None) -> list[str]:
    """Give each listen endpoint of this machine written with port ``auto`` (e.g.
    ``tcp/127.0.0.1:auto``) a port that is free now, in ``spec`` itself (so every process this
    spec starts uses it); returns the endpoints so chosen."""
    import socket

    eps, _ = _listen_of(spec, machine)
    chosen = []
    for i, ep in enumerate(eps):
        proto, _, addr = ep.partition("/")
        addr, sep, tail = addr.partition("#")
        host, _, port = addr.rpartition(":")
        if port != AUTO_PORT:
            continue
        h = host.strip("[]") or "0.0.0.0"
        typ = socket.SOCK_DGRAM if proto in ("udp", "quic") else socket.SOCK_STREAM
        with socket.socket(socket.AF_INET6 if ":" in h else socket.AF_INET, typ) as s:
            s.bind((h, 0))
            eps[i] = f"{proto}/{host}:{s.getsockname()[1]}{sep}{tail}"
        chosen.append(eps[i])
    return chosen


def _listen_problems(spec: GraphSpec, machine: str | None) -> list[tuple[tuple, str, str]]:
    """(field path, endpoint, why) for each TCP/UDP listen endpoint of this machine that
    cannot be bound now (a port taken by another process, an address not on this host)."""
    import socket

    eps, path = _listen_of(spec, machine)
    out = []
    for i, ep in enumerate(eps):
        proto, _, addr = ep.partition("/")
        addr = addr.split("#", 1)[0]
        host, _, port = addr.rpartition(":")
        kind = {
            "tcp": socket.SOCK_STREAM,
            "tls": socket.SOCK_STREAM,
            "udp": socket.SOCK_DGRAM,
            "quic": socket.SOCK_DGRAM,
        }
        if proto not in kind or not port.isdigit() or int(port) == 0:
            continue
        host = host.strip("[]") or "0.0.0.0"
        try:
            infos = socket.getaddrinfo(host, int(port), type=kind[proto])
        except OSError:
            continue  # zenoh names the bad address itself
        fam, typ, _, _, sa = infos[0]
        s = socket.socket(fam, typ)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as zenoh: TIME_WAIT is no clash
            s.bind(sa)
        except OSError as e:
            import errno

            why = (
                f"port {port} on {host} is already in use (another run of this graph, or another program)"
                if e.errno == errno.EADDRINUSE
                else f"cannot listen on {host}:{port}: {e.strerror}"
            )
            out.append(((*path, i), ep, why))
        finally:
            s.close()
    return out


def check_listen_free(spec: GraphSpec, machine: str | None = None) -> list[str]:
    """One line per listen endpoint of this machine that is taken, as ``FILE:LINE:COL: field:
    what (hint)``; empty when all can be bound."""
    probs = _listen_problems(spec, machine)
    if not probs:
        return []
    ck = _Checker(spec.path, spec.source_text)
    try:
        ck.pos = _Positions(yaml.compose(spec.source_text))
    except yaml.YAMLError:
        pass
    for path, ep, why in probs:
        ck.add(path, f"{ep}: {why}", "stop the other run, or choose another port")
    return ck.ordered()


def endpoints_for(spec: GraphSpec, machine: str | None = None, role: str = "tool", connect: list[str] | None = None):
    """zenoh endpoints of one process of this graph.

    - ``launcher``: listens on the machine's (or the network's) ``listen`` and connects to its
      ``connect`` endpoints; it is the rendezvous of that machine's operators.
    - ``node``: connects to its launcher and listens on an ephemeral port of the same host, so
      operators on one machine link directly (gossip) and get shared memory.
    - ``tool`` (CLI, recorder, replay): like a node, or to ``connect`` when given.

    Every one of them opens in the key space of the spec's run (:func:`run_of`).
    """
    from .transport import Endpoints, run_namespace

    ns = run_namespace(run_of(spec, machine))

    net = spec.file.network
    m = spec.file.machines.get(machine) if machine else None
    listen = list(m.listen) if m and m.listen is not None else list(net.listen)
    conn = list(m.connect) if m and m.connect is not None else list(net.connect)
    base = os.path.dirname(os.path.abspath(spec.path)) if os.path.isfile(spec.path) else ""
    tls = _tls_config(net.tls, m.tls if m else None, base)
    acl = m.access_control if m and m.access_control else net.access_control
    extra = dict(net.zenoh)
    if role == "launcher":
        return Endpoints(
            mode=net.mode,
            listen=listen,
            connect=conn,
            multicast=net.multicast,
            tls=tls,
            access_control=acl,
            extra=extra,
            namespace=ns,
        )
    targets = connect if connect else [_local(e) for e in listen]
    own = [_ephemeral(e) for e in listen] if role == "node" else []
    mode = "peer" if net.mode != "client" else "client"
    # nodes listen too (peers on other machines link to them directly), so they enforce the
    # access control as their launcher does; tools only connect out
    return Endpoints(
        mode=mode,
        listen=own,
        connect=targets,
        multicast=net.multicast,
        tls=tls,
        access_control=acl if role == "node" else None,
        extra=extra,
        namespace=ns,
    )
