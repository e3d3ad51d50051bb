#!/usr/bin/env python
"""Mapper benchmarks (CPU). Prints tables, writes PNG plots, optionally JSON.

    python tools/bench_mapper.py [--quick] [--json out.json] [--plot-dir DIR] [--threads N] [--backends torch,native]

(a) raster: forward+backward of 50k random Gaussians, 320x240, 28 channels, for the tile
    rasteriser's default settings and for the bounded prototype setting (16 px tiles, 32
    Gaussians per tile, no deeper chunks), for each of the CPU tile backends (``--backends``,
    default torch and native), with the ratio to the first.
(b) update: time per mapping update (default ~10 iterations) on the ICL frames at 160x120
    and 320x240 for each backend, with the final mapping loss and the PSNR of the final map
    rendered at the keyframes (so a faster backend is seen to map as well), and, in the same
    run, one optimisation iteration of the naive dense rasteriser (all visible Gaussians x all
    pixels) on the same map and keyframe, from which the dense update time is extrapolated
    (densify render + iterations x dense step).
(c) memory: a synthetic world of 10 M Gaussians (1 M with --quick) streamed through the
    submap cache along a path that mostly explores and sometimes turns back (reloading
    submaps from disk); resident memory is printed as the stored map grows.
"""
from __future__ import annotations

import argparse
import gc
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil
import torch

from operators.mapper.gaussians import GaussianSet
from operators.mapper.geometry import invert, make_keyframe
from operators.common.camera import PinholeCamera
from operators.mapper.mapping import GaussianMapper, MapperConfig, _render_cam
from operators.mapper.metrics import psnr
from operators.mapper.operator import MapperParams
from operators.mapper.raster import rasterize
from operators.mapper.store import SubmapStore
from operators.common.data import shared_data

ICL = str(shared_data("icl-livingroom-5"))


def rss_mb() -> float:
    return psutil.Process().memory_info().rss / 2**20


def best_of(fn, reps: int) -> tuple[float, float, float]:
    """(min, median) wall seconds and min CPU seconds of ``fn`` over ``reps`` runs after one
    warm-up (CPU time is the steadier one where other work shares the cores)."""
    fn()
    ts, cs = [], []
    for _ in range(reps):
        t, c = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    return min(ts), float(np.median(ts)), min(cs)


# ------------------------------------------------------------------------------------ (a)

def bench_raster(reps: int, backends: list[str]) -> list[dict]:
    cam = PinholeCamera(200.0, 200.0, 159.5, 119.5, 320, 240)
    g = torch.Generator().manual_seed(0)
    n = 50_000
    z = torch.rand(n, generator=g) * 3 + 1
    m = torch.stack([(torch.rand(n, generator=g) * 320 - 160) / 200 * z, (torch.rand(n, generator=g) * 240 - 120) / 200 * z, z], 1)
    s = z / 200 * (0.7 + torch.rand(n, generator=g) * 1.5)
    o = torch.rand(n, generator=g) * 0.8 + 0.1
    ch = torch.rand(n, 28, generator=g)
    rows = []
    for name, kw in [("tile 8, chunk 32, max_k 256 (default)", dict(tile=8, k=32, max_k=256)),
                     ("tile 16, k = max_k = 32 (bounded prototype)", dict(tile=16, k=32, max_k=32))]:
        for backend in backends:
            p = [t.clone().requires_grad_() for t in (m, s, o, ch)]

            def step():
                r = rasterize(*p, cam, backend=backend, **kw)
                (r.image.sum() + r.alpha.sum()).backward()
            lo, med, cpu = best_of(step, reps)
            st = rasterize(m, s, o, ch, cam, backend=backend, **kw).stats
            rows.append({"config": name, "backend": backend, "fwd_bwd_s_min": lo, "fwd_bwd_s_median": med,
                         "fwd_bwd_cpu_s_min": cpu, "overflow_tiles": st["overflow_tiles"], "tiles": st["tiles"], "max_per_tile": st["max_per_tile"]})
    return rows


# ------------------------------------------------------------------------------------ (b)

def keyframes(width: int, height: int, max_depth: float) -> list:
    from operators.sources.dataset import RGBDDataset
    ds = RGBDDataset(ICL)
    out = []
    for n in range(len(ds)):
        f = ds[n]
        i = f.intrinsics
        out.append(make_keyframe(f.rgb, f.depth, PinholeCamera.of(i), f.T_wc, stamp=n,
                                 width=width, height=height, max_depth=max_depth))
    return out


def bench_update(width: int, height: int, iterations: int, dense: bool, backend: str) -> dict:
    cfg = MapperConfig(width=width, height=height, iterations=iterations, backend=backend)
    kfs = keyframes(width, height, cfg.max_depth)
    mapper = GaussianMapper(cfg)
    times, cpu = [], []
    for kf in kfs:
        t, c = time.perf_counter(), time.process_time()
        r = mapper.update(kf)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    res = {"resolution": f"{width}x{height}", "backend": backend, "iterations": iterations,
           "gaussians": mapper.store.stats()["num_gaussians"],
           # the first update maps into an empty map: report the rest
           "update_s_mean": float(np.mean(times[1:])), "update_s_max": float(np.max(times[1:])),
           "update_cpu_s_mean": float(np.mean(cpu[1:])), "optimised_last": r.optimised,
           "final_loss": r.losses[-1] if r.losses else float("nan")}
    # quality of the final map: PSNR at the keyframes (depth-valid pixels), rendered with this backend
    with torch.no_grad():
        ps = [psnr(mapper.render(kf.T_wc, kf.cam, features=False, median=False)["color"].clamp(0, 1).numpy(),
                   kf.rgb.numpy(), (kf.depth > 0).numpy()) for kf in kfs]
    res["psnr_keyframes_db"] = float(np.mean(ps))
    # one optimisation iteration on the final map / last keyframe, tile vs dense
    kf = kfs[-1]
    g, _ = mapper.store.world_gaussians()
    T = torch.as_tensor(invert(kf.T_wc), dtype=torch.float32)
    mc = g.means @ T[:3, :3].T + T[:3, 3]
    vis = mapper._visible(g, mc, kf.cam)
    g, mc = g.subset(vis), mc[vis]

    def one(backend: str):
        leaves = GaussianSet(**{k: v.clone().requires_grad_() for k, v in g.tensors().items()})
        r = _render_cam(mc.clone().requires_grad_(), leaves, kf.cam, False, {**cfg.raster_kwargs(), "backend": backend})
        mapper._loss(r, kf).backward()
    res["visible"] = int(vis.sum())
    res["tile_iter_s"] = best_of(lambda: one(backend), 3)[0]
    if dense:
        t = time.perf_counter()
        one("dense")
        res["dense_iter_s"] = time.perf_counter() - t
        # densify render + iterations x (forward + backward)
        res["dense_update_s_est"] = res["dense_iter_s"] * (iterations + 0.5)
        res["speedup_vs_dense"] = res["dense_update_s_est"] / res["update_s_mean"]
    return res


# ------------------------------------------------------------------------------------ (c)

def bench_memory(total: int, per_step: int, host_budget_mb: float, feature_dim: int, report_every: int) -> dict:
    tmp = tempfile.mkdtemp(prefix="bench-submaps-")
    p = MapperParams()                   # the submap radii the graphs run
    store = SubmapStore(feature_dim, submap_radius=p.submap_radius, local_radius=p.local_radius,
                        host_budget_bytes=int(host_budget_mb * 2**20), disk_dir=tmp)
    rng = np.random.default_rng(0)
    x, heading, stored, step = 0.0, 1.0, 0, 0
    rows = []
    t0 = time.perf_counter()
    try:
        while stored < total:
            # explore forward; every 60 steps walk back 15 m (reloading submaps from disk), then on
            if step % 60 >= 45:
                heading = -1.0
            else:
                heading = 1.0
            x += heading * 1.0
            T = np.eye(4)
            T[:3, 3] = [x, 0.0, 1.0]
            store.update_local(T[:3, 3])
            sub, _ = store.active(T, step)
            n = min(per_step, total - stored)
            pts = rng.normal(size=(n, 3)).astype(np.float32) * np.array([2.0, 3.0, 1.0], np.float32)
            new = GaussianSet(torch.from_numpy(pts), torch.full((n,), -4.0), torch.zeros(n), torch.rand(n, 3),
                              torch.randn(n, feature_dim))
            old = store.load(sub.id)
            store.set_gaussians(sub.id, GaussianSet.cat([old, new]) if len(old) else new)
            store.enforce_budget()
            local, _ = store.world_gaussians()            # what the operator publishes each update
            del local
            stored += n
            step += 1
            if step % report_every == 0 or stored >= total:
                gc.collect()
                st = store.stats()
                rows.append({"stored": stored, "rss_mb": rss_mb(), "local": st["local_gaussians"], "host_mb": st["host_bytes"] / 2**20,
                             "submaps": st["submaps_total"], "disk": st["submaps_disk"], "t_s": time.perf_counter() - t0})
                r = rows[-1]
                print(f"  {r['stored']:>10,d} stored  RSS {r['rss_mb']:7.1f} MB  local {r['local']:>8,d}  host {r['host_mb']:6.1f} MB  "
                      f"submaps {r['submaps']:4d} (disk {r['disk']:4d})  {r['t_s']:6.1f} s", flush=True)
    finally:
        store.close()
        shutil.rmtree(tmp, ignore_errors=True)
    half = next(r for r in rows if r["stored"] >= total / 2)
    return {"total": total, "per_step": per_step, "host_budget_mb": host_budget_mb, "rows": rows,
            "peak_rss_mb": max(r["rss_mb"] for r in rows),
            "rss_growth_second_half_mb": rows[-1]["rss_mb"] - half["rss_mb"]}


# ------------------------------------------------------------------------------------ main

def plot(updates: list[dict], mem: dict, out_dir: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    if updates:
        fig, ax = plt.subplots(figsize=(5, 3.5))
        labels = [f"{u['resolution']}\n{u['backend']}" for u in updates]
        xs = np.arange(len(labels))
        ax.bar(xs - 0.2, [u["update_s_mean"] for u in updates], 0.4, label="tile rasteriser (measured)")
        dense = [(x, u["dense_update_s_est"]) for x, u in zip(xs, updates) if "dense_update_s_est" in u]
        if dense:
            ax.bar([x + 0.2 for x, _ in dense], [d for _, d in dense], 0.4, label="dense (extrapolated)")
            ax.set_yscale("log")
        ax.axhline(1.0, color="k", ls="--", lw=0.8, label="target 1 s")
        ax.set_xticks(xs, labels)
        ax.set_ylabel("seconds per mapping update")
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = out_dir / "bench_mapper_update.png"
        fig.savefig(p, dpi=120)
        files.append(str(p))
    if mem:
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.plot([r["stored"] / 1e6 for r in mem["rows"]], [r["rss_mb"] for r in mem["rows"]], "-o", ms=3)
        ax.axhline(2048, color="k", ls="--", lw=0.8, label="2 GB target")
        ax.set_xlabel("Gaussians stored (millions)")
        ax.set_ylabel("resident memory (MB)")
        ax.set_ylim(0, max(2200, 1.1 * mem["peak_rss_mb"]))
        ax.legend(fontsize=8)
        fig.tight_layout()
        p = out_dir / "bench_mapper_memory.png"
        fig.savefig(p, dpi=120)
        files.append(str(p))
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="short run: fewer repetitions, 1 M Gaussians, no dense at 320x240")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch default)")
    ap.add_argument("--iterations", type=int, default=MapperConfig().iterations)
    ap.add_argument("--skip", default="", help="comma list of parts to skip: raster,update,memory")
    ap.add_argument("--backends", default="torch,native", help="comma list of CPU rasteriser backends (a) and (b) compare")
    ap.add_argument("--json", help="write all results here")
    ap.add_argument("--plot-dir", default=".", help="where the PNG plots go")
    a = ap.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    skip = set(filter(None, a.skip.split(",")))
    backends = list(filter(None, a.backends.split(",")))
    out: dict = {"threads": torch.get_num_threads(), "quick": a.quick}
    print(f"mapper benchmarks, torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"{psutil.cpu_count()} CPUs{' (quick)' if a.quick else ''}")
    if "raster" not in skip:
        print("\n(a) rasteriser forward+backward, 50k Gaussians, 320x240, 28 channels")
        out["raster"] = bench_raster(2 if a.quick else 5, backends)
        for r in out["raster"]:
            base = next(b for b in out["raster"] if b["config"] == r["config"])
            print(f"  {r['config']:45s} {r['backend']:7s} {r['fwd_bwd_s_min']:.3f} s (median {r['fwd_bwd_s_median']:.3f}; "
                  f"cpu {r['fwd_bwd_cpu_s_min']:.3f} s, {base['fwd_bwd_cpu_s_min'] / r['fwd_bwd_cpu_s_min']:.2f}x "
                  f"{base['backend']})  "
                  f"tiles over bound {r['overflow_tiles']}/{r['tiles']}, max per tile {r['max_per_tile']}")
    updates = []
    if "update" not in skip:
        if not Path(ICL).is_dir():
            print(f"\n(b) skipped: {ICL} not found")
        else:
            print(f"\n(b) mapping update, ICL frames, {a.iterations} iterations")
            for w, h in [(160, 120), (320, 240)]:
                base = None
                for i, backend in enumerate(backends):
                    # the dense extrapolation once per resolution (it does not depend on the tile backend)
                    u = bench_update(w, h, a.iterations, dense=i == 0 and not (a.quick and w > 160), backend=backend)
                    updates.append(u)
                    base = base or u
                    line = (f"  {u['resolution']:8s} {backend:7s} update {u['update_s_mean']:.2f} s mean "
                            f"(cpu {u['update_cpu_s_mean']:.2f} s, max {u['update_s_max']:.2f}, "
                            f"{base['update_cpu_s_mean'] / u['update_cpu_s_mean']:.2f}x {base['backend']} in cpu)  "
                            f"{u['gaussians']} Gaussians, {u['visible']} visible; one iteration {u['tile_iter_s']:.3f} s; "
                            f"final loss {u['final_loss']:.4f}, keyframe PSNR {u['psnr_keyframes_db']:.2f} dB")
                    if "dense_iter_s" in u:
                        line += (f"; dense {u['dense_iter_s']:.2f} s -> dense update ~{u['dense_update_s_est']:.1f} s "
                                 f"({u['speedup_vs_dense']:.0f}x)")
                    print(line, flush=True)
            out["update"] = updates
    mem = {}
    if "memory" not in skip:
        total = 1_000_000 if a.quick else 10_000_000
        print(f"\n(c) memory: streaming {total:,d} Gaussians through the submap cache (host budget 256 MB)")
        # in a fresh process, so the resident memory is the cache's and not what (a)/(b) left behind
        import multiprocessing as mp
        with mp.get_context("spawn").Pool(1) as pool:
            mem = pool.apply(bench_memory, (total, 20_000, 256.0, 24, 5 if a.quick else 25))
        print(f"  peak RSS {mem['peak_rss_mb']:.0f} MB, change over the second half of the stream "
              f"{mem['rss_growth_second_half_mb']:+.0f} MB (target: flat, <= 2048 MB)")
        out["memory"] = mem
    files = plot(updates, mem, Path(a.plot_dir))
    if files:
        print("\nplots: " + ", ".join(files))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
