"""Replay fails loudly, with one line naming what is wrong: a recording that cannot stand in
for the replaced node, a lockstep that stalls, a replay that produced nothing; a cut-off
recording replays up to its last complete chunk with a warning."""
from __future__ import annotations

import os
import subprocess
import sys

from atlas_flow.lockstep import InputTrace
from atlas_flow.mcapio import META_RUN, McapReader, McapSink
from atlas_flow.messages import decode, encode, schema_hash
from operators.msgs import Odometry

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "record"))
import recplay_helpers as H  # noqa: E402

GOLDEN = os.path.join(H.DATA, "golden_chain.mcap")
KILLED = os.path.join(H.DATA, "record_killed.mcap")


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([H.PY, "-m", "atlas_flow.cli", *args], capture_output=True, text=True, timeout=timeout,
                          env=H.child_env(), cwd=H.ROOT)


def _rewrite(src: str, dst: str, keep=lambda topic: True, edit=lambda topic, data: data, topics: str = "",
             att=lambda topic, a: a) -> str:
    """A copy of recording ``src`` with some topics left out or some messages changed."""
    r = McapReader(src)
    msgs = list(r.records())
    run = dict(r.metadata(META_RUN) or {})
    if topics:
        run["topics"] = topics
    sink = McapSink(dst)
    sink.add_metadata(META_RUN, run)
    for m in msgs:
        if keep(m.topic):
            sink.write(m.topic, edit(m.topic, m.data), att(m.topic, m.channel.attachment), m.log_time,
                       m.publish_time, m.sequence)
    sink.close({})
    return dst


def _graph(tmp_path) -> str:
    return H.write(str(tmp_path / "golden.yaml"), H.golden_graph(H.free_port()))


def test_a_recording_without_the_replaced_nodes_outputs_is_refused(tmp_path):
    light = _rewrite(GOLDEN, str(tmp_path / "light.mcap"), keep=lambda t: not t.endswith("src/odom"),
                     topics="clk/*,double/*,mix/*,*/_trace")
    p = _cli("replay", light, "--graph", _graph(tmp_path), "--replace", "src,clk", "--deterministic")
    assert p.returncode == 1
    assert p.stderr.strip().splitlines()[-1] == (
        "replay: the recording lacks src/odom (outputs of src read by double.odom, mix.odom): it cannot stand in "
        "for src (record them: the graph's full record profile; `atlas-flow info` lists what a recording can replace)")
    info = _cli("info", light)
    assert "--replace: clk, double" in info.stdout and "not src: lacks src/odom" in info.stdout, info.stdout


def test_a_stalled_lockstep_names_the_node_and_the_input_it_waits_for(tmp_path):
    state = {"done": False}

    def edit(topic: str, data: bytes) -> bytes:
        b = decode(InputTrace, data)
        if topic.endswith("mix/_trace") and b.final and not state["done"]:
            state["done"] = True     # mix claims it handled a 999th twist from double
            code = b.inputs.index("twist")
            b.codes.append(code), b.k.append(999), b.stamp.append(0), b.seq.append(0)
        return encode(b) if topic.endswith("/_trace") else data

    bad = _rewrite(GOLDEN, str(tmp_path / "stall.mcap"), edit=lambda t, d: edit(t, d) if t.endswith("_trace") else d)
    assert state["done"]
    p = _cli("replay", bad, "--graph", _graph(tmp_path), "--replace", "src,clk", "--deterministic",
             "--run-dir", str(tmp_path / "run"), "--no-progress")
    assert p.returncode == 1, p.stdout + p.stderr
    line = p.stderr.strip().splitlines()[-1]
    assert line.startswith("replay: lockstep stalled after ") and \
        "1 recorded inputs not handled: mix waits for input twist (sample 999 of atlas/golden/double/twist; 40 were sent)" \
        in line, p.stderr


def test_a_replay_that_replays_nothing_fails(tmp_path):
    p = _cli("replay", GOLDEN, "--graph", _graph(tmp_path), "--replace", "src,clk", "--topics", "nothing/*",
             "--run-dir", str(tmp_path / "run"), "--no-progress", "--linger", "0.2")
    assert p.returncode == 1, p.stdout + p.stderr
    assert "replay: warning: no recorded topic matches nothing/*" in p.stderr
    assert p.stderr.strip().splitlines()[-1] == "replay: nothing was replayed from " + GOLDEN + " (topics nothing/*)"


def test_a_cut_off_recording_replays_to_its_last_chunk_with_a_warning():
    p = _cli("replay", KILLED, "--rate", "0", "--wait", "0", "--listen", f"tcp/127.0.0.1:{H.free_port()}",
             "--no-progress")
    assert p.returncode == 0, p.stderr
    assert "is cut off" in p.stderr and "replayed up to its last complete chunk" in p.stderr, p.stderr
    n = int(p.stdout.split("replayed ")[1].split(" messages")[0])
    assert n == sum(1 for _ in McapReader(KILLED).records()) > 0
    info = _cli("info", KILLED)
    assert "warning:   the recorder did not close this file" in info.stdout, info.stdout


def test_a_recording_of_another_version_names_the_message_that_changed(tmp_path):
    old = _rewrite(GOLDEN, str(tmp_path / "old.mcap"),
                   att=lambda t, a: a.split(b"#")[0] + b"#0123456789abcdef" if t.endswith("src/odom") else a)
    p = _cli("replay", old, "--graph", _graph(tmp_path), "--replace", "src,clk", "--deterministic")
    assert p.returncode == 1
    line = p.stderr.strip().splitlines()[-1]
    assert line.startswith(f"replay: {old} does not fit ") and line.endswith(
        "src/odom: operators.msgs:Odometry has another schema in the recording (0123456789abcdef) than in this "
        f"version ({schema_hash(Odometry)})"), p.stderr


def test_a_file_that_is_not_a_recording(tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a recording")
    p = _cli("replay", str(bad), "--rate", "0", "--wait", "0", "--listen", f"tcp/127.0.0.1:{H.free_port()}")
    assert p.returncode == 2 and p.stderr.strip() == f"replay: {bad}: {bad}: not an MCAP file (bad magic)", p.stderr
