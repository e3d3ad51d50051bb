"""The two-machine test graph (robot + gpu), written for given addresses, and the helpers that
run ``atlas-flow run G.yaml --machine NAME`` in each namespace."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from typing import Any, Callable

import yaml

from tests.network.netns import Host, TwoHosts

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PORT = 7447
OPS = "tests.network.ops"
DRIVER = "operators.driver.operator:Driver"

# What docs/multi-machine.md recommends for a robot on a radio link, as measured by
# test_net_linkloss.py: a lease longer than the outages to ride through (zenoh's default is
# 10 s; when a lease expires over a dead TCP link, zenoh 1.10 closes it with a 10 s SO_LINGER
# that blocks the process's receive threads, robot-local traffic included), and a quick retry
# of the configured endpoint (default 1..4 s) for when a transport did close.
ROBOT_LINK = {
    "transport/link/tx/lease": 30000,
    "connect/retry": {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2},
}


def graph_dict(robot_ip: str, gpu_ip: str, out_dir: str, *, name: str = "twohost", proto: str = "tcp",
               tls: dict | None = None, machine_tls: dict[str, dict] | None = None,
               access_control: dict | None = None, hz: float = 20.0, zenoh: dict | None = None,
               record: bool = True) -> dict:
    """The graph: the robot streams odometry, the gpu plans commands, the robot's driver
    drives the base. Only the robot connects (to the gpu machine's fixed address); the gpu
    machine listens. No multicast: these endpoints are all either side knows."""
    g: dict[str, Any] = {
        "name": name,
        "description": "robot: sensor + base driver; gpu: planner (network tests)",
        "network": {"mode": "peer", "multicast": False},
        "machines": {
            "robot": {"listen": [f"{proto}/{robot_ip}:{PORT}"], "connect": [f"{proto}/{gpu_ip}:{PORT}"]},
            "gpu": {"listen": [f"{proto}/{gpu_ip}:{PORT}"], "connect": []},
        },
        "nodes": [
            {"id": "sensor", "machine": "robot", "operator": f"{OPS}:Sensor", "inputs": {"tick": f"timer/hz/{hz:g}"}},
            {"id": "planner", "machine": "gpu", "operator": f"{OPS}:Planner", "inputs": {"odom": "sensor/odom"}},
            {"id": "driver", "machine": "robot", "operator": DRIVER, "params": {"timeout_s": 0.5},
             "inputs": {"cmd_in": "planner/cmd", "tick": "timer/hz/50"}},
            {"id": "rtap", "machine": "robot", "operator": f"{OPS}:RobotTap",
             "params": {"path": os.path.join(out_dir, "robot_tap.jsonl")},
             "inputs": {"cmd": {"source": "planner/cmd", "queue": {"policy": "fifo", "size": 256}},
                        "cmd_vel": {"source": "driver/cmd_vel", "queue": {"policy": "fifo", "size": 256}},
                        "odom": {"source": "sensor/odom", "queue": {"policy": "fifo", "size": 256}}}},
            {"id": "gtap", "machine": "gpu", "operator": f"{OPS}:GpuTap",
             "params": {"path": os.path.join(out_dir, "gpu_tap.jsonl")},
             "inputs": {"odom": {"source": "sensor/odom", "queue": {"policy": "fifo", "size": 256}}}},
        ],
        "stop_grace_s": 2.0,
    }
    if tls is not None:
        g["network"]["tls"] = tls
    for m, t in (machine_tls or {}).items():
        g["machines"][m]["tls"] = t
    if access_control is not None:
        g["network"]["access_control"] = access_control
    if zenoh:
        g["network"]["zenoh"] = zenoh
    if record and recorder_available():
        g["record"] = {"path": os.path.join(out_dir, "rec-{machine}.mcap"), "compression": "none"}
    return g


def doc_block(doc: str, marker: str) -> str:
    """The fenced code block after ``<!-- test: MARKER -->`` in docs/DOC."""
    import re

    with open(os.path.join(REPO, "docs", doc), encoding="utf-8") as f:
        text = f.read()
    m = re.search(r"<!-- test: " + re.escape(marker) + r" -->\s*```\w*\n(.*?)```", text, re.S)
    if not m:
        raise LookupError(f"docs/{doc} has no block marked {marker!r}")
    return m.group(1)


def with_taps(g: dict, out_dir: str) -> dict:
    """``g`` plus the two recording taps the tests measure from (robot side and gpu side)."""
    taps = [n for n in graph_dict("0.0.0.0", "0.0.0.0", out_dir, record=False)["nodes"] if n["id"] in ("rtap", "gtap")]
    return dict(g, nodes=list(g["nodes"]) + taps)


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
    e["PYTHONPATH"] = os.pathsep.join([REPO, e.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return e


def launch(host: Host, graph: str, machine: str, log_path: str) -> subprocess.Popen:
    """``atlas-flow run GRAPH --machine MACHINE`` inside ``host``'s namespace."""
    log = open(log_path, "w", encoding="utf-8")
    run_dir = os.path.join(os.path.dirname(log_path), f"run-{machine}")
    try:
        return host.popen([sys.executable, "-m", "atlas_flow.cli", "run", graph, "--machine", machine,
                           "--run-dir", run_dir], stdout=log, stderr=subprocess.STDOUT, env=env(), cwd=REPO)
    finally:
        log.close()  # the child has its own descriptor


def start_pair(net: TwoHosts, graph: str, out_dir: str) -> tuple[subprocess.Popen, subprocess.Popen]:
    gpu = launch(net.gpu, graph, "gpu", os.path.join(out_dir, "gpu.log"))
    robot = launch(net.robot, graph, "robot", os.path.join(out_dir, "robot.log"))
    return robot, gpu


def wait_for(pred: Callable[[], bool], timeout: float, every: float = 0.1) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(every)
    return bool(pred())


def read_log(path: str) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.read()
    except FileNotFoundError:
        return ""


def probe(host: Host, *args: str, timeout: float = 30.0) -> dict:
    """Run tests/network/zprobe.py inside ``host``; its JSON line as a dict."""
    import json

    r = host.run([sys.executable, os.path.join(REPO, "tests", "network", "zprobe.py"), *args],
                 env=env(), cwd=REPO, timeout=timeout)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"zprobe {' '.join(args)} gave no result: {r.stderr[-1500:]}")
    return json.loads(lines[-1])
