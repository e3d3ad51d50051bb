"""The simulated base: exact unicycle integration and collision handling against a World.

The base is kinematic: a commanded (v, ω) held over a physics step moves it along the exact
arc. A step whose end pose would overlap an obstacle keeps the old position (turning in place
still happens) and counts as a collision if the previous step was not already blocked, so
pushing against a wall is one collision, not one per step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from operators.common.geometry import wrap_angle

from .world import World


def unicycle_step(x: float, y: float, theta: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """Exact pose after holding (v, w) for dt: an arc of radius v/w, or a line when w = 0."""
    if abs(w) < 1e-9:
        return x + v * dt * math.cos(theta), y + v * dt * math.sin(theta), theta
    th1 = theta + w * dt
    r = v / w
    return x + r * (math.sin(th1) - math.sin(theta)), y - r * (math.cos(th1) - math.cos(theta)), wrap_angle(th1)


@dataclass
class StepResult:
    blocked: bool = False
    new_collision: bool = False
    geom: int = -1


class Base:
    """Robot base pose, actual velocity and collision count in one World."""

    def __init__(self, world: World, x: float, y: float, theta: float, radius: float = 0.3) -> None:
        if radius <= 0:
            raise ValueError(f"robot radius must be > 0, got {radius}")
        self.world = world
        self.radius = float(radius)
        self.x, self.y, self.theta = float(x), float(y), wrap_angle(float(theta))
        self.v = 0.0
        self.w = 0.0
        self.collisions = 0
        self.last_hit = -1
        self._blocked = False
        self.distance = 0.0     # path length actually driven, metres

    def step(self, v: float, w: float, dt: float) -> StepResult:
        nx, ny, nth = unicycle_step(self.x, self.y, self.theta, v, w, dt)
        moved = math.hypot(nx - self.x, ny - self.y)
        hit = self.world.collision(nx, ny, self.radius) if moved > 0 else -1
        if hit >= 0 and self.world.collision(self.x, self.y, self.radius) >= 0:
            # already overlapping (e.g. placed there): let it move out if that reduces overlap
            hit = -1 if self._clearance(nx, ny) > self._clearance(self.x, self.y) else hit
        if hit >= 0:
            self.theta = nth
            self.v, self.w = 0.0, w
            new = not self._blocked
            self._blocked = True
            if new:
                self.collisions += 1
            self.last_hit = hit
            return StepResult(True, new, hit)
        self.distance += moved
        self.x, self.y, self.theta = nx, ny, nth
        self.v, self.w = v, w
        self._blocked = False
        return StepResult()

    def _clearance(self, x: float, y: float) -> float:
        """Largest radius (up to ours) free at (x, y), by bisection on the exact test."""
        lo, hi = 0.0, self.radius
        for _ in range(12):
            mid = (lo + hi) / 2
            if self.world.collision(x, y, mid) >= 0:
                hi = mid
            else:
                lo = mid
        return lo
