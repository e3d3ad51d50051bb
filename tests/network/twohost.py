"""The two-machine test graph (robot + gpu), written for given addresses, and the helpers that
run ``atlas-flow run G.yaml --machine NAME`` in each namespace."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from typing import Any

import yaml

from netns import Host, TwoHosts

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
HERE = os.path.dirname(os.path.abspath(__file__))
PORT = 7447


def graph_dict(robot_ip: str, gpu_ip: str, out_dir: str, *, name: str = "twohost", proto: str = "tcp",
               tls: dict | None = None, access_control: dict | None = None, hz: float = 20.0,
               timeout_s: float = 0.5, zenoh: dict | None = None) -> dict:
    """The graph: robot streams odometry, gpu plans commands, the robot's watchdog drives the
    base. Only the robot connects (to the gpu machine's fixed address); the gpu machine just
    listens. No multicast: the endpoints below are all either side knows."""
    g: dict[str, Any] = {
        "name": name,
        "description": "robot: sensor + watchdog driver; gpu: planner (network tests)",
        "network": {"mode": "peer", "multicast": False},
        "machines": {
            "robot": {"listen": [f"{proto}/{robot_ip}:{PORT}"], "connect": [f"{proto}/{gpu_ip}:{PORT}"]},
            "gpu": {"listen": [f"{proto}/{gpu_ip}:{PORT}"], "connect": []},
        },
        "nodes": [
            {"id": "sensor", "machine": "robot", "operator": "ops:Sensor", "inputs": {"tick": f"timer/hz/{hz:g}"}},
            {"id": "planner", "machine": "gpu", "operator": "ops:Planner", "inputs": {"odom": "sensor/odom"}},
            {"id": "driver", "machine": "robot", "operator": "ops:Watchdog", "params": {"timeout_s": timeout_s},
             "inputs": {"cmd_in": "planner/cmd", "tick": "timer/hz/50"}},
            {"id": "rtap", "machine": "robot", "operator": "ops:RobotTap",
             "params": {"path": os.path.join(out_dir, "robot_tap.jsonl")},
             "inputs": {"cmd": {"source": "planner/cmd", "queue": {"policy": "fifo", "size": 256}},
                        "cmd_vel": {"source": "driver/cmd_vel", "queue": {"policy": "fifo", "size": 256}}}},
            {"id": "gtap", "machine": "gpu", "operator": "ops:GpuTap",
             "params": {"path": os.path.join(out_dir, "gpu_tap.jsonl")},
             "inputs": {"odom": {"source": "sensor/odom", "queue": {"policy": "fifo", "size": 256}}}},
        ],
        "stop_grace_s": 2.0,
    }
    if tls is not None:
        g["network"]["tls"] = tls
    if access_control is not None:
        g["network"]["access_control"] = access_control
    if zenoh:
        g["network"]["zenoh"] = zenoh
    if recorder_available():
        g["record"] = {"path": os.path.join(out_dir, "{machine}.mcap"), "compression": "none"}
    return g


def recorder_available() -> bool:
    """``atlas-flow record`` is what the launcher starts for a graph's record section."""
    from atlas_flow.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return "record" in sub.choices


def write_graph(path: str, g: dict) -> str:
    with open(path, "w", encoding="utf-8") as f:
        yaml.safe_dump(g, f, sort_keys=False)
    return path


def env() -> dict[str, str]:
    e = dict(os.environ)
    # the test operators (``ops:...``) import from this folder; the package from the repo
    e["PYTHONPATH"] = os.pathsep.join([HERE, REPO, e.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    e.setdefault("ATLAS_FLOW_LOG", "INFO")
    return e


def launch(host: Host, graph: str, machine: str, log_path: str) -> subprocess.Popen:
    """``atlas-flow run GRAPH --machine MACHINE`` inside ``host``'s namespace."""
    log = open(log_path, "w", encoding="utf-8")
    run_dir = os.path.join(os.path.dirname(log_path), f"run-{machine}")
    return host.popen([sys.executable, "-m", "atlas_flow.cli", "run", graph, "--machine", machine,
                       "--run-dir", run_dir], stdout=log, stderr=subprocess.STDOUT, env=env(), cwd=REPO)


def wait_for(pred, timeout: float, every: float = 0.1) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(every)
    return bool(pred())


def start_pair(net: TwoHosts, graph: str, out_dir: str) -> tuple[subprocess.Popen, subprocess.Popen]:
    gpu = launch(net.gpu, graph, "gpu", os.path.join(out_dir, "gpu.log"))
    robot = launch(net.robot, graph, "robot", os.path.join(out_dir, "robot.log"))
    return robot, gpu


def read_log(path: str) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.read()
    except FileNotFoundError:
        return ""
