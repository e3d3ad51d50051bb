"""Property tests of the graph parser: any text gives a graph or a GraphError whose problems
point into the file (never a traceback), valid generated graphs parse to the topology they
were built with, and the per-process network settings follow the documented rules."""
from __future__ import annotations

import copy
import os
import re

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from atlas_flow.graph import GraphError, GraphSpec, TlsSpec, _tls_config, endpoints_for, parse_graph

SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
PROBLEM = re.compile(r"^(?P<file>[^:]+):(?P<line>\d+):(?P<col>\d+): \S.*")
OPERATORS = ["atlas_flow.examples:Counter", "atlas_flow.examples:Scale", "atlas_flow.examples:Sum",
             "atlas_flow.examples:Collect", "atlas_flow.examples:Nope", "no.such.module:X", "not-a-ref"]


def check_outcome(text: str, path: str = "g.yaml", import_operators: bool = True, overrides=None):
    """Parse; a GraphError must list problems that point at a place in the file."""
    try:
        spec = parse_graph(text, path, overrides, import_operators=import_operators)
    except GraphError as e:
        assert e.problems, "a GraphError without problems"
        n_lines = text.count("\n") + 2
        for p in e.problems:
            m = PROBLEM.match(p)
            if p.startswith("--set"):
                continue
            assert m and m.group("file") == path, p
            assert 1 <= int(m.group("line")) <= n_lines, (p, n_lines)
        return None
    assert isinstance(spec, GraphSpec)
    return spec


scalars = st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=False) | st.text(max_size=8)
yamlish = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                       | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=25)


@SETTINGS
@given(text=st.text(max_size=300))
def test_any_text_gives_a_graph_or_located_problems(text):
    check_outcome(text, import_operators=False)


@SETTINGS
@given(doc=yamlish)
def test_any_yaml_document_gives_a_graph_or_located_problems(doc):
    check_outcome(yaml.safe_dump(doc), import_operators=False)


def base_graph() -> dict:
    return {
        "name": "g",
        "network": {"mode": "peer", "listen": ["tcp/127.0.0.1:7447"]},
        "nodes": [
            {"id": "a", "operator": "atlas_flow.examples:Counter", "inputs": {"tick": "timer/hz/10"}},
            {"id": "b", "operator": "atlas_flow.examples:Scale", "params": {"factor": 3}, "inputs": {"x": "a/value"}},
            {"id": "c", "operator": "atlas_flow.examples:Collect",
             "inputs": {"x": {"source": "b/y", "queue": {"policy": "fifo", "size": 4}}}},
        ],
    }


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated_graphs(draw):
    g = base_graph()
    paths = [p for p in _paths(g) if p]
    path = draw(st.sampled_from(paths))
    parent = g
    for k in path[:-1]:
        parent = parent[k]
    kind = draw(st.sampled_from(["replace", "delete", "unknown-key", "operator", "duplicate-id", "source"]))
    if kind == "replace":
        parent[path[-1]] = draw(yamlish)
    elif kind == "delete":
        del parent[path[-1]]
    elif kind == "unknown-key":
        target = parent[path[-1]] if isinstance(parent[path[-1]], dict) else parent
        if isinstance(target, dict):
            target[draw(st.sampled_from(["speling", "colour", "extra"]))] = draw(scalars)
    elif kind == "operator":
        g["nodes"][draw(st.integers(0, 2))]["operator"] = draw(st.sampled_from(OPERATORS))
    elif kind == "duplicate-id":
        g["nodes"][2]["id"] = g["nodes"][draw(st.integers(0, 1))]["id"]
    else:
        g["nodes"][2]["inputs"]["x"] = draw(st.sampled_from(["b/nope", "zz/y", "b", "timer/hz/0", "timer/xx/1",
                                                             "external/ok", "external/", "b/y/z"]))
    return g


@SETTINGS
@given(g=mutated_graphs())
def test_mutated_graphs_give_a_graph_or_located_problems(g):
    check_outcome(yaml.safe_dump(g, sort_keys=False))


@SETTINGS
@given(sets=st.lists(st.text(max_size=20), max_size=3))
def test_overrides_never_crash(sets):
    check_outcome(yaml.safe_dump(base_graph(), sort_keys=False), overrides=sets)


def test_unknown_key_is_named_where_it_is():
    g = base_graph()
    g["nodes"][1]["speling"] = 1
    text = yaml.safe_dump(g, sort_keys=False)
    with pytest.raises(GraphError) as e:
        parse_graph(text, "g.yaml")
    line = next(i + 1 for i, ln in enumerate(text.splitlines()) if "speling" in ln)
    assert any(p.startswith(f"g.yaml:{line}:") and "speling" in p for p in e.value.problems), e.value.problems


ids = st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True).filter(lambda s: s not in ("timer", "external"))


@SETTINGS
@given(names=st.lists(ids, min_size=1, max_size=6, unique=True), hz=st.integers(1, 100),
       factors=st.lists(st.floats(-10, 10, allow_nan=False), min_size=6, max_size=6))
def test_generated_chains_parse_to_their_topology(names, hz, factors):
    nodes = [{"id": names[0], "operator": "atlas_flow.examples:Counter", "inputs": {"tick": f"timer/hz/{hz}"}}]
    prev = f"{names[0]}/value"
    for n, f in zip(names[1:], factors):
        nodes.append({"id": n, "operator": "atlas_flow.examples:Scale", "params": {"factor": f}, "inputs": {"x": prev}})
        prev = f"{n}/y"
    spec = check_outcome(yaml.safe_dump({"name": "chain", "nodes": nodes}))
    assert spec is not None and [n.id for n in spec.nodes] == names
    for a, b in zip(names, names[1:]):
        out = "value" if a == names[0] else "y"
        assert spec.consumers(f"{a}/{out}") == [(b, "x")]
    assert spec.node(names[0]).inputs["tick"].timer_period_ns == int(1e9 / hz)


hosts = st.sampled_from(["127.0.0.1", "0.0.0.0", "10.77.1.1", "192.168.4.20"])
protos = st.sampled_from(["tcp", "tls"])


@SETTINGS
@given(proto=protos, host=hosts, port=st.integers(1024, 65535), peer=hosts)
def test_node_endpoints_follow_their_launcher(proto, host, port, peer):
    """A node connects to its launcher (0.0.0.0 reached as 127.0.0.1) and listens on an
    ephemeral port of the same host; the launcher listens and connects as the file says."""
    tls = {"root_ca_certificate": "ca.pem", "certificate": "m.pem", "private_key": "m.key"} if proto == "tls" else None
    g = {"name": "n", "nodes": [{"id": "a", "operator": "atlas_flow.examples:Counter", "machine": "m",
                                 "inputs": {"tick": "timer/hz/1"}}],
         "network": {"tls": tls} if tls else {},
         "machines": {"m": {"listen": [f"{proto}/{host}:{port}"], "connect": [f"{proto}/{peer}:7447"]}}}
    spec = parse_graph(yaml.safe_dump(g), "n.yaml")
    launcher, node = endpoints_for(spec, "m", "launcher"), endpoints_for(spec, "m", "node")
    assert launcher.listen == [f"{proto}/{host}:{port}"] and launcher.connect == [f"{proto}/{peer}:7447"]
    local = "127.0.0.1" if host == "0.0.0.0" else host
    assert node.connect == [f"{proto}/{local}:{port}"]
    assert node.listen == [f"{proto}/{host}:0"]
    assert node.multicast is False and launcher.multicast is False
    assert (node.tls is None) == (proto == "tcp")


paths_ = st.one_of(st.none(), st.sampled_from(["a.pem", "/abs/b.pem", "sub/c.pem"]))


@SETTINGS
@given(net_ca=paths_, m_ca=paths_, net_cert=paths_, m_cert=paths_, mutual=st.sampled_from([None, True, False]),
       m_mutual=st.sampled_from([None, True, False]))
def test_machine_tls_overrides_network_tls(net_ca, m_ca, net_cert, m_cert, mutual, m_mutual):
    net = TlsSpec(root_ca_certificate=net_ca, certificate=net_cert, private_key=net_cert and "k.key",
                  mutual=mutual)
    mach = TlsSpec(root_ca_certificate=m_ca, certificate=m_cert, private_key=m_cert and "mk.key", mutual=m_mutual)
    base = "/graphs"
    try:
        out = _tls_config(net, mach, base)
    except ValueError as e:
        assert "tls:" in str(e)
        return
    ca = m_ca or net_ca
    assert out["root_ca_certificate"] == os.path.normpath(os.path.join(base, ca))
    cert = m_cert or net_cert
    if cert:
        assert out["connect_certificate"] == out["listen_certificate"] == os.path.normpath(os.path.join(base, cert))
    want_mutual = (m_mutual if m_mutual is not None else mutual) is not False
    assert out["enable_mtls"] is want_mutual


def test_tls_needs_a_ca_and_mutual_tls_needs_a_certificate():
    with pytest.raises(ValueError, match="root_ca_certificate"):
        _tls_config(TlsSpec(certificate="c.pem", private_key="c.key"))
    with pytest.raises(ValueError, match="mutual"):
        _tls_config(TlsSpec(root_ca_certificate="ca.pem"))
    assert _tls_config(TlsSpec(root_ca_certificate="ca.pem", mutual=False))["enable_mtls"] is False
    assert _tls_config(None, None) is None
    g = copy.deepcopy(base_graph())
    assert endpoints_for(parse_graph(yaml.safe_dump(g), "g.yaml"), None, "node").tls is None
