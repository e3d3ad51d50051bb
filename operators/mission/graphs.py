"""Mission graph files for tools and tests: load one with overrides, on ports of its own.

Several missions on one machine (a benchmark next to a test run, two people's runs) must not
share zenoh ports: a launcher that cannot listen fails, and one that connects to another graph's
port mixes the two graphs. :func:`fresh_ports` rewrites every ``tcp/HOST:PORT`` endpoint of a
graph's text to a free port, the same port wherever the same number appeared, so the endpoints
of a multi-machine graph still meet (the robot's ``connect`` goes where the gpu ``listen``s).
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from atlas_flow.graph import GraphSpec, parse_graph
from atlas_flow.graph_network import free_port

_ENDPOINT = re.compile(r"\b((?:tcp|udp|tls|quic)/[A-Za-z0-9_.\-]+|(?:tcp|udp|tls|quic)/\[[0-9a-fA-F:]+\]):(\d{2,5})\b")


def fresh_ports(text: str, ports: dict[int, int] | None = None) -> tuple[str, dict[int, int]]:
    """``text`` with each endpoint port replaced by a free one; returns (text, old -> new).

    Port 0 (an ephemeral port already) is kept. Pass ``ports`` to reuse a mapping."""
    mapping = dict(ports or {})

    def sub(m: re.Match) -> str:
        old = int(m.group(2))
        if old == 0:
            return m.group(0)
        if old not in mapping:
            new = free_port()
            while new in mapping.values():
                new = free_port()
            mapping[old] = new
        return f"{m.group(1)}:{mapping[old]}"

    return _ENDPOINT.sub(sub, text), mapping


def load_mission_graph(path: str | os.PathLike, overrides: list[str] | None = None, *,
                       own_ports: bool = False, write_to: str | os.PathLike | None = None) -> GraphSpec:
    """Parse a graph file with ``--set``-style overrides (``node.param=value``).

    ``own_ports``: move the graph to free ports first (see :func:`fresh_ports`). ``write_to``: also
    write the (rewritten) text there and parse it from that path, so that ``atlas-flow run`` in
    another process (a second launcher, ``atlas-flow task -g``) sees the same ports."""
    src = Path(path)
    text = src.read_text()
    if own_ports:
        text, _ = fresh_ports(text)
    where = str(src)
    if write_to is not None:
        Path(write_to).write_text(text)
        where = str(write_to)
    return parse_graph(text, where, overrides or [])


def world_overrides(world: str, seed: int, scale: float | None = None,
                    nodes: tuple[str, ...] = ("mission", "sim")) -> list[str]:
    """Overrides that put the sim and the mission node (its ground truth) in the same world."""
    out = []
    for n in nodes:
        out += [f"{n}.world={world}", f"{n}.seed={seed}"]
        if scale is not None:
            out.append(f"{n}.scale={scale}")
    return out


# Sensing presets for a mission graph (``atlas-flow mission --preset``, ``tools/eval_paper.py``).
# The graphs' own settings are the honest ones (drifting odometry with loop closures, stereo-like
# depth, the default encoder); ``oracle`` is the upper bound: ground-truth poses, clean depth and
# the simulator's labels as the semantic sensor. Each is also a plain ``--set`` away.
PRESETS: dict[str, list[str]] = {
    "honest": [],
    "oracle": ["sim.drift=false", "sim.stereo_depth=false", "encoder.backend=sim-labels"],
}


def preset_overrides(name: str | None) -> list[str]:
    """The ``--set`` overrides of a sensing preset (none for ``None``)."""
    if not name:
        return []
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r} (presets: {', '.join(PRESETS)})")
    return list(PRESETS[name])
