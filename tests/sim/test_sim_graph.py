"""A real graph, headless: sim + driver + a planner that goes quiet, as separate processes
over zenoh on loopback, on the sim's clock. The driver's watchdog must stop the base."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from atlas_flow.graph_network import free_port

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]


GRAPH = """name: simdrive
network: {{mode: peer, listen: [tcp/127.0.0.1:{port}]}}
clock: {{mode: sim, source: sim/clock}}
stop_grace_s: 3.0
nodes:
  - id: sim
    operator: operators.sim.operator:Sim
    params: {{world: indoor, scale: 0.4, seed: 1, width: 80, height: 60, camera_hz: 5,
              tick_hz: 20, real_time_factor: 2.0, max_sim_s: 5.0, drive: wall}}
    inputs:
      cmd_vel: driver/cmd_vel
    ends_graph: true
  - id: driver
    operator: operators.driver.operator:Driver
    params: {{max_v: 0.5, timeout_s: 0.5}}
    inputs:
      cmd_in: planner/cmd
      tick: timer/hz/20
  - id: planner
    operator: sim_graph_ops:QuietingPlanner
    params: {{v: 0.4, talk_s: 2.0}}
    inputs:
      tick: timer/hz/10
  - id: probe
    operator: sim_graph_ops:Probe
    params: {{path: "{probe}"}}
    inputs:
      odom: {{source: sim/odom, queue: {{policy: fifo, size: 1000}}}}
      rgbd: {{source: sim/rgbd, queue: {{policy: fifo, size: 100}}}}
      collisions: sim/collisions
      clock: sim/clock
"""


def test_sim_driver_graph_runs_headless_and_the_watchdog_stops_the_base(tmp_path):
    probe = tmp_path / "probe.json"
    graph = tmp_path / "simdrive.yaml"
    graph.write_text(GRAPH.format(port=free_port(), probe=probe))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(REPO)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env.pop("DISPLAY", None)
    proc = subprocess.run([sys.executable, "-m", "atlas_flow.cli", "run", str(graph), "--no-record",
                           "--run-dir", str(tmp_path / "run")], capture_output=True, text=True, timeout=90,
                          env=env, cwd=REPO)
    logs = proc.stdout[-3000:] + proc.stderr[-3000:]
    assert proc.returncode == 0, logs
    seen = json.loads(probe.read_text())
    assert seen["clock"] >= 4.9e9, logs
    assert seen["rgbd"] >= 15 and seen["rgbd_shapes"][:3] == [60, 80, 3], logs
    odom = seen["odom"]
    assert len(odom) > 100
    moving = [o for o in odom if 0.8e9 < o[0] < 2.0e9]
    assert moving and all(o[3] > 0.1 for o in moving), logs
    late = [o for o in odom if o[0] > 3.2e9]
    assert late and all(o[3] == 0.0 for o in late), logs        # stopped by the watchdog
    assert late[0][1] == late[-1][1] and late[0][2] == late[-1][2]
    assert seen["collisions"] == 0
