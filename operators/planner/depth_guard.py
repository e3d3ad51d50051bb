"""Obstacles seen in the newest depth frames, for the local planner's collision checks.

The Gaussian map is built at ~1 Hz from downscaled frames and holds thin things badly: a door
leaf seen edge-on is a few centimetres wide, a table leg or a pole a few pixels. Such things
are plain in the camera's depth image, every frame. :class:`DepthObstacles` back-projects the
recent frames (subsampled) into the world frame of the pose estimate, keeps the points in the
obstacle height band within ``max_range_m``, and turns them into ground-plane obstacle points:
cells of ``cell_m`` that hold at least ``min_hits`` points of one frame. A vertical structure
stacks many pixels into one cell, while an isolated noisy pixel (stereo speckle) does not make
an obstacle.

The points live for ``keep_s`` seconds of graph time (what left the view while the robot turned
is still avoided for a moment) and at most ``max_frames`` frames. They enter the same chance
constraint as the map's Gaussians, each with ``sigma_m``; nothing here reads ground truth, only
the depth the camera measured and the pose the robot estimated.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from operators.common.camera import backproject
from operators.common.geometry import quat_to_matrix

from .collision import CollisionModel


@dataclass(frozen=True)
class DepthGuardConfig:
    stride: int = 4               # every stride-th pixel in each direction (320×240 -> 80×60)
    max_range_m: float = 3.0      # beyond this the map (and the global planner) decides
    z_min: float = CollisionModel.z_min  # obstacle height band (floor at z = 0), the collision model's
    z_max: float = CollisionModel.z_max
    cell_m: float = 0.05          # ground-plane cell of one obstacle point
    min_hits: int = 2             # points of one frame in a cell for it to count
    keep_s: float = 3.0           # forget frames older than this (graph seconds)
    max_frames: int = 8
    sigma_m: float = 0.03         # position uncertainty of one point in the chance constraint

    def __post_init__(self) -> None:
        if self.stride < 1 or self.min_hits < 1 or self.max_frames < 1:
            raise ValueError("stride, min_hits and max_frames must be >= 1")
        if not (self.max_range_m > 0 and self.cell_m > 0 and self.sigma_m > 0 and self.keep_s >= 0):
            raise ValueError("max_range_m, cell_m, sigma_m must be > 0 and keep_s >= 0")
        if self.z_max <= self.z_min:
            raise ValueError(f"empty obstacle height band [{self.z_min}, {self.z_max}]")


def obstacle_cells(points: np.ndarray, cfg: DepthGuardConfig) -> np.ndarray:
    """Integer ground cells (K×2) holding >= min_hits of these points in the height band."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    p = p[(p[:, 2] >= cfg.z_min) & (p[:, 2] <= cfg.z_max)]
    if not len(p):
        return np.zeros((0, 2), np.int64)
    cells, counts = np.unique(np.floor(p[:, :2] / cfg.cell_m).astype(np.int64), axis=0, return_counts=True)
    return cells[counts >= cfg.min_hits]


def cell_centres(cells: np.ndarray, cell_m: float) -> np.ndarray:
    return (np.asarray(cells, np.float64).reshape(-1, 2) + 0.5) * cell_m


class DepthObstacles:
    """Recent depth frames as obstacle points (see the module docstring)."""

    def __init__(self, cfg: DepthGuardConfig | None = None) -> None:
        self.cfg = cfg or DepthGuardConfig()
        self.frames: deque[tuple[float, np.ndarray]] = deque(maxlen=self.cfg.max_frames)

    def add(self, t_s: float, depth: np.ndarray, intrinsics, pose) -> np.ndarray:
        """One frame (depth in metres, ``intrinsics`` with fx, fy, cx, cy and width/height of the
        depth image, ``pose`` with t and q of camera-to-world); returns its obstacle points."""
        d = np.asarray(depth)
        if d.ndim != 2:
            raise ValueError(f"depth must be H×W, got shape {d.shape}")
        sx = d.shape[1] / float(intrinsics.width)
        sy = d.shape[0] / float(intrinsics.height)
        pts = backproject(np.asarray(d, np.float32), intrinsics.fx * sx, intrinsics.fy * sy, intrinsics.cx * sx, intrinsics.cy * sy,
                          quat_to_matrix(pose.q), np.asarray(pose.t, np.float64), self.cfg.stride, self.cfg.max_range_m)
        cells = obstacle_cells(pts, self.cfg)
        self.frames.append((float(t_s), cells))
        return cell_centres(cells, self.cfg.cell_m)

    def points(self, now_s: float) -> np.ndarray:
        """Obstacle points (K×2) of the frames seen within keep_s of ``now_s``, deduplicated."""
        recent = [c for t, c in self.frames if now_s - t <= self.cfg.keep_s and len(c)]
        if not recent:
            return np.zeros((0, 2))
        return cell_centres(np.unique(np.concatenate(recent), axis=0), self.cfg.cell_m)
