"""Run one mission graph in this process and collect its summary (used by ``atlas-flow
mission``, ``tools/eval_nav.py`` and the mission tests).

The graph's mission node writes ``summary.json`` into the run directory when its task list ends
(success or time-out); this module adds what only the launcher knows — the peak memory of all
the graph's processes and where the recording and the Rerun file are — and writes it back.

Ctrl-C: a command or tool that runs missions (in any of its threads) wraps them in
:func:`stop_on_signals`. SIGINT or SIGTERM then stops every mission of the process the way the
launcher stops a graph (SIGINT to each node, so the mission node writes its summary; SIGTERM,
SIGKILL after the graph's grace), and no further mission starts (:func:`interrupted`); a second
signal SIGKILLs what is left at once. Without it, a Ctrl-C reached only the main thread of a
tool whose missions ran in worker threads, and the tool waited for them to end on their own.
"""
from __future__ import annotations

import json
import os
import signal
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import IO, Callable, Iterator

from atlas_flow.graph import GraphSpec
from atlas_flow.launcher import Launcher


@dataclass
class MissionResult:
    code: int                    # the launcher's exit code (1 when it ran past the wall timeout)
    summary: dict | None         # summary.json with peak_rss_mb, recording, rerun; None if none was written
    run_dir: str
    timed_out: bool = False
    launcher: Launcher | None = None   # for its children's restart counts and exit codes

    @property
    def success(self) -> bool:
        return bool(self.summary and self.summary.get("success"))


_active: set[Launcher] = set()       # the missions this process runs now (any thread)
_active_lock = threading.Lock()
_interrupt = threading.Event()
_signals: list[int] = []             # signals received under stop_on_signals


def interrupted() -> bool:
    """A SIGINT/SIGTERM arrived under :func:`stop_on_signals`: start no new mission."""
    return _interrupt.is_set()


def stop_all(now: bool = False) -> None:
    """Stop every mission of this process (``now``: SIGKILL their processes)."""
    _interrupt.set()
    with _active_lock:
        launchers = list(_active)
    for launcher in launchers:
        launcher.stop()
        if now:
            for c in list(launcher.children):
                if c.proc is not None and c.proc.poll() is None:
                    try:
                        os.killpg(c.proc.pid, signal.SIGKILL)
                    except (ProcessLookupError, PermissionError):
                        pass


@contextmanager
def stop_on_signals(name: str = "atlas-flow") -> Iterator[None]:
    """SIGINT/SIGTERM stop the missions (see the module's docstring); a second one kills them.
    From the main thread only (Python's rule for signal handlers); elsewhere it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_signal(sig: int, _frame) -> None:
        _signals.append(sig)
        if len(_signals) == 1:
            os.write(2, f"\n[{name}] {signal.Signals(sig).name}: stopping the running mission(s); "
                        f"again to kill them at once\n".encode())
            stop_all()
        else:
            os.write(2, f"[{name}] {signal.Signals(sig).name} again: killing the mission processes\n".encode())
            stop_all(now=True)

    _interrupt.clear()
    _signals.clear()
    prev = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in prev.items():
            signal.signal(s, h)


def exit_code_after_signal(code: int) -> int:
    """128 + the first signal received (130 for Ctrl-C), else ``code``."""
    return 128 + _signals[0] if _signals else code


def _memory(pid: int) -> int:
    """Proportional set size (PSS) where the OS has it, else RSS: the operators are forked from one
    zygote and share its pages, which a sum of RSS would count once per process."""
    import psutil

    p = psutil.Process(pid)
    try:
        return int(p.memory_full_info().pss)
    except (AttributeError, psutil.AccessDenied):
        return int(p.memory_info().rss)


def _watch_memory(launcher: Launcher, peak: list[float], stop: threading.Event, period_s: float = 0.5) -> None:
    """Peak of the summed memory of the launcher's processes."""
    import psutil

    while not stop.wait(period_s):
        total = 0
        for c in list(launcher.children):
            if c.proc is None or c.proc.poll() is not None:
                continue
            try:
                total += _memory(c.proc.pid)
            except psutil.Error:
                pass
        peak[0] = max(peak[0], total / 2**20)


def run_mission(spec: GraphSpec, *, task: str | None = None, machine: str | None = None,
                run_dir: str | None = None, timeout_s: float = 900.0, console: IO[str] | None = None,
                exclude: set[str] | frozenset[str] = frozenset(), record: bool = True,
                during: Callable[[Launcher], None] | None = None, handle_signals: bool = False) -> MissionResult:
    """Launch ``spec`` (the nodes of ``machine``, or all), wait for its end or ``timeout_s`` wall
    seconds, and return the summary. ``during(launcher)`` runs in a thread once the graph is
    up (tests use it to re-task or kill a node); ``task`` replaces the graph's task list.
    ``handle_signals``: SIGINT/SIGTERM stop it (:func:`stop_on_signals`; only in the main thread).
    After such a signal (:func:`interrupted`) no mission starts: the result has code 130, no summary."""
    env = {"ATLAS_FLOW_TASK": task} if task else {}
    rec = spec.file.record
    if run_dir and rec is not None and rec.path.startswith("runs/{run}/"):
        # keep the recording next to the summary and the .rrd when the run directory is chosen
        rec.path = os.path.join(run_dir.replace("{", "{{").replace("}", "}}"), rec.path[len("runs/{run}/"):])
    launcher = Launcher(spec, machine=machine, extra_env=env, run_dir=run_dir, exclude=exclude, record=record,
                        console=console if console is not None else open(os.devnull, "w"))
    if interrupted():
        return MissionResult(code=130, summary=None, run_dir=launcher.run_dir, launcher=launcher)
    with stop_on_signals() if handle_signals else _nothing():
        return _run(launcher, timeout_s, during)


@contextmanager
def _nothing() -> Iterator[None]:
    yield


def _run(launcher: Launcher, timeout_s: float, during: Callable[[Launcher], None] | None) -> MissionResult:
    peak = [0.0]
    stop = threading.Event()
    timed_out = False
    with _active_lock:
        _active.add(launcher)
    if interrupted():      # the signal came while this mission was being set up
        launcher.stop()
    try:
        launcher.start()
        threading.Thread(target=_watch_memory, args=(launcher, peak, stop), daemon=True).start()
        helper = None
        if during is not None:
            helper = threading.Thread(target=during, args=(launcher,), daemon=True, name="mission-during")
            helper.start()
        code = launcher.wait(timeout_s)
        if code is None:
            timed_out = True
            launcher.stop()
            launcher.wait()
            code = 1
        if helper is not None:
            helper.join(60.0)     # what it did (and measured) is complete when we return
    finally:
        stop.set()
        if launcher.exit_code is None:   # an exception on the way: leave no processes behind
            launcher.stop()
            launcher.wait(60.0)
        with _active_lock:
            _active.discard(launcher)
    return MissionResult(code=int(code), summary=_complete_summary(launcher, peak[0]), run_dir=launcher.run_dir,
                         timed_out=timed_out, launcher=launcher)


def _complete_summary(launcher: Launcher, peak_mb: float) -> dict | None:
    path = os.path.join(launcher.run_dir, "summary.json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        data = json.load(f)
    data["peak_rss_mb"] = round(peak_mb, 1)
    rec = getattr(launcher, "recording_path", None)
    if rec:
        data["recording"] = rec
    rrd = sorted(os.path.join(launcher.run_dir, n) for n in os.listdir(launcher.run_dir) if n.endswith(".rrd"))
    if rrd:
        data["rerun"] = rrd[0]
    data["summary_json"] = path
    with open(path, "w") as f:
        json.dump(data, f, indent=2, default=float)
    return data
