"""The pattern for pinning a golden recording (docs/replay.md): a recording committed under
tests/data, made once by the graph's own ``record:`` section; the test replays it through the
graph under test with the sources replaced and asserts that every node decided what it
decided then.

``tests/data/golden_chain.mcap`` (``tests/record/make_fixtures.py golden``) is the chain graph
on a sim clock: ``src`` -> ``double`` -> ``mix``, where ``mix`` also reads ``src`` directly, so
its output depends on how its two inputs interleaved in the live run. Replaying the recorded
arrival order would not reproduce it; replaying each node's recorded input trace does.
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from atlas_flow.diff import diff_recordings
from atlas_flow.graph import load_graph
from atlas_flow.mcapio import read_info
from atlas_flow.replay import ReplayError, plan_graph_replay

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "record"))
import recplay_helpers as H  # noqa: E402

GOLDEN = os.path.join(H.DATA, "golden_chain.mcap")
DECISIONS = ["double/twist", "mix/mixed"]       # what the nodes under test sent


def replay(recording: str, graph: str, out: str, *extra: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``atlas-flow replay ... --deterministic --record OUT`` as a user runs it."""
    return subprocess.run([H.PY, "-m", "atlas_flow.cli", "replay", recording, "--graph", graph, "--replace", "src,clk",
                           "--deterministic", "--record", out, "--no-progress", "--step-timeout", "20", *extra],
                          capture_output=True, text=True, timeout=timeout, env=H.child_env(), cwd=H.ROOT)


def assert_same_decisions(recorded: str, replayed: str, topics: list[str]) -> dict[str, int]:
    res = diff_recordings(recorded, replayed, topics=topics)
    assert res.same, res.difference.line()
    return res.compared


@pytest.fixture()
def graph(tmp_path) -> str:
    return H.write(str(tmp_path / "golden.yaml"), H.golden_graph(H.free_port()))


def test_the_pinned_recording_replays_to_the_same_decisions(tmp_path, graph):
    out = str(tmp_path / "replayed.mcap")
    p = replay(GOLDEN, graph, out, "--run-dir", str(tmp_path / "run"))
    assert p.returncode == 0, p.stdout + p.stderr
    assert "traced inputs handled in recorded order" in p.stdout, p.stdout
    compared = assert_same_decisions(GOLDEN, out, DECISIONS)
    counts = {t.split("/", 2)[2]: s.count for t, s in read_info(GOLDEN).topics.items()}
    assert compared == {t: counts[t] for t in DECISIONS} and compared["mix/mixed"] == 80


def test_a_changed_operator_is_caught_by_the_golden_diff(tmp_path, graph):
    changed = H.write(str(tmp_path / "changed.yaml"), open(graph).read().replace("factor: 2.0", "factor: 2.5"))
    out = str(tmp_path / "changed.mcap")
    p = replay(GOLDEN, changed, out, "--run-dir", str(tmp_path / "run"))
    assert p.returncode == 0, p.stdout + p.stderr
    assert "runs with other params than recorded (factor: recorded 2.0, graph 2.5)" in p.stderr, p.stderr
    d = diff_recordings(GOLDEN, out, topics=DECISIONS).difference
    assert d is not None and d.topic == "double/twist" and d.field == "v" and d.index == 0
    # ... and --recorded-params replays what was recorded despite the changed graph file
    again = str(tmp_path / "recorded-params.mcap")
    p = replay(GOLDEN, changed, again, "--recorded-params", "--run-dir", str(tmp_path / "run2"))
    assert p.returncode == 0 and "--recorded-params: double run with the parameters of the recorded run" in p.stderr
    assert_same_decisions(GOLDEN, again, DECISIONS)


def test_a_recording_of_another_graph_is_refused_with_what_differs(tmp_path, graph):
    other = H.write(str(tmp_path / "other.yaml"), open(graph).read().replace("recplay_ops:Double", "recplay_ops:Twice"))
    with pytest.raises(ReplayError, match="node double: recorded with operator recplay_ops:Double, "
                                          "the graph has recplay_ops:Twice"):
        plan_graph_replay(GOLDEN, load_graph(other), ["src", "clk"], deterministic=True)
