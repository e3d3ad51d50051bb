"""Two "hosts" on one box: two network namespaces joined through a third (a router) by veth pairs.

Each namespace has its own network stack (own loopback, own addresses, own ports), so two
``atlas-flow run ... --machine X`` launchers in them behave like two machines on a cable:
only the addresses written in the graph file reach the other side, and multicast from one
namespace cannot be seen by the host or the other namespace.

Needs root and ``ip`` (Debian package ``iproute2``). ``skip_reason()`` says why not, so tests
can ``pytest.skip`` with a clear message.

    with TwoHosts.create() as net:
        p = net.robot.popen(["python", "-m", "atlas_flow.cli", "run", "g.yaml", "--machine", "robot"])
        net.cut()        # the router between them silently drops both directions, like a radio fade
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
    """Namespaces ``robot`` and ``gpu`` and the ``link`` router between them."""

    robot: Host
    gpu: Host
    link: Host
    cut_method: str | None = None

    @classmethod
    def create(cls, subnet: str = "10.77", tag: str | None = None) -> "TwoHosts":
        """``robot`` (SUBNET.1.1) -- ``link`` router -- ``gpu`` (SUBNET.2.1): the middle namespace
        forwards between two veth pairs, so a cut there is a loss far away from both machines
        (their TCP sees no local error and backs off as it would on a real radio link)."""
        tag = tag or uuid.uuid4().hex[:6]
        robot = Host(ns=f"af-{tag}-robot", ifname="veth-robot", ip=f"{subnet}.1.1")
        gpu = Host(ns=f"af-{tag}-gpu", ifname="veth-gpu", ip=f"{subnet}.2.1")
        link = Host(ns=f"af-{tag}-link", ifname="", ip="")
        made: list[str] = []
        try:
            for h in (robot, gpu, link):
                _ip("netns", "add", h.ns)
                made.append(h.ns)
            # created straight inside the namespaces, so the names never clash in the host's
            for h, peer, gw in ((robot, "to-robot", f"{subnet}.1.254"), (gpu, "to-gpu", f"{subnet}.2.254")):
                _ip("link", "add", h.ifname, "netns", h.ns, "type", "veth", "peer", "name", peer, "netns", link.ns)
                _ip("-n", h.ns, "addr", "add", f"{h.ip}/24", "dev", h.ifname)
                _ip("-n", link.ns, "addr", "add", f"{gw}/24", "dev", peer)
                for ns, dev in ((h.ns, h.ifname), (link.ns, peer), (h.ns, "lo")):
                    _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", h.ns, "route", "add", "default", "via", gw)
            r = link.run(["sh", "-c", "echo 1 > /proc/sys/net/ipv4/ip_forward"])
            if r.returncode != 0:
                raise RuntimeError(f"cannot enable forwarding in {link.ns}: {r.stderr.strip()}")
        except Exception:
            for ns in made:
                _ip("netns", "del", ns, check=False)
            raise
        return cls(robot=robot, gpu=gpu, link=link)

    @property
    def hosts(self) -> tuple[Host, Host]:
        return self.robot, self.gpu

    # ---- link loss
    def cut(self, method: str = "far") -> None:
        """Break the link both ways.

        - ``far``: the router in the middle silently discards everything between the two (a
          radio fade: no carrier change, no error at either end; TCP retransmits and backs off)
        - ``blackhole``: each machine discards packets to the other itself (the sender's TCP
          gets a local error at once, unlike a far loss)
        - ``down``: the robot's interface goes down (a pulled cable on the robot)
        """
        if self.cut_method is not None:
            raise RuntimeError("link is already cut")
        for args in self._cut_cmds(method):
            _ip(*args)
        self.cut_method = method

    def restore(self) -> None:
        if self.cut_method is not None:
            for args in self._cut_cmds(self.cut_method, undo=True):
                _ip(*args, check=False)
        self.cut_method = None

    def _cut_cmds(self, method: str, undo: bool = False) -> list[tuple[str, ...]]:
        op = "del" if undo else "add"
        if method == "far":
            return [("-n", self.link.ns, "route", op, "blackhole", f"{h.ip}/32") for h in self.hosts]
        if method == "blackhole":
            return [("-n", self.robot.ns, "route", op, "blackhole", f"{self.gpu.ip}/32"),
                    ("-n", self.gpu.ns, "route", op, "blackhole", f"{self.robot.ip}/32")]
        if method == "down":
            # the default route goes with the interface: put it back on the way up
            if undo:
                return [("-n", self.robot.ns, "link", "set", self.robot.ifname, "up"),
                        ("-n", self.robot.ns, "route", "replace", "default", "via", self._gw(self.robot))]
            return [("-n", self.robot.ns, "link", "set", self.robot.ifname, "down")]
        raise ValueError(f"unknown cut method {method!r} (far, blackhole or down)")

    @staticmethod
    def _gw(h: Host) -> str:
        return h.ip.rsplit(".", 1)[0] + ".254"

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
        for h in (*self.hosts, self.link):
            _ip("netns", "del", h.ns, check=False)

    def __enter__(self) -> "TwoHosts":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
