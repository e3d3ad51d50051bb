#!/usr/bin/env python3
"""Recorder benchmark: a graph publishing 320x240 RGB-D at 30 Hz, odometry at 100 Hz and a
24-channel feature map at 5 Hz, recorded by ``atlas-flow record`` in its own process.

Phases (one invocation):
1. live — the graph runs under the launcher for ``--seconds``; the recorder records it.
   Reports write MB/s, messages published (counted by the publishing operator) vs recorded
   (counted in the file), and the recorder's peak RSS.
2. flood — one process publishes the same mix as fast as zenoh lets it (blocking puts) for a
   few seconds; the recorded RGB-D rate over 30 Hz is the headroom factor (a lower bound when
   nothing was lost: then the publisher, not the recorder, was the limit).
3. baselines — the same encoded messages written in-process with the raw ``mcap`` writer and
   with atlas-flow's ``McapSink`` (no zenoh): the ceiling of the file-writing part.

    .venv/bin/python tools/bench_record.py [--seconds 20] [--json OUT]
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import socket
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

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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


def _flood_publisher(port: int, seconds: float, fh: int, fw: int, counts_file: str) -> None:
    from atlas_flow.transport import Endpoints, TypedPublisher, open_session

    s = open_session(Endpoints(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]))
    pubs = {k: TypedPublisher(s, f"atlas/flood/sim/{k}", t, block=True)
            for k, t in (("rgbd", RGBD), ("odom", Odometry), ("features", FeatureMap))}
    rgbd, feats = make_frames(fh=fh, fw=fw)
    odom = Odometry(pose=Pose())
    deadline = time.monotonic() + 30
    while not all(p._pub.matching_status.matching for p in pubs.values()) and time.monotonic() < deadline:
        time.sleep(0.05)   # until the recorder has subscribed
    time.sleep(0.2)
    n = {"rgbd": 0, "odom": 0, "features": 0}
    # keep the live mix: per 1/5 s of data, 6 RGB-D frames, 20 odometry samples, 1 feature map
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        for j in range(20):
            if j % 10 == 0 or j % 10 == 3 or j % 10 == 6:
                pubs["rgbd"].put(rgbd[n["rgbd"] % len(rgbd)])
                n["rgbd"] += 1
            pubs["odom"].put(odom)
            n["odom"] += 1
        pubs["features"].put(feats[n["features"] % len(feats)])
        n["features"] += 1
    time.sleep(0.5)
    with open(counts_file, "w") as f:
        json.dump(n, f)
    s.close()


def phase_flood(seconds: float, tmp: str, fh: int, fw: int) -> dict:
    port = free_port()
    out = os.path.join(tmp, "flood.mcap")
    counts_file = os.path.join(tmp, "flood.json")
    # the publisher listens, the recorder joins it like it joins a running graph
    rec = start_recorder(["--connect", f"tcp/127.0.0.1:{port}", "--prefix", "atlas/flood"], out)
    pub = subprocess.run([sys.executable, os.path.abspath(__file__), "--flood-publisher", str(port), str(seconds),
                          str(fh), str(fw), counts_file], env=child_env(), cwd=ROOT, timeout=seconds + 120)
    if pub.returncode != 0:
        raise RuntimeError("flood publisher failed")
    time.sleep(1.0)
    rss, line = stop_recorder(rec)
    with open(counts_file) as f:
        published = json.load(f)
    recorded, size, _ = recorded_counts(out)
    busy = max(writer_throughput(out), 1e-9)
    lost = sum(published.values()) - sum(recorded.get(k, 0) for k in published)
    return {"published": published, "recorded": {k: recorded.get(k, 0) for k in published},
            "rgbd_hz": recorded.get("rgbd", 0) / busy, "write_mb_s": size / 1e6 / busy, "writer_busy_s": busy,
            "peak_rss_mb": rss, "lost": lost, "recorder_limited": lost > 0, "recorder_line": line}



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
    ap.add_argument("--flood-seconds", type=float, default=None, help="length of the flood phase (default min(5, seconds))")
    ap.add_argument("--feature-hw", default="240x320", help="feature map size HxW (24 channels, float16)")
    ap.add_argument("--json", help="write the results here")
    ap.add_argument("--flood-publisher", nargs=5, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.flood_publisher:
        port, secs, fh, fw, counts = a.flood_publisher
        _flood_publisher(int(port), float(secs), int(fh), int(fw), counts)
        return 0
    fh, fw = (int(v) for v in a.feature_hw.lower().split("x"))
    flood_s = a.flood_seconds if a.flood_seconds is not None else min(5.0, a.seconds)
    with tempfile.TemporaryDirectory(prefix="bench_record-") as tmp:
        live = phase_live(a.seconds, tmp, fh, fw)
        flood = phase_flood(flood_s, tmp, fh, fw)
        base = phase_baselines(a.seconds, tmp, fh, fw)
    published = sum(live["published"].values())
    recorded = sum(live["recorded"].values())
    headroom = flood["rgbd_hz"] / RATES["rgbd"]
    result = {
        "seconds": a.seconds, "feature_hw": [fh, fw], "input_mb_s": base["input_mb_s"],
        "published": published, "recorded": recorded, "equal": published == recorded,
        "published_by_topic": live["published"], "recorded_by_topic": live["recorded"],
        "write_mb_s": live["write_mb_s"], "peak_rss_mb": live["peak_rss_mb"],
        "headroom": headroom, "headroom_is_lower_bound": not flood["recorder_limited"],
        "flood": flood, "baselines": {k: v for k, v in base.items() if k != "input_mb_s"},
        "live_recorder_line": live["recorder_line"],
    }
    lb = "" if flood["recorder_limited"] else " (lower bound: publisher-limited, nothing lost)"
    print(f"{'phase':<22} {'MB/s':>8} {'RGB-D Hz':>9} {'published':>10} {'recorded':>9} {'peak RSS':>9}")
    print(f"{'live (recorder proc)':<22} {live['write_mb_s']:>8.1f} {live['recorded']['rgbd'] / max(live['duration_s'], 1e-9):>9.1f} "
          f"{published:>10} {recorded:>9} {live['peak_rss_mb']:>7.0f} MB")
    print(f"{'flood (recorder proc)':<22} {flood['write_mb_s']:>8.1f} {flood['rgbd_hz']:>9.1f} "
          f"{sum(flood['published'].values()):>10} {sum(flood['recorded'].values()):>9} {flood['peak_rss_mb']:>7.0f} MB")
    for k, v in base.items():
        if k != "input_mb_s":
            print(f"{k + ' (in-process)':<22} {v['write_mb_s']:>8.1f} {v['rgbd_hz']:>9.1f}")
    print(f"input {base['input_mb_s']:.1f} MB/s; recorded == published: {published == recorded}; "
          f"headroom {headroom:.1f}x over 30 Hz{lb}; recorder vs raw mcap writer "
          f"{flood['write_mb_s'] / base['raw_mcap']['write_mb_s']:.2f}x")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0 if published == recorded else 1


if __name__ == "__main__":
    sys.exit(main())
