#!/usr/bin/env python
"""Open-vocabulary segmentation on held-out worlds, per frame (2D) and from the map (3D).

    python tools/eval_segmentation.py --json runs/encoder/seg.json            # seeds 6-10, ~20-30 min on 2 cores
    python tools/eval_segmentation.py --quick                                 # seed 6, fewer frames, no CLIP-dinoiser

For each seed and world kind (indoor, outdoor) the world of that seed is generated (its own
textures, shades, light and layout; seeds 1000-1999 are refused: they are training seeds).
2D: random free views (as in training, other draws); each backend's features of a frame are
scored against the queries, a pixel gets the class of its best query (scores upsampled
bilinearly to 320×240), against the simulator's labels; with ``--close N`` also N close-up
views per world (0.35–1.3 m from an object or the wall ahead, the range the judge decides in),
scored apart (``*_2dclose``). 3D (``learned`` and the ``sim-labels``
oracle): look-around sequences (two spots, eight headings each) are mapped with the Gaussian
mapper at ground-truth poses, the map's features are rendered back at those poses (160×120)
and labelled the same way, over the pixels the map covers (silhouette > 0.5) with depth in
range. Queries: ``vocab`` (each class as the system embeds it: the normalised mean of its
descriptions, ``vocabulary.CLASS_DESCRIPTIONS``; columns without suffix), ``names`` (the bare
class names) and ``unseen`` (``prompts.UNSEEN``: prompts used in no training or PCA list; a
class takes its best prompt). ``unseen_top1``: of the
unseen prompts of classes present in a world kind, the fraction whose best-scoring class
(mean cosine over that class's pixels) is their own.

Backends: ``learned`` (ours), ``sim-labels`` (oracle: reads the labels; upper bound),
``maskclip`` / ``clip-dinoiser`` with random weights (the floor; 2D only, their own 512-d text
space). Scoring reads ground truth (labels, poses) — evaluation only. Scores are computed over
the 36 classes; mIoU over the classes present in the ground truth of that world kind.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from operators.common.headless import headless_offline  # noqa: E402

headless_offline(passive_omp=True)       # before numpy, torch and MuJoCo load

import numpy as np  # noqa: E402

from atlas_flow.progress import Progress  # noqa: E402


def parse_seeds(s: str) -> list[int]:
    out: list[int] = []
    for part in s.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def look_around(world, rng, spots: int, headings: int):
    from operators.encoder.learned.dataset import PoseSampler
    from operators.sim.offline import SimConfig, camera_pose
    cfg = SimConfig()   # the robot's own camera mount
    s = PoseSampler(world, rng, near_object=0.5)
    poses = []
    for _ in range(spots):
        x, y, th = s.base()
        for k in range(headings):
            poses.append(camera_pose(x, y, th + 2 * math.pi * k / headings, cfg.camera_height,
                                     math.radians(cfg.camera_pitch_deg), cfg.camera_forward))
    return poses


def render_views(world, poses):
    from operators.sim.offline import Renderer, SimConfig
    cfg = SimConfig()   # the robot's own camera
    with Renderer(world, cfg.width, cfg.height, cfg.fovy, cfg.max_depth) as r:
        return [r.render(R, t) for R, t in poses]


QUERIES = ("vocab", "names", "unseen")


class Scorer:
    """Accumulates 2D / 3D confusions and ranking samples for one backend and world kind."""

    def __init__(self, n: int) -> None:
        from operators.encoder.learned.segmetrics import Confusion
        self.c = {f"{d}_{q}": Confusion(n) for d in ("2d", "2dclose", "3d") for q in QUERIES}
        self.rank_f: list[np.ndarray] = []
        self.rank_l: list[np.ndarray] = []
        self.cover: list[float] = []


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="6-10")
    ap.add_argument("--kinds", default="indoor,outdoor")
    ap.add_argument("--frames", type=int, default=48,
                    help="2D views per world (48: with 12, as until session 11, a class with a few hundred "
                         "pixels in the sample swung the mIoU by several points; run 6 read 0.525 / 0.587 on 12 "
                         "and 0.587 / 0.658 on 48, the first 12 being the same views)")
    ap.add_argument("--close", type=int, default=0,
                    help="2D close-up views per world besides --frames (0.35-1.3 m from an object or the wall "
                         "ahead: the judge's range), scored apart as *_2dclose")
    ap.add_argument("--spots", type=int, default=2, help="3D: look-around spots per world (8 headings each)")
    ap.add_argument("--iterations", type=int, help="3D: mapper iterations per keyframe (default: the mapper's)")
    ap.add_argument("--backends", default="learned,sim-labels,maskclip,clip-dinoiser")
    ap.add_argument("--weights", default="", help="learned encoder weights (default: the shipped file)")
    ap.add_argument("--no-map", action="store_true", help="skip the 3D (map) evaluation")
    ap.add_argument("--quick", action="store_true", help="seed 6, 6 frames, 1 spot, 5 iterations, no clip-dinoiser")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default="", help="write the results here (and their plot beside it, .png)")
    ap.add_argument("--plot-from", metavar="JSON", help="only draw the plot of an earlier --json file (next to it)")
    a = ap.parse_args(argv)
    if a.plot_from:
        try:
            results = json.loads(Path(a.plot_from).read_text())
            print(f"-> {write_plot(results, Path(a.plot_from).with_suffix('.png'))}")
        except (OSError, ValueError, KeyError, TypeError) as e:
            print(f"eval_segmentation: cannot plot {a.plot_from}: {e}", file=sys.stderr)
            return 2
        return 0
    if a.quick:
        a.seeds, a.frames, a.spots, a.iterations = "6", 6, 1, 5
        a.backends = ",".join(b for b in a.backends.split(",") if b != "clip-dinoiser")

    import torch
    torch.set_num_threads(a.threads)
    from operators.encoder.backends import Frame, make_backend
    from operators.encoder.learned import prompts as P
    from operators.encoder.learned.dataset import PoseSampler, check_eval_seeds, grid_labels, world_for
    from operators.encoder.learned.poses import TrainPoseSampler
    from operators.encoder.learned.segmetrics import class_scores, prompt_ranking
    from operators.encoder.pca import SIM_LABELS_PCA, PCABasis
    from operators.encoder.vocabulary import SIM_CLASSES
    from operators.mapper.geometry import make_keyframe
    from operators.mapper.mapping import GaussianMapper, MapperConfig
    from operators.sim.offline import CLASSES
    from operators.common.camera import PinholeCamera

    seeds = parse_seeds(a.seeds)
    check_eval_seeds(seeds)
    kinds = [k.strip() for k in a.kinds.split(",") if k.strip()]
    names = [b.strip() for b in a.backends.split(",") if b.strip()]
    K = len(SIM_CLASSES)
    label_map = np.array([SIM_CLASSES.index(c) if c in SIM_CLASSES else -1 for c in CLASSES], np.int64)
    basis = PCABasis.load(SIM_LABELS_PCA).truncate(24)
    cam = PinholeCamera.from_fovy(320, 240, 60.0)
    # the mapper at half the frame size: the 3-D scores compare with labels[::2, ::2]
    mapper_cfg = MapperConfig(width=160, height=120, **({} if a.iterations is None else {"iterations": a.iterations}))

    def log(msg: str) -> None:
        print(f"[eval_segmentation {time.strftime('%H:%M:%S')}] {msg}", flush=True)

    # queries per backend: (names, unseen) as (vectors, owner)
    backends, queries = {}, {}
    for n in names:
        opts = {"weights": a.weights} if n == "learned" else {"random_init": True} if n in ("maskclip", "clip-dinoiser") else {}
        b = make_backend(n, **opts)
        backends[n] = b
        un_texts, un_owner = P.prompt_table(SIM_CLASSES, "unseen")
        from operators.encoder.vocabulary import describe
        vocab = np.stack([b.encode_text(list(describe(c))).vectors.mean(0) for c in SIM_CLASSES])
        queries[n] = {"vocab": (vocab / np.linalg.norm(vocab, axis=1, keepdims=True), list(range(K))),
                      "names": (b.encode_text(list(SIM_CLASSES)).vectors, list(range(K))),
                      "unseen": (b.encode_text(un_texts).vectors, un_owner)}
    un_texts, un_owner = P.prompt_table(SIM_CLASSES, "unseen")
    scorers = {(n, k): Scorer(K) for n in names for k in kinds}
    compressed = {"learned", "sim-labels"}

    def features_of(n: str, f) -> np.ndarray:
        """Unit features on the backend's grid, as the mapper receives them (decoded from the
        24-d compression for learned / sim-labels; the full 512-d map for CLIP)."""
        b = backends[n]
        frame = Frame(rgb=f.rgb, depth=f.depth, labels=f.labels, classes=CLASSES)
        if n in compressed:
            z = b.encode_compressed(frame, basis.mean, basis.components).astype(np.float16).astype(np.float32)
            return z, basis.decode(z)
        return None, b.encode_image(frame).features

    def label(n: str, feats: np.ndarray, which: str, size: tuple[int, int]) -> np.ndarray:
        vecs, owner = queries[n][which]
        s = class_scores(feats, vecs, owner, K)
        st = torch.from_numpy(np.where(np.isfinite(s), s, -10.0)).permute(2, 0, 1)[None]
        up = torch.nn.functional.interpolate(st, size=size, mode="bilinear", align_corners=False)[0]
        return up.argmax(0).numpy()

    t_start = time.perf_counter()
    timing = {n: [] for n in names}
    map_kfs = 0 if a.no_map else 8 * a.spots
    per_world = sum(a.frames + a.close + (map_kfs if n in compressed else 0) for n in names)
    bar = Progress(per_world * len(seeds) * len(kinds), "eval_segmentation", unit="frames encoded")
    for seed in seeds:
        for kind in kinds:
            world = world_for(seed, kind)
            rng = np.random.default_rng([seed, 31337, kinds.index(kind)])
            sampler = PoseSampler(world, rng)
            views = render_views(world, [sampler.camera() for _ in range(a.frames)])
            seq_poses = look_around(world, rng, a.spots, 8) if not a.no_map else []
            seq = render_views(world, seq_poses) if seq_poses else []
            # close-up views from their own draws, so the others stay what they were
            near = TrainPoseSampler(world, np.random.default_rng([seed, 4242, kinds.index(kind)]), close=1.0)
            close_views = render_views(world, [near.camera() for _ in range(a.close)]) if a.close else []
            log(f"seed {seed} {kind} (scale {world.scale:.2f}): {len(views)} views, {len(seq)} map keyframes")
            for n in names:
                sc = scorers[(n, kind)]
                for f in views:
                    bar.update(note=f"seed {seed} {kind} {n}")
                    gt = label_map[f.labels]
                    t0 = time.perf_counter()
                    _, feats = features_of(n, f)
                    timing[n].append(time.perf_counter() - t0)
                    for which in QUERIES:
                        sc.c[f"2d_{which}"].add(gt, label(n, feats, which, gt.shape))
                    g = label_map[grid_labels(f.labels, f.labels.shape[0] // feats.shape[0])]
                    keep = np.nonzero(g.ravel() >= 0)[0]
                    pick = rng.choice(keep, min(1500, len(keep)), replace=False)
                    sc.rank_f.append(feats.reshape(-1, feats.shape[-1])[pick])
                    sc.rank_l.append(g.ravel()[pick])
                for f in close_views:
                    bar.update(note=f"seed {seed} {kind} {n} close")
                    gt = label_map[f.labels]
                    _, feats = features_of(n, f)
                    for which in QUERIES:
                        sc.c[f"2dclose_{which}"].add(gt, label(n, feats, which, gt.shape))
                if not seq or n not in compressed:
                    continue
                mapper = GaussianMapper(mapper_cfg)
                kfs = []
                for i, ((R, t), f) in enumerate(zip(seq_poses, seq)):
                    bar.update(note=f"seed {seed} {kind} {n} map")
                    z, _ = features_of(n, f)
                    T = np.eye(4)
                    T[:3, :3], T[:3, 3] = R, t
                    kf = make_keyframe(f.rgb, f.depth, cam, T, stamp=i * 10**9, features=z, width=mapper_cfg.width,
                                       height=mapper_cfg.height, max_depth=mapper_cfg.max_depth)
                    mapper.update(kf)
                    kfs.append((kf, f))
                for kf, f in kfs:
                    out = mapper.render(kf.T_wc, kf.cam, features=True)
                    sil = out["silhouette"].numpy()
                    feat = out["features"].numpy() / np.maximum(sil, 1e-4)[..., None]
                    gt = label_map[f.labels[::2, ::2]]
                    d = f.depth[::2, ::2]
                    mask = (sil > 0.5) & (d > 0) & (d <= 5.0)
                    sc.cover.append(float(mask.sum() / max(1, ((d > 0) & (d <= 5.0)).sum())))
                    dec = basis.decode(feat)
                    for which in QUERIES:
                        sc.c[f"3d_{which}"].add(gt, label(n, dec, which, gt.shape), mask)
            log(f"  done ({time.perf_counter() - t_start:.0f} s so far)")
    bar.close()

    results: dict = {}
    for n in names:
        results[n] = {}
        for kind in kinds:
            sc = scorers[(n, kind)]
            r: dict = {}
            for key, conf in sc.c.items():
                if conf.m.sum() == 0:
                    continue
                s = conf.scores(SIM_CLASSES)
                dim, which = key.split("_")
                suffix = "" if which == "vocab" else f"_{which}"
                for m in ("miou", "macc", "fwiou", "pixel_acc"):
                    r[f"{m}_{dim}{suffix}"] = round(s[m], 4)
                if which == "vocab":
                    r[f"per_class_iou_{dim}"] = s["per_class_iou"]
            if sc.cover:
                r["coverage_3d"] = round(float(np.mean(sc.cover)), 3)
            feats = np.concatenate(sc.rank_f)
            labs = np.concatenate(sc.rank_l)
            present = sorted(set(labs.tolist()))
            vecs, owner = queries[n]["unseen"]
            sel = [i for i, o in enumerate(owner) if o in present]
            ranks = prompt_ranking(feats, labs, vecs[sel], [owner[i] for i in sel], present)
            r["unseen_top1"] = round(float(np.mean([o == b for o, b, _ in ranks])), 4) if ranks else float("nan")
            r["unseen_misranked"] = {un_texts[sel[i]]: SIM_CLASSES[b] for i, (o, b, _) in enumerate(ranks) if o != b}
            results[n][kind] = r
        results[n]["ms_per_frame"] = round(1e3 * float(np.median(timing[n])), 1) if timing[n] else None
    results["meta"] = {"seeds": seeds, "kinds": kinds, "frames_per_world": a.frames, "close_views_per_world": a.close, "map_keyframes_per_world": 8 * a.spots,
                       "mapper_iterations": mapper_cfg.iterations, "quick": a.quick, "wall_s": round(time.perf_counter() - t_start, 1),
                       "weights": a.weights or "shipped", "command": " ".join(["tools/eval_segmentation.py", *(argv or sys.argv[1:])])}

    print(f"\nopen-vocabulary segmentation, seeds {a.seeds}, {a.frames} views + {a.close} close-up views + {map_kfs} map keyframes per world")
    cols = ["miou_2d", "macc_2d", "fwiou_2d", "miou_2d_names", "miou_2d_unseen", *(["miou_2dclose"] if a.close else []),
            "miou_3d", "macc_3d", "fwiou_3d",
            "miou_3d_names", "miou_3d_unseen", "coverage_3d", "unseen_top1"]
    print(f"{'backend':<14}{'world':<9}" + "".join(f"{c.replace('miou_', ''):>11}" for c in cols))
    for n in names:
        for kind in kinds:
            r = results[n][kind]
            print(f"{n:<14}{kind:<9}" + "".join(f"{r[c]:>11.3f}" if c in r else f"{'-':>11}" for c in cols))
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(results, indent=1))
        print(f"-> {a.json}")
        print(f"-> {write_plot(results, Path(a.json).with_suffix('.png'))}")
    return 0


def write_plot(results: dict, png: Path) -> Path:
    """Per-class IoU (2D, the vocabulary prompts) of each backend, one panel per world, with each
    backend's mIoU in the legend; the classes in the order of the first backend's scores."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in results if n != "meta"]
    kinds = [k for k in (results.get("meta") or {}).get("kinds", ["indoor", "outdoor"])
             if any(k in results[n] for n in names)]
    fig, axes = plt.subplots(len(kinds), 1, figsize=(12, 3.4 * len(kinds)), squeeze=False)
    for ax, kind in zip(axes[:, 0], kinds):
        rows = [(n, results[n][kind]) for n in names if kind in results[n] and "per_class_iou_2d" in results[n][kind]]
        if not rows:
            ax.set_axis_off()
            continue
        classes = sorted(rows[0][1]["per_class_iou_2d"], key=lambda c: -rows[0][1]["per_class_iou_2d"][c])
        w = 0.8 / len(rows)
        for i, (n, r) in enumerate(rows):
            ious = [r["per_class_iou_2d"].get(c, float("nan")) for c in classes]
            ax.bar(np.arange(len(classes)) + (i - (len(rows) - 1) / 2) * w, ious, w,
                   label=f"{n} (mIoU {r.get('miou_2d', float('nan')):.2f})")
        ax.set_xticks(np.arange(len(classes)), classes, rotation=60, ha="right", fontsize=8)
        ax.set_ylim(0, 1)
        ax.set_ylabel("IoU (2D)")
        ax.set_title(f"{kind}: per-class IoU of the vocabulary prompts")
        ax.legend(fontsize=8, ncol=len(rows))
    meta = results.get("meta") or {}
    fig.suptitle(f"open-vocabulary segmentation, seeds {meta.get('seeds', '?')} (sim-labels is the oracle upper bound)")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)
    return png


if __name__ == "__main__":
    sys.exit(main())
