#!/usr/bin/env python
"""Fit a Gaussian map on some frames of an RGB-D dataset and score a held-out view.

    python tools/eval_map.py --dataset ../shared/data/icl-livingroom-5 --train 1,2,3,4 --test 5 \
        [--iters 10] [--width 160 --height 120] [--json out.json] [--render out.png]

Frames are named by their ids in the dataset. The test view is rendered at the working
resolution and compared with the (equally downscaled) test frame over the pixels the map
covers (silhouette > 0.9): PSNR and SSIM of colour, RMSE of depth (where the test frame has
depth). Coverage is the fraction of test pixels covered.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from operators.common.camera import PinholeCamera
from operators.mapper.geometry import make_keyframe
from operators.mapper.mapping import GaussianMapper, MapperConfig
from operators.mapper.metrics import depth_rmse, psnr, ssim
from operators.sources.dataset import RGBDDataset


def keyframe(ds: RGBDDataset, fid: str, cfg: MapperConfig, stamp: int):
    f = ds[ds.index_of(fid)]
    i = f.intrinsics
    return make_keyframe(f.rgb, f.depth, PinholeCamera.of(i), f.T_wc, stamp=stamp,
                         width=cfg.width, height=cfg.height, max_depth=cfg.max_depth, device=cfg.device)


def evaluate(dataset: str, train: list[str], test: str, cfg: MapperConfig, passes: int = 1) -> dict:
    ds = RGBDDataset(dataset)
    mapper = GaussianMapper(cfg)
    t0 = time.perf_counter()
    kfs = [keyframe(ds, fid, cfg, n * 10**9) for n, fid in enumerate(train)]
    updates = []
    for p in range(passes):
        for kf in kfs:
            r = mapper.update(kf)
            updates.append(r.seconds)
    fit_s = time.perf_counter() - t0
    kt = keyframe(ds, test, cfg, len(train) * 10**9)
    out = mapper.render(kt.T_wc, kt.cam, features=False)
    sil = out["silhouette"].cpu().numpy()
    mask = sil > 0.9
    pred = out["color"].clamp(0, 1).cpu().numpy()
    gt = kt.rgb.cpu().numpy()
    res = {
        "psnr_db": psnr(pred, gt, mask),
        "ssim": ssim(pred, gt, mask),
        "depth_rmse_m": depth_rmse(out["depth_norm"].cpu().numpy(), kt.depth.cpu().numpy(), mask),
        "coverage": float(mask.mean()),
        "num_gaussians": mapper.store.stats()["num_gaussians"],
        "fit_s": fit_s,
        "mean_update_s": float(np.mean(updates)) if updates else 0.0,
        "train": train, "test": test, "width": cfg.width, "height": cfg.height, "iterations": cfg.iterations,
        "passes": passes,
    }
    res["_images"] = (pred, gt, mask)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--train", required=True, help="comma-separated frame ids to fit on")
    ap.add_argument("--test", required=True, help="frame id of the held-out view")
    ap.add_argument("--iters", type=int, default=None, help="Adam iterations per keyframe (default: mapper default)")
    ap.add_argument("--passes", type=int, default=1, help="rounds over the train frames")
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--device", default=MapperConfig().device)
    ap.add_argument("--backend", default=MapperConfig().backend)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch default)")
    ap.add_argument("--json", help="write the metrics here")
    ap.add_argument("--render", help="write rendered | ground truth | coverage side by side to this PNG")
    a = ap.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    cfg = MapperConfig(width=a.width, height=a.height, device=a.device, backend=a.backend,
                       iterations=MapperConfig().iterations if a.iters is None else a.iters)
    try:
        res = evaluate(a.dataset, [s.strip() for s in a.train.split(",") if s.strip()], a.test.strip(), cfg, a.passes)
    except (ValueError, KeyError, FileNotFoundError) as e:
        print(f"eval_map: {e}", file=sys.stderr)
        return 2
    pred, gt, mask = res.pop("_images")
    print(f"dataset {a.dataset}  train {','.join(res['train'])}  test {res['test']}  "
          f"{res['width']}x{res['height']}  iters {res['iterations']}  passes {res['passes']}")
    print(f"  PSNR {res['psnr_db']:.2f} dB   SSIM {res['ssim']:.3f}   depth RMSE {res['depth_rmse_m']:.3f} m   "
          f"coverage {res['coverage']:.3f}   (covered = silhouette > 0.9)")
    print(f"  {res['num_gaussians']} Gaussians, fit {res['fit_s']:.1f} s, {res['mean_update_s']:.2f} s per update")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    if a.render:
        import cv2
        cov = np.repeat(mask[..., None], 3, axis=2).astype(np.float32)
        img = np.concatenate([pred, gt, cov], axis=1)
        cv2.imwrite(a.render, cv2.cvtColor((img * 255).astype(np.uint8), cv2.COLOR_RGB2BGR))
    return 0


if __name__ == "__main__":
    sys.exit(main())
