"""The judge's memory of the ground it has seen: is the robot standing on what the task names?

The robot's camera (0.8 m up, pitched 10° down, 60° vertical view) sees the ground no nearer
than ~0.95 m ahead, ~1.24 m along the ray: inside the judge's 1.2 m range there is no ground at
all.  A task whose target is a place one stands on — "find the parking lot", "find boardwalk
near road" — could never be confirmed by what is in range (session 10: outdoor-3 seed 1 said
"0 % of the view in range" for 640 s).  So the judge remembers, on a 2-D grid of the world, how
often each ground cell it saw (out to ``look_depth``) scored above the threshold, and a frame
also counts as hot when the cells under the camera — the robot drove onto them — were seen hot.
A ground pixel is hot only when it clears the threshold *and* the vocabulary class it is nearest
to is one the task names (the judge's class check): a road beside parked cars scores above the
threshold for "find the parking lot", but is nearer "road" (outdoor-3 seeds 1 and 2 said a false
"yes" on the street at the start without it).

Plain numpy; the frame's pose is the odometry's (it may drift: what the robot stands on was seen
a metre or two earlier, so the drift in between is small).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from operators.common.geometry import quat_to_matrix

from .gate import downsample_depth, sample_pixels


@dataclass(frozen=True)
class GroundConfig:
    cell_m: float = 0.25          # grid of the memory
    max_height_m: float = 0.15    # a point this low (world z) is ground
    footprint_m: float = 0.4      # cells within this of the camera's ground point are "under the robot"
    min_seen: float = 0.5         # ... at least this fraction of them must have been seen
    min_hot: float = 0.85         # ... and this fraction of those seen hot (each cell: hot in most views):
                                  # a street the encoder half took for a parking lot read 67-78 % under
                                  # the robot on tuning seeds 1 and 2 (outdoor-3), three false "yes"


@dataclass
class Standing:
    seen: float                   # fraction of the footprint's cells ever seen
    hot: float                    # fraction of the seen ones hot in most of their views
    hot_now: bool                 # both above the config's bounds


class GroundMemory:
    """Per ground cell: how many views scored it, how many of them above the threshold."""

    def __init__(self, cfg: GroundConfig | None = None) -> None:
        self.cfg = cfg or GroundConfig()
        self.views: dict[tuple[int, int], list[int]] = {}

    def reset(self) -> None:
        self.views.clear()

    def add(self, scored: np.ndarray, hot: np.ndarray, depth: np.ndarray,
            intrinsics: tuple[float, float, float, float], t_wc: list[float] | np.ndarray,
            q_wc: list[float] | np.ndarray) -> int:
        """Record a frame: ``scored`` and ``hot`` (H'×W' bool at the feature grid: the pixels the gate
        scored, those that match the task), ``depth`` the frame's z depth (H×W), pinhole
        ``intrinsics`` at image resolution, camera-to-world pose.  Returns how many ground cells
        the frame saw."""
        fh, fw = scored.shape
        h, w = depth.shape[:2]
        d = downsample_depth(np.asarray(depth, np.float32), (fh, fw)).astype(np.float64)
        ok = scored & (d > 0.05)
        if not ok.any():
            return 0
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        rows, cols = sample_pixels((fh, fw), (h, w))
        r, c = np.nonzero(ok)
        z = d[r, c]
        pc = np.stack([(cols[c] - cx) / fx * z, (rows[r] - cy) / fy * z, z], 1)
        pw = pc @ quat_to_matrix(q_wc).T + np.asarray(t_wc, np.float64)
        ground = pw[:, 2] <= self.cfg.max_height_m
        if not ground.any():
            return 0
        cells = np.floor(pw[ground, :2] / self.cfg.cell_m).astype(np.int64)
        hits_px = hot[r, c][ground]
        keys, inv = np.unique(cells, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        # one vote per cell and frame: hot when most of the frame's pixels in it are
        n = np.bincount(inv, minlength=len(keys))
        k = np.bincount(inv, weights=hits_px.astype(np.float64), minlength=len(keys))
        for (i, j), votes, hits in zip(keys.tolist(), n, k):
            v = self.views.setdefault((i, j), [0, 0])
            v[0] += 1
            v[1] += int(hits * 2 > votes)
        return len(keys)

    def under(self, xy: tuple[float, float] | np.ndarray) -> Standing:
        """What the memory says of the ground within ``footprint_m`` of ``xy``."""
        cfg = self.cfg
        x, y = float(xy[0]), float(xy[1])
        n = int(np.ceil(cfg.footprint_m / cfg.cell_m))
        i0, j0 = int(np.floor(x / cfg.cell_m)), int(np.floor(y / cfg.cell_m))
        cells = total = hot = 0
        for i in range(i0 - n, i0 + n + 1):
            for j in range(j0 - n, j0 + n + 1):
                if np.hypot((i + 0.5) * cfg.cell_m - x, (j + 0.5) * cfg.cell_m - y) > cfg.footprint_m:
                    continue
                cells += 1
                v = self.views.get((i, j))
                if v is not None:
                    total += 1
                    hot += int(v[1] * 2 > v[0])
        seen = total / cells if cells else 0.0
        frac = hot / total if total else 0.0
        return Standing(seen, frac, seen >= cfg.min_seen and frac >= cfg.min_hot)
