"""Real ICL-NUIM frames through a real graph: dataset source -> mapper (separate processes,
zenoh on loopback) -> a saved map with Gaussians where the frames saw surfaces."""
import os
import subprocess
import sys

import pytest

from atlas_flow.graph_network import free_port

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.path.join(os.path.dirname(ROOT), "shared", "data", "icl-livingroom-5")


@pytest.mark.skipif(not os.path.isdir(DATA), reason=f"shared ICL frames not found at {DATA}")
@pytest.mark.timeout(300)
def test_dataset_frames_build_a_map_in_a_graph(tmp_path):
    out = tmp_path / "map"
    graph = open(os.path.join(ROOT, "graphs", "dataset_icl.yaml")).read()
    graph = graph.replace("tcp/127.0.0.1:7452", f"tcp/127.0.0.1:{free_port()}")
    (tmp_path / "g.yaml").write_text(graph)
    cmd = [sys.executable, "-m", "atlas_flow.cli", "run", str(tmp_path / "g.yaml"),
           "--set", f"camera.path={DATA}", "--set", f"mapper.save_map_on_exit={out}",
           "--exclude", "viewer", "--run-dir", str(tmp_path / "run")]
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=280)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert "all 5 frames sent" in p.stdout
    from operators.mapper.store import read_index
    index = read_index(str(out))
    assert sum(s["count"] for s in index["submaps"]) > 10_000
    assert sum(len(s["keyframes"]) for s in index["submaps"]) >= 2   # several real frames were fused
