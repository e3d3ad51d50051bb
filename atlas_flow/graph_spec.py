"""Graph files, the data: the file format (msgspec structs, so ``atlas-flow schema`` is their JSON
schema) and the resolved spec the runtime works from (:class:`GraphSpec`, its nodes and inputs).

Nothing here reads a file or checks one: :mod:`atlas_flow.graph` parses, :mod:`atlas_flow.graph_check`
validates, :mod:`atlas_flow.graph_network` turns a spec into zenoh endpoints.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from typing import Any, Literal

import msgspec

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
    stall_warning_s: float = 5.0  # launcher reports a node silent/not reporting this long (0: off)


# ---------------------------------------------------------------- the resolved spec

TIMER_RE = re.compile(r"^timer/(hz|ms)/([0-9]+(?:\.[0-9]+)?)$")
ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")
EXTERNAL = "external"  # sources "external/NAME": key atlas/<graph>/external/NAME, fed from outside
# a listen endpoint's port written "auto" (tcp/127.0.0.1:auto): chosen free at launch
AUTO_PORT = "auto"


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


def graph_schema() -> dict:
    """The JSON schema of a graph file (``atlas-flow schema``)."""
    return msgspec.json.schema(GraphFile)
