"""What exploration remembers between plans: the way it has been heading and the passages found.

- :class:`Trail` (``explore.back_cost``, ``explore.back_window_m``): the robot's last metres driven
  towards frontiers; its direction is the way exploration has been going, so that a frontier
  back that way costs more (:func:`operators.planner.exploration.back_factor`).  A detour to a
  relevance target is not exploration: back from one, the trail moves with the robot and keeps
  its direction.
- :class:`Doors` (``explore.door_memory_m``): passages in mapped walls once looked through
  (:func:`operators.planner.doorways.passages`), each with the way in, until the robot has been
  through one (within 0.75 m of its centre).

Plain numpy, world coordinates.
"""
from __future__ import annotations

import math

import numpy as np


class Trail:
    def __init__(self, window_m: float) -> None:
        self.window_m = float(window_m)
        self.points: list[np.ndarray] = []

    def record(self, xy: np.ndarray) -> None:
        """A pose while exploring: points 0.25 m apart over the last ``window_m``; a jump of more
        than 1 m (back from a detour) shifts the whole trail."""
        xy = np.asarray(xy, np.float64)[:2]
        if self.points and np.linalg.norm(xy - self.points[-1]) < 0.25:
            return
        if self.points and np.linalg.norm(xy - self.points[-1]) > 1.0:
            shift = xy - self.points[-1]
            self.points = [q + shift for q in self.points]
            return
        self.points.append(xy.copy())
        while len(self.points) > 2 and np.linalg.norm(self.points[-1] - self.points[1]) >= self.window_m:
            self.points.pop(0)

    def way(self) -> np.ndarray | None:
        """Unit vector of the way driven, or None before half the window has been driven."""
        if len(self.points) < 2:
            return None
        v = self.points[-1] - self.points[0]
        n = float(np.linalg.norm(v))
        return v / n if n >= 0.5 * self.window_m else None


class Doors:
    SAME_M = 1.5          # a passage this close to a remembered one is that one
    THROUGH_M = 0.75      # the robot this close to a passage's centre has been through it

    def __init__(self) -> None:
        self.open: list[tuple[float, float, float, float]] = []    # (x, y, nx, ny): centre, the way in
        self.through: list[tuple[float, float]] = []               # gone through: never remembered again

    def remember(self, found: list[tuple[float, float, float, float]]) -> None:
        # once through a door, the robot sees it from the other side: that is the way it came, not a
        # new way in (it would draw the robot straight back out of a building it had just entered)
        for d in found:
            if not any(math.hypot(d[0] - e[0], d[1] - e[1]) <= self.SAME_M for e in [*self.open, *self.through]):
                self.open.append(d)

    def robot_at(self, xy: np.ndarray) -> None:
        for e in self.open:
            if math.hypot(xy[0] - e[0], xy[1] - e[1]) <= self.THROUGH_M:
                self.through.append((e[0], e[1]))
        if self.open:
            self.open = [e for e in self.open if math.hypot(xy[0] - e[0], xy[1] - e[1]) > self.THROUGH_M]
