#!/usr/bin/env python3
"""Fit the PCA basis that compresses a backend's dense features (ATLAS: 512 -> 24).

Streams features through scikit-learn's IncrementalPCA, keeps some data out, and prints (and
plots to PNG) the reconstruction cosine similarity for 12/24/48/128/256 dimensions, as the
paper's PCA figure does.

    # the shipped sim-labels basis (vocabulary of object/scene descriptions)
    python tools/fit_pca.py --backend sim-labels --out operators/encoder/data/sim_labels_pca.npz \
        --plot runs/pca_sim_labels.png
    # CLIP-DINOiser on an image folder (e.g. COCO 2017 val), real weights
    python tools/fit_pca.py --backend clip-dinoiser --images ~/coco/val2017 \
        --weights ViT-B-16.bin --heads clip_dinoiser.pt --out clip_dinoiser_pca.npz
    # from a recording (RGBD messages; sim-labels uses their labels)
    python tools/fit_pca.py --backend sim-labels --mcap runs/sim.mcap --out sim_pca.npz
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Iterator

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from operators.encoder.backends import Frame, make_backend  # noqa: E402
from atlas_flow.progress import Progress  # noqa: E402
from operators.encoder.fitting import FitReport, fit_frames, fit_sim_labels  # noqa: E402

IMAGE_EXT = (".png", ".jpg", ".jpeg", ".bmp")


def _read_image(path: Path, size: tuple[int, int] | None) -> np.ndarray:
    import cv2
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"cannot read image {path}")
    if size is not None:
        bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(bgr[:, :, ::-1])


def image_files(folder: Path, limit: int) -> list[Path]:
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_EXT)
    if not files:
        raise SystemExit(f"no images under {folder}")
    return files[:limit or None]


def image_frames(files: list[Path], size) -> Iterator[Frame]:
    for i, p in enumerate(files):
        yield Frame(rgb=_read_image(p, size), stamp=i)


def dataset_files(folder: Path, limit: int) -> list[Path]:
    """A TUM-format RGB-D sequence (``rgb.txt``), else an ICL/plain ``rgb/`` folder."""
    listing = folder / "rgb.txt"
    if listing.is_file():
        files = [folder / line.split()[1] for line in listing.read_text().splitlines()
                 if line.strip() and not line.startswith("#")]
    elif (folder / "rgb").is_dir():
        files = sorted(p for p in (folder / "rgb").iterdir() if p.suffix.lower() in IMAGE_EXT)
    else:
        raise SystemExit(f"{folder}: neither rgb.txt (TUM) nor an rgb/ folder")
    return files[:limit or None]


def mcap_frames(path: Path, topic: str, limit: int) -> Iterator[Frame]:
    from mcap.reader import make_reader

    from atlas_flow.messages import decode
    from operators.msgs import RGBD
    n = 0
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if topic and channel.topic != topic:
                continue
            if not topic and not (schema and schema.name.endswith("RGBD")):
                continue
            msg = decode(RGBD, message.data)
            yield Frame(rgb=msg.rgb.array(), labels=None if msg.labels is None else msg.labels.array(),
                        classes=tuple(msg.classes), stamp=msg.header.stamp)
            n += 1
            if limit and n >= limit:
                return
    if n == 0:
        raise SystemExit(f"{path}: no RGBD messages{' on ' + topic if topic else ''}")


def print_table(report: FitReport, out=sys.stdout) -> None:
    rows = {report.heldout_name: report.heldout, **report.extra}
    dims = sorted({d for r in rows.values() for d in r})
    print("reconstruction cosine similarity (mean over samples)", file=out)
    print(f"{'set':<18}" + "".join(f"{d:>8d}" for d in dims), file=out)
    for name, r in rows.items():
        print(f"{name:<18}" + "".join(f"{r[d]:8.4f}" if d in r else f"{'-':>8}" for d in dims), file=out)


def plot(report: FitReport, path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = {report.heldout_name: report.heldout, **report.extra}
    dims = sorted({d for r in rows.values() for d in r})
    fig, ax = plt.subplots(figsize=(7, 3.2))
    width = 0.8 / len(rows)
    for j, (name, r) in enumerate(rows.items()):
        xs = [i + (j - (len(rows) - 1) / 2) * width for i, d in enumerate(dims) if d in r]
        ax.bar(xs, [r[d] for d in dims if d in r], width, label=name)
    ax.set_xticks(range(len(dims)), [str(d) for d in dims])
    lo = min(v for r in rows.values() for v in r.values())
    ax.set_ylim(max(0.0, lo - 0.05), 1.005)
    ax.set_xlabel("PCA dimension")
    ax.set_ylabel("cosine similarity")
    ax.set_title(title)
    ax.grid(axis="y", linestyle="--", alpha=0.5)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(str(path), dpi=120)
    plt.close(fig)


def parse_size(text: str) -> tuple[int, int] | None:
    if not text or text == "native":
        return None
    w, _, h = text.lower().partition("x")
    return int(w), int(h)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="sim-labels", choices=["sim-labels", "maskclip", "clip-dinoiser"])
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--vocabulary", action="store_true", help="sim-labels: our description vocabulary (default)")
    src.add_argument("--images", type=Path, help="a folder of images (searched recursively)")
    src.add_argument("--dataset", type=Path, help="a TUM/ICL-format RGB-D sequence folder")
    src.add_argument("--mcap", type=Path, help="a recording with RGBD messages")
    ap.add_argument("--topic", default="", help="MCAP topic (default: every RGBD channel)")
    ap.add_argument("--out", type=Path, required=True, help="output .npz")
    ap.add_argument("--plot", type=Path, help="PNG of the reconstruction table")
    ap.add_argument("--components", type=int, default=256, help="components kept (>= the dims used)")
    ap.add_argument("--class-weight", type=int, default=10,
                    help="sim-labels vocabulary fit: repeats of each class embedding")
    ap.add_argument("--holdout", type=float, default=0.2, help="vocabulary share kept out")
    ap.add_argument("--holdout-every", type=int, default=5, help="frames: every N-th is kept out")
    ap.add_argument("--rows-per-frame", type=int, default=2000)
    ap.add_argument("--max-frames", type=int, default=0)
    ap.add_argument("--size", default="320x240", help="resize images to WxH, or 'native'")
    ap.add_argument("--weights", default="", help="CLIP ViT-B/16 weights file")
    ap.add_argument("--heads", default="", help="CLIP-DINOiser head weights file")
    ap.add_argument("--random-init", action="store_true", help="CLIP with random weights (testing only)")
    ap.add_argument("--output-stride", type=int, default=4, help="sim-labels grid stride")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch default)")
    ap.add_argument("--json", action="store_true", help="print the table as JSON")
    args = ap.parse_args(argv)

    import torch
    if args.threads:
        torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    if args.backend == "sim-labels":
        backend = make_backend("sim-labels", output_stride=args.output_stride)
    else:
        opts = dict(weights=args.weights, random_init=args.random_init)
        if args.backend == "clip-dinoiser":
            opts["heads"] = args.heads
        backend = make_backend(args.backend, **opts)

    from_frames = args.images or args.dataset or args.mcap
    if not from_frames:
        if args.backend != "sim-labels":
            ap.error(f"{args.backend}: give --images, --dataset or --mcap")
        report = fit_sim_labels(backend, n_components=args.components, class_weight=args.class_weight,
                                holdout=args.holdout, seed=args.seed)
    else:
        size = parse_size(args.size)
        total: int | None = args.max_frames or None
        if args.images or args.dataset:
            files = image_files(args.images, args.max_frames) if args.images else dataset_files(args.dataset,
                                                                                                 args.max_frames)
            frames, total = image_frames(files, size), len(files)
            source = f"images:{args.images}" if args.images else f"dataset:{args.dataset}"
        else:
            frames, source = mcap_frames(args.mcap, args.topic, args.max_frames), f"mcap:{args.mcap}"
        meta = dict(source=source, weights=args.weights or ("random-init" if args.random_init else ""),
                    heads=args.heads, size=args.size)
        with Progress(total, f"fit PCA ({args.backend})", unit="frames") as bar:
            report = fit_frames(backend, frames, n_components=args.components, holdout_every=args.holdout_every,
                                rows_per_frame=args.rows_per_frame, seed=args.seed, meta=meta, progress=bar.set)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    report.basis.save(args.out)
    if args.json:
        print(json.dumps({"heldout": report.heldout, **report.extra, "out": str(args.out)}))
    else:
        print(f"{args.backend}: {report.basis.dim} components of {report.basis.full_dim}-d features, "
              f"{report.basis.meta.get('n_samples')} samples, {time.perf_counter() - t0:.1f} s -> {args.out}")
        print_table(report)
    if args.plot:
        plot(report, args.plot, f"PCA round trip, {args.backend}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
