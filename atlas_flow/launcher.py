"""Spawns and supervises the operators of one machine of a graph.

Each node runs as its own child process in its own process group; the children die with the
launcher (PR_SET_PDEATHSIG), also when it is SIGKILLed. Logs are prefixed with the node id on
the console and written to ``runs/<run-id>/logs/<node>.log``. Stop: SIGINT to each child
(its operator's teardown runs) -> grace -> SIGTERM -> 2 s -> SIGKILL.

Operator nodes are forked by a zygote (``runner.serve_zygote``): one interpreter that has
imported the runtime and the operator modules once, so that ten nodes do not pay ten
interpreter starts and ten imports of numpy, zenoh, torch, ... A node with its own ``env:``
(which may have to act at interpreter start or at import) and ``command:`` nodes are started
as fresh processes, and so is every node when ``ATLAS_FLOW_ZYGOTE=0``.
"""

from __future__ import annotations

import json
import logging
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import IO, Any

from .graph import (
    GraphSpec,
    NodeSpec,
    check_listen_free,
    endpoints_for,
    make_run_id,
    resolve_auto_ports,
    run_of,
)
from .messages import NodeStats
from .operator import RESTART_ENV, RUN_DIR_ENV
from .stats import startup_mark
from .transport import DropCounter, check_run_name, open_session, run_token_key, subscribe_typed, topic_key
from .watchdog import StallWatch
from .zygote import PRESTARTED, Zygote, ForkedProc, child_preexec

log = logging.getLogger("atlas.launcher")


class LaunchError(RuntimeError):
    """The graph cannot start (its message is meant for the user as it is)."""


def new_run_id(spec: GraphSpec) -> str:
    return make_run_id(spec.name)


@dataclass
class Child:
    node: NodeSpec
    argv: list[str]
    env: dict[str, str]
    proc: subprocess.Popen | None = None
    restarts: int = 0
    next_start: float = 0.0
    state: str = "pending"  # pending | running | backoff | done | failed
    exit_codes: list[int] = field(default_factory=list)
    log_file: IO[str] | None = None


class Launcher:
    def __init__(
        self,
        spec: GraphSpec,
        machine: str | None = None,
        exclude: frozenset[str] | set[str] = frozenset(),
        extra_env: dict[str, str] | None = None,
        run_dir: str | None = None,
        console: IO[str] | None = None,
        record: bool = True,
        run: str | None = None,
    ) -> None:
        if machine is not None and machine not in spec.file.machines:
            raise ValueError(
                f"machine {machine!r} is not declared in {spec.path} "
                f"(declared: {', '.join(spec.file.machines) or 'none'})"
            )
        self.spec = spec
        self.machine = machine  # None: every node of the graph runs here
        self.exclude = set(exclude)
        self.extra_env = dict(extra_env or {})
        self.run_id = new_run_id(spec)  # names the run directory (unique per launch)
        # the run's key space: --run, else the spec's run (a tool of this process may have
        # chosen it already), else the graph file's network.run / split-graph / this run id
        if run is not None:
            spec.run = check_run_name(run)
        elif (
            spec.run is None
            and not spec.file.network.run
            and not (machine is not None and len({n.machine for n in spec.nodes}) > 1)
        ):
            spec.run = self.run_id
        self.run = run_of(spec, machine)
        self.run_dir = run_dir or os.path.join("runs", self.run_id)
        self.console = console if console is not None else sys.stdout
        self.record = record
        self.children: list[Child] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.exit_code: int | None = None
        self.session: Any = None
        self.started_at = 0.0
        self._zygote: Zygote | None = None
        self._run_token: Any = None
        self.auto_listen: list[str] = []
        self._watch: StallWatch | None = None  # stall reports from the nodes' statistics
        self._watch_lock = threading.Lock()
        self._watch_sub: Any = None
        self._watch_next = 0.0

    # ---- building the children
    def _node_env(self, node: NodeSpec) -> dict[str, str]:
        ep = endpoints_for(self.spec, node.machine, role="node")
        cfg = {
            "graph": self.spec.name,
            "node": {
                "id": node.id,
                "operator": node.operator,
                "params": node.params,
                "inputs": {
                    n: {"source": i.source, "policy": i.policy, "size": i.size, "latched": i.latched}
                    for n, i in node.inputs.items()
                },
                "latched_outputs": node.latched_outputs,
            },
            "clock_mode": self.spec.clock_mode,
            "clock_source": self.spec.clock_source,
            "endpoints": json.loads(ep.to_json()),
            "lockstep": self.extra_env.get("ATLAS_FLOW_LOCKSTEP") == "1",
        }
        env = dict(os.environ)
        env.update(node.env)
        env.update(self.extra_env)
        env["ATLAS_FLOW_NODE"] = json.dumps(cfg)
        env["ATLAS_FLOW_GRAPH"] = self.spec.name
        env["ATLAS_FLOW_NODE_ID"] = node.id
        env[RUN_DIR_ENV] = os.path.abspath(self.run_dir)
        env["ATLAS_FLOW_ZENOH_CONNECT"] = json.dumps(ep.connect)
        env["PYTHONUNBUFFERED"] = "1"
        if self.record and self.spec.file.record is not None:  # nodes wait until the recorder hears them
            env["ATLAS_FLOW_RECORDING"] = "1"
            # ... and publish losslessly, but only when the whole graph is on this machine: a
            # blocking put towards another machine would stall the robot's own loop for as long
            # as a radio link is down (zenoh blocks, then closes the link after 5 s).
            if len({n.machine for n in self.spec.nodes}) <= 1:
                env["ATLAS_FLOW_LOSSLESS"] = "1"
        return env

    def _build(self) -> None:
        for node in self.spec.nodes:
            if node.id in self.exclude:
                continue
            if self.machine is not None and node.machine != self.machine:
                continue
            env = self._node_env(node)
            argv = list(node.command) if node.command else [sys.executable, "-m", "atlas_flow.runner"]
            self.children.append(Child(node=node, argv=argv, env=env))
        rec = self.spec.file.record
        if rec is not None and self.record:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            out = rec.path.format(name=self.spec.name, stamp=stamp, run=self.run_id, machine=self.machine or "all")
            os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
            argv = [
                sys.executable,
                "-m",
                "atlas_flow.cli",
                "record",
                "--graph",
                self.spec.path,
                "-o",
                out,
                "--run",
                self.run,
                "--compression",
                rec.compression,
                *rec.profile_topics(),
            ]
            if self.machine:
                argv += ["--machine", self.machine]
            if self.auto_listen:  # the file says "auto": tell the recorder the ports chosen
                for e in endpoints_for(self.spec, self.machine, role="tool").connect:
                    argv += ["--connect", e]
            rnode = NodeSpec(
                id="_recorder",
                operator=None,
                command=argv,
                machine=self.machine,
                params={},
                inputs={},
                outputs=[],
                restart=type(self.spec.nodes[0].restart)(policy="on-failure", max=3),
                required=False,
                ends_graph=False,
                env={},
            )
            env = dict(os.environ)
            env["PYTHONUNBUFFERED"] = "1"
            self.children.append(Child(node=rnode, argv=argv, env=env))
            self.recording_path = out

    # ---- processes
    def _forkable(self, node: NodeSpec) -> bool:
        return node.operator is not None and not node.command and not node.env

    def _start_zygote(self) -> None:
        if os.environ.get("ATLAS_FLOW_ZYGOTE", "1") == "0":
            return
        early = PRESTARTED.pop(os.path.abspath(self.spec.path), None) if self.spec.path else None
        if early is not None and early.alive:
            self._zygote = early
            return
        modules = sorted(
            {
                c.node.operator.partition(":")[0]
                for c in self.children  # type: ignore[union-attr]
                if self._forkable(c.node)
            }
        )
        if modules:
            self._zygote = Zygote(modules)

    def _fork(self, c: Child) -> ForkedProc | None:
        if self._zygote is None or not self._forkable(c.node):
            return None
        r, w = os.pipe()
        try:
            p = self._zygote.spawn(c.node.operator.partition(":")[0], c.env, w)  # type: ignore[union-attr]
        finally:
            os.close(w)
        if p is None:
            os.close(r)
            return None
        p.stdout = os.fdopen(r, "r", encoding="utf-8", errors="replace")
        return p

    def _spawn(self, c: Child) -> None:
        if c.log_file is None:
            c.log_file = open(os.path.join(self.run_dir, "logs", f"{c.node.id}.log"), "a", encoding="utf-8")
        c.env[RESTART_ENV] = str(c.restarts)
        c.proc = self._fork(c) or subprocess.Popen(  # type: ignore[assignment]
            c.argv,
            env=c.env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            preexec_fn=child_preexec,
            text=True,
            errors="replace",
            bufsize=1,
        )
        c.state = "running"
        if self._watch is not None:
            with self._watch_lock:
                self._watch.restarted(c.node.id, time.monotonic())
        threading.Thread(target=self._pump, args=(c, c.proc), daemon=True, name=f"log-{c.node.id}").start()

    def _pump(self, c: Child, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        prefix = f"[{c.node.id}] "
        for line in proc.stdout:
            with self._lock:
                try:
                    self.console.write(prefix + line)
                    self.console.flush()
                except (ValueError, OSError):
                    pass
                if c.log_file and not c.log_file.closed:
                    c.log_file.write(line)
                    c.log_file.flush()

    def say(self, text: str) -> None:
        with self._lock:
            try:
                self.console.write(f"[atlas-flow] {text}\n")
                self.console.flush()
            except (ValueError, OSError):
                pass

    def start(self) -> "Launcher":
        startup_mark("launcher: start")
        self.auto_listen = resolve_auto_ports(self.spec, self.machine)  # listen: [tcp/HOST:auto]
        taken = check_listen_free(self.spec, self.machine)
        if taken:  # before any process starts; zenoh alone would say "Address already in use"
            raise LaunchError("\n".join(taken))
        os.makedirs(os.path.join(self.run_dir, "logs"), exist_ok=True)
        self.started_at = time.monotonic()
        self._build()
        self._start_zygote()  # it imports while this process opens its session
        try:
            self.session = open_session(endpoints_for(self.spec, self.machine, role="launcher"))
        except Exception as e:  # a busy port, a bad zenoh key, a TLS file: one line, not a traceback
            if self._zygote is not None:
                self._zygote.close()
                self._zygote = None
            why = re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(e))
            raise LaunchError(f"graph {self.spec.name}: cannot open the launcher's zenoh session: {why}") from None
        startup_mark("launcher: session open")
        # tools find the run by this token (``atlas-flow echo/hz/topics/task/record`` without --run)
        self._run_token = self.session.liveliness().declare_token(run_token_key(self.spec.name, self.machine))
        self._watch_stalls()
        recorders = [c for c in self.children if c.node.id == "_recorder"]
        for c in recorders:  # first, so that it records the operators' first samples
            self._spawn(c)
        if recorders:
            self._wait_for_recorder(15.0)
        for c in self.children:
            if c.node.id != "_recorder":
                self._spawn(c)
        startup_mark("launcher: all nodes spawned")
        where = f" on machine {self.machine}" if self.machine else ""
        if self.auto_listen:
            self.say(f"graph {self.spec.name}{where}: listening on {', '.join(self.auto_listen)} (listen: auto)")
        self.say(
            f"graph {self.spec.name}{where}: started {len(self.children)} processes; logs in {self.run_dir}/logs"
            f"; run {self.run}"
        )
        return self

    def _wait_for_recorder(self, timeout_s: float) -> None:
        """Until the recorder's liveliness token appears (it has subscribed), at most timeout_s."""
        key = f"atlas/{self.spec.name}/_recorder/ready"
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                if any(r.ok is not None for r in self.session.liveliness().get(key, timeout=0.5)):
                    return
            except Exception:  # liveliness unavailable: do not hold the graph back
                return
            rec = next(c for c in self.children if c.node.id == "_recorder")
            if rec.proc is not None and rec.proc.poll() is not None:
                return
        self.say("the recorder did not report ready within %.0f s; starting the operators anyway" % timeout_s)

    def _watch_stalls(self) -> None:
        """Hear every node's statistics, for :meth:`_check_stalls` (``stall_warning_s`` 0: off)."""
        after = self.spec.file.stall_warning_s
        if after <= 0 or self.session is None:
            return
        now = time.monotonic()
        ins = {c.node.id: {n: i.source for n, i in c.node.inputs.items()} for c in self.children}
        self._watch = StallWatch(ins, after_s=after, now=now)

        def on_stats(st: NodeStats, _sample: Any) -> None:
            with self._watch_lock:
                if self._watch is not None:
                    self._watch.report(st, time.monotonic())

        self._watch_sub = subscribe_typed(
            self.session, topic_key(self.spec.name, "*", "_stats"), NodeStats, on_stats, DropCounter("launcher")
        )

    def _check_stalls(self, now: float) -> None:
        if self._watch is None or now < self._watch_next:
            return
        self._watch_next = now + 0.5
        running = {c.node.id for c in self.children if c.state == "running"}
        with self._watch_lock:
            lines = self._watch.check(now, running)
        for line in lines:
            self.say(line)

    def poll(self) -> int | None:
        """One supervision step; returns the graph's exit code once it has ended."""
        if self.exit_code is not None:
            return self.exit_code
        now = time.monotonic()
        self._check_stalls(now)
        for c in self.children:
            if c.state == "running" and c.proc is not None:
                rc = c.proc.poll()
                if rc is None:
                    continue
                c.exit_codes.append(rc)
                pol = c.node.restart
                failed = rc != 0
                if not failed and c.node.ends_graph:
                    self.say(f"{c.node.id} finished (exit 0): stopping the graph")
                    self._finish(0)
                    return self.exit_code
                again = pol.policy == "always" or (pol.policy == "on-failure" and failed)
                if again and c.restarts < pol.max:
                    c.restarts += 1
                    c.state = "backoff"
                    c.next_start = now + pol.backoff_s * (2 ** (c.restarts - 1))
                    self.say(
                        f"{c.node.id} exited with {rc}; restart {c.restarts}/{pol.max} in {c.next_start - now:.1f} s"
                    )
                else:
                    c.state = "failed" if failed else "done"
                    self.say(f"{c.node.id} exited with {rc}" + ("; not restarting" if failed else ""))
                    if failed and c.node.required:
                        self.say(f"required node {c.node.id} failed for good: stopping the graph")
                        self._finish(1)
                        return self.exit_code
            elif c.state == "backoff" and now >= c.next_start:
                self._spawn(c)
        if self.children and all(c.state in ("done", "failed") for c in self.children if c.node.id != "_recorder"):
            failed = any(c.state == "failed" and c.node.required for c in self.children)
            self._finish(1 if failed else 0)
        return self.exit_code

    def _finish(self, code: int) -> None:
        self.exit_code = code
        self._shutdown()

    def wait(self, timeout: float | None = None) -> int | None:
        end = None if timeout is None else time.monotonic() + timeout
        while self.exit_code is None:
            if self._stop.is_set():
                self._finish(self.exit_code if self.exit_code is not None else 0)
                break
            self.poll()
            if end is not None and time.monotonic() >= end:
                return None
            self._stop.wait(0.05)
        return self.exit_code

    def stop(self, code: int = 0) -> None:
        """Request a stop (safe from a signal handler or another thread)."""
        if self.exit_code is None:
            self._stop.set()

    def _shutdown(self) -> None:
        procs = [c for c in self.children if c.proc is not None and c.proc.poll() is None]
        # operators first, the recorder last so it sees everything they published
        ops = [c for c in procs if c.node.id != "_recorder"]
        rec = [c for c in procs if c.node.id == "_recorder"]
        grace = self.spec.file.stop_grace_s
        for group in (ops, rec):
            self._signal(group, signal.SIGINT)
            if not self._reap(group, grace):
                self._signal(group, signal.SIGTERM)
                if not self._reap(group, 2.0):
                    self._signal(group, signal.SIGKILL)
                    self._reap(group, 2.0)
        if self._zygote is not None:
            self._zygote.close()
            self._zygote = None
        for c in self.children:
            if c.state == "running":
                c.state = "done"
            if c.log_file:
                c.log_file.close()
        if self.session is not None:
            try:
                if self._watch_sub is not None:
                    self._watch_sub.undeclare()
                    self._watch_sub = None
                if self._run_token is not None:
                    self._run_token.undeclare()
                    self._run_token = None
                self.session.close()
            except Exception:
                pass
            self.session = None

    def _signal(self, group: list[Child], sig: int) -> None:
        for c in group:
            if c.proc is not None and c.proc.poll() is None:
                try:
                    os.killpg(c.proc.pid, sig)
                except ProcessLookupError:
                    pass

    def _reap(self, group: list[Child], timeout: float) -> bool:
        end = time.monotonic() + timeout
        for c in group:
            if c.proc is None:
                continue
            try:
                c.proc.wait(max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                return False
        return True

    def __enter__(self) -> "Launcher":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        if self.exit_code is None:
            self._finish(0)


def run_graph(spec: GraphSpec, machine: str | None = None, **kw: Any) -> int:
    """Run until the graph ends or SIGINT/SIGTERM; returns the exit code."""
    launcher = Launcher(spec, machine=machine, **kw)
    prev = {s: signal.signal(s, lambda *_: launcher.stop()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        launcher.start()
        code = launcher.wait()
    finally:
        for s, h in prev.items():
            signal.signal(s, h)
    return int(code or 0)
