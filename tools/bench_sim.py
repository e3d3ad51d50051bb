"""Benchmark the simulator: sim steps per second with RGB + depth + labels rendered every step.

    .venv/bin/python tools/bench_sim.py [--frames 60] [--seed 0] [--json OUT]

For each world (full size) and resolution, the camera follows the ground-truth shortest path
from the world's start to a far target (so the views are the ones a mission sees), one
rendered frame per step. Reported: world size (geoms, m²), geoms drawn per frame after view
culling, and the rate with culling and, as the baseline in the same run, without it.
``--json OUT`` writes {"hz": {"indoor_320x240": ...}, "hz_nocull": {...}, "worlds": {...}}.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from operators.sim.core import SimConfig, SimCore  # noqa: E402
from operators.sim.groundtruth import shortest_path  # noqa: E402
from operators.sim.world import generate  # noqa: E402

ROUTES = {"indoor": ("refrigerator", "bed", "tv"), "outdoor": ("pier entrance", "minivan", "barrier")}
SIZES = ((320, 240), (160, 120))


def route_poses(world, n: int) -> list[tuple[float, float, float]]:
    """n poses along shortest paths from the start to the route targets, heading along the path."""
    pts = []
    for target in ROUTES[world.kind]:
        path = shortest_path(world, world.start[:2], (target,), 0.3).points
        if len(path) >= 2:
            pts.append(path)
    poses = []
    for path in pts:
        seg = np.diff(path, axis=0)
        seglen = np.hypot(seg[:, 0], seg[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(seglen)])
        for s in np.linspace(0, cum[-1], max(2, n // len(pts)), endpoint=False):
            k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
            a = (s - cum[k]) / max(seglen[k], 1e-9)
            x, y = path[k] + a * seg[k]
            poses.append((float(x), float(y), math.atan2(seg[k, 1], seg[k, 0])))
    return poses[:n]


def bench_one(world, w: int, h: int, poses, cull: bool) -> tuple[float, float]:
    cfg = SimConfig(width=w, height=h, camera_hz=100.0, physics_hz=100.0, odom_hz=100.0)
    core = SimCore(world, cfg)
    core.renderer.cull = cull
    drawn = []
    try:
        core.step()  # warm-up: first frame pays for texture upload
        t0 = time.perf_counter()
        for (x, y, th) in poses:
            core.base.x, core.base.y, core.base.theta = x, y, th
            out = core.step()
            drawn.append(out.frames[0].frame.drawn_geoms)
        dt = time.perf_counter() - t0
    finally:
        core.close()
    return len(poses) / dt, float(np.mean(drawn))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per measurement")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--no-baseline", action="store_true", help="skip the no-culling baseline")
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args(argv)

    result = {"hz": {}, "hz_nocull": {}, "drawn_geoms": {}, "worlds": {},
              "gl": os.environ.get("MUJOCO_GL", ""), "frames": args.frames}
    print(f"MUJOCO_GL={result['gl']}  frames per measurement={args.frames}")
    print(f"{'world':8} {'size':>8} {'geoms':>6} {'m2':>8} {'drawn':>6} {'hz':>7} {'no-cull hz':>10} {'ratio':>6}")
    for kind in ("indoor", "outdoor"):
        world = generate(kind, args.seed, args.scale)
        result["worlds"][kind] = {"geoms": world.n_geoms, "area_m2": round(world.area_m2, 1)}
        poses = route_poses(world, args.frames)
        for w, h in SIZES:
            key = f"{kind}_{w}x{h}"
            hz, drawn = bench_one(world, w, h, poses, True)
            result["hz"][key] = round(hz, 2)
            result["drawn_geoms"][key] = round(drawn, 1)
            base = None
            if not args.no_baseline:
                base, _ = bench_one(world, w, h, poses, False)
                result["hz_nocull"][key] = round(base, 2)
            ratio = f"{hz / base:6.2f}" if base else "     -"
            print(f"{kind:8} {w}x{h:<4} {world.n_geoms:6d} {world.area_m2:8.0f} {drawn:6.0f} {hz:7.1f} "
                  f"{(base or 0):10.1f} {ratio}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
