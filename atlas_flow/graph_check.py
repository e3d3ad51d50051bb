"""Graph files, the checks: every problem as ``FILE:LINE:COL: path.to.field: what is wrong (what
would be right)``, several at once.

:class:`Checker` converts YAML to the file-format structs field by field and places each
problem at its YAML position; the check functions below it cover what the types cannot:
duplicate and bad node ids, operators that cannot be imported, params against the operator's
own Params struct, inputs and outputs the operator does not declare, dangling ``node/output``
and timer sources, producer/consumer message type mismatches, undeclared machines, cycles that
no latched or feedback edge breaks, the sim clock's source, and ``auto`` ports and run names of
the network section. :func:`atlas_flow.graph.parse_graph` runs them in order.
"""

from __future__ import annotations

import importlib
import re
import types
import typing
from typing import Any, Literal

import msgspec
import yaml

from .graph_spec import (
    AUTO_PORT,
    EXTERNAL,
    ID_RE,
    GraphFile,
    Input,
    NodeFile,
    NodeSpec,
    QueueSpec,
)
from .messages import Message, Tick, type_name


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


class Positions:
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


class Checker:
    def __init__(self, file: str, text: str) -> None:
        self.file = file
        self.text = text
        self.problems: list[str] = []
        self.pos = Positions(None)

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
            self.add(path, f"expected a mapping, got {kind_of(raw)}", "keys: " + ", ".join(_field_names(typ)))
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


def kind_of(v: Any) -> str:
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


def import_operator(ref: str) -> type:
    mod, _, cls = ref.partition(":")
    if not mod or not cls:
        raise ImportError(f"expected 'package.module:Class', got {ref!r}")
    obj: Any = importlib.import_module(mod)
    for part in cls.split("."):
        obj = getattr(obj, part)
    return obj


def _type_label(t: type) -> str:
    return type_name(t)


def apply_overrides(ck: Checker, nodes_f: list[tuple[int, NodeFile]], overrides: list[str]) -> None:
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


def check_nodes(
    ck: Checker,
    gf: GraphFile,
    nodes_f: list[tuple[int, NodeFile]],
    import_operators: bool,
    only_machine: str | None = None,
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
        elif nf.operator is not None and import_operators and only_machine in (None, machine):
            try:
                cls = import_operator(nf.operator)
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
            # outputs are known when the file declares them or the operator class was imported
            if out not in prod.outputs and (prod.outputs or classes.get(node) is not None):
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


def _check_cycles(ck: Checker, specs: list[NodeSpec], index: dict[str, int]) -> None:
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


def check_clock(ck: Checker, gf: GraphFile, specs: list[NodeSpec]) -> tuple[str, str | None]:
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


def check_network(ck: Checker, gf: GraphFile) -> None:
    """``auto`` ports only where this side listens; a run name the key space accepts."""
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
