#!/usr/bin/env python
"""Chance-constrained collision check: spatial index vs brute force.

For each map size N (log-spaced 10 k … 10 M Gaussians, constant density: the map grows in area,
as a robot's map does), times the check of a 140-point, 5 m straight trajectory that runs along a
corridor whose walls sit at the query radius (so every point has Gaussians near it), with

- the index (``operators.planner.collision.GaussianIndex``, a 2-D k-d tree; built once per
  local-map update, its build time reported separately), and
- a brute-force torch baseline (distances from every point to every Gaussian, then the same
  exact probability where they are within the query radius),

in the same run, checks that both give the same safe/unsafe answer, prints a table and writes a
PNG plot.  ``--json OUT`` writes ``indexed_ms`` (the safe/unsafe check the planner uses),
``indexed_risk_ms`` (the full risk of every point), ``brute_ms`` and ``index_build_ms`` (each: N as
a string -> milliseconds) plus the settings.

    .venv/bin/python tools/bench_collision.py --max-n 1e6 --json runs/bench_collision.json
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from operators.planner.collision import (CollisionModel, GaussianIndex, brute_force_risk,  # noqa: E402
                                         check_radius, safe_distance)
from operators.testing.floorplans import scatter_gaussians  # noqa: E402

PRESETS = {
    # the planner's defaults for the simulated indoor robot (docs/planning.md)
    "sim": dict(r0=0.1, c=1.5, delta=1e-3),
    # the paper's Table of hyperparameters
    "paper": dict(r0=0.7, c=1.5, delta=1e-3),
}


def _median_ms(fn, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(1e3 * (time.perf_counter() - t0))
    return float(np.median(ts))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--min-n", type=float, default=1e4)
    ap.add_argument("--max-n", type=float, default=1e7, help="largest map (e.g. 1e6 for a quick run)")
    ap.add_argument("--steps", type=int, default=7, help="log-spaced sizes from min to max (inclusive)")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="sim")
    ap.add_argument("--points", type=int, default=140)
    ap.add_argument("--length", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--brute-repeats", type=int, default=3)
    ap.add_argument("--no-brute", action="store_true", help="skip the baseline (not for reported numbers)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads for the baseline (0: torch default)")
    ap.add_argument("--device", default="cpu", help="torch device of the baseline (cpu, cuda)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plot", default="", help="PNG path (default: next to --json, or runs/bench_collision.png)")
    ap.add_argument("--json", default="", help="write results to this JSON file")
    args = ap.parse_args(argv)

    import torch
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    pre = PRESETS[args.preset]
    sizes = np.unique(np.round(np.logspace(math.log10(args.min_n), math.log10(args.max_n), args.steps)).astype(np.int64))
    rng = np.random.default_rng(args.seed)
    # the corridor's walls start inside the query radius (the largest per-Gaussian safe
    # distance), so every point has Gaussians to evaluate and some of them fail
    reach = float(safe_distance(0.08, pre["r0"], pre["c"], pre["delta"]))
    halfwidth = 0.9 * reach
    traj = np.stack([np.linspace(0.0, args.length, args.points), np.zeros(args.points)], 1)
    print(f"preset {args.preset}: r0={pre['r0']} c={pre['c']} delta={pre['delta']}  query radius {reach:.3f} m  "
          f"trajectory {args.points} points over {args.length} m")
    print(f"{'N':>10} {'build ms':>10} {'check ms':>10} {'risk ms':>9} {'brute ms':>10} {'speed-up':>9} {'near/pt':>8} "
          f"{'unsafe':>7} agree")
    res: dict = {"indexed_ms": {}, "indexed_risk_ms": {}, "brute_ms": {}, "index_build_ms": {}, "unsafe_points": {},
                 "near_per_point": {}, "agree": {}, "r_star_m": {}}
    for n in sizes:
        pos, sig, op = scatter_gaussians(int(n), rng, clear_halfwidth=halfwidth, length=args.length)
        r_star = check_radius(sig, 1250.0, pre["r0"], pre["c"], pre["delta"])
        model = CollisionModel(r0=pre["r0"], c=pre["c"], delta=pre["delta"], r_star=max(r_star, 1e-3),
                               z_min=-1.0, z_max=3.0)
        t0 = time.perf_counter()
        index = GaussianIndex.from_gaussians(pos, sig, op, model)
        build = 1e3 * (time.perf_counter() - t0)
        safe = index.safe(traj)
        t_idx = _median_ms(lambda index=index: index.safe(traj), args.repeats)
        t_risk = _median_ms(lambda index=index: index.risk(traj), args.repeats)
        near = np.mean([len(x) for x in index.tree.query_ball_point(traj, index.reach)])
        t_bf = float("nan")
        agree = None
        if not args.no_brute:
            gx = torch.as_tensor(index.xy, dtype=torch.float32, device=args.device)
            gs = torch.as_tensor(index.sigma, dtype=torch.float32, device=args.device)
            # float32 for a fair speed; the answer is compared with the index's
            bf = brute_force_risk(traj, gx, gs, model, reach=index.reach, device=args.device, dtype=torch.float32)
            agree = bool(np.array_equal(bf <= model.delta, safe))
            reps = args.brute_repeats if n <= 1_000_000 else 1
            t_bf = _median_ms(lambda reach=index.reach: brute_force_risk(traj, gx, gs, model, reach=reach, device=args.device,
                                                       dtype=torch.float32), reps)
            del gx, gs
        key = str(int(n))
        res["indexed_ms"][key] = t_idx
        res["indexed_risk_ms"][key] = t_risk
        res["brute_ms"][key] = t_bf
        res["index_build_ms"][key] = build
        res["unsafe_points"][key] = int((~safe).sum())
        res["near_per_point"][key] = float(near)
        res["agree"][key] = agree
        res["r_star_m"][key] = r_star
        sp = t_bf / t_idx if t_idx > 0 and np.isfinite(t_bf) else float("nan")
        print(f"{n:>10d} {build:>10.1f} {t_idx:>10.3f} {t_risk:>9.3f} {t_bf:>10.1f} {sp:>9.0f} {near:>8.1f} "
              f"{int((~safe).sum()):>7d} {agree}")
        del pos, sig, op, index

    ks = list(res["indexed_ms"])
    if len(ks) >= 2:
        n0, n1 = float(ks[0]), float(ks[-1])
        slope = math.log(res["indexed_ms"][ks[-1]] / res["indexed_ms"][ks[0]]) / math.log(n1 / n0)
        res["indexed_loglog_slope"] = slope
        print(f"indexed time grows as N^{slope:.2f} (1 = linear)")
    res["settings"] = {"preset": args.preset, **pre, "points": args.points, "length_m": args.length,
                       "query_radius_m": reach, "corridor_halfwidth_m": halfwidth, "density_per_m2": 500.0, "repeats": args.repeats,
                       "torch_threads": torch.get_num_threads(), "device": args.device,
                       "cpu": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
    plot = args.plot or (os.path.splitext(args.json)[0] + ".png" if args.json else os.path.join("runs", "bench_collision.png"))
    for f in (plot, args.json):
        if f:
            os.makedirs(os.path.dirname(os.path.abspath(f)), exist_ok=True)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        xs = [int(k) for k in ks]
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.loglog(xs, [res["indexed_ms"][k] for k in ks], "o-", label="k-d tree check (safe?)")
        ax.loglog(xs, [res["indexed_risk_ms"][k] for k in ks], "o:", label="k-d tree, full risk")
        if not args.no_brute:
            ax.loglog(xs, [res["brute_ms"][k] for k in ks], "s-", label="brute force (torch)")
        ax.loglog(xs, [res["index_build_ms"][k] for k in ks], "^--", label="index build (per map update)")
        ax.axhline(5.0, color="grey", lw=0.8, ls=":", label="5 ms target")
        ax.set_xlabel("Gaussians in the map")
        ax.set_ylabel("ms")
        ax.set_title(f"{args.points}-point {args.length:g} m trajectory, preset {args.preset}")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(plot, dpi=120)
        res["plot"] = plot
        print(f"plot: {plot}")
    except Exception as e:  # a missing plotting backend must not lose the numbers
        print(f"plot skipped: {e}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
        print(f"json: {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
