"""Run one mission graph in this process and collect its summary (used by ``atlas-flow
mission``, ``tools/eval_nav.py`` and the mission tests).

The graph's mission node writes ``summary.json`` into the run directory when its task list ends
(success or time-out); this module adds what only the launcher knows — the peak memory of all
the graph's processes and where the recording and the Rerun file are — and writes it back.
"""
from __future__ import annotations

import json
import os
import signal
import threading
from dataclasses import dataclass
from typing import IO, Callable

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
    up (tests use it to re-task or kill a node); ``task`` replaces the graph's task list."""
    env = {"ATLAS_FLOW_TASK": task} if task else {}
    rec = spec.file.record
    if run_dir and rec is not None and rec.path.startswith("runs/{run}/"):
        # keep the recording next to the summary and the .rrd when the run directory is chosen
        rec.path = os.path.join(run_dir.replace("{", "{{").replace("}", "}}"), rec.path[len("runs/{run}/"):])
    launcher = Launcher(spec, machine=machine, extra_env=env, run_dir=run_dir, exclude=exclude, record=record,
                        console=console if console is not None else open(os.devnull, "w"))
    prev = {}
    if handle_signals:
        prev = {s: signal.signal(s, lambda *_: launcher.stop()) for s in (signal.SIGINT, signal.SIGTERM)}
    peak = [0.0]
    stop = threading.Event()
    timed_out = False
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
        for s, h in prev.items():
            signal.signal(s, h)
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
