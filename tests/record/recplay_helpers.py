"""Shared by the record/replay tests and tests/record/make_fixtures.py: graphs on free ports,
the recorder CLI as a process, environments for child processes."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from atlas_flow.graph_network import free_port  # noqa: F401 (the tests take it from here)

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
DATA = os.path.join(ROOT, "tests", "data")
PY = sys.executable


def child_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    paths = [HERE, ROOT] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])
    env["PYTHONPATH"] = os.pathsep.join(paths)
    env.setdefault("ATLAS_FLOW_LOG", "WARNING")
    env.update(extra or {})
    return env


def use_child_env() -> None:
    """The launcher copies os.environ into its children: make recplay_ops importable there."""
    os.environ.update(child_env())


def chain_graph(name: str, port: int, *, rate_hz: float = 50, limit: int = 60,
                factor: float = 2.0, mix: bool = True, clock: str = "wall", delay_s: float = 1.0) -> str:
    """src (timer) -> double -> mix (also fed by src: a diamond)."""
    def node(nid: str, op: str, inputs: str, outputs: str, params: str = "") -> str:
        return (f"  - id: {nid}\n    operator: recplay_ops:{op}\n    inputs: {inputs}\n"
                + (f"    params: {params}\n" if params else ""))
    text = f"name: {name}\nnetwork: {{listen: [tcp/127.0.0.1:{port}]}}\n"
    if clock == "sim":
        text += "clock: {mode: sim, source: clk/clock}\n"
    text += "nodes:\n"
    text += (f"  - id: src\n    operator: recplay_ops:Source\n    inputs: {{tick: timer/hz/{rate_hz:g}}}\n"
             f"    params: {{limit: {limit}, delay_s: {delay_s}}}\n    ends_graph: true\n")
    if clock == "sim":
        text += "  - id: clk\n    operator: recplay_ops:SimClock\n"
    fifo = "queue: {policy: fifo, size: 1000}"   # a busy machine must not make a test drop samples
    text += node("double", "Double", f"{{odom: {{source: src/odom, {fifo}}}}}", "[twist]", f"{{factor: {factor}}}")
    if mix:
        text += node("mix", "Mix", f"{{odom: {{source: src/odom, {fifo}}}, twist: {{source: double/twist, {fifo}}}}}",
                     "[mixed]")
    return text


def golden_graph(port: int) -> str:
    """The graph of tests/data/golden_chain.mcap (see make_fixtures.golden): the chain on a sim
    clock, with the order-sensitive ``mix``."""
    return chain_graph("golden", port, rate_hz=50, limit=40, clock="sim", delay_s=0.5)


def write(path: str, text: str) -> str:
    with open(path, "w") as f:
        f.write(text)
    return path


def start_recorder(graph_path: str, out: str, *extra: str) -> subprocess.Popen:
    p = subprocess.Popen([PY, "-m", "atlas_flow.cli_record", "record", "--graph", graph_path, "-o", out, *extra],
                         env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    line = p.stdout.readline()   # "recording ..." once subscribed
    if not line.startswith("recording"):
        p.kill()
        raise RuntimeError(f"recorder did not start: {line}{p.stdout.read()}")
    return p


def stop_recorder(p: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 30) -> str:
    p.send_signal(sig)
    out, _ = p.communicate(timeout=timeout)
    return out


def run_graph(spec, run_dir: str, *, seconds: float | None = None, timeout: float = 30.0) -> int:
    """Run under the real launcher until the graph ends (or ``seconds``); returns its exit code."""
    from atlas_flow.launcher import Launcher

    with open(os.devnull, "w") as devnull:
        launcher = Launcher(spec, run_dir=run_dir, console=devnull, record=False)
        launcher.start()
        try:
            code = launcher.wait(seconds if seconds is not None else timeout)
            if code is None and seconds is None:
                raise TimeoutError("graph did not end")
        finally:
            if launcher.exit_code is None:
                launcher.stop()
                launcher.wait(15)
        return launcher.exit_code or 0


def wait_connected(seconds: float = 1.0) -> None:
    time.sleep(seconds)
