#!/usr/bin/env python3
"""Recorder benchmark: a graph publishing 320x240 RGB-D at 30 Hz, odometry at 100 Hz and a
24-channel feature map at 5 Hz, recorded by ``atlas-flow record`` in its own process.

Phases (one invocation):
1. live — the graph runs under the launcher for ``--seconds``; the recorder records it.
   Reports write MB/s, messages published (counted by the publishing operator) vs recorded
   (counted in the file), and the recorder's peak RSS.
2. load — one process publishes the same mix at 2, 3, 4, 6, 8 x its rates, a few seconds
   each, to a recorder with a small queue; the fastest step recorded without loss, over 30 Hz
   RGB-D, is the headroom factor (a lower bound if no step lost anything).
3. baselines — the same encoded messages written in-process with the raw ``mcap`` writer and
   with atlas-flow's ``McapSink`` (no zenoh): the ceiling of the file-writing part.

    .venv/bin/python tools/bench_record.py [--seconds 20] [--json OUT]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import msgspec
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from atlas_flow.messages import NDArray, Tick, attachment_for, encode  # noqa: E402
from atlas_flow.graph_network import free_port  # noqa: E402
from atlas_flow.operator import Operator  # noqa: E402
from operators.msgs import RGBD, FeatureMap, Intrinsics, Odometry, Pose  # noqa: E402

RATES = {"rgbd": 30.0, "odom": 100.0, "features": 5.0}


# ---------------------------------------------------------------- synthetic sensor data

def make_frames(n: int = 4, h: int = 240, w: int = 320, fh: int = 240, fw: int = 320, dim: int = 24,
                seed: int = 0) -> tuple[list[RGBD], list[FeatureMap]]:
    """Smooth images with sensor-like noise (compress about as badly as real camera data)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    fyy, fxx = np.mgrid[0:fh, 0:fw]
    rgbd, feats = [], []
    for i in range(n):
        img = np.stack([(xx + yy + 7 * i) % 256, (2 * xx + i) % 256, (3 * yy) % 256], -1).astype(np.int16)
        img = np.clip(img + rng.integers(-8, 8, img.shape), 0, 255).astype(np.uint8)
        depth = (2.0 + np.sin((xx + i) / 40.0) + rng.normal(0, 0.01, (h, w))).astype(np.float32)
        rgbd.append(RGBD(rgb=NDArray.of(img), depth=NDArray.of(depth),
                         intrinsics=Intrinsics(fx=250.0, fy=250.0, cx=w / 2, cy=h / 2, width=w, height=h),
                         pose=Pose()))
        f = (rng.normal(0, 0.1, (fh, fw, dim)) + np.sin((fxx + i) / 30.0)[..., None]).astype(np.float16)
        feats.append(FeatureMap(features=NDArray.of(f), backend="bench", dim=dim, full_dim=512))
    return rgbd, feats


class BenchSensors(Operator):
    """The publishing side of the live phase: one output per sensor, each on its own timer."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        feature_h: int = 240
        feature_w: int = 320
        counts_file: str = ""

    inputs = {"rgbd_tick": Tick, "odom_tick": Tick, "features_tick": Tick}
    outputs = {"rgbd": RGBD, "odom": Odometry, "features": FeatureMap}

    def setup(self) -> None:
        self.rgbd, self.feats = make_frames(fh=self.params.feature_h, fw=self.params.feature_w)
        self.n = {"rgbd": 0, "odom": 0, "features": 0}
        self.seqs: dict[str, list[int]] = {k: [] for k in self.n}   # header.seq of each sample sent

    def on_input(self, name: str, msg: Tick) -> None:
        out = name[: -len("_tick")]
        i = self.n[out]
        if out == "rgbd":
            m = self.rgbd[i % len(self.rgbd)]
        elif out == "features":
            m = self.feats[i % len(self.feats)]
        else:
            m = Odometry(pose=Pose(t=[i * 0.01, 0.0, 0.0]), x=i * 0.01)
        m.header = self.ctx.header("world")
        self.send(out, m)
        self.n[out] = i + 1
        self.seqs[out].append(m.header.seq)

    def teardown(self) -> None:
        if self.params.counts_file:
            with open(self.params.counts_file, "w") as f:
                json.dump(self.seqs, f)


# ---------------------------------------------------------------- helpers

def peak_rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([HERE, ROOT] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def start_recorder(args: list[str], out: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "atlas_flow.cli_record", "record", "-o", out, "--quiet", *args],
                            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)


def stop_recorder(p: subprocess.Popen) -> tuple[float, str]:
    rss = peak_rss_mb(p.pid)
    p.send_signal(signal.SIGINT)
    text, _ = p.communicate(timeout=120)
    return rss, text.strip().splitlines()[-1] if text.strip() else ""


def recorded_counts(path: str) -> tuple[dict[str, int], int, float]:
    from atlas_flow.mcapio import read_info

    info = read_info(path)
    return {t.rsplit("/", 1)[-1]: s.count for t, s in info.topics.items()}, info.file_size, info.duration_s


def recorded_seqs(path: str) -> dict[str, list[int]]:
    from atlas_flow.mcapio import McapReader

    out: dict[str, list[int]] = {}
    for m in McapReader(path).records():
        out.setdefault(m.topic.rsplit("/", 1)[-1], []).append(m.sequence)
    return out


def writer_throughput(path: str) -> float:
    """Seconds the recorder's writer was busy: first sample received -> last sample written."""
    from atlas_flow.mcapio import META_STATS, McapReader

    r = McapReader(path)
    r.time_range()
    st = r.metadata(META_STATS) or {}
    return (int(st.get("last_write_ns", 0)) - int(st.get("first_receive_ns", 0))) / 1e9


# ---------------------------------------------------------------- phases

def phase_live(seconds: float, tmp: str, fh: int, fw: int) -> dict:
    from atlas_flow.graph import parse_graph
    from atlas_flow.launcher import Launcher

    port = free_port()
    counts_file = os.path.join(tmp, "published.json")
    text = f"""
name: bench
network: {{listen: [tcp/127.0.0.1:{port}]}}
nodes:
  - id: sim
    operator: bench_record:BenchSensors
    params: {{feature_h: {fh}, feature_w: {fw}, counts_file: {counts_file}}}
    inputs:
      rgbd_tick: timer/hz/{RATES['rgbd']:g}
      odom_tick: timer/hz/{RATES['odom']:g}
      features_tick: timer/hz/{RATES['features']:g}
"""
    gpath = os.path.join(tmp, "bench.yaml")
    with open(gpath, "w") as f:
        f.write(text)
    spec = parse_graph(text, gpath)
    out = os.path.join(tmp, "live.mcap")
    rec = start_recorder(["--graph", gpath], out)
    time.sleep(1.5)   # recorder connected before the first sample
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = child_env()["PYTHONPATH"]
    try:
        with open(os.devnull, "w") as devnull:
            launcher = Launcher(spec, run_dir=os.path.join(tmp, "run"), console=devnull, record=False)
            launcher.start()
            t0 = time.monotonic()
            while time.monotonic() - t0 < seconds + 1.0:   # +1 s: the operator's setup
                launcher.poll()
                time.sleep(0.1)
            launcher.stop()
            launcher.wait(30)
    finally:
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old
    time.sleep(1.0)
    rss, line = stop_recorder(rec)
    with open(counts_file) as f:
        sent = json.load(f)
    got = recorded_seqs(out)
    _, size, dur = recorded_counts(out)
    # the recorder joins a running graph: compare over the span it was listening (header.seq
    # numbers every sample of the node), so samples before it connected do not count as lost
    lo = min((min(v) for v in got.values() if v), default=0)
    hi = max((max(v) for v in got.values() if v), default=-1)
    published = {k: sum(1 for q in v if lo <= q <= hi) for k, v in sent.items()}
    recorded = {k: sum(1 for q in got.get(k, []) if lo <= q <= hi) for k in sent}
    return {"published": published, "recorded": recorded,
            "published_total": {k: len(v) for k, v in sent.items()},
            "file_mb": size / 1e6, "duration_s": dur, "write_mb_s": size / 1e6 / max(dur, 1e-9),
            "peak_rss_mb": rss, "recorder_line": line}


def _paced_publisher(port: int, factors: list[float], step_s: float, fh: int, fw: int, counts_file: str) -> None:
    """Publishes the live mix at ``factor`` x its rates, one step per factor, each on its own
    keys (``atlas/load/x<factor>/...``) so the recording tells the steps apart."""
    from atlas_flow.transport import Endpoints, TypedPublisher, open_session

    s = open_session(Endpoints(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]))
    rgbd, feats = make_frames(fh=fh, fw=fw)
    odom = Odometry(pose=Pose())
    types = {"rgbd": RGBD, "odom": Odometry, "features": FeatureMap}
    counts: dict[str, dict[str, int]] = {}
    for factor in factors:
        step = f"x{factor:g}"
        pubs = {k: TypedPublisher(s, f"atlas/load/{step}/{k}", t) for k, t in types.items()}
        deadline = time.monotonic() + 30
        while not all(p._pub.matching_status.matching for p in pubs.values()) and time.monotonic() < deadline:
            time.sleep(0.02)   # until the recorder has subscribed
        n = {k: 0 for k in types}
        t0 = time.monotonic()
        due = {k: t0 for k in types}
        period = {k: 1.0 / (RATES[k] * factor) for k in types}
        while True:
            k = min(due, key=due.get)
            if due[k] - t0 >= step_s:
                break
            wait = due[k] - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            m = rgbd[n[k] % len(rgbd)] if k == "rgbd" else feats[n[k] % len(feats)] if k == "features" else odom
            pubs[k].put(m)   # congestion control DROP, as the runners publish: loss shows up as loss
            n[k] += 1
            due[k] += period[k]
        counts[step] = {**n, "seconds": time.monotonic() - t0}
        time.sleep(1.5)   # the recorder drains its queue before the next step
    with open(counts_file, "w") as f:
        json.dump(counts, f)
    s.close()


def phase_headroom(factors: list[float], step_s: float, tmp: str, fh: int, fw: int) -> dict:
    """The live mix at increasing multiples of its rates; the highest multiple recorded without
    loss is the headroom. The recorder gets a small queue (32 MB) so that a writer slower than
    the input overflows within a step instead of hiding in the buffer."""
    port = free_port()
    out = os.path.join(tmp, "load.mcap")
    counts_file = os.path.join(tmp, "load.json")
    rec = start_recorder(["--connect", f"tcp/127.0.0.1:{port}", "--prefix", "atlas/load", "--queue-mb", "32"], out)
    pub = subprocess.run([sys.executable, os.path.abspath(__file__), "--paced-publisher", str(port), str(step_s),
                          str(fh), str(fw), counts_file, *map(str, factors)], env=child_env(), cwd=ROOT,
                         timeout=len(factors) * (step_s + 40) + 60)
    if pub.returncode != 0:
        raise RuntimeError("paced publisher failed")
    time.sleep(1.0)
    rss, line = stop_recorder(rec)
    with open(counts_file) as f:
        published = json.load(f)
    from atlas_flow.mcapio import read_info
    info = read_info(out)
    steps = []
    for step, n in published.items():
        got = {k: info.topics.get(f"atlas/load/{step}/{k}").count if f"atlas/load/{step}/{k}" in info.topics else 0
               for k in RATES}
        lost = sum(n[k] for k in RATES) - sum(got.values())
        mb = sum(s.bytes for t, s in info.topics.items() if t.startswith(f"atlas/load/{step}/"))
        steps.append({"factor": float(step[1:]), "published": {k: n[k] for k in RATES}, "recorded": got,
                      "lost": lost, "rgbd_hz": n["rgbd"] / n["seconds"], "mb_s": mb / 1e6 / n["seconds"]})
    ok = [s for s in steps if s["lost"] == 0]
    best = max(ok, key=lambda s: s["rgbd_hz"]) if ok else None
    return {"steps": steps, "headroom": (best["rgbd_hz"] / RATES["rgbd"]) if best else 0.0,
            "sustained_mb_s": best["mb_s"] if best else 0.0, "peak_rss_mb": rss, "recorder_line": line,
            "limited_by_recorder": any(s["lost"] for s in steps)}


def phase_baselines(seconds: float, tmp: str, fh: int, fw: int) -> dict:
    from mcap.writer import CompressionType, Writer

    from atlas_flow.mcapio import McapSink

    rgbd, feats = make_frames(fh=fh, fw=fw)
    odom = Odometry(pose=Pose())
    # one second of the live mix, pre-encoded
    sec: list[tuple[str, bytes, bytes]] = []
    for i in range(100):
        if i % 10 in (0, 3, 6):
            sec.append(("atlas/b/sim/rgbd", encode(rgbd[i % len(rgbd)]), attachment_for(RGBD)))
        sec.append(("atlas/b/sim/odom", encode(odom), attachment_for(Odometry)))
        if i % 20 == 0:
            sec.append(("atlas/b/sim/features", encode(feats[i % len(feats)]), attachment_for(FeatureMap)))
    per_sec_bytes = sum(len(p) for _, p, _ in sec)
    n_sec = max(2, int(min(seconds, 10)))
    res = {}
    path = os.path.join(tmp, "raw.mcap")
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=4 << 20, compression=CompressionType.ZSTD)
        w.start()
        chans = {}
        for key, _, att in sec:
            if key not in chans:
                sid = w.register_schema(att.decode(), "jsonschema", b"{}")
                chans[key] = w.register_channel(key, "msgpack", sid)
        t = 0
        for _ in range(n_sec):
            for key, payload, _ in sec:
                t += 1
                w.add_message(chans[key], log_time=t, data=payload, publish_time=t)
        w.finish()
    dt = time.perf_counter() - t0
    res["raw_mcap"] = {"write_mb_s": per_sec_bytes * n_sec / 1e6 / dt, "rgbd_hz": 30 * n_sec / dt}
    sink = McapSink(os.path.join(tmp, "sink.mcap"), compression="zstd")
    t0 = time.perf_counter()
    t = 0
    for _ in range(n_sec):
        for key, payload, att in sec:
            t += 1
            sink.write(key, payload, att, t)
    sink.close({})
    dt = time.perf_counter() - t0
    res["atlas_sink"] = {"write_mb_s": per_sec_bytes * n_sec / 1e6 / dt, "rgbd_hz": 30 * n_sec / dt}
    res["input_mb_s"] = per_sec_bytes / 1e6
    return res


# ---------------------------------------------------------------- main

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the live phase")
    ap.add_argument("--step-seconds", type=float, default=None, help="length of each load step (default min(4, seconds))")
    ap.add_argument("--factors", default="2,3,4,6,8", help="load steps, as multiples of the live rates")
    ap.add_argument("--feature-hw", default="240x320", help="feature map size HxW (24 channels, float16)")
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--paced-publisher", nargs="+", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.paced_publisher:
        port, secs, fh, fw, counts, *factors = a.paced_publisher
        _paced_publisher(int(port), [float(f) for f in factors], float(secs), int(fh), int(fw), counts)
        return 0
    fh, fw = (int(v) for v in a.feature_hw.lower().split("x"))
    step_s = a.step_seconds if a.step_seconds is not None else min(4.0, a.seconds)
    factors = [float(f) for f in a.factors.split(",") if f]
    with tempfile.TemporaryDirectory(prefix="bench_record-") as tmp:
        live = phase_live(a.seconds, tmp, fh, fw)
        load = phase_headroom(factors, step_s, tmp, fh, fw)
        base = phase_baselines(a.seconds, tmp, fh, fw)
    published = sum(live["published"].values())
    recorded = sum(live["recorded"].values())
    result = {
        "seconds": a.seconds, "feature_hw": [fh, fw], "input_mb_s": base["input_mb_s"],
        "published": published, "recorded": recorded, "equal": published == recorded,
        "published_by_topic": live["published"], "recorded_by_topic": live["recorded"],
        "write_mb_s": live["write_mb_s"], "peak_rss_mb": live["peak_rss_mb"],
        "headroom": load["headroom"], "headroom_is_lower_bound": not load["limited_by_recorder"],
        "sustained_mb_s": load["sustained_mb_s"], "load": load,
        "baselines": {k: v for k, v in base.items() if k != "input_mb_s"},
        "live_recorder_line": live["recorder_line"],
    }
    print(f"{'phase':<26} {'MB/s':>8} {'RGB-D Hz':>9} {'published':>10} {'recorded':>9} {'lost':>6}")
    print(f"{'live x1 (recorder proc)':<26} {live['write_mb_s']:>8.1f} "
          f"{live['recorded']['rgbd'] / max(live['duration_s'], 1e-9):>9.1f} {published:>10} {recorded:>9} "
          f"{published - recorded:>6}   peak RSS {live['peak_rss_mb']:.0f} MB")
    for st in load["steps"]:
        print(f"{'load x%g (recorder proc)' % st['factor']:<26} {st['mb_s']:>8.1f} {st['rgbd_hz']:>9.1f} "
              f"{sum(st['published'].values()):>10} {sum(st['recorded'].values()):>9} {st['lost']:>6}")
    for k, v in base.items():
        if k != "input_mb_s":
            print(f"{k + ' (in-process)':<26} {v['write_mb_s']:>8.1f} {v['rgbd_hz']:>9.1f}")
    lb = "" if load["limited_by_recorder"] else " (lower bound: no step lost anything)"
    print(f"input {base['input_mb_s']:.1f} MB/s; recorded == published: {published == recorded}; "
          f"headroom {load['headroom']:.1f}x over 30 Hz{lb}; sustained {load['sustained_mb_s']:.0f} MB/s "
          f"= {load['sustained_mb_s'] / base['raw_mcap']['write_mb_s']:.2f}x the raw mcap writer in-process")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0 if published == recorded else 1


if __name__ == "__main__":
    sys.exit(main())
