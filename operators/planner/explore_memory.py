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
    STEP_M = 0.25         # where the robot has been, a point this often

    def __init__(self) -> None:
        self.open: list[tuple[float, float, float, float]] = []    # (x, y, nx, ny): centre, the way in
        self._been: list[tuple[float, float]] = []                 # where the robot has been

    def remember(self, found: list[tuple[float, float, float, float]]) -> None:
        # a passage the robot has been through (before it was ever found, too: a door driven through
        # at a glance) is the way it came, not a new way in — seen from inside it would draw the
        # robot straight back out of the building it had just entered
        been = np.asarray(self._been, np.float64).reshape(-1, 2)
        for d in found:
            if any(math.hypot(d[0] - e[0], d[1] - e[1]) <= self.SAME_M for e in self.open):
                continue
            if len(been) and float(np.min(np.hypot(been[:, 0] - d[0], been[:, 1] - d[1]))) <= self.THROUGH_M:
                continue
            self.open.append(d)

    def robot_at(self, xy: np.ndarray) -> None:
        x, y = float(xy[0]), float(xy[1])
        if not self._been or math.hypot(x - self._been[-1][0], y - self._been[-1][1]) >= self.STEP_M:
            self._been.append((x, y))
        if self.open:
            self.open = [e for e in self.open if math.hypot(x - e[0], y - e[1]) > self.THROUGH_M]
