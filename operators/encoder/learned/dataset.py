"""Frames rendered from seeded worlds, cached as one ``.npz``: what the learned encoder trains
and is evaluated on. Training seeds are 1000–1999 (:data:`TRAIN_SEEDS`); every evaluation seed
lies outside that range (a check refuses an overlap).

A world is drawn from its seed (kind alternating indoor / outdoor, scale in [0.4, 1.0]).
Evaluation views (``PoseSampler``) are free base poses, half of them picked near an object (a
random instance, 1–4 m away, facing it give or take 20°), half anywhere free; the camera
height (0.6–1.0 m) and pitch (0–20° down) vary around the robot's mount (0.8 m, 10°).
Training frames use ``poses.TrainPoseSampler`` (indoor views mostly inside the rooms, more of
them aimed at small objects); see there.

Stored per frame: RGB (uint8), depth (uint16 mm, 0 = none, beyond 5 m zero as on the robot),
labels at the network's output grid (the majority class of each 4×4 cell, as ``sim-labels``
does), full-resolution labels (optional, for evaluation), the camera pose and world kind/seed.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

TRAIN_SEEDS = range(1000, 2000)
POSES = ("train", "close", "uniform")
STRIDE = 4


def check_eval_seeds(seeds: Iterable[int]) -> None:
    bad = [s for s in seeds if s in TRAIN_SEEDS]
    if bad:
        raise ValueError(f"seeds {bad} are training seeds ({TRAIN_SEEDS.start}-{TRAIN_SEEDS.stop - 1}); "
                         "evaluate on others")


def grid_labels(labels: np.ndarray, stride: int = STRIDE) -> np.ndarray:
    """Majority class per stride×stride cell (ties: the lower id); H, W multiples of stride."""
    h, w = labels.shape
    gh, gw = h // stride, w // stride
    cells = labels[: gh * stride, : gw * stride].reshape(gh, stride, gw, stride).transpose(0, 2, 1, 3)
    cells = cells.reshape(gh * gw, stride * stride).astype(np.int64)
    n = int(cells.max()) + 1
    counts = np.zeros((gh * gw, n), np.int32)
    np.add.at(counts, (np.repeat(np.arange(gh * gw), stride * stride), cells.ravel()), 1)
    return counts.argmax(1).reshape(gh, gw).astype(np.uint8)


@dataclass
class PoseSampler:
    """Random camera poses in a world's free space (see the module docstring)."""

    world: object
    rng: np.random.Generator
    robot_radius: float = 0.3
    near_object: float = 0.5

    def __post_init__(self) -> None:
        self._insts = [i for i in self.world.instances[1:] if i.geoms]

    def base(self) -> tuple[float, float, float]:
        w, rng = self.world, self.rng
        x0, y0, x1, y1 = w.bounds
        for _ in range(400):
            if self._insts and rng.random() < self.near_object:
                inst = self._insts[int(rng.integers(len(self._insts)))]
                g = w.geoms[inst.geoms[0]]
                a, d = rng.uniform(0, 2 * math.pi), rng.uniform(1.0, 4.0)
                x, y = g.pos[0] + d * math.cos(a), g.pos[1] + d * math.sin(a)
                th = math.atan2(g.pos[1] - y, g.pos[0] - x) + rng.normal(0, 0.35)
            else:
                x, y, th = rng.uniform(x0, x1), rng.uniform(y0, y1), rng.uniform(-math.pi, math.pi)
            if x0 < x < x1 and y0 < y < y1 and w.free(x, y, self.robot_radius):
                return float(x), float(y), float(th)
        return tuple(float(v) for v in w.start)

    def camera(self) -> tuple[np.ndarray, np.ndarray]:
        from operators.sim.offline import camera_pose
        x, y, th = self.base()
        return camera_pose(x, y, th, float(self.rng.uniform(0.6, 1.0)), math.radians(self.rng.uniform(0.0, 20.0)), 0.15)


def world_for(seed: int, kind: str | None = None, scale: float | None = None):
    """The world of a dataset seed: kind alternates with the seed, scale drawn from it."""
    from operators.sim.offline import generate
    rng = np.random.default_rng([int(seed), 424242])
    k = kind or ("indoor" if seed % 2 == 0 else "outdoor")
    s = float(rng.uniform(0.4, 1.0)) if scale is None else float(scale)
    return generate(k, int(seed), s)


def render_frames(seeds: Iterable[int], frames_per_world: int, width: int = 320, height: int = 240,
                  kind: str | None = None, scale: float | None = None, full_labels: bool = False,
                  max_depth: float = 5.0, log: Callable[[str], None] | None = None,
                  poses: str = "train") -> dict[str, np.ndarray]:
    """Render ``frames_per_world`` frames from each seed's world into arrays.

    ``poses``: "train" (``poses.TrainPoseSampler``: indoor views inside the rooms, aimed at
    small objects), "close" (the same sampler, every view close up: 0.35–1.3 m from what fills
    it) or "uniform" (``PoseSampler``, as the evaluation draws its views)."""
    from operators.sim.offline import Renderer

    from .poses import TrainPoseSampler
    if poses not in POSES:
        raise ValueError(f"poses must be one of {POSES}, got {poses!r}")
    if width % 16 or height % 16:
        raise ValueError(f"frame size must be a multiple of 16, got {width}x{height}")
    rgb, depth, lab, full, R, t, kinds, wseeds = [], [], [], [], [], [], [], []
    t0 = time.perf_counter()
    seeds = list(seeds)
    for n, seed in enumerate(seeds):
        w = world_for(seed, kind, scale)
        rng = np.random.default_rng([int(seed), 77])
        sampler = PoseSampler(w, rng) if poses == "uniform" else TrainPoseSampler(w, rng, close=float(poses == "close"))
        with Renderer(w, width, height, 60.0, max_depth) as r:
            for _ in range(frames_per_world):
                Rc, tc = sampler.camera()
                f = r.render(Rc, tc)
                rgb.append(f.rgb)
                depth.append(np.round(f.depth * 1000.0).astype(np.uint16))
                lab.append(grid_labels(f.labels))
                if full_labels:
                    full.append(f.labels.astype(np.uint8))
                R.append(Rc.astype(np.float32))
                t.append(tc.astype(np.float32))
                kinds.append(0 if w.kind == "indoor" else 1)
                wseeds.append(seed)
        if log and (n + 1) % 10 == 0:
            log(f"rendered {n + 1}/{len(seeds)} worlds, {len(rgb)} frames, {time.perf_counter() - t0:.0f} s")
    out = {"rgb": np.stack(rgb), "depth": np.stack(depth), "labels": np.stack(lab),
           "R": np.stack(R), "t": np.stack(t), "kind": np.array(kinds, np.uint8),
           "seed": np.array(wseeds, np.int32)}
    if full_labels:
        out["labels_full"] = np.stack(full)
    return out


def save(path: str | Path, data: dict[str, np.ndarray]) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savez(str(path), **data)


def load(path: str | Path) -> dict[str, np.ndarray]:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"dataset not found: {p} (render one with tools/train_encoder.py --render)")
    with np.load(str(p), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
