"""What a recording can stand in for, and whether it fits a graph (no zenoh, no processes).

- :func:`replace_candidates`: the nodes a recording can replace (``--replace``): those all of
  whose consumed outputs (outputs another node reads, and the graph clock if it is theirs)
  were recorded. Used by ``atlas-flow info`` and by replay's own check.
- :func:`missing_outputs`: for ``--replace NODE``, which consumed outputs the recording lacks.
- :func:`graph_mismatches`: a recording of another graph or another version: operators,
  message schemas, parameters that differ from the graph being replayed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

import yaml


@dataclass
class GraphShape:
    """The parts of a graph that replay cares about: node -> operator, params, input sources."""

    name: str
    clock_source: str | None
    operators: dict[str, str | None] = field(default_factory=dict)
    params: dict[str, dict] = field(default_factory=dict)
    sources: dict[str, dict[str, str]] = field(default_factory=dict)  # node -> input -> "node/output"

    @classmethod
    def of_spec(cls, spec: Any) -> "GraphShape":
        g = cls(spec.name, spec.clock_source if spec.clock_mode == "sim" else None)
        for n in spec.nodes:
            g.operators[n.id] = n.operator
            g.params[n.id] = dict(n.params or {})
            g.sources[n.id] = {i.name: i.source for i in n.inputs.values()}
        return g

    @classmethod
    def of_text(cls, text: str) -> "GraphShape | None":
        """From a recorded graph file's text (None when it is not a readable graph)."""
        try:
            raw = yaml.safe_load(text)
        except yaml.YAMLError:
            return None
        if not isinstance(raw, dict) or not isinstance(raw.get("nodes"), list):
            return None
        clock = raw.get("clock")
        src = clock.get("source") if isinstance(clock, dict) and clock.get("mode") == "sim" else None
        g = cls(str(raw.get("name", "")), src)
        for n in raw["nodes"]:
            if not isinstance(n, dict) or "id" not in n:
                continue
            nid = str(n["id"])
            g.operators[nid] = n.get("operator")
            g.params[nid] = n.get("params") if isinstance(n.get("params"), dict) else {}
            ins = n.get("inputs") if isinstance(n.get("inputs"), dict) else {}
            g.sources[nid] = {k: (v.get("source", "") if isinstance(v, dict) else str(v)) for k, v in ins.items()}
        return g

    def consumed_outputs(self, node: str) -> dict[str, list[str]]:
        """``node/output`` of ``node`` that another node reads -> the readers (``node.input``)."""
        out: dict[str, list[str]] = {}
        for other, ins in self.sources.items():
            if other == node:
                continue
            for name, src in ins.items():
                if src.partition("/")[0] == node:
                    out.setdefault(src, []).append(f"{other}.{name}")
        if self.clock_source and self.clock_source.partition("/")[0] == node:
            out.setdefault(self.clock_source, []).append("the graph clock")
        return out


def _topics(recorded_keys: Iterable[str]) -> set[str]:
    """``node/output`` of recorded ``atlas/<graph>/node/output`` keys."""
    out = set()
    for k in recorded_keys:
        parts = k.split("/")
        out.add("/".join(parts[2:]) if len(parts) >= 4 and parts[0] == "atlas" else k)
    return out


def recorded_patterns(run: dict | None) -> Callable[[str], bool] | None:
    """Whether the recorder was told to record ``node/output`` (from the recording's metadata);
    None when the recording does not say. A topic it was told to record but does not hold was
    never sent in that run (e.g. a collisions topic of a run without collisions)."""
    if not run or not run.get("topics"):
        return None
    from .record import TopicFilter

    flt = TopicFilter("atlas/_g", [p for p in run["topics"].split(",") if p])
    return lambda topic: flt(f"atlas/_g/{topic}")


def missing_outputs(
    graph: GraphShape, node: str, recorded_keys: Iterable[str], covered: Callable[[str], bool] | None = None
) -> dict[str, list[str]]:
    """Consumed outputs of ``node`` the recording lacks (not counting those it was told to
    record, per ``covered``: they were never sent)."""
    have = _topics(recorded_keys)
    return {
        t: r
        for t, r in graph.consumed_outputs(node).items()
        if t not in have and not (covered is not None and covered(t))
    }


@dataclass
class Candidate:
    node: str
    consumed: list[str]
    missing: list[str]

    @property
    def ok(self) -> bool:
        return bool(self.consumed) and not self.missing


def replace_candidates(
    graph: GraphShape, recorded_keys: Iterable[str], covered: Callable[[str], bool] | None = None
) -> list[Candidate]:
    """Every node that has consumed outputs, with those the recording lacks."""
    keys = list(recorded_keys)
    out = []
    for n in graph.sources:
        consumed = sorted(graph.consumed_outputs(n))
        if consumed:
            out.append(Candidate(n, consumed, sorted(missing_outputs(graph, n, keys, covered))))
    return out


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict):
            out.update(_flat(v, key))
        else:
            out[key] = v
    return out


def param_differences(recorded: dict, now: dict, limit: int = 8) -> list[str]:
    """Parameters set on both sides to different values (a parameter only one side has is a
    default of another operator version: not reported)."""
    a, b = _flat(json.loads(json.dumps(recorded, default=str))), _flat(json.loads(json.dumps(now, default=str)))
    diffs = [f"{k}: recorded {a[k]!r}, graph {b[k]!r}" for k in sorted(set(a) & set(b)) if a[k] != b[k]]
    return diffs[:limit] + ([f"... {len(diffs) - limit} more"] if len(diffs) > limit else [])


def graph_mismatches(
    graph: GraphShape,
    *,
    recorded_operators: dict[str, str],
    recorded_params: dict[str, dict],
    channel_types: dict[str, tuple[str, str]],
    expected_types: dict[str, tuple[str, str]],
    recorded_version: str = "",
    version: str = "",
) -> tuple[list[str], list[str]]:
    """(errors, warnings). ``recorded_operators``/``recorded_params``: per node, as the recorded
    run had them (from its traces). ``channel_types``/``expected_types``: ``node/output`` ->
    (type name, schema hash) in the recording and in this graph's operators."""
    errors, warnings = [], []
    for n, op in sorted(recorded_operators.items()):
        if n in graph.operators and op and graph.operators[n] and op != graph.operators[n]:
            errors.append(f"node {n}: recorded with operator {op}, the graph has {graph.operators[n]}")
    for t, (name, h) in sorted(channel_types.items()):
        want = expected_types.get(t)
        if want is None or not want[0] or not name:
            continue
        if want[0] != name:
            errors.append(f"{t}: recorded as {name}, this graph's {t.partition('/')[0]} sends {want[0]}")
        elif h and want[1] and h != want[1]:
            errors.append(f"{t}: {name} has another schema in the recording ({h}) than in this version ({want[1]})")
    for n, p in sorted(recorded_params.items()):
        if n in graph.params:
            d = param_differences(p, graph.params[n])
            if d:
                warnings.append(
                    f"node {n} runs with other params than recorded ({'; '.join(d)}); "
                    f"pass --set {n}.PARAM=VALUE to replay what was recorded"
                )
    if recorded_version and version and recorded_version != version:
        warnings.append(f"recorded by atlas-flow {recorded_version}, replaying with {version}")
    return errors, warnings
