"""The launcher as a supervisor: restart policies, required nodes, process groups, and
shutdown that leaves no process behind (Ctrl-C, SIGTERM, a stubborn child, SIGKILL of the
launcher itself)."""
from __future__ import annotations

import os
import re
import signal
import time

import pytest

from runtime_helpers import Launched, Tap, alive, read_jsonl, wait_until, write_graph

POLICIES = """nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/20}
  - id: steady
    operator: atlas_flow.examples:Collect
    params: {path: STEADY}
    inputs: {x: counter/value}
  - id: flaky
    operator: atlas_flow.examples:Scale
    params: {crash_after: 4}
    inputs: {x: counter/value}
    restart: {policy: on-failure, max: 2, backoff_s: 0.2}
  - id: once
    operator: atlas_flow.examples:Scale
    params: {crash_after: 2}
    inputs: {x: counter/value}
    restart: {policy: never}
  - id: again
    operator: atlas_flow.examples:Collect
    params: {count: 2}
    inputs: {x: counter/value}
    restart: {policy: always, max: 1, backoff_s: 0.1}
"""


def test_crashing_operator_is_restarted_per_policy_and_the_rest_keep_running(tmp_path):
    steady = tmp_path / "steady.jsonl"
    g, port = write_graph(tmp_path, POLICIES.replace("STEADY", str(steady)))
    with Launched(g) as run:
        wait_until(lambda: "flaky exited with 1; not restarting" in run.console()
                   and "again exited with 0" in run.console(), 30, "flaky to fail for good")
        console = run.console()
        # on-failure: restarted max times with exponential backoff, then given up
        assert "[atlas-flow] flaky exited with 1; restart 1/2 in 0.2 s" in console
        assert "[atlas-flow] flaky exited with 1; restart 2/2 in 0.4 s" in console
        assert (run.run_dir / "logs" / "flaky.log").read_text().count("RuntimeError: crashing on purpose at input 4") == 3
        # never: not restarted; always: restarted after a clean exit too
        assert "[atlas-flow] once exited with 1; not restarting" in console and "once exited with 1; restart" not in console
        assert "[atlas-flow] again exited with 0; restart 1/1 in 0.1 s" in console
        assert console.rstrip().endswith("again exited with 0") or "again exited with 0\n" in console
        # the others never noticed: one steady process, still receiving
        n = len(read_jsonl(steady))
        wait_until(lambda: len(read_jsonl(steady)) > n + 5, 10, "steady to keep receiving")
        lines = read_jsonl(steady)
        assert len({x["pid"] for x in lines}) == 1
        values = [x["value"] for x in lines]
        assert values == sorted(values)
        assert run.proc.poll() is None                  # no required node failed: still running
        assert run.stop() == 0


def test_required_node_that_fails_for_good_stops_the_graph_with_an_error(tmp_path):
    g, port = write_graph(tmp_path, """nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/20}
  - id: vital
    operator: atlas_flow.examples:Scale
    params: {crash_after: 3}
    inputs: {x: counter/value}
    required: true
    restart: {policy: on-failure, max: 1, backoff_s: 0.1}
""")
    with Launched(g) as run:
        assert run.wait(30) == 1
        console = run.console()
    assert "[atlas-flow] vital exited with 1; restart 1/1" in console
    assert "[atlas-flow] required node vital failed for good: stopping the graph" in console
    assert alive(sorted(run.seen)) == []


THREE = """nodes:
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/20}
  - id: double
    operator: atlas_flow.examples:Scale
    inputs: {x: counter/value}
  - id: sink
    operator: atlas_flow.examples:Collect
    params: {path: SINK}
    inputs: {x: double/y}
"""


def start_three(tmp_path):
    g, port = write_graph(tmp_path, THREE.replace("SINK", str(tmp_path / "sink.jsonl")))
    run = Launched(g)
    with Tap(port) as tap:
        pids = tap.node_pids("g", ["counter", "double", "sink"])
    run.descendants()
    return run, pids


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_stop_signal_stops_every_process(tmp_path, sig):
    run, pids = start_three(tmp_path)
    with run:
        for pid in pids.values():       # each node in its own process group
            assert os.getpgid(pid) == pid != os.getpgid(run.proc.pid)
        t0 = time.monotonic()
        assert run.stop(sig) == 0
        # within the 2 s grace: the operators honoured the stop event, no SIGTERM/SIGKILL needed
        assert time.monotonic() - t0 < 2.0
        assert alive(sorted(run.seen | set(pids.values()))) == []


def test_sigkill_of_the_launcher_leaves_no_orphans(tmp_path):
    run, pids = start_three(tmp_path)
    with run:
        everyone = sorted(run.seen | set(pids.values()))
        assert len(everyone) >= 3
        run.proc.kill()
        run.proc.wait(5)
        wait_until(lambda: alive(everyone) == [], 5, "the children to die with the launcher")


def test_a_child_that_ignores_the_stop_is_killed_after_the_grace(tmp_path):
    g, port = write_graph(tmp_path, """nodes:
  - id: stubborn
    command: [python3, -c, "import os, signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready', os.environ['ATLAS_FLOW_NODE_ID'], os.environ['ATLAS_FLOW_GRAPH'], flush=True); time.sleep(60)"]
  - id: counter
    operator: atlas_flow.examples:Counter
    inputs: {tick: timer/hz/20}
""", grace=0.5)
    with Launched(g) as run:
        wait_until(lambda: "[stubborn] ready stubborn g" in run.console(), 20, "the command node")
        run.descendants()
        (stub,) = [p for p in run.descendants() if "ready" in " ".join(p.cmdline())]
        t0 = time.monotonic()
        assert run.stop(signal.SIGINT, timeout=15) == 0
        took = time.monotonic() - t0
        # grace 0.5 s -> SIGTERM (ignored) -> 2 s -> SIGKILL
        assert 2.3 < took < 8, took
        assert alive([stub.pid] + sorted(run.seen)) == []


def test_a_failing_command_node_is_restarted_too(tmp_path):
    g, _ = write_graph(tmp_path, """nodes:
  - id: flaky
    command: [python3, -c, "import sys; print('try'); sys.exit(3)"]
    restart: {policy: on-failure, max: 2, backoff_s: 0.1}
    required: true
""")
    with Launched(g) as run:
        assert run.wait(20) == 1
    console = run.console()
    assert console.count("[flaky] try") == 3
    assert re.search(r"flaky exited with 3; restart 2/2", console)
    assert (run.run_dir / "logs" / "flaky.log").read_text().splitlines() == ["try"] * 3
