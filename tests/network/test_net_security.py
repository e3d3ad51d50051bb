"""TLS with mutual authentication and zenoh access control, configured from the graph file,
exactly as docs/security.md shows: the page's openssl commands make the CA and certificates,
its graph section configures the two machines, and outside clients try their luck."""
from __future__ import annotations

import os
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor

import pytest
import yaml

from tests.network import twohost as th
from tests.network.ops import read_tap


def doc_block(marker: str) -> str:
    return th.doc_block("security.md", marker)


def make_certs(where: str) -> str:
    if shutil.which("openssl") is None:
        pytest.skip("the 'openssl' command is missing (apt-get install openssl)")
    os.makedirs(where, exist_ok=True)
    r = subprocess.run(["sh", "-e", "-c", doc_block("certs")], cwd=where, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    return os.path.join(where, "certs")


def test_doc_section_is_what_the_graph_accepts(tmp_path):
    """The documented section parses as a graph's network and machines sections."""
    from atlas_flow.graph import endpoints_for, parse_graph

    section = yaml.safe_load(doc_block("graph"))
    g = {"name": "doc", "nodes": [{"id": "n", "operator": "atlas_flow.examples:Counter",
                                   "machine": "robot", "inputs": {"tick": "timer/hz/1"}}], **section}
    (tmp_path / "g.yaml").write_text(yaml.safe_dump(g))
    spec = parse_graph((tmp_path / "g.yaml").read_text(), str(tmp_path / "g.yaml"))
    for role in ("launcher", "node"):
        ep = endpoints_for(spec, "robot", role)
        assert ep.tls["root_ca_certificate"] == str(tmp_path / "certs" / "ca.pem")
        assert ep.tls["connect_certificate"] == str(tmp_path / "certs" / "robot.pem")
        assert ep.tls["enable_mtls"] is True and ep.tls["verify_name_on_connect"] is True
        assert ep.access_control["default_permission"] == "deny"
    tool = endpoints_for(spec, "gpu", "tool")
    assert tool.tls["listen_private_key"] == str(tmp_path / "certs" / "gpu.key") and tool.access_control is None
    from atlas_flow.transport import zenoh_config
    c = zenoh_config(endpoints_for(spec, "robot", "launcher"))  # zenoh itself accepts every key
    assert '"default_permission":"deny"' in c.get_json("access_control").replace(" ", "")


def test_mtls_and_access_control_between_machines(two_hosts, tmp_path):
    net = two_hosts
    out = str(tmp_path)
    certs = make_certs(out)
    rogue = make_certs(os.path.join(out, "rogue"))   # same commands, another CA
    section = yaml.safe_load(doc_block("graph"))
    assert (net.robot.ip, net.gpu.ip) == ("10.77.1.1", "10.77.2.1"), "the doc's addresses"
    g = th.graph_dict(net.robot.ip, net.gpu.ip, out, record=False)
    g["network"] = section["network"]
    g["machines"] = section["machines"]
    graph = th.write_graph(os.path.join(out, "g.yaml"), g)

    robot, gpu = th.start_pair(net, graph, out)
    rtap = os.path.join(out, "robot_tap.jsonl")
    assert th.wait_for(lambda: sum(r["input"] == "cmd" for r in read_tap(rtap)) >= 10, 25), \
        th.read_log(os.path.join(out, "robot.log"))[-2000:] + th.read_log(os.path.join(out, "gpu.log"))[-2000:]

    ep = f"tls/{net.robot.ip}:7447"
    ca = ["--ca", os.path.join(certs, "ca.pem")]

    def ident(d: str, name: str) -> list[str]:
        return [*ca, "--cert", os.path.join(d, f"{name}.pem"), "--key", os.path.join(d, f"{name}.key")]

    # nobody without a certificate from our CA gets a session
    attempts = {
        "plain tcp": ["--connect", f"tcp/{net.robot.ip}:7447", "open"],
        "tls without a client certificate": ["--connect", ep, *ca, "open"],
        "certificate of another CA": ["--connect", ep, *ident(rogue, "robot"), "open"],
    }
    with ThreadPoolExecutor(len(attempts)) as pool:
        results = dict(zip(attempts, pool.map(lambda a: th.probe(net.robot, "--timeout", "3", *a), attempts.values())))
    for what, r in results.items():
        assert r["opened"] is False, (what, r)

    # an authenticated viewer may watch (a plain zenoh client: the run's keys, run/<run>/atlas/...) ...
    viewer = ["--connect", ep, *ident(certs, "viewer")]
    seen = th.probe(net.robot, *viewer, "sub", "run/twohost/atlas/twohost/sensor/odom", "--seconds", "1.5")
    assert seen["opened"] and seen["count"] > 5, seen
    # ... but not drive: its commands go out (it knows the subscribers) and are refused
    for key in ("run/twohost/atlas/twohost/driver/cmd_vel", "run/twohost/atlas/twohost/planner/cmd"):
        r = th.probe(net.robot, *viewer, "put", key, "--type", "operators.msgs:Twist", "--json", '{"v": 7.7}')
        assert r["opened"] and r["sent"] == 20 and r["matching"], (key, r)
    # a teleop identity may publish on the one key its policy allows
    teleop = ["--connect", ep, *ident(certs, "teleop")]
    r = th.probe(net.robot, *teleop, "put", "run/twohost/atlas/twohost/planner/cmd", "--type", "operators.msgs:Twist",
                 "--json", '{"v": 0.25, "w": 0.125}')
    assert r["opened"] and r["sent"] == 20, r
    assert th.wait_for(lambda: any(x["input"] == "cmd" and x["w"] == 0.125 for x in read_tap(rtap)), 5)

    rows = read_tap(rtap)
    assert not [x for x in rows if x.get("v") == 7.7], "a viewer's command reached the robot"
    assert robot.poll() is None and gpu.poll() is None
