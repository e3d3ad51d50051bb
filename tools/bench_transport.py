#!/usr/bin/env python3
"""Transport benchmark: atlas-flow operators against raw zenoh-python and dora-rs, in one invocation.

    .venv/bin/python tools/bench_transport.py [--json OUT] [--rounds N] [--repeat B] [--startup-runs K] [--dora PATH]

1. Round trip: Ping <-> Pong (atlas_flow.examples) launched from a graph by the launcher; the
   same between two raw zenoh-python processes; and between two dora-rs Python nodes run by
   ``dora run`` when dora is installed (``--dora``, ``$ATLAS_BENCH_DORA`` or ``dora`` on PATH;
   its nodes run with the python next to the ``dora`` binary, which must have ``dora-rs`` and
   ``pyarrow``; skipped with a note otherwise). Payloads of 64 B, 8 KB, 230 KB (a 320x240x3
   image), 1.2 MB and 4 MB, the same bytes for all three: median and p99. Each is two node
   processes plus one supervising process (launcher / none / the dora CLI with its daemon).
2. Throughput at 230 KB: one process sends a stream of samples as fast as it can to another
   (congestion control "drop", as the runtime's default); what arrives, per second.
3. Start-up of a 10-operator graph: from the `atlas-flow run` command to the moment every
   operator has received its first input (a chain of 10, so the last one receiving is the
   moment all have); with the launcher's zygote (default) and with ATLAS_FLOW_ZYGOTE=0.

The raw baseline is the least a Python program does with zenoh: both sides take each sample's
payload as ``bytes`` (``ZBytes.to_bytes()``), the pong side publishes those bytes back, both in
zenoh's callback thread. Its config is zenoh's default (``zenoh.Config()``: peer mode, shared
memory on with its transport optimisation for samples over 3 KB), with only what two processes
need to find each other set: a TCP endpoint on loopback, and multicast scouting off so that a
benchmark never joins another program's zenoh peers on the same machine.

This file also holds the two operators of the throughput graph (run as ``bench_transport:...``
with tools/ on PYTHONPATH) and the raw zenoh worker processes (``--raw ROLE``).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import msgspec
import numpy as np

from atlas_flow.examples import Blob, Scalar
from atlas_flow.graph_network import free_port
from atlas_flow.messages import NDArray, Tick
from atlas_flow.operator import Operator

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SIZES = [64, 8 * 1024, 320 * 240 * 3, 1_200_000, 4_000_000]
THROUGHPUT_SIZE = 320 * 240 * 3


LABELS = {64: "64 B", 8 * 1024: "8 KB", 320 * 240 * 3: "230 KB", 1_200_000: "1.2 MB", 4_000_000: "4 MB"}


def human(n: int) -> str:
    return LABELS.get(n, f"{n} B")


def stats_us(samples: list[float]) -> dict[str, float]:
    a = np.asarray(samples) * 1e6
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)), "n": int(a.size)}


# ---------------------------------------------------------------- throughput operators (atlas side)

class Blaster(Operator):
    """Once the drain says it is ready, sends ``count`` Blobs of ``size`` bytes back to back."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        count: int = 300
        size: int = THROUGHPUT_SIZE

    inputs = {"ready": Scalar}
    outputs = {"data": Blob}

    def setup(self) -> None:
        self.done = False

    def on_input(self, name: str, msg: Scalar) -> None:
        if self.done:
            return
        self.done = True
        data = NDArray.of(np.zeros(self.params.size, np.uint8))
        for _ in range(self.params.count):
            self.send("data", Blob(data=data, sent_ns=time.monotonic_ns()))


class Drain(Operator):
    """Counts Blobs; asks for them (``ready``) until the first arrives; writes the arrival
    statistics to ``out`` and stops once nothing came for ``idle_s``."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        out: str
        idle_s: float = 1.0

    inputs = {"data": Blob, "tick": Tick}
    outputs = {"ready": Scalar}

    def setup(self) -> None:
        self.n = 0
        self.nbytes = 0
        self.first = self.last = 0

    def on_input(self, name: str, msg) -> None:
        now = time.monotonic_ns()
        if name == "data":
            self.n += 1
            self.nbytes += len(msg.data.data)
            self.first = self.first or now
            self.last = now
        elif self.n == 0:
            self.send("ready", Scalar(value=1.0))
        elif now - self.last > self.params.idle_s * 1e9:
            write_drain(self.params.out, self.n, self.nbytes, self.first, self.last)
            self.ctx.request_stop(0)


def write_drain(path: str, n: int, nbytes: int, first: int, last: int) -> None:
    with open(path, "w") as f:
        json.dump({"received": n, "bytes": nbytes, "first_ns": first, "last_ns": last}, f)


# ---------------------------------------------------------------- raw zenoh workers

def raw_session(listen: list[str], connect: list[str]):
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    c.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(c)


def raw_pong(port: int) -> None:
    s = raw_session([f"tcp/127.0.0.1:{port}"], [])
    pub = s.declare_publisher("bench/pong")
    s.declare_subscriber("bench/ping", lambda sample: pub.put(sample.payload.to_bytes()))
    threading.Event().wait()  # until killed


def raw_ping(port: int, sizes: list[int], rounds: int, warmup: int, out: str) -> None:
    s = raw_session([], [f"tcp/127.0.0.1:{port}"])
    pub = s.declare_publisher("bench/ping")
    got = threading.Event()
    s.declare_subscriber("bench/pong", lambda sample: (sample.payload.to_bytes(), got.set()))
    results: dict[str, list[float]] = {}
    for size in sizes:
        payload = bytes(size)
        i = 0
        while i < warmup + rounds:
            got.clear()
            t0 = time.perf_counter()
            pub.put(payload)
            if not got.wait(1.0):  # lost before both sides had matched: send again
                continue
            dt = time.perf_counter() - t0
            if i >= warmup:
                results.setdefault(str(size), []).append(dt)
            i += 1
    Path(out).write_text(json.dumps(results))
    s.close()
    os._exit(0)


def raw_blaster(port: int, count: int, size: int) -> None:
    s = raw_session([f"tcp/127.0.0.1:{port}"], [])
    pub = s.declare_publisher("bench/data")
    ready = threading.Event()
    s.declare_subscriber("bench/ready", lambda sample: ready.set())
    ready.wait()
    payload = bytes(size)
    for _ in range(count):
        pub.put(payload)
    threading.Event().wait()  # until killed (keeps the session up while the drain finishes)


def raw_drain(port: int, out: str, idle_s: float = 1.0) -> None:
    s = raw_session([], [f"tcp/127.0.0.1:{port}"])
    ready = s.declare_publisher("bench/ready")
    state = {"n": 0, "bytes": 0, "first": 0, "last": 0}
    lock = threading.Lock()

    def cb(sample) -> None:
        data = sample.payload.to_bytes()
        now = time.monotonic_ns()
        with lock:
            state["n"] += 1
            state["bytes"] += len(data)
            state["first"] = state["first"] or now
            state["last"] = now

    s.declare_subscriber("bench/data", cb)
    while True:
        time.sleep(0.1)
        with lock:
            n, last = state["n"], state["last"]
        if n == 0:
            ready.put(b"1")
        elif time.monotonic_ns() - last > idle_s * 1e9:
            break
    write_drain(out, state["n"], state["bytes"], state["first"], state["last"])
    s.close()
    os._exit(0)


# ---------------------------------------------------------------- dora-rs nodes (run by `dora run`)

DORA_PING = r'''
import json, sys, time
import numpy as np, pyarrow as pa
from dora import Node

sizes, rounds, warmup, out = [int(x) for x in sys.argv[1].split(",")], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
node = Node()
payloads = {s: pa.array(np.zeros(s, np.uint8)) for s in sizes}
plan = [(s, i) for s in sizes for i in range(warmup + rounds)]
k, t0, started, heard, first = -1, 0.0, False, False, 0.0
results = {}

def send():
    global t0
    t0 = time.perf_counter()
    node.send_output("ping", payloads[plan[k][0]], {"k": k})

for event in node:
    if event["type"] != "INPUT":
        continue
    if event["id"] == "tick":
        if not started:
            started, k = True, 0
            send()
        elif not heard:
            send()  # lost before the pong side was up: again
        heard = False
        continue
    if event["metadata"].get("k") != k:
        continue
    dt = time.perf_counter() - t0
    first = first or time.time()
    heard = True
    size, i = plan[k]
    if i >= warmup:
        results.setdefault(str(size), []).append(dt)
    k += 1
    if k >= len(plan):
        break
    send()
with open(out, "w") as f:
    json.dump({"rtt": results, "first_pong_wall": first}, f)
'''

DORA_PONG = r'''
from dora import Node

node = Node()
for event in node:
    if event["type"] == "INPUT":
        node.send_output("pong", event["value"], event["metadata"])
'''


def find_dora(flag: str | None) -> tuple[str | None, str]:
    """The dora binary and the python its nodes run with, or (None, why not)."""
    import shutil

    dora = flag or os.environ.get("ATLAS_BENCH_DORA") or shutil.which("dora")
    if not dora or not Path(dora).exists():
        return None, "dora not found (pass --dora PATH, set ATLAS_BENCH_DORA, or put dora on PATH)"
    py = Path(dora).parent / "python"
    py = str(py) if py.exists() else (shutil.which("python3") or "python3")
    r = subprocess.run([py, "-c", "import dora, pyarrow, numpy"], capture_output=True, text=True)
    if r.returncode != 0:
        return None, f"{py} cannot import dora-rs / pyarrow / numpy: {r.stderr.strip().splitlines()[-1:]}"
    return dora, py


def dora_version(dora: str) -> str:
    r = subprocess.run([dora, "--version"], capture_output=True, text=True)
    return (r.stdout or r.stderr).strip()


def dora_pingpong(tmp: Path, dora: str, py: str, sizes: list[int], rounds: int,
                  warmup: int) -> tuple[dict[str, list[float]], float]:
    """Round trips between two dora Python nodes; also the seconds from the `dora run`
    command to the first answered ping."""
    d = tmp / "dora"
    d.mkdir(exist_ok=True)
    (d / "ping.py").write_text(DORA_PING)
    (d / "pong.py").write_text(DORA_PONG)
    out = d / "rtt.json"
    (d / "dataflow.yml").write_text(f"""nodes:
  - id: ping
    path: {py}
    args: {d / 'ping.py'} {','.join(map(str, sizes))} {rounds} {warmup} {out}
    inputs:
      pong: pong/pong
      tick: dora/timer/millis/500
    outputs: [ping]
  - id: pong
    path: {py}
    args: {d / 'pong.py'}
    inputs:
      ping: ping/ping
    outputs: [pong]
""")
    env = dict(os.environ, PATH=os.pathsep.join([str(Path(dora).parent), os.environ.get("PATH", "")]))
    t0 = time.time()
    r = subprocess.run([dora, "run", str(d / "dataflow.yml")], capture_output=True, text=True, timeout=300,
                       env=env, cwd=d)
    if not out.exists():
        raise RuntimeError(f"dora ping-pong failed (exit {r.returncode}):\n{r.stdout[-3000:]}{r.stderr[-3000:]}")
    res = json.loads(out.read_text())
    return res["rtt"], res["first_pong_wall"] - t0


# ---------------------------------------------------------------- the measurements

def env_with_tools() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def launch(graph: Path, run_dir: Path, timeout: float, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "atlas_flow.cli", "run", str(graph), "--run-dir", str(run_dir)],
                          capture_output=True, text=True, timeout=timeout, env={**env_with_tools(), **env}, cwd=REPO)


def worker(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--raw", *args], env=env_with_tools())


def atlas_pingpong(tmp: Path, sizes: list[int], rounds: int, warmup: int) -> dict[str, list[float]]:
    out = tmp / "atlas_rtt.json"
    graph = tmp / "pingpong.yaml"
    graph.write_text(f"""name: bench-pingpong
network: {{mode: peer, listen: [tcp/127.0.0.1:{free_port()}]}}
nodes:
  - id: ping
    operator: atlas_flow.examples:Ping
    params: {{sizes: {sizes}, rounds: {rounds}, warmup: {warmup}, out: {out}}}
    inputs: {{pong: {{source: pong/pong, feedback: true}}, tick: timer/hz/2}}
    ends_graph: true
  - id: pong
    operator: atlas_flow.examples:Pong
    inputs: {{ping: ping/ping}}
""")
    r = launch(graph, tmp / "run-pingpong", timeout=300)
    if r.returncode != 0 or not out.exists():
        raise RuntimeError(f"atlas ping-pong failed (exit {r.returncode}):\n{r.stdout[-3000:]}{r.stderr[-3000:]}")
    return json.loads(out.read_text())


def raw_pingpong(tmp: Path, sizes: list[int], rounds: int, warmup: int) -> dict[str, list[float]]:
    port = free_port()
    out = tmp / "raw_rtt.json"
    pong = worker("pong", str(port))
    try:
        ping = worker("ping", str(port), ",".join(map(str, sizes)), str(rounds), str(warmup), str(out))
        if ping.wait(300) != 0:
            raise RuntimeError("raw zenoh ping failed")
    finally:
        pong.kill()
        pong.wait()
    return json.loads(out.read_text())


def rate(d: dict, sent: int) -> dict[str, float]:
    span = max(d["last_ns"] - d["first_ns"], 1) / 1e9
    msgs = (d["received"] - 1) / span if d["received"] > 1 else 0.0
    return {"msgs_per_s": msgs, "MB_per_s": msgs * THROUGHPUT_SIZE / 1e6, "received": d["received"], "sent": sent}


def atlas_throughput(tmp: Path, count: int) -> dict[str, float]:
    out = tmp / "atlas_drain.json"
    graph = tmp / "throughput.yaml"
    graph.write_text(f"""name: bench-throughput
network: {{mode: peer, listen: [tcp/127.0.0.1:{free_port()}]}}
nodes:
  - id: blaster
    operator: bench_transport:Blaster
    params: {{count: {count}, size: {THROUGHPUT_SIZE}}}
    inputs: {{ready: {{source: drain/ready, feedback: true}}}}
  - id: drain
    operator: bench_transport:Drain
    params: {{out: {out}}}
    inputs:
      data: {{source: blaster/data, queue: {{policy: fifo, size: {count}}}}}
      tick: timer/hz/10
    ends_graph: true
""")
    r = launch(graph, tmp / "run-throughput", timeout=120)
    if r.returncode != 0 or not out.exists():
        raise RuntimeError(f"atlas throughput failed (exit {r.returncode}):\n{r.stdout[-3000:]}{r.stderr[-3000:]}")
    return rate(json.loads(out.read_text()), count)


def raw_throughput(tmp: Path, count: int) -> dict[str, float]:
    port = free_port()
    out = tmp / "raw_drain.json"
    blaster = worker("blaster", str(port), str(count), str(THROUGHPUT_SIZE))
    try:
        drain = worker("drain", str(port), str(out))
        try:
            if drain.wait(120) != 0:
                raise RuntimeError("raw zenoh drain failed")
        finally:
            drain.kill()
            drain.wait()
    finally:
        blaster.kill()
        blaster.wait()
    return rate(json.loads(out.read_text()), count)


def startup_graph(tmp: Path, n: int = 10) -> tuple[Path, Path]:
    """A chain counter -> scale x (n-2) -> collect: the last node's first input comes once
    every operator has received one."""
    first = tmp / "first_input.jsonl"
    nodes = ["  - id: n0\n    operator: atlas_flow.examples:Counter\n    inputs: {tick: timer/ms/5}\n"]
    for i in range(1, n - 1):
        src = "n0/value" if i == 1 else f"n{i - 1}/y"
        nodes.append(f"  - id: n{i}\n    operator: atlas_flow.examples:Scale\n    inputs: {{x: {src}}}\n")
    nodes.append(f"  - id: n{n - 1}\n    operator: atlas_flow.examples:Collect\n    params: {{path: {first}, count: 1}}\n"
                 f"    inputs: {{x: n{n - 2}/y}}\n    ends_graph: true\n")
    graph = tmp / "startup.yaml"
    graph.write_text(f"name: bench-startup\nnetwork: {{mode: peer, listen: [tcp/127.0.0.1:{free_port()}]}}\n"
                     "nodes:\n" + "".join(nodes))
    return graph, first


def startup(tmp: Path, runs: int, zygote: bool = True) -> tuple[list[float], list[list[tuple[float, str]]]]:
    """Seconds from the command to the last node's first input, per run; and per run the
    start-up trace (``ATLAS_FLOW_STARTUP_TRACE``): (seconds after the command, what)."""
    graph, first = startup_graph(tmp)
    out, traces = [], []
    for k in range(runs):
        first.unlink(missing_ok=True)
        trace = tmp / f"startup-trace-{k}-{int(zygote)}.txt"
        t0 = time.time_ns()
        r = launch(graph, tmp / f"run-startup-{k}-{int(zygote)}", timeout=120, ATLAS_FLOW_ZYGOTE="1" if zygote else "0",
                   ATLAS_FLOW_STARTUP_TRACE=str(trace))
        if r.returncode != 0 or not first.exists():
            raise RuntimeError(f"start-up graph failed (exit {r.returncode}):\n{r.stdout[-3000:]}{r.stderr[-3000:]}")
        out.append((json.loads(first.read_text().splitlines()[0])["now"] - t0) / 1e9)
        marks = []
        for line in (trace.read_text().splitlines() if trace.exists() else []):
            ns, _pid, what = line.split(" ", 2)
            marks.append(((int(ns) - t0) / 1e9, what))
        traces.append(sorted(marks))
    return out, traces


def startup_phases(marks: list[tuple[float, str]]) -> list[tuple[str, float, float]]:
    """(phase, first time, last time) over the nodes: where a start-up's time went."""
    import re

    phases: dict[str, list[float]] = {}
    for t, what in marks:
        key = re.sub(r"^node \S+: ", "nodes: ", what)
        key = re.sub(r" \(.*\)$", "", key)
        phases.setdefault(key, []).append(t)
    return sorted(((k, min(v), max(v)) for k, v in phases.items()), key=lambda x: x[1])


# ---------------------------------------------------------------- main

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--rounds", type=int, default=300, help="round trips per payload size")
    ap.add_argument("--warmup", type=int, default=30)
    ap.add_argument("--stream", type=int, default=300, help="samples sent in the throughput test")
    ap.add_argument("--startup-runs", type=int, default=3)
    ap.add_argument("--dora", help="the dora binary (default: $ATLAS_BENCH_DORA, else dora on PATH)")
    ap.add_argument("--skip-throughput", action="store_true", help="leave out the throughput test")
    ap.add_argument("--repeat", type=int, default=1,
                    help="measure the round trips in this many blocks, alternating atlas-flow / zenoh / dora "
                         "(each block --rounds/--repeat rounds), so that a changing load hits all alike")
    ap.add_argument("--raw", nargs="+", help=argparse.SUPPRESS)  # internal: a raw zenoh worker
    args = ap.parse_args(argv)
    if args.raw:
        role, *rest = args.raw
        if role == "pong":
            raw_pong(int(rest[0]))
        elif role == "ping":
            raw_ping(int(rest[0]), [int(x) for x in rest[1].split(",")], int(rest[2]), int(rest[3]), rest[4])
        elif role == "blaster":
            raw_blaster(int(rest[0]), int(rest[1]), int(rest[2]))
        elif role == "drain":
            raw_drain(int(rest[0]), rest[1])
        return 0

    load = os.getloadavg()
    print(f"bench_transport: {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}", flush=True)
    dora, dora_py = find_dora(args.dora)
    dora_note = "" if dora else dora_py
    print(f"dora-rs: {dora_version(dora) + ' (' + dora + ')' if dora else 'skipped: ' + dora_note}", flush=True)
    dora_rtt: dict[str, list[float]] = {}
    dora_first = None
    with tempfile.TemporaryDirectory(prefix="bench-transport-") as d:
        tmp = Path(d)
        atlas: dict[str, list[float]] = {}
        raw: dict[str, list[float]] = {}
        per_block = max(1, args.rounds // max(1, args.repeat))
        for b in range(max(1, args.repeat)):
            for k, v in atlas_pingpong(tmp, SIZES, per_block, args.warmup).items():
                atlas.setdefault(k, []).extend(v)
            for k, v in raw_pingpong(tmp, SIZES, per_block, args.warmup).items():
                raw.setdefault(k, []).extend(v)
            if dora and not dora_note:
                try:
                    d_rtt, d_first = dora_pingpong(tmp, dora, dora_py, SIZES, per_block, args.warmup)
                    for k, v in d_rtt.items():
                        dora_rtt.setdefault(k, []).extend(v)
                    dora_first = d_first if dora_first is None else min(dora_first, d_first)
                except (RuntimeError, subprocess.TimeoutExpired) as e:
                    dora_note = f"dora run failed: {str(e)[:300]}"
                    print(dora_note, flush=True)
            if args.repeat > 1:
                print(f"  round-trip block {b + 1}/{args.repeat} done, load {os.getloadavg()[0]:.2f}", flush=True)
        if not args.skip_throughput:
            try:
                thr_atlas = atlas_throughput(tmp, args.stream)
                thr_raw = raw_throughput(tmp, args.stream)
            except (RuntimeError, subprocess.TimeoutExpired) as e:  # the round trips are kept
                print(f"throughput test failed, left out: {str(e)[:300]}", flush=True)
                args.skip_throughput = True
        starts, start_traces = startup(tmp, args.startup_runs)
        starts_fresh, _ = startup(tmp, args.startup_runs, zygote=False)
    load_end = os.getloadavg()

    rtt = {str(s): {"atlas": stats_us(atlas[str(s)]), "zenoh": stats_us(raw[str(s)])} for s in SIZES}
    for s in SIZES:
        if str(s) in dora_rtt:
            rtt[str(s)]["dora"] = stats_us(dora_rtt[str(s)])
    ratio = {str(s): rtt[str(s)]["atlas"]["median_us"] / rtt[str(s)]["zenoh"]["median_us"] for s in SIZES}
    ratio_dora = {str(s): rtt[str(s)]["atlas"]["median_us"] / rtt[str(s)]["dora"]["median_us"]
                  for s in SIZES if "dora" in rtt[str(s)]}
    print(f"\nround trip (µs), {args.rounds} per size: median / p99; ratio = atlas-flow median / the other's")
    print(f"{'payload':>10} {'bytes':>9}   {'atlas-flow':>19}   {'zenoh (default cfg)':>19}   {'dora-rs':>19}"
          f"   {'vs zenoh':>8} {'vs dora':>8}")
    for s in SIZES:
        r = rtt[str(s)]
        cell = lambda k: (f"{r[k]['median_us']:9.1f} {r[k]['p99_us']:9.1f}" if k in r else f"{'-':>9} {'-':>9}")
        vd = f"{ratio_dora[str(s)]:7.2f}x" if str(s) in ratio_dora else f"{'-':>8}"
        print(f"{human(s):>10} {s:>9}   {cell('atlas')}   {cell('zenoh')}   {cell('dora')}   {ratio[str(s)]:7.2f}x {vd}")
    if not dora_rtt:
        print(f"  dora-rs: {dora_note}")
    if not args.skip_throughput:
        thr_ratio = thr_atlas["msgs_per_s"] / thr_raw["msgs_per_s"] if thr_raw["msgs_per_s"] else float("nan")
        print(f"\nthroughput at {human(THROUGHPUT_SIZE)} ({args.stream} sent back to back, congestion control drop):")
        for name, t in (("atlas-flow", thr_atlas), ("raw zenoh", thr_raw)):
            print(f"  {name:<11} {t['msgs_per_s']:8.0f} msg/s  {t['MB_per_s']:8.0f} MB/s  received {t['received']}/{t['sent']}")
        print(f"  ratio {thr_ratio:.2f}x")
    med = statistics.median(starts)
    med_fresh = statistics.median(starts_fresh)
    print("\nstart-up of a 10-operator graph (command -> every operator has its first input):")
    print(f"  nodes forked by the zygote (default)       median {med:.3f} s of {', '.join(f'{x:.3f}' for x in starts)}")
    print(f"  a fresh interpreter per node (ZYGOTE=0)    median {med_fresh:.3f} s of "
          f"{', '.join(f'{x:.3f}' for x in starts_fresh)}")
    k_med = min(range(len(starts)), key=lambda i: abs(starts[i] - med))
    phases = startup_phases(start_traces[k_med])
    if phases:
        print("  where the time went (the median run, seconds after the command; first .. last node):")
        for what, t_first, t_last in phases:
            span = f"{t_first:6.3f}" + (f" .. {t_last:6.3f}" if t_last - t_first > 1e-3 else "")
            print(f"    {span:<16} {what}")
    big = [str(320 * 240 * 3), "4000000"]
    ok_rtt = all(ratio[k] <= 1.2 for k in big)
    print(f"\ntargets: <= 1.2x zenoh (default config) at 230 KB and 4 MB: {'met' if ok_rtt else 'NOT met'} "
          f"({ratio[big[0]]:.2f}x, {ratio[big[1]]:.2f}x); ", end="")
    if big[0] in ratio_dora:
        print(f"<= 0.5x dora-rs at 230 KB: {'met' if ratio_dora[big[0]] <= 0.5 else 'NOT met'} "
              f"({ratio_dora[big[0]]:.2f}x); ", end="")
    print(f"start-up <= 1.0 s: {'met' if med <= 1.0 else 'NOT met'} ({med:.3f} s)")
    print(f"load average at the end {load_end[0]:.2f} {load_end[1]:.2f} {load_end[2]:.2f}")
    if args.json:
        import zenoh

        from atlas_flow import shm as atlas_shm

        out = {
            "ratio_vs_zenoh": ratio,
            "ratio_vs_dora": ratio_dora,
            "startup_10_operators_s": med,
            "startup_runs_s": starts,
            "startup_phases_s": [{"what": w, "first": a, "last": b} for w, a, b in phases],
            "startup_10_operators_no_zygote_s": med_fresh,
            "startup_no_zygote_runs_s": starts_fresh,
            "rtt_us": rtt,
            "atlas_shm": {"enabled": atlas_shm.ENABLED, "min_bytes": atlas_shm.MIN_BYTES,
                          "pool_bytes": atlas_shm.POOL_BYTES},
            "zenoh_baseline_config": {"shared_memory": json.loads(zenoh.Config().get_json("transport/shared_memory")),
                                      "set": ["listen/connect endpoints (tcp on loopback)",
                                              "scouting/multicast/enabled=false"]},
            "dora": {"binary": dora, "version": dora_version(dora) if dora else None, "note": dora_note,
                     "first_pong_after_command_s": dora_first},
            "rounds": args.rounds,
            "repeat": args.repeat,
            "cpus": os.cpu_count(),
            "load_average": load,
            "load_average_end": load_end,
        }
        if not args.skip_throughput:
            out["throughput_230kb"] = {"atlas": thr_atlas, "zenoh": thr_raw, "ratio": thr_ratio}
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
