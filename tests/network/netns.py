"""Two "hosts" on one box: two network namespaces joined by a veth pair.

Each namespace has its own network stack (own loopback, own addresses, own ports), so two
``atlas-flow run ... --machine X`` launchers in them behave like two machines on a cable:
only the addresses written in the graph file reach the other side, and multicast from one
namespace cannot be seen by the host or the other namespace.

Needs root and ``ip`` (Debian package ``iproute2``). ``skip_reason()`` says why not, so tests
can ``pytest.skip`` with a clear message.

    with TwoHosts.create() as net:
        p = net.robot.popen(["python", "-m", "atlas_flow.cli", "run", "g.yaml", "--machine", "robot"])
        net.cut()        # both directions silently drop (blackhole routes), like a radio fade
        net.restore()
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Sequence


def skip_reason() -> str | None:
    """Why namespaces cannot be made here, or None when they can."""
    if os.name != "posix" or not hasattr(os, "geteuid"):
        return "network namespaces need Linux"
    if os.geteuid() != 0:
        return "network namespaces need root (run the network tests as root)"
    if shutil.which("ip") is None:
        return "the 'ip' command is missing (apt-get install iproute2)"
    probe = f"afprobe{uuid.uuid4().hex[:6]}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create a network namespace: {r.stderr.strip() or r.returncode}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)} failed: {r.stderr.strip()}")
    return r


@dataclass
class Host:
    """One namespace: its name, its veth interface and its address on the link."""

    ns: str
    ifname: str
    ip: str
    procs: list[subprocess.Popen] = field(default_factory=list)

    def argv(self, cmd: Sequence[str]) -> list[str]:
        return ["ip", "netns", "exec", self.ns, *cmd]

    def run(self, cmd: Sequence[str], **kw: Any) -> subprocess.CompletedProcess:
        kw.setdefault("capture_output", True)
        kw.setdefault("text", True)
        return subprocess.run(self.argv(cmd), **kw)

    def popen(self, cmd: Sequence[str], **kw: Any) -> subprocess.Popen:
        """Start ``cmd`` inside this namespace. ``ip netns exec`` execs in place, so the Popen's
        pid is the command's own pid (signals reach it directly)."""
        p = subprocess.Popen(self.argv(cmd), **kw)
        self.procs.append(p)
        return p

    def pids(self) -> list[int]:
        r = _ip("netns", "pids", self.ns, check=False)
        return [int(x) for x in r.stdout.split()] if r.returncode == 0 else []


def stop_process(p: subprocess.Popen, grace_s: float = 8.0) -> int | None:
    """SIGINT (the launcher's clean stop), then SIGKILL if it does not end within ``grace_s``."""
    if p.poll() is None:
        try:
            p.send_signal(signal.SIGINT)
            p.wait(grace_s)
        except subprocess.TimeoutExpired:
            p.kill()
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                pass
    return p.returncode


@dataclass
class TwoHosts:
    """Two namespaces ``robot`` and ``gpu`` on one /24 joined by a veth pair."""

    robot: Host
    gpu: Host
    cut_method: str | None = None

    @classmethod
    def create(cls, subnet: str = "10.77.0", tag: str | None = None) -> "TwoHosts":
        tag = tag or uuid.uuid4().hex[:6]
        robot = Host(ns=f"af-{tag}-robot", ifname="veth-robot", ip=f"{subnet}.1")
        gpu = Host(ns=f"af-{tag}-gpu", ifname="veth-gpu", ip=f"{subnet}.2")
        made: list[str] = []
        try:
            for h in (robot, gpu):
                _ip("netns", "add", h.ns)
                made.append(h.ns)
            # created straight inside the namespaces, so the names never clash in the host's
            _ip("link", "add", robot.ifname, "netns", robot.ns, "type", "veth",
                "peer", "name", gpu.ifname, "netns", gpu.ns)
            for h in (robot, gpu):
                _ip("-n", h.ns, "addr", "add", f"{h.ip}/24", "dev", h.ifname)
                _ip("-n", h.ns, "link", "set", h.ifname, "up")
                _ip("-n", h.ns, "link", "set", "lo", "up")
        except Exception:
            for ns in made:
                _ip("netns", "del", ns, check=False)
            raise
        return cls(robot=robot, gpu=gpu)

    @property
    def hosts(self) -> tuple[Host, Host]:
        return self.robot, self.gpu

    # ---- link loss
    def cut(self, method: str = "blackhole") -> None:
        """Break the link both ways. ``blackhole``: each side silently discards packets to the
        other (no carrier change, no error on the wire: a radio fade). ``down``: the veth goes
        down (a pulled cable: both ends lose carrier)."""
        if self.cut_method is not None:
            raise RuntimeError("link is already cut")
        if method == "blackhole":
            _ip("-n", self.robot.ns, "route", "add", "blackhole", f"{self.gpu.ip}/32")
            _ip("-n", self.gpu.ns, "route", "add", "blackhole", f"{self.robot.ip}/32")
        elif method == "down":
            _ip("-n", self.robot.ns, "link", "set", self.robot.ifname, "down")
        else:
            raise ValueError(f"unknown cut method {method!r} (blackhole or down)")
        self.cut_method = method

    def restore(self) -> None:
        if self.cut_method == "blackhole":
            _ip("-n", self.robot.ns, "route", "del", "blackhole", f"{self.gpu.ip}/32", check=False)
            _ip("-n", self.gpu.ns, "route", "del", "blackhole", f"{self.robot.ip}/32", check=False)
        elif self.cut_method == "down":
            _ip("-n", self.robot.ns, "link", "set", self.robot.ifname, "up", check=False)
        self.cut_method = None

    # ---- teardown
    def close(self) -> None:
        """Stop what was started in the namespaces (SIGINT, then SIGKILL by pid), then delete
        them; deleting a namespace deletes its end of the veth and with it the pair."""
        for h in self.hosts:
            for p in h.procs:
                stop_process(p)
        deadline = time.monotonic() + 3.0
        for h in self.hosts:
            # stragglers are children of our launchers (they die with them); kill any left by pid
            while h.pids() and time.monotonic() < deadline:
                time.sleep(0.1)
            for pid in h.pids():
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for h in self.hosts:
            _ip("netns", "del", h.ns, check=False)

    def __enter__(self) -> "TwoHosts":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
