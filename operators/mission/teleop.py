"""Scripted tele-operation: drive the simulated robot to a place along its ground-truth shortest
path, as the paper's operator drove the robot to the pier to build a map before the
"navigate to the entrance of the pier" run.

It stands in for a person with a joystick, so it may use the simulator's ground truth (true
pose, the world's occupancy); it is never part of the autonomous robot. ``Teleop`` ends the
graph (``ends_graph: true``) on arrival, after ``settle_s`` standing still so the mapper takes
in the last views; with the mapper's ``save_map_on_exit`` that run leaves a map behind.
"""
from __future__ import annotations

import math

import msgspec
import numpy as np

from atlas_flow.messages import Message, Tick
from atlas_flow.operator import Operator
from operators.msgs import Odometry, Twist


def pursuit(path: np.ndarray, pose: tuple[float, float, float], lookahead: float, v_max: float,
            w_max: float, turn_in_place: float = 0.8) -> tuple[float, float, int]:
    """Pure pursuit on a polyline from a unicycle pose: (v, w, index of the nearest vertex).

    Turns on the spot when the look-ahead point is more than ``turn_in_place`` rad off the heading
    (a pure-pursuit arc there would swing the robot wide into whatever it is turning around)."""
    x, y, th = pose
    p = np.asarray([x, y])
    d = np.hypot(*(path - p).T)
    i = int(np.argmin(d))
    goal = path[-1]
    for j in range(i, len(path)):
        if d[j] >= lookahead:
            goal = path[j]
            break
    err = math.atan2(goal[1] - y, goal[0] - x) - th
    err = math.atan2(math.sin(err), math.cos(err))
    w = max(-w_max, min(w_max, 2.0 * err))
    if abs(err) > turn_in_place:
        return 0.0, w, i
    v = v_max * max(0.2, math.cos(err)) * min(1.0, float(np.hypot(*(path[-1] - p))) / max(lookahead, 1e-6) + 0.2)
    return min(v, v_max), w, i


class Teleop(Operator):
    class Params(msgspec.Struct, forbid_unknown_fields=True):
        target: str = "navigate to the entrance of the pier"   # a task prompt or a target name
        world: str = "outdoor"          # must match the sim (YAML anchors)
        seed: int = 1
        scale: float = 1.0
        clearance_m: float = 0.6        # the path keeps this far from obstacles
        v_max: float = 0.6
        w_max: float = 1.0
        lookahead_m: float = 1.0
        arrive_m: float = 0.5           # arrived when this close to the path's end
        settle_s: float = 3.0           # stand still this long (sim time) before ending the run
        wait_ready: bool = False        # do not move before the first sample on ``ready`` (e.g. the
                                        # encoder's features: a map built before them has no semantics)

    inputs = {"odom": Odometry, "tick": Tick, "ready": Message}
    outputs = {"cmd_vel": Twist}

    def setup(self) -> None:
        self.path: np.ndarray | None = None
        self.pose: tuple[float, float, float] | None = None
        self.arrived_ns: int | None = None
        self.travelled = 0.0
        self.last_xy: tuple[float, float] | None = None
        self.ready = not self.params.wait_ready

    def _plan(self, x: float, y: float) -> None:
        from operators.sim import groundtruth as gt

        world = gt.world_for(self.params.world, self.params.seed, scale=self.params.scale)
        try:
            targets = gt.targets_for(self.params.target)
        except KeyError:
            targets = (self.params.target,)
        res = gt.shortest_path(world, (x, y), targets, self.params.clearance_m)
        if not math.isfinite(res.length):
            res = gt.shortest_path(world, (x, y), targets, 0.35)
        if not math.isfinite(res.length):
            raise RuntimeError(f"no path from ({x:.1f}, {y:.1f}) to {targets} in {self.params.world} "
                               f"seed {self.params.seed} scale {self.params.scale}")
        self.path = densify(res.points, 0.5)
        self.log.info("driving %.1f m to %s (%d waypoints)", res.length, ", ".join(targets), len(self.path))

    def on_input(self, name: str, msg) -> None:
        if name == "odom":
            x = msg.true_x if msg.true_x is not None else msg.x
            y = msg.true_y if msg.true_y is not None else msg.y
            th = msg.true_theta if msg.true_theta is not None else msg.theta
            self.pose = (x, y, th)
            if self.last_xy is not None:
                self.travelled += math.hypot(x - self.last_xy[0], y - self.last_xy[1])
            self.last_xy = (x, y)
            if self.path is None:
                self._plan(x, y)
        elif name == "ready":
            if not self.ready:
                self.log.info("ready: driving off")
            self.ready = True
        elif name == "tick" and self.ready and self.pose is not None and self.path is not None:
            self._drive()

    def _drive(self) -> None:
        p = self.params
        assert self.pose is not None and self.path is not None
        if self.arrived_ns is None and math.hypot(self.pose[0] - self.path[-1][0], self.pose[1] - self.path[-1][1]) <= p.arrive_m:
            self.arrived_ns = self.ctx.now()
            self.log.info("arrived after %.1f m; settling for %.0f s", self.travelled, p.settle_s)
        if self.arrived_ns is not None:
            self.send("cmd_vel", Twist(header=self.ctx.header(), v=0.0, w=0.0))
            if (self.ctx.now() - self.arrived_ns) / 1e9 >= p.settle_s:
                self.ctx.request_stop(0)
            return
        v, w, i = pursuit(self.path, self.pose, p.lookahead_m, p.v_max, p.w_max)
        self.path = self.path[i:]          # never steer back to waypoints already passed
        self.send("cmd_vel", Twist(header=self.ctx.header(), v=v, w=w))


def densify(points: np.ndarray, step: float) -> np.ndarray:
    """Polyline resampled so that no two consecutive vertices are more than ``step`` apart."""
    pts = np.asarray(points, np.float64)
    out = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.asarray(out)
