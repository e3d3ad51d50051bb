"""Helpers of the runtime tests: free ports, graph files, a launcher in a subprocess, and a
zenoh session onto a running graph. Real processes, real zenoh on loopback."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import psutil

from atlas_flow.graph_network import free_port  # noqa: F401 (the tests take it from here)

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
GRAPHS = HERE / "graphs"


def graph_env(**extra: str) -> dict[str, str]:
    """The environment of launched graphs: the test operators importable, logs unbuffered."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(REPO)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def write_graph(tmp_path: Path, body: str, name: str = "g", port: int | None = None,
                grace: float = 2.0) -> tuple[Path, int]:
    """Write a graph named ``name`` listening on a free port; ``body`` is the ``nodes:`` list
    and any other top-level keys. Returns (path, port)."""
    port = port or free_port()
    path = tmp_path / f"{name}.yaml"
    path.write_text(f"name: {name}\nnetwork: {{mode: peer, listen: [tcp/127.0.0.1:{port}]}}\nstop_grace_s: {grace}\n{body}")
    return path, port


def wait_until(pred: Callable[[], Any], timeout: float, what: str = "condition", interval: float = 0.05) -> Any:
    end = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


def read_jsonl(path: Path) -> list[dict]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # a line being written right now
            pass
    return out


def cli(*args: str, timeout: float = 30, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "atlas_flow.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=graph_env(), cwd=cwd or REPO)


def alive(pids: list[int]) -> list[int]:
    """The pids still running (zombies count as gone: they have exited)."""
    out = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                out.append(pid)
        except psutil.NoSuchProcess:
            pass
    return out


class Launched:
    """``atlas-flow run GRAPH`` in a subprocess; console output goes to a file."""

    _n = 0

    def __init__(self, graph: Path, *args: str, run_dir: Path | None = None, cwd: Path | None = None,
                 env: dict[str, str] | None = None) -> None:
        self.graph = graph
        self.run_dir = run_dir if run_dir is not None else graph.parent / "run"
        Launched._n += 1
        self.console_path = graph.parent / f"console-{graph.stem}-{Launched._n}.txt"
        self._out = open(self.console_path, "w")
        argv = [sys.executable, "-m", "atlas_flow.cli", "run", str(graph), *args]
        if self.run_dir is not False:
            argv += ["--run-dir", str(self.run_dir)]
        self.proc = subprocess.Popen(argv, stdout=self._out, stderr=subprocess.STDOUT, env=env or graph_env(),
                                     cwd=cwd or REPO)
        self.seen: set[int] = set()

    def console(self) -> str:
        return self.console_path.read_text(errors="replace")

    def descendants(self) -> list[psutil.Process]:
        try:
            kids = psutil.Process(self.proc.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []
        self.seen.update(k.pid for k in kids)
        return kids

    def wait(self, timeout: float = 20) -> int:
        return self.proc.wait(timeout)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15) -> int:
        self.descendants()
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        return self.proc.wait(timeout)

    def __enter__(self) -> "Launched":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.descendants()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        # never leave anything behind, whatever the test did
        for pid in alive(sorted(self.seen)):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self._out.close()


class Tap:
    """A zenoh session onto a running graph that keeps the samples of some keys (of whichever
    run reaches it: each test graph has its own port)."""

    def __init__(self, port: int) -> None:
        from atlas_flow.transport import Endpoints, open_session

        self.session = open_session(Endpoints(connect=[f"tcp/127.0.0.1:{port}"]))
        self.samples: dict[str, list[Any]] = {}
        self._lock = threading.Lock()
        self._subs: list[Any] = []
        self._diag_keys: list[str] = []

    def keep(self, key: str, msg_type: type) -> None:
        from atlas_flow.messages import decode

        from atlas_flow.transport import strip_run

        def cb(sample: Any) -> None:
            msg = decode(msg_type, sample.payload.to_bytes())
            with self._lock:  # keys as the graph's own processes see them: without run/<run>/
                self.samples.setdefault(strip_run(str(sample.key_expr))[1], []).append(msg)

        self._subs.append(self.session.declare_subscriber(key, cb))
        self._subs.append(self.session.declare_subscriber(f"run/*/{key}", cb))  # any run of the graph

    def latest(self, key: str) -> Any:
        with self._lock:
            v = self.samples.get(key)
            return v[-1] if v else None

    def node_pids(self, graph: str, nodes: list[str], timeout: float = 20) -> dict[str, int]:
        """Wait for a Diagnostics sample of each node (every runner sends one a second);
        returns node -> pid."""
        from atlas_flow.messages import Diagnostics

        if not any(k == f"atlas/{graph}/*/_diag" for k in self._diag_keys):
            self._diag_keys.append(f"atlas/{graph}/*/_diag")
            self.keep(f"atlas/{graph}/*/_diag", Diagnostics)

        def pids() -> dict[str, int] | None:
            out = {}
            for n in nodes:
                d = self.latest(f"atlas/{graph}/{n}/_diag")
                if d is None:
                    return None
                out[n] = d.pid
            return out
        return wait_until(pids, timeout, f"diagnostics of {nodes}")

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()

    def __enter__(self) -> "Tap":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
