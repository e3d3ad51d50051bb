"""Graph files: YAML -> validated spec.

``load_graph(path)`` parses and checks a graph file and returns a :class:`GraphSpec`, or raises
:class:`GraphError` whose ``problems`` are lines of the form
``FILE:LINE:COL: path.to.field: what is wrong (what would be right)``.

This module is the entry; the work is in three parts, as dora-rs keeps its descriptor apart
from its validation:

- :mod:`atlas_flow.graph_spec`: the file format and the resolved spec (data only);
- :mod:`atlas_flow.graph_check`: YAML positions, the field-by-field conversion and every check;
- :mod:`atlas_flow.graph_network`: endpoints, TLS, access control, runs and listen ports.

The names the rest of the project imports from here are re-exported below.
"""

from __future__ import annotations

import os

import yaml

from .graph_check import Checker, Positions, apply_overrides, check_clock, check_network, check_nodes, kind_of
from .graph_check import import_operator as _import_operator  # the name atlas_flow.runner imports
from .graph_network import check_listen_free, endpoints_for, join_run, make_run_id, resolve_auto_ports, run_of
from .graph_network import tls_config as _tls_config  # the name the parser's property tests import
from .graph_spec import GraphError, GraphFile, GraphSpec, NodeFile, NodeSpec, TlsSpec, graph_schema

__all__ = [
    "GraphError",
    "GraphSpec",
    "NodeSpec",
    "TlsSpec",
    "_import_operator",
    "_tls_config",
    "check_listen_free",
    "endpoints_for",
    "graph_schema",
    "join_run",
    "load_graph",
    "make_run_id",
    "parse_graph",
    "resolve_auto_ports",
    "run_of",
]


def load_graph(
    path: str | os.PathLike,
    overrides: list[str] | None = None,
    import_operators: bool = True,
    machine: str | None = None,
) -> GraphSpec:
    """Parse and validate a graph file. ``overrides`` are ``node.param=value`` strings
    (value parsed as YAML; dots go into nested params: ``mapper.pca.dim=12``). ``machine``: import
    (and check against their classes) only the operators of that machine's nodes, the ones its
    launcher runs; the other machines' launchers check theirs."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise GraphError([f"{path}:1:1: (file): cannot read: {e.strerror}"]) from None
    return parse_graph(text, path, overrides, import_operators, machine)


def parse_graph(
    text: str,
    path: str = "<graph>",
    overrides: list[str] | None = None,
    import_operators: bool = True,
    machine: str | None = None,
) -> GraphSpec:
    """Parse and validate graph text (``path`` names it in the problems); see :func:`load_graph`.
    ``import_operators=False`` skips what needs the operator classes (params, declared inputs
    and outputs, message types): for tools that only read a graph's shape."""
    ck = Checker(path, text)
    try:
        root = yaml.compose(text)
        raw = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line, col = (mark.line + 1, mark.column + 1) if mark else (1, 1)
        problem = getattr(e, "problem", None) or str(e)
        raise GraphError([f"{path}:{line}:{col}: (yaml): {problem} (check indentation and quoting)"]) from None
    ck.pos = Positions(root)
    if not isinstance(raw, dict):
        what = "the file is empty" if raw is None else f"expected a mapping, got {kind_of(raw)}"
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

    apply_overrides(ck, nodes_f, overrides or [])
    specs = check_nodes(ck, gf, nodes_f, import_operators, machine)
    clock_mode, clock_source = check_clock(ck, gf, specs)
    check_network(ck, gf)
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
