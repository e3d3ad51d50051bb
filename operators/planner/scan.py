"""Looking around in place: when a scan pays, and how far the robot has turned.

The robot's camera sees a ~75° wedge; the mapper integrates about one frame a second.  Turning a
full circle on the spot costs no path length (SP/PL counts translation only) and a few seconds, and
shows everything within sensor range that is in line of sight — at the start of a task, and on
arriving somewhere new (through a door, at a frontier), that is most of what the robot could learn
by driving around.  A scan pays when many directions around the robot still lead into unknown
space close by: :func:`unseen_fraction` casts rays on the coverage grid and counts the directions
whose ray meets an unknown cell (inside the grid) before an occupied one within ``radius``.
Cells outside the grid do not count: the mapper grows its grid with a margin round what it has
seen, so the edge of the grid says nothing about what the camera has missed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from operators.common.geometry import wrap_angle

from .grid import OCCUPIED, UNKNOWN, GridInfo


def unseen_fraction(info: GridInfo, robot_xy: np.ndarray, radius: float = 3.0, n_rays: int = 72,
                    skip_m: float = 0.4) -> float:
    """Fraction of ``n_rays`` directions round ``robot_xy`` whose ray meets an unknown grid cell
    before an occupied one, between ``skip_m`` (the robot's own cells, always cleared) and
    ``radius``."""
    if radius <= skip_m or n_rays < 1:
        raise ValueError("need radius > skip_m and n_rays >= 1")
    g = info.grid
    ang = np.linspace(0.0, 2 * math.pi, n_rays, endpoint=False)
    ts = np.arange(skip_m, radius + 1e-9, info.res / 2)
    d = np.stack([np.cos(ang), np.sin(ang)], 1)
    pts = np.asarray(robot_xy, np.float64)[None, None, :2] + ts[None, :, None] * d[:, None, :]
    c = np.floor((pts - info.origin) / info.res).astype(np.int64)
    inside = (c[..., 0] >= 0) & (c[..., 0] < g.shape[1]) & (c[..., 1] >= 0) & (c[..., 1] < g.shape[0])
    val = np.full(inside.shape, 255, np.int16)                  # outside: neither unknown nor a wall
    val[inside] = g[c[..., 1][inside], c[..., 0][inside]]
    blocked = (val == OCCUPIED) | (val == 255)
    first_block = np.where(blocked.any(1), blocked.argmax(1), len(ts))
    unknown = val == UNKNOWN
    first_unknown = np.where(unknown.any(1), unknown.argmax(1), len(ts) + 1)
    return float(np.mean(first_unknown < first_block))


@dataclass
class Turn:
    """Heading change accumulated from odometry (unwrapped), to know when a scan is complete and
    whether it still makes progress."""

    last: float
    started_s: float = 0.0
    total: float = 0.0
    best: float = 0.0
    progress_s: float = 0.0        # last time |total| grew by ``step`` beyond its best

    def __post_init__(self) -> None:
        self.progress_s = self.started_s

    def update(self, theta: float, now: float, step: float = 0.05) -> float:
        self.total += float(wrap_angle(theta - self.last))
        self.last = float(theta)
        if abs(self.total) >= self.best + step:
            self.best = abs(self.total)
            self.progress_s = now
        return abs(self.total)
