"""The clusterer in a real graph: separate processes over zenoh on loopback. The region graph
appears as submaps arrive and a new task re-scores it at once (same tree, new scores)."""
import json
import os
import subprocess
import sys

import yaml

from atlas_flow.graph_network import free_port

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))


def test_region_graph_appears_and_retasking_rescores_it(tmp_path):
    tap = tmp_path / "tap.jsonl"
    graph = {
        "name": "clusterer-test",
        "network": {"mode": "peer", "multicast": False, "listen": [f"tcp/127.0.0.1:{free_port()}"]},
        "nodes": [
            {"id": "feed", "operator": "clusterer_ops:Feed", "params": {"submaps": 3},
             "inputs": {"tick": "timer/hz/4",
                        "graph": {"source": "clusterer/region_graph", "feedback": True}}},
            {"id": "clusterer", "operator": "operators.clusterer.operator:Clusterer",
             "params": {"samples": 1500},
             "inputs": {"submap_summary": {"source": "feed/submaps", "queue": {"policy": "fifo", "size": 16}},
                        "task": {"source": "feed/task", "latched": True}}},
            {"id": "tap", "operator": "clusterer_ops:Tap", "params": {"path": str(tap)},
             "inputs": {"graph": {"source": "clusterer/region_graph", "queue": {"policy": "fifo", "size": 16}},
                        "task": {"source": "feed/task", "queue": {"policy": "fifo", "size": 4}}},
             "ends_graph": True},
        ],
        "stop_grace_s": 2.0,
    }
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(graph, sort_keys=False))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([HERE, REPO, os.environ.get("PYTHONPATH", "")]),
               OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-m", "atlas_flow.cli", "run", str(path), "--no-record",
                           "--run-dir", str(tmp_path / "run")], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    recs = [json.loads(line) for line in tap.read_text().splitlines()]
    graphs = [r for r in recs if r["input"] == "graph"]
    # the graph appears and grows with the submaps before any task
    untasked = [g for g in graphs if g["task"] == ""]
    assert untasked and untasked[-1]["submaps"] == [0, 1, 2]
    assert all(s == 0 for s in untasked[-1]["scores"])
    a = next(g for g in graphs if g["task"] == "task A")
    b = next(g for g in graphs if g["task"] == "task B")
    assert a["ids"] == b["ids"] == untasked[-1]["ids"] and a["parents"] == b["parents"]
    assert a["scores"] != b["scores"] and all(s != 0 for s in b["scores"])
    # "immediately": the re-scored graph reaches the tap within a fraction of a second of the task
    task_b = next(r for r in recs if r["input"] == "task" and r["task"] == "task B")
    print(f"re-task latency (task publish -> re-scored graph at the tap): {(b['now'] - task_b['stamp']) / 1e6:.1f} ms")
    assert b["now"] - task_b["stamp"] < 0.5e9, (b["now"] - task_b["stamp"]) / 1e9
