"""Graph files, the network: the zenoh endpoints, TLS and access control of each process of a
graph (launcher, node, tool), the run whose key space they open in, and listen ports (``auto``
ones chosen, taken ones reported as graph-file problems).
"""

from __future__ import annotations

import os
from typing import Any

import yaml

from .graph_check import Checker, Positions
from .graph_spec import AUTO_PORT, GraphSpec, TlsSpec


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


def tls_config(net: TlsSpec | None, machine: TlsSpec | None = None, base_dir: str = "") -> dict | None:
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


def resolve_auto_ports(spec: GraphSpec, machine: str | None = None) -> list[str]:
    """Give each listen endpoint of this machine written with port ``auto`` (e.g.
    ``tcp/127.0.0.1:auto``) a port that is free now, in ``spec`` itself (so every process this
    spec starts uses it); returns the endpoints so chosen."""
    eps, _ = _listen_of(spec, machine)
    chosen = []
    for i, ep in enumerate(eps):
        proto, _, addr = ep.partition("/")
        addr, sep, tail = addr.partition("#")
        host, _, port = addr.rpartition(":")
        if port != AUTO_PORT:
            continue
        picked = free_port(host.strip("[]") or "0.0.0.0", udp=proto in ("udp", "quic"))
        eps[i] = f"{proto}/{host}:{picked}{sep}{tail}"
        chosen.append(eps[i])
    return chosen


def free_port(host: str = "127.0.0.1", udp: bool = False) -> int:
    """A port on ``host`` (IPv4 or IPv6) that nobody uses at the time of asking, picked by the OS.
    For ``auto`` listen ports, and for tools and tests that write graph files."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_DGRAM if udp else socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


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
    ck = Checker(spec.path, spec.source_text)
    try:
        ck.pos = Positions(yaml.compose(spec.source_text))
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
    tls = tls_config(net.tls, m.tls if m else None, base)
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
