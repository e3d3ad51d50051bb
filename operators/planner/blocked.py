"""Places the robot could not get through, remembered by the global planner.

The coverage grid marks what the camera saw occupied; a gap it shows free can still be too
narrow for the local planner's chance constraint (outdoor-1 report seed 9, sessions 17-18: two
bushes 1.0 m apart in a tree row, the loaded map's way to the pier through them; the local
planner keeps 0.64 m from every Gaussian, so the robot stood at the gap turning on the spot
for 1,500 s while the global planner gave up one target after another and routed the next one
through the same gap). When a target is given up for want of progress while the robot has not
moved at all, the place ahead of it, towards where it was going, is marked occupied in the
planner's view of the grid: submap edges and paths then take the way round or another way. The
disk stays clear of the robot itself (``ahead_m`` beyond ``radius_m``): at 0.7 m ahead with a
0.6 m radius it reached within 0.1 m of the robot, no path left the spot, and the robot stood
there (seed 9's second try, session 18).

Plain numpy, world coordinates; the robot's own grid and the local planner are untouched.
"""
from __future__ import annotations

import math

import numpy as np

from .grid import OCCUPIED, GridInfo


class BlockedPlaces:
    def __init__(self, radius_m: float, ahead_m: float, still_m: float) -> None:
        self.radius_m, self.ahead_m, self.still_m = float(radius_m), float(ahead_m), float(still_m)
        self.places: list[tuple[float, float]] = []
        self._still: tuple[float, float, float] | None = None     # (x, y, since): where the robot stands

    def robot_at(self, now: float, xy: np.ndarray) -> None:
        x, y = float(xy[0]), float(xy[1])
        if self._still is None or math.hypot(x - self._still[0], y - self._still[1]) > self.still_m:
            self._still = (x, y, now)

    def still_for(self, now: float) -> float:
        """Seconds the robot has stayed within ``still_m`` of where it stands."""
        return now - self._still[2] if self._still is not None else 0.0

    def add(self, robot_xy: np.ndarray, goal_xy: np.ndarray) -> tuple[float, float] | None:
        """The robot stood still wanting to reach ``goal_xy``: remember the place ``ahead_m`` towards it."""
        d = np.asarray(goal_xy, np.float64)[:2] - np.asarray(robot_xy, np.float64)[:2]
        n = float(np.linalg.norm(d))
        if self.radius_m <= 0 or n < 0.3:
            return None
        p = np.asarray(robot_xy, np.float64)[:2] + d / n * min(self.ahead_m, n)
        place = (float(p[0]), float(p[1]))
        if any(math.hypot(place[0] - x, place[1] - y) < self.radius_m for x, y in self.places):
            return None                                        # known already

        self.places.append(place)
        return place

    def mark(self, info: GridInfo | None) -> GridInfo | None:
        """``info`` with every remembered place's disk occupied (a copy; ``info`` itself when none lies on it)."""
        if info is None or not self.places:
            return info
        h, w = info.grid.shape
        grid = None
        for x, y in self.places:
            cx, cy = (x - info.origin[0]) / info.res - 0.5, (y - info.origin[1]) / info.res - 0.5
            k = self.radius_m / info.res
            r0, r1 = max(0, int(cy - k) - 1), min(h, int(cy + k) + 2)
            c0, c1 = max(0, int(cx - k) - 1), min(w, int(cx + k) + 2)
            if r0 >= r1 or c0 >= c1:
                continue
            rr, cc = np.ogrid[r0:r1, c0:c1]
            disk = (rr - cy) ** 2 + (cc - cx) ** 2 <= k * k
            if grid is None:
                grid = info.grid.copy()
            grid[r0:r1, c0:c1][disk] = OCCUPIED
        return info if grid is None else GridInfo(grid=grid, origin=info.origin, res=info.res)
