#!/usr/bin/env python3
"""Makes the recordings under tests/data/ with the project's own tools (the real launcher,
runner and ``atlas-flow record``). Re-run after a change to the message types:

    .venv/bin/python tests/record/make_fixtures.py          (all)
    .venv/bin/python tests/record/make_fixtures.py golden   (only the pinned replay recording)
"""
from __future__ import annotations

import math
import os
import signal
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import recplay_helpers as H  # noqa: E402

sys.path.insert(0, H.ROOT)


def chain(out: str, tmp: str, clock: str = "wall") -> None:
    from atlas_flow.graph import load_graph

    g = H.write(os.path.join(tmp, f"recplay-{clock}.yaml"),
                H.chain_graph("recplay", H.free_port(), rate_hz=50, limit=40, clock=clock))
    rec = H.start_recorder(g, out)
    H.use_child_env()
    H.run_graph(load_graph(g), os.path.join(tmp, "run"))
    time.sleep(0.5)
    print(H.stop_recorder(rec).strip().splitlines()[-1])


def killed(out: str, tmp: str) -> None:
    """A recorder SIGKILLed while the graph runs: no summary, a cut-off last record."""
    from atlas_flow.graph import load_graph
    from atlas_flow.launcher import Launcher

    g = H.write(os.path.join(tmp, "killed.yaml"), H.chain_graph("recplay", H.free_port(), rate_hz=50, limit=0))
    rec = H.start_recorder(g, out, "--flush-s", "0.2", "--chunk-mb", "0.004")
    H.use_child_env()
    with open(os.devnull, "w") as devnull:
        launcher = Launcher(load_graph(g), run_dir=os.path.join(tmp, "run2"), console=devnull, record=False).start()
        time.sleep(3.0)
        rec.send_signal(signal.SIGKILL)
        rec.wait()
        launcher.stop()
        launcher.wait(15)
    size = os.path.getsize(out)
    # SIGKILL lands between writes: also cut the file inside its last record, as a crash mid-write would
    with open(out, "r+b") as f:
        f.truncate(size - 7)
    print(f"killed recorder left {size} bytes (cut to {size - 7})")


def mission(out: str) -> None:
    """One of every message the viewer draws, published on zenoh and recorded."""
    from atlas_flow.messages import Header, NDArray
    from atlas_flow.transport import Endpoints, TypedPublisher, open_session
    from operators import msgs as M

    port = H.free_port()
    s = open_session(Endpoints(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]))
    import subprocess
    rec = subprocess.Popen([H.PY, "-m", "atlas_flow.cli_record", "record", "--connect", f"tcp/127.0.0.1:{port}",
                            "--prefix", "atlas/mission", "-o", out], env=H.child_env(), stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, cwd=H.ROOT)
    rec.stdout.readline()
    kinds = {"sim/rgbd": M.RGBD, "sim/odom": M.Odometry, "mapper/local_map": M.LocalMap,
             "mapper/submaps": M.SubmapSummary, "clusterer/region_graph": M.RegionGraph,
             "global_planner/reference_path": M.Path, "local_planner/trajectory": M.Trajectory,
             "judge/verdict": M.Verdict, "mapper/local_relevance": M.LocalRelevance}
    pubs = {k: TypedPublisher(s, f"atlas/mission/{k}", t, block=True) for k, t in kinds.items()}
    deadline = time.monotonic() + 20
    while not all(p._pub.matching_status.matching for p in pubs.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    rng = np.random.default_rng(1)
    h, w = 24, 32
    for i in range(10):
        t = i * 100_000_000   # sim time: 0.1 s steps
        x, y, th = 0.2 * i, 0.05 * i, 0.1 * i
        hdr = lambda: Header(stamp=t, seq=i, frame_id="world")  # noqa: E731
        img = (rng.integers(0, 255, (h, w, 3))).astype(np.uint8)
        depth = np.full((h, w), 1.5 + 0.1 * i, np.float32)
        pose = M.Pose(t=[x, y, 0.5], q=[0.0, 0.0, math.sin(th / 2), math.cos(th / 2)])
        pubs["sim/rgbd"].put(M.RGBD(header=hdr(), rgb=NDArray.of(img), depth=NDArray.of(depth), pose=pose,
                                    intrinsics=M.Intrinsics(fx=30.0, fy=30.0, cx=16.0, cy=12.0, width=w, height=h)))
        pubs["sim/odom"].put(M.Odometry(header=hdr(), pose=pose, x=x, y=y, theta=th, v=0.2))
        if i % 3 == 0:
            n = 300
            pos = rng.normal(0, 1.0, (n, 3)).astype(np.float32) + np.array([x, y, 0.5], np.float32)
            pubs["mapper/local_map"].put(M.LocalMap(
                header=hdr(), positions=NDArray.of(pos), sigma=NDArray.of(np.full(n, 0.05, np.float32)),
                opacity=NDArray.of(np.full(n, 0.8, np.float32)),
                features=NDArray.of(rng.normal(0, 1, (n, 24)).astype(np.float16)),
                colors=NDArray.of(rng.integers(0, 255, (n, 3)).astype(np.uint8)) if i % 2 == 0 else None,
                submap_ids=[i // 3]))
            pubs["mapper/submaps"].put(M.SubmapSummary(
                header=hdr(), submap_id=i // 3, anchor=M.Pose(t=[x, y, 0.0]), positions=NDArray.of(pos[:50]),
                features=NDArray.of(rng.normal(0, 1, (50, 24)).astype(np.float16)), num_gaussians=n))
            sub = [M.SubmapNode(id=j, anchor=[0.6 * j, 0.15 * j, 0.0], score=0.1 * j, root=10 * j) for j in range(i // 3 + 1)]
            regions = [M.RegionNode(id=10 * j + k, submap_id=j, level=1 if k else 0, parent=-1 if k == 0 else 10 * j,
                                    position=[0.6 * j + 0.3 * k, 0.15 * j, 0.2], extent=[0.5, 0.5, 0.5],
                                    count=20, score=float(rng.random())) for j in range(i // 3 + 1) for k in range(3)]
            adj = [(j, j + 1) for j in range(i // 3)]
            pubs["clusterer/region_graph"].put(M.RegionGraph(header=hdr(), submaps=sub, regions=regions,
                                                             adjacency=adj, task="find the red chair"))
            pubs["global_planner/reference_path"].put(M.Path(
                header=hdr(), points=NDArray.of(np.array([[x, y, 0], [x + 1, y + 0.5, 0], [x + 2, y + 2, 0]], np.float32)),
                task="find the red chair", utility=0.5))
            score = rng.random((8, 8)).astype(np.float32)
            score[0, 0] = np.nan
            pubs["mapper/local_relevance"].put(M.LocalRelevance(header=hdr(), origin=[x - 0.4, y - 0.4], resolution=0.1,
                                                                score=NDArray.of(score), task="find the red chair"))
        states = np.array([[x + 0.1 * k, y, th] for k in range(5)], np.float32)
        pubs["local_planner/trajectory"].put(M.Trajectory(
            header=hdr(), states=NDArray.of(states), times=NDArray.of(np.arange(5, dtype=np.float32) * 0.2),
            controls=NDArray.of(np.tile(np.array([0.5, 0.0], np.float32), (5, 1)))))
        time.sleep(0.02)
    pubs["judge/verdict"].put(M.Verdict(header=Header(stamp=10 * 100_000_000, seq=11), done=True,
                                        task="find the red chair", description="a red chair is in view",
                                        score=0.91, backend="offline"))
    time.sleep(0.5)
    print(H.stop_recorder(rec).strip().splitlines()[-1])
    s.close()


def golden(out: str, tmp: str) -> None:
    """A pinned ("golden") recording for tests/replay/test_replay_golden.py: the chain graph on
    a sim clock, recorded by its own ``record:`` section (full profile: the sources' outputs and
    every node's input trace), so ``--replace src,clk --deterministic`` reproduces it exactly,
    even ``mix``, whose output depends on how its two inputs interleaved in the live run."""
    import shutil

    from atlas_flow.graph import load_graph
    from atlas_flow.launcher import Launcher

    text = H.golden_graph(H.free_port()) + f"record: {{path: '{tmp}/golden.mcap', topics: ['*', '*/_trace']}}\n"
    g = H.write(os.path.join(tmp, "golden.yaml"), text)
    H.use_child_env()
    with open(os.devnull, "w") as devnull:
        launcher = Launcher(load_graph(g), run_dir=os.path.join(tmp, "run3"), console=devnull).start()
        code = launcher.wait(60)
    assert code == 0, f"golden graph ended with {code}"
    shutil.copy(launcher.recording_path, out)
    print(f"golden recording: {os.path.getsize(out)} bytes")


def main() -> int:
    os.makedirs(H.DATA, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        if sys.argv[1:] == ["golden"]:   # only the pinned recording
            golden(os.path.join(H.DATA, "golden_chain.mcap"), tmp)
            return 0
        golden(os.path.join(H.DATA, "golden_chain.mcap"), tmp)
        chain(os.path.join(H.DATA, "record_chain.mcap"), tmp)
        chain(os.path.join(H.DATA, "record_sim_clock.mcap"), tmp, clock="sim")
        killed(os.path.join(H.DATA, "record_killed.mcap"), tmp)
        mission(os.path.join(H.DATA, "viewer_mission.mcap"))
    for f in sorted(os.listdir(H.DATA)):
        if f.endswith(".mcap"):
            print(f"{f}: {os.path.getsize(os.path.join(H.DATA, f))} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
