#!/usr/bin/env python3
"""Encoder cost per 320×240 frame, per backend, on CPU (real architectures; random CLIP
weights are fine for timing), plus PCA compression and relevance costs.

Baselines in the same run: learned's compressed route against its 384-d map then PCA, and
against sim-labels (the oracle's cost); sim-labels' compressed route against forming the 384-d map then
compressing; clip-dinoiser against plain maskclip (the cost of the heads); implicit-decode
relevance against explicit decode.

    python tools/bench_encoder.py --threads 2 --frames 5
    python tools/bench_encoder.py --backends learned --frames 20     # the learned encoder only (target <= 50 ms)
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
import os  # noqa: E402
# OpenMP threads that spin while waiting make torch ~10x slower on a loaded 2-core machine
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def timed(fn, repeat: int, warmup: int = 1) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(1e3 * (time.perf_counter() - t0))
    return out


def row(name: str, ms: list[float], base: float | None = None, note: str = "") -> str:
    med = statistics.median(ms)
    ratio = f"{med / base:6.2f}x" if base else "       "
    return f"{name:<44}{med:10.2f}{min(ms):10.2f}  {ratio}  {note}"


def sim_frame(h: int = 240, w: int = 320):
    from operators.encoder.backends import Frame
    from operators.encoder.vocabulary import INDOOR_CLASSES
    rng = np.random.default_rng(0)
    lab = np.zeros((h, w), np.int32)
    for c in range(1, len(INDOOR_CLASSES)):                      # rectangles of every class
        r0, c0 = rng.integers(0, h - 40), rng.integers(0, w - 60)
        lab[r0:r0 + rng.integers(10, 40), c0:c0 + rng.integers(10, 60)] = c
    return Frame(labels=lab, classes=INDOOR_CLASSES, stamp=1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=5, help="timed frames per backend")
    ap.add_argument("--threads", type=int, default=2, help="torch threads")
    ap.add_argument("--backends", default="learned,sim-labels,maskclip,clip-dinoiser")
    ap.add_argument("--weights", default="", help="learned encoder weights (default: the shipped file)")
    ap.add_argument("--gaussians", type=int, default=100_000, help="features scored in the relevance rows")
    args = ap.parse_args(argv)

    import torch
    torch.set_num_threads(args.threads)
    from operators.common.relevance import TaskSpace, relevance
    from operators.encoder.backends import Frame, make_backend
    from operators.encoder.pca import SIM_LABELS_PCA, PCABasis

    print(f"encoder benchmark: 320×240 frames, CPU, {torch.get_num_threads()} torch threads, "
          f"{args.frames} timed runs (median / min ms)")
    print(f"{'what':<44}{'median':>10}{'min':>10}  {'ratio':>7}")
    names = [n.strip() for n in args.backends.split(",") if n.strip()]
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)

    if "learned" in names:
        basis = PCABasis.load(SIM_LABELS_PCA).truncate(24)
        b = make_backend("learned", weights=args.weights)
        depth = rng.uniform(0.5, 5.0, (240, 320)).astype(np.float32)
        frame = Frame(rgb=rgb, depth=depth)
        naive = timed(lambda: basis.compress(b.encode_image(frame).features), args.frames, warmup=2)
        print(row("learned: 384-d map, then PCA (baseline)", naive))
        fast = timed(lambda: b.encode_compressed(frame, basis.mean, basis.components), args.frames, warmup=2)
        med = statistics.median(fast)
        print(row("learned: compressed route -> 80×60×24", fast, statistics.median(naive),
                  f"target <= 50 ms: {'met' if med <= 50 else 'NOT met'}"))
        black = Frame(rgb=np.zeros_like(rgb), depth=np.zeros_like(depth))
        ms = timed(lambda: b.encode_compressed(black, basis.mean, basis.components), args.frames)
        print(row("learned: an all-black frame (denormals flushed)", ms, med))
        small = Frame(rgb=rgb[::2, ::2].copy(), depth=depth[::2, ::2].copy())
        ms = timed(lambda: b.encode_compressed(small, basis.mean, basis.components), args.frames)
        print(row("learned: 160×120 frame (resized to 320×240)", ms, med))
        n_params = sum(p.numel() for p in b.net.parameters())
        print(f"{'learned: parameters':<44}{n_params:10d}  weights file {b.weights_path.stat().st_size / 1e6:.1f} MB")

    if "sim-labels" in names:
        basis = PCABasis.load(SIM_LABELS_PCA).truncate(24)
        b = make_backend("sim-labels")
        frame = sim_frame()
        naive = timed(lambda: basis.compress(b.encode_image(frame).features), args.frames)
        print(row("sim-labels: 384-d map, then PCA (baseline)", naive))
        fast = timed(lambda: b.encode_compressed(frame, basis.mean, basis.components), args.frames)
        print(row("sim-labels: compressed route -> 80×60×24", fast, statistics.median(naive)))
        noisy = make_backend("sim-labels", blur_sigma=1.0, noise_std=0.3, label_dropout=0.1)
        ms = timed(lambda: noisy.encode_compressed(frame, basis.mean, basis.components), args.frames)
        print(row("sim-labels: + blur, noise, dropout", ms, statistics.median(naive)))
        ms = timed(lambda: b.encode_text(["find cushions"]), args.frames, warmup=0)
        print(row("sim-labels: task text (cached)", ms))
        t0 = time.perf_counter()
        b.encode_text([f"prompt number {i}" for i in range(8)])
        print(row("sim-labels: 8 new texts", [1e3 * (time.perf_counter() - t0)]))

    clip_base = None
    for name in ("maskclip", "clip-dinoiser"):
        if name not in names:
            continue
        b = make_backend(name, random_init=True)
        ms = timed(lambda: b.encode_image(Frame(rgb=rgb)), args.frames)
        note = f"{b.loaded.implementation} ViT-B/16 -> 15×20×512"
        print(row(f"{name}: image", ms, clip_base, note))
        clip_base = clip_base or statistics.median(ms)
        b2 = make_backend(name, random_init=True, image_scale=2.0) if name == "maskclip" else None
        if b2 is not None:
            ms2 = timed(lambda: b2.encode_image(Frame(rgb=rgb)), max(1, args.frames // 2))
            print(row(f"{name}: image at 2× (640×480 in, 30×40 out)", ms2, clip_base))
            del b2
        ms = timed(lambda: (b._text_cache.clear(), b.encode_text(["find the white minivan"])), args.frames)
        print(row(f"{name}: task text (uncached)", ms))

    # PCA compression of a dense map, and relevance of a local map's worth of Gaussians
    for full_dim, shape in ((512, (15, 20)), (384, (60, 80))):
        x = rng.standard_normal((*shape, full_dim)).astype(np.float32)
        comps = np.linalg.qr(rng.standard_normal((full_dim, 24)))[0].T.astype(np.float32)
        mean = rng.standard_normal(full_dim).astype(np.float32)
        ms = timed(lambda: ((x - mean) @ comps.T).astype(np.float16), args.frames)
        print(row(f"PCA compress {shape[0]}×{shape[1]}×{full_dim} -> 24 (fp16)", ms))
    comps = np.linalg.qr(rng.standard_normal((512, 24)))[0].T.astype(np.float32)
    ts = TaskSpace(rng.standard_normal(512).astype(np.float32), rng.standard_normal((4, 512)).astype(np.float32),
                   rng.standard_normal(512).astype(np.float32) * 0.1, comps)
    z = rng.standard_normal((args.gaussians, 24)).astype(np.float16)

    def explicit():
        f = ts.decode(z)
        f /= np.linalg.norm(f, axis=1, keepdims=True)
        q = np.vstack([ts.embedding, ts.negatives])
        return f @ (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    base = timed(explicit, args.frames)
    print(row(f"relevance, {args.gaussians} feats: explicit decode", base))
    for mode in ("cosine", "pairwise"):
        ms = timed(lambda: relevance(z, ts, mode), args.frames)
        print(row(f"relevance, {args.gaussians} feats: {mode}", ms, statistics.median(base)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
