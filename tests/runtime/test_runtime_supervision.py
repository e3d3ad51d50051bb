"""The launcher as a supervisor: restart policies, required nodes, process groups, and
shutdown that leaves no process behind (Ctrl-C, SIGTERM, a stubborn child, SIGKILL of the
launcher itself)."""
from __future__ import annotations

import os
import re
import signal
import time

import pytest

from runtime_helpers import REPO, Launched, Tap, alive, graph_env, read_jsonl, wait_until, write_graph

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
    g, port = write_graph(tmp_path, THREE.replace("SINK", str(tmp_path / "sink.jsonl")), grace=4.0)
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
        # within the 4 s grace: the operators honoured the stop event, no SIGTERM/SIGKILL needed
        assert time.monotonic() - t0 < 4.0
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


PROBES = """nodes:
  - id: forked-a
    operator: runtime_test_ops:EnvProbe
    params: {path: OUT}
    inputs: {tick: timer/hz/1}
  - id: forked-b
    operator: runtime_test_ops:EnvProbe
    params: {path: OUT}
    inputs: {tick: timer/hz/1}
  - id: own-env
    operator: runtime_test_ops:EnvProbe
    params: {path: OUT}
    inputs: {tick: timer/hz/1}
    env: {PROBE_VALUE: "7"}
"""


@pytest.mark.parametrize("zygote", ["1", "0"])
def test_each_node_gets_its_own_process_environment_and_rng(tmp_path, zygote):
    out = tmp_path / "probes.jsonl"
    g, _ = write_graph(tmp_path, PROBES.replace("OUT", str(out)))
    with Launched(g, env=graph_env(ATLAS_FLOW_ZYGOTE=zygote)) as run:
        wait_until(lambda: len(read_jsonl(out)) == 3, 20, "three probes")
        probes = {p["node"]: p for p in read_jsonl(out)}
        launcher = run.proc.pid
        for node, p in probes.items():
            assert p["env"]["ATLAS_FLOW_NODE_ID"] == node and p["env"]["ATLAS_FLOW_GRAPH"] == "g"
            assert p["pgid"] == p["pid"] and p["cwd"] == str(REPO)
            assert ("PROBE_VALUE" in p["env"]) == (node == "own-env")
        assert probes["own-env"]["env"]["PROBE_VALUE"] == "7"
        assert probes["own-env"]["ppid"] == launcher          # a node with its own env: fresh interpreter
        forked = probes["forked-a"]["ppid"] == probes["forked-b"]["ppid"] != launcher
        assert forked == (zygote == "1")
        assert len({p["draw"] for p in probes.values()}) == 3
        everyone = sorted(run.seen | {p["pid"] for p in probes.values()})
        assert run.stop() == 0
        assert alive(everyone) == []


@pytest.mark.skipif(os.environ.get("ATLAS_FLOW_ZYGOTE") == "0", reason="zygote disabled")
def test_a_module_that_starts_threads_at_import_is_not_forked(tmp_path):
    out = tmp_path / "probes.jsonl"
    g, _ = write_graph(tmp_path, PROBES.replace("OUT", str(out)).replace(
        "  - id: own-env\n    operator: runtime_test_ops:EnvProbe", "  - id: thready\n    operator: runtime_test_thready:ThreadyProbe")
        .replace('    env: {PROBE_VALUE: "7"}\n', ""))
    with Launched(g) as run:
        wait_until(lambda: len(read_jsonl(out)) == 3, 30, "three probes")
        probes = {p["node"]: p for p in read_jsonl(out)}
        (zygote,) = [p for p in run.descendants() if "--zygote" in p.cmdline() and p.ppid() == run.proc.pid]
        assert probes["thready"]["ppid"] == run.proc.pid                 # a fresh interpreter
        assert probes["forked-a"]["ppid"] == probes["forked-b"]["ppid"] == zygote.pid
        assert zygote.num_threads() <= 2                                 # main + the BLAS pool, no worker
        assert "runtime_test_thready" in zygote.cmdline()[zygote.cmdline().index("--zygote") + 2]
        assert run.stop() == 0


@pytest.mark.skipif(os.environ.get("ATLAS_FLOW_ZYGOTE") == "0", reason="zygote disabled")
def test_nodes_come_back_if_the_zygote_dies(tmp_path):
    """The nodes die with the zygote that forked them; the restart policy brings them back,
    started as fresh processes."""
    sink = tmp_path / "sink.jsonl"
    g, port = write_graph(tmp_path, THREE.replace("SINK", str(sink)).replace(
        "    inputs: {x: double/y}\n", "    inputs: {x: double/y}\n    restart: {policy: on-failure, max: 1, backoff_s: 0.1}\n"))
    with Launched(g) as run:
        wait_until(lambda: len(read_jsonl(sink)) > 3, 20, "the sink's first values")
        (zygote,) = [p for p in run.descendants() if "--zygote" in p.cmdline() and p.ppid() == run.proc.pid]
        zygote.kill()
        wait_until(lambda: "sink exited with -9; restart 1/1" in run.console(), 10, "the sink to be restarted")
        n = len(read_jsonl(sink))
        # counter and double (restart: on-failure by default) are back as well: values flow again
        wait_until(lambda: len(read_jsonl(sink)) > n + 3, 20, "values after the restart")
        assert len({x["pid"] for x in read_jsonl(sink)}) == 2
        assert run.stop() == 0
        assert alive(sorted(run.seen)) == []
