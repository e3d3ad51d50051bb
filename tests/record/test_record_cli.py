"""The commands as a user runs them: record (killed with SIGKILL), info, replay, diff."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import msgspec

from atlas_flow.graph import load_graph
from atlas_flow.launcher import Launcher
from atlas_flow.mcapio import McapReader, McapSink, read_info
from atlas_flow.record import Recorder
from atlas_flow.transport import Endpoints, open_session

import recplay_helpers as H

CHAIN = os.path.join(H.DATA, "record_chain.mcap")


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([H.PY, "-m", "atlas_flow.cli_record", *args], capture_output=True, text=True,
                          env=H.child_env(), cwd=H.ROOT, timeout=timeout)


def test_sigkilled_recorder_leaves_a_readable_file(tmp_path, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", H.child_env()["PYTHONPATH"])
    g = H.write(str(tmp_path / "g.yaml"), H.chain_graph("recplay", H.free_port(), rate_hz=50, limit=0, delay_s=0))
    out = str(tmp_path / "k.mcap")
    # as the launcher starts it: options, then patterns, then more options
    rec = H.start_recorder(g, out, "--compression", "lz4", "src/*", "double/*", "--flush-s", "0.2")
    with open(os.devnull, "w") as devnull:
        launcher = Launcher(load_graph(g), run_dir=str(tmp_path / "run"), console=devnull, record=False).start()
        try:
            time.sleep(2.5)
            rec.send_signal(signal.SIGKILL)
            rec.wait(10)
        finally:
            launcher.stop()
            launcher.wait(15)
    info = read_info(out)
    assert not info.complete and info.stats is None
    assert set(info.topics) == {"atlas/recplay/src/odom", "atlas/recplay/double/twist"}
    assert info.topics["atlas/recplay/src/odom"].count >= 25   # ~1 s of 50 Hz made it to disk
    assert info.run["graph_text"] == open(g).read()          # the graph file travels with the data
    assert all(c.message_encoding == "msgpack" for c in McapReader(out).channels())
    # `info` names what it could not read and still summarises the rest
    p = _cli("info", out)
    assert p.returncode == 0, p.stderr
    assert "NO SUMMARY" in p.stdout and "atlas/recplay/src/odom" in p.stdout and "lost:      unknown" in p.stdout
    j = json.loads(_cli("info", out, "--json").stdout)
    assert j["messages"] == info.messages and not j["complete"]
    # `replay` publishes every recovered message (here to a recorder joining its listen port)
    port = H.free_port()
    player = subprocess.Popen([H.PY, "-m", "atlas_flow.cli_record", "replay", out, "--listen", f"tcp/127.0.0.1:{port}",
                               "--rate", "0", "--wait", "2", "--no-progress"], env=H.child_env(), cwd=H.ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    s = open_session(Endpoints(mode="peer", connect=[f"tcp/127.0.0.1:{port}"]))
    again = str(tmp_path / "again.mcap")
    r = Recorder(s, again, prefix="atlas/recplay").start()
    text, _ = player.communicate(timeout=60)
    time.sleep(0.5)
    summary = r.stop()
    s.close()
    assert player.returncode == 0, text
    assert f"replayed {info.messages} messages" in text
    assert sum(summary.written.get(t, 0) for t in info.topics) == info.messages


def _copy_with_change(src: str, dst: str, topic: str, index: int, field: str, value) -> None:
    sink = McapSink(dst)
    n = 0
    for m in McapReader(src).records():
        data = m.data
        if m.topic.endswith(topic):
            if n == index:
                obj = msgspec.msgpack.decode(data)
                obj[field] = value
                data = msgspec.msgpack.encode(obj)
            n += 1
        sink.write(m.topic, data, m.channel.attachment, m.log_time, m.publish_time, m.sequence)
    sink.close()


def test_diff_exit_codes_and_first_difference(tmp_path):
    same = str(tmp_path / "same.mcap")
    changed = str(tmp_path / "changed.mcap")
    _copy_with_change(CHAIN, same, "double/twist", -1, "v", 0.0)
    _copy_with_change(CHAIN, changed, "double/twist", 5, "v", 123.5)
    p = _cli("diff", CHAIN, same)
    assert p.returncode == 0 and "identical: 160 messages on 3 topics" in p.stdout, p.stdout + p.stderr
    p = _cli("diff", CHAIN, changed)
    assert p.returncode == 1
    assert "double/twist[5]: v: 12.0 != 123.5" in p.stdout
    p = _cli("diff", CHAIN, changed, "--topics", "src/*", "mix/*")
    assert p.returncode == 0
    p = _cli("diff", CHAIN, changed, "--ignore", "v")
    assert p.returncode == 0


def test_diff_counts_and_arrays(tmp_path):
    from atlas_flow.diff import first_difference
    from atlas_flow.messages import NDArray
    import numpy as np

    a = np.zeros((3, 4), np.float32)
    b = a.copy()
    b[2, 1] = 0.5
    assert first_difference(NDArray.of(a), NDArray.of(b), "depth") == ("depth[2,1]", "0.0", "0.5")
    assert first_difference(NDArray.of(a), NDArray.of(a[:2]), "depth")[0] == "depth.shape"
    short = str(tmp_path / "short.mcap")
    sink = McapSink(short)
    for i, m in enumerate(McapReader(CHAIN).records()):
        if i < 150:
            sink.write(m.topic, m.data, m.channel.attachment, m.log_time)
    sink.close()
    p = _cli("diff", CHAIN, short)
    assert p.returncode == 1 and "(count)" in p.stdout


def test_replay_cli_deterministic_into_a_graph(tmp_path):
    g = H.write(str(tmp_path / "g.yaml"), H.chain_graph("recplay", H.free_port()))
    outs = []
    for n in "ab":
        out = str(tmp_path / f"{n}.mcap")
        p = _cli("replay", CHAIN, "--graph", g, "--replace", "src", "--deterministic", "--record", out,
                 "--run-dir", str(tmp_path / f"run-{n}"), timeout=120)
        assert p.returncode == 0, p.stdout + p.stderr
        assert "replayed 40 messages" in p.stdout and "lost 0" in p.stdout
        outs.append(out)
    p = _cli("diff", *outs)
    assert p.returncode == 0, p.stdout
    assert _cli("replay", CHAIN, "--deterministic").returncode == 2        # needs --graph
    p = _cli("replay", CHAIN, "--graph", g, "--replace", "nosuch", "--run-dir", str(tmp_path / "run-x"))
    assert p.returncode == 1 and "no node 'nosuch'" in p.stderr
