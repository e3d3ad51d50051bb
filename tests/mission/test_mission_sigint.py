"""Ctrl-C stops a benchmark tool and everything it started: ``tools/eval_nav.py`` with two missions
running at once (``--jobs 2``, the case of issue 20 where it ignored SIGINT and waited for its
worker threads' missions), CI-sized, real graphs. SIGINT once both missions are under way: the
tool exits with 130 and no process of either run is left."""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import psutil
import pytest
from mission_helpers import CI_SETS, REPO, logs_tail, mission_env, wait_for_line

pytestmark = pytest.mark.timeout(400)


def _run_processes(out_dir) -> list[psutil.Process]:
    """Every live process started with a run directory under ``out_dir`` in its environment
    (nodes started as fresh processes, the recorder). A node forked by the zygote sets its
    environment after the fork, which /proc does not show: those are found through the tree."""
    found = []
    for p in psutil.process_iter(["pid"]):
        try:
            if str(out_dir) in p.environ().get("ATLAS_FLOW_RUN_DIR", "") and p.status() != psutil.STATUS_ZOMBIE:
                found.append(p)
        except (psutil.Error, OSError):
            pass
    return found


def _snapshot(p: psutil.Process) -> tuple[int, float, list[str]] | None:
    """(pid, creation time, command line) of a process, or None if it is already gone."""
    try:
        return p.pid, p.create_time(), p.cmdline()
    except psutil.Error:
        return None


def _alive(procs: dict[int, float]) -> list[psutil.Process]:
    """Those of ``procs`` (pid -> create time) still running (not a later process with a reused pid)."""
    left = []
    for pid, created in procs.items():
        try:
            p = psutil.Process(pid)
            if p.create_time() == created and p.status() != psutil.STATUS_ZOMBIE:
                left.append(p)
        except psutil.Error:
            pass
    return left


def test_eval_nav_stops_on_sigint_with_two_missions_running(tmp_path):
    out = tmp_path / "eval"
    argv = [sys.executable, "tools/eval_nav.py", "--worlds", "indoor", "--seeds", "0", "--jobs", "2",
            "--methods", "atlas,frontier", "--wall-timeout", "900", "--out", str(out)]
    for s in CI_SETS + ["sim.real_time_factor=0.25"]:   # slow: neither mission ends before the signal
        argv += ["--set", s]
    log = tmp_path / "eval_nav.out"
    with open(log, "w") as f:
        tool = subprocess.Popen(argv, cwd=REPO, env=mission_env(), stdout=f, stderr=subprocess.STDOUT)
    try:
        runs = [out / f"{m}-indoor-s0-find_cushions" for m in ("atlas", "frontier")]
        for r in runs:   # both missions under way: their mission node has handed out the task
            m = wait_for_line(r / "logs" / "mission.log", r"task 'find cushions': shortest path", 300,
                              stop=lambda: tool.poll() is not None)
            assert m, log.read_text()[-3000:] + logs_tail(r)
        # (a short-lived helper process may exit between listing and reading it: skip those)
        tree = [i for i in map(_snapshot, psutil.Process(tool.pid).children(recursive=True)) if i]
        before = {pid: created for pid, created, _ in tree + [i for i in map(_snapshot, _run_processes(out)) if i]}
        nodes = [cmd for _, _, cmd in tree if "atlas_flow.runner" in " ".join(cmd)]
        assert len(nodes) >= 2 * 9, [cmd[:4] for _, _, cmd in tree]     # two graphs' nodes (no viewer)
        t0 = time.monotonic()
        tool.send_signal(signal.SIGINT)
        try:
            code = tool.wait(60)     # a hang check, not a speed test: unfixed, it waited for the missions
        except subprocess.TimeoutExpired:
            pytest.fail("eval_nav still running 60 s after SIGINT\n" + log.read_text()[-3000:])
        took = time.monotonic() - t0
        print(f"eval_nav exited {code} {took:.1f} s after SIGINT")
        text = log.read_text()
        assert code == 130, text[-3000:]
        assert "interrupted" in text, text[-3000:]
        time.sleep(0.5)                  # the children's parent-death signal is asynchronous
        left = _alive(before) + [p for p in _run_processes(out) if p.pid not in before]
        assert not left, [(p.pid, p.cmdline()[:3]) for p in left]
        # the mission nodes were stopped, not killed: each wrote its summary of the unfinished task
        for r in runs:
            assert "stopped before the task ended" in (r / "summary.json").read_text(), logs_tail(r)
    finally:
        if tool.poll() is None:
            tool.kill()
            tool.wait()
        for p in _run_processes(out):
            p.kill()
