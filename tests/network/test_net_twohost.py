"""Two machines on one box: ``atlas-flow run G.yaml --machine robot`` in one namespace and
``--machine gpu`` in the other, G being the graph of docs/multi-machine.md; data must flow
both ways over the graph file's endpoints alone, the CLI tools must see both machines, and
stopping the launchers must leave no process behind."""
from __future__ import annotations

import os
import re
import sys

import yaml

from tests.network import twohost as th
from tests.network.netns import stop_process
from tests.network.ops import read_tap


def _udp_sockets(host) -> list[str]:
    return [ln for ln in host.run(["ss", "-uanH"]).stdout.splitlines() if ln.strip()]


def test_documented_graph_flows_both_ways_between_namespaces(two_hosts, tmp_path):
    net = two_hosts
    out = str(tmp_path)
    g = yaml.safe_load(th.doc_block("multi-machine.md", "graph"))
    assert g["network"]["multicast"] is False
    assert (g["machines"]["robot"]["listen"], g["machines"]["gpu"]["listen"]) == \
        ([f"tcp/{net.robot.ip}:7447"], [f"tcp/{net.gpu.ip}:7447"]), "the doc's addresses are the namespaces'"
    graph = th.write_graph(os.path.join(out, "g.yaml"), th.with_taps(g, out))

    robot, gpu = th.start_pair(net, graph, out)
    rtap, gtap = os.path.join(out, "robot_tap.jsonl"), os.path.join(out, "gpu_tap.jsonl")
    # robot -> gpu (odometry) and gpu -> robot (commands, then the driver's output)
    assert th.wait_for(lambda: sum(r["input"] == "cmd" for r in read_tap(rtap)) >= 20, 25), \
        th.read_log(os.path.join(out, "robot.log"))[-2000:] + th.read_log(os.path.join(out, "gpu.log"))[-2000:]
    rows, odom = read_tap(rtap), read_tap(gtap)
    assert len(odom) >= 10
    cmds = [r for r in rows if r["input"] == "cmd"]
    # each command names the odometry sample it was planned from: a true round trip
    planned_from = {int(r["frame"].split(":")[1]) for r in cmds}
    assert planned_from & {r["seq"] for r in odom}
    assert any(r["input"] == "cmd_vel" and r["v"] > 0 for r in rows), "the driver never drove the base"

    # the doc's commands: a tool on the robot sees the gpu machine's topics and rates
    topics = net.robot.run([sys.executable, "-m", "atlas_flow.cli", "topics", "--graph", graph, "--machine", "robot",
                            "--duration", "1.5"], env=th.env(), cwd=th.REPO, timeout=30)
    assert topics.returncode == 0, topics.stderr[-1500:]
    assert "atlas/robot-gpu/planner/cmd" in topics.stdout and "atlas/robot-gpu/sensor/odom" in topics.stdout
    echo = net.gpu.run([sys.executable, "-m", "atlas_flow.cli", "echo", "driver/cmd_vel", "--graph", graph,
                        "--machine", "gpu", "--once", "--timeout", "10"], env=th.env(), cwd=th.REPO, timeout=30)
    assert echo.returncode == 0 and "operators.msgs:Twist" in echo.stdout, echo.stdout[-500:] + echo.stderr[-1500:]

    # nobody scouted: no UDP socket at all in either namespace (multicast scouting is UDP)
    for h in net.hosts:
        assert _udp_sockets(h) == [], f"{h.ns}: {_udp_sockets(h)}"
    # every connection is between the two machines' own addresses
    for h, other in ((net.robot, net.gpu), (net.gpu, net.robot)):
        est = h.run(["ss", "-tnH", "state", "established"]).stdout
        peers = set(re.findall(r"\s(\d+\.\d+\.\d+\.\d+):\d+\s*$", est, re.M))
        assert peers <= {h.ip, other.ip}, peers

    # a clean stop on both sides, and no orphan left in either namespace
    assert stop_process(robot) == 0
    assert stop_process(gpu) == 0
    assert th.wait_for(lambda: not net.robot.pids() and not net.gpu.pids(), 5), (net.robot.pids(), net.gpu.pids())
