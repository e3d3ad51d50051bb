"""The launcher's end of the zygote (``runner.serve_zygote``), which forks a graph's operator
processes from one interpreter that has imported their modules once.

Standard library only: ``atlas-flow run`` starts the zygote (:func:`prestart_zygote`) before it
imports the rest of the runtime or parses the graph, so the zygote's imports overlap all of that.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from collections import deque
from typing import IO


def set_parent_death_signal(sig: int = signal.SIGKILL) -> None:
    """Linux: die with the parent (so a SIGKILLed launcher leaves no orphans)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, sig, 0, 0, 0)  # PR_SET_PDEATHSIG
    except OSError:
        pass


PRESTARTED: dict[str, "Zygote"] = {}


def prestart_zygote(graph_path: str, machine: str | None = None) -> None:
    """Start the zygote of graph file ``graph_path`` now, before the graph is parsed: it then
    imports the runtime and the operator modules (of ``machine``'s nodes only, when given) while
    this process parses and validates the graph, instead of after. The launcher of that graph
    takes it over; an unused one dies with this process."""
    if os.environ.get("ATLAS_FLOW_ZYGOTE", "1") == "0":
        return
    path = os.path.abspath(graph_path)
    if path not in PRESTARTED and os.path.isfile(path):
        PRESTARTED[path] = Zygote([f"@graph={path}"] + ([f"@machine={machine}"] if machine else []))


def child_preexec() -> None:
    os.setpgrp()
    set_parent_death_signal(signal.SIGKILL)


class ForkedProc:
    """The ``subprocess.Popen`` surface the launcher uses, for a node forked by the zygote."""

    def __init__(self, pid: int, cv: threading.Condition) -> None:
        self.pid = pid
        self.returncode: int | None = None
        self.stdout: IO[str] | None = None
        self._cv = cv

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        with self._cv:
            if not self._cv.wait_for(lambda: self.returncode is not None, timeout):
                raise subprocess.TimeoutExpired(f"node process {self.pid}", timeout or 0)
        return self.returncode  # type: ignore[return-value]


class Zygote:
    """The launcher's end of ``runner.serve_zygote``."""

    def __init__(self, modules: list[str]) -> None:
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "atlas_flow.runner", "--zygote", str(theirs.fileno()), "", *modules],
            pass_fds=(theirs.fileno(),),
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            preexec_fn=child_preexec,
        )
        theirs.close()
        self.sock = ours
        self.alive = True
        self._cv = threading.Condition()
        self._pids: deque[int | None] = deque()
        self._procs: dict[int, ForkedProc] = {}
        self._exited: dict[int, int] = {}  # exits reported before their proc was registered
        threading.Thread(target=self._read, daemon=True, name="zygote").start()

    def _read(self) -> None:
        while True:
            try:
                msg = self.sock.recv(1 << 16)
            except OSError:
                msg = b""
            if not msg:
                break
            m = json.loads(msg)
            with self._cv:
                if "exit" in m:
                    p = self._procs.pop(m["exit"], None)
                    if p is None:
                        self._exited[m["exit"]] = m["code"]
                    else:
                        p.returncode = m["code"]
                elif "pid" in m:
                    self._pids.append(m["pid"])
                self._cv.notify_all()
        with self._cv:  # the zygote is gone, and its nodes with it (parent-death signal)
            self.alive = False
            for p in self._procs.values():
                p.returncode = -signal.SIGKILL
            self._procs.clear()
            self._cv.notify_all()

    def spawn(self, module: str, env: dict[str, str], out_fd: int, timeout: float = 60.0) -> ForkedProc | None:
        """Fork a node of operator ``module`` with ``env`` writing to ``out_fd``; None if the
        zygote cannot (then the node is started as a fresh process)."""
        with self._cv:
            if not self.alive:
                return None
            try:
                req = {"env": env, "cwd": os.getcwd(), "module": module}
                socket.send_fds(self.sock, [json.dumps(req).encode()], [out_fd])
            except OSError:  # e.g. an environment too big for one message
                return None
            if not self._cv.wait_for(lambda: self._pids or not self.alive, timeout):
                self.alive = False  # a late answer would be taken for the next node's: done with it
                try:
                    self.sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                return None
            if not self._pids:
                return None
            pid = self._pids.popleft()
            if pid is None:  # the zygote could not fork
                return None
            p = ForkedProc(pid, self._cv)
            if p.pid in self._exited:
                p.returncode = self._exited.pop(p.pid)
            else:
                self._procs[p.pid] = p
            return p

    def close(self) -> None:
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        try:
            self.proc.wait(2.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.sock.close()
