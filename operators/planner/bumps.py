"""Obstacles felt, not seen: forward motion commanded while odometry shows none.

The camera looks ahead, so the flank of a bush or a table edge beside the robot may never have
been mapped, or was mapped thinner than it is (grazing views of round things). When the base is
told to drive and does not move, something is in front of it: :class:`BumpDetector` turns that
into a virtual obstacle point just ahead of the robot, placed exactly at the safe distance so the
current pose stays admissible (the robot may still turn on the spot and leave) while every motion
into the front half-plane becomes unsafe. A real base gets the same signal from wheel odometry
or a motor-current limit; nothing here reads the simulator's ground truth.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BumpConfig:
    hold_s: float = 1.5          # commanded forward this long without moving: a bump (0: off)
    min_cmd_v: float = 0.1       # m/s: slower commands do not count as "told to drive"
    min_motion_m: float = 0.05   # moved less than this over hold_s: did not move
    max_points: int = 64         # oldest bumps are forgotten first


class BumpDetector:
    def __init__(self, cfg: BumpConfig, offset_m: float) -> None:
        if offset_m <= 0:
            raise ValueError(f"bump offset must be > 0, got {offset_m}")
        self.cfg = cfg
        self.offset_m = float(offset_m)
        self.points: list[tuple[float, float]] = []
        self._ref: tuple[float, float, float] | None = None     # (t, x, y) when driving began

    def update(self, t_s: float, pose: np.ndarray, cmd_v: float) -> tuple[float, float] | None:
        """Feed one odometry pose (x, y, theta) with the forward speed last commanded; returns the
        new obstacle point when this pose completes a bump."""
        if self.cfg.hold_s <= 0:
            return None
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        if cmd_v < self.cfg.min_cmd_v:
            self._ref = None
            return None
        if self._ref is None or math.hypot(x - self._ref[1], y - self._ref[2]) > self.cfg.min_motion_m:
            self._ref = (t_s, x, y)
            return None
        if t_s - self._ref[0] < self.cfg.hold_s:
            return None
        self._ref = (t_s, x, y)
        p = (x + self.offset_m * math.cos(th), y + self.offset_m * math.sin(th))
        self.points.append(p)
        del self.points[:-self.cfg.max_points]
        return p

    def array(self) -> np.ndarray:
        return np.asarray(self.points, np.float64).reshape(-1, 2)
