"""Render a montage of RGB / depth / labels from both simulated worlds -> docs/sim_montage.png.

    .venv/bin/python tools/make_montage.py [--out docs/sim_montage.png] [--seed 0]

Each row is one camera view of a full-size world (its start pose, then views facing task
targets); the columns are the RGB image, the depth (0 to max depth, black = no depth), and
the class labels, with a legend of the classes in view (largest first).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from operators.sim.groundtruth import view_pose  # noqa: E402
from operators.sim.offline import CLASSES, Renderer, SimConfig, camera_pose, generate  # noqa: E402

VIEWS = {
    "indoor": [("start (corridor)", None), ("couch + cushions", "couch"), ("kitchen", "refrigerator"),
               ("bedroom", "bed")],
    "outdoor": [("start (building entrance)", None), ("white minivan", "minivan"),
                ("pier entrance", "pier entrance"), ("road blockage", "barrier")],
}
LEGEND_W = 170
MOUNT = SimConfig()   # the robot's own camera mount
FONT = cv2.FONT_HERSHEY_SIMPLEX


def palette() -> np.ndarray:
    rng = np.random.default_rng(3)
    pal = rng.integers(40, 256, (len(CLASSES), 3)).astype(np.uint8)
    pal[CLASSES.index("sky")] = (135, 180, 235)
    return pal


def render_views(kind: str, seed: int, width: int, height: int, max_depth: float):
    world = generate(kind, seed)
    rows = []
    with Renderer(world, width, height, max_depth=max_depth) as r:
        for title, target in VIEWS[kind]:
            pose = world.start if target is None else view_pose(world, target, 3.0 if kind == "indoor" else 6.0)
            if pose is None:
                continue
            R, t = camera_pose(pose[0], pose[1], pose[2], MOUNT.camera_height, math.radians(MOUNT.camera_pitch_deg),
                               MOUNT.camera_forward)
            rows.append((f"{kind}: {title}", r.render(R, t)))
    return world, rows


def depth_image(depth: np.ndarray, max_depth: float) -> np.ndarray:
    d8 = (np.clip(depth / max_depth, 0, 1) * 255).astype(np.uint8)
    img = cv2.applyColorMap(d8, cv2.COLORMAP_VIRIDIS)[..., ::-1].copy()
    img[depth <= 0] = 0
    return img


def text(img: np.ndarray, s: str, org, scale=0.45, color=(255, 255, 255), box=True) -> None:
    (w, h), base = cv2.getTextSize(s, FONT, scale, 1)
    x, y = org
    if box:
        cv2.rectangle(img, (x - 3, y - h - 4), (x + w + 3, y + base + 1), (0, 0, 0), -1)
    cv2.putText(img, s, (x, y), FONT, scale, color, 1, cv2.LINE_AA)


def legend(labels: np.ndarray, pal: np.ndarray, height: int) -> np.ndarray:
    img = np.full((height, LEGEND_W, 3), 255, np.uint8)
    ids, counts = np.unique(labels, return_counts=True)
    for k, c in enumerate(ids[np.argsort(-counts)][: height // 18]):
        y = 8 + 18 * k
        img[y:y + 12, 8:20] = pal[c]
        text(img, CLASSES[c], (26, y + 11), 0.42, (0, 0, 0), box=False)
    return img


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/sim_montage.png")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--max-depth", type=float, default=5.0)
    args = ap.parse_args(argv)

    pal = palette()
    blocks, info = [], []
    for kind in ("indoor", "outdoor"):
        world, rows = render_views(kind, args.seed, args.width, args.height, args.max_depth)
        info.append(f"{kind}: {world.n_geoms} geoms, {world.area_m2:,.0f} m2")
        for title, f in rows:
            rgb = f.rgb.copy()
            text(rgb, title, (6, 16))
            row = np.concatenate([rgb, depth_image(f.depth, args.max_depth), pal[f.labels],
                                  legend(f.labels, pal, args.height)], axis=1)
            row[:, [args.width, 2 * args.width, 3 * args.width]] = 255
            blocks.append(row)
            blocks.append(np.full((2, row.shape[1], 3), 255, np.uint8))
    width = blocks[0].shape[1]
    head = np.full((44, width, 3), 255, np.uint8)
    text(head, f"atlas-flow sim, seed {args.seed}, {args.width}x{args.height}   |   " + "   ".join(info),
         (8, 16), 0.45, (0, 0, 0), box=False)
    for k, name in enumerate(["RGB", f"depth 0-{args.max_depth:g} m (black: none)", "class labels", "classes"]):
        text(head, name, (8 + k * args.width, 38), 0.45, (0, 0, 0), box=False)
    img = np.concatenate([head] + blocks[:-1], axis=0)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), img[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {out} ({len(blocks) // 2} views, {out.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
