"""The global planner operator (discrete, 0.2 Hz): re-plans on ticks and task changes, moves the
local goal along the reference path as odometry comes in.  The decision logic is
:mod:`operators.planner.global_core`; this file only keeps state between messages and converts
messages."""
from __future__ import annotations

import math
import time

import numpy as np

from atlas_flow.messages import NDArray, Tick
from atlas_flow.operator import Operator
from operators.common.geometry import planar_pose
from operators.msgs import Coverage, LocalGoal, LocalRelevance, Odometry, Path, RegionGraph, TaskEmbedding, Verdict

from .global_core import GlobalConfig, GlobalPlannerCore
from .grid import GridInfo

NS = 1_000_000_000


def _grid_info(msg: Coverage) -> GridInfo:
    g = np.asarray(msg.grid.array())
    if g.ndim != 2:
        raise ValueError(f"Coverage.grid must be H×W, got shape {g.shape}")
    return GridInfo(grid=g, origin=np.asarray(msg.origin[:2], np.float64), res=float(msg.resolution))


class GlobalPlanner(Operator):
    """Discrete planner. Re-plans on each tick (0.2 Hz in the graph) and at once when the task
    text changes; moves the local goal along the reference path as odometry comes in."""

    class Params(GlobalConfig, frozen=True, forbid_unknown_fields=True):
        """The core's settings (:class:`~operators.planner.global_core.GlobalConfig`, frontier
        scoring under ``explore``) and the shell's own."""

        goal_update_m: float = 0.3            # resend the local goal when it moved this much
        # --- semantic-blind baseline switch (tools/eval_nav.py): false = ignore the region graph
        # and the local relevance, plan only frontier exploration (no semantic prior); same judge
        semantic: bool = True

    inputs = {"region_graph": RegionGraph, "odom": Odometry, "coverage": Coverage, "tick": Tick,
              "task": TaskEmbedding, "local_relevance": LocalRelevance, "verdict": Verdict}
    outputs = {"reference_path": Path, "local_goal": LocalGoal}

    def setup(self) -> None:
        p = self.params
        p.check()
        self.core = GlobalPlannerCore(p)
        self.graph: RegionGraph | None = None
        self.local_rel: LocalRelevance | None = None
        self.info: GridInfo | None = None
        self.robot: np.ndarray | None = None
        self.task = ""
        self._sent_goal: tuple[float, float, str] | None = None
        self.plans = 0

    def _now_s(self) -> float:
        return self.ctx.now() / NS

    def on_input(self, name: str, msg) -> None:
        if name == "task":
            if msg.text != self.task:
                self.task = msg.text
                self.core.reset_task()
                self._replan()
        elif name == "region_graph":
            self.graph = msg
        elif name == "coverage":
            self.info = self.core.blocked.mark(_grid_info(msg))
            if self.robot is not None and self.core.plan is not None and self.core.plan.kind == "none":
                self._replan()                    # e.g. the first grid: decide (or scan) now, not at the next tick
        elif name == "local_relevance":
            self.local_rel = msg
            if self.params.semantic and self.core.wants_replan(self._now_s(), self.robot, msg, self.info, self.task):
                self._replan()
        elif name == "odom":
            self.robot = planar_pose(msg)
            blocked = len(self.core.blocked.places)
            if self.core.plan is None or self.core.on_pose(self._now_s(), self.robot, self.info):
                if len(self.core.blocked.places) != blocked:     # a place found blocked: route round it now
                    self.info = self.core.blocked.mark(self.info)
                self._replan()
            else:
                self._send_goal(force=False)
        elif name == "verdict":
            # the judge's sighting beyond its range (planner/sightings.py); the baseline sees none
            if msg.sighting is not None and len(msg.sighting) >= 2 and msg.task == self.task and self.params.semantic and \
                    self.core.on_sighting(self._now_s(), self.robot, msg.sighting[0], msg.sighting[1],
                                          msg.sighting_score):
                self._replan()
        elif name == "tick":
            self._replan()

    def _replan(self) -> None:
        if self.robot is None:
            return
        t0 = time.perf_counter()
        semantic = self.params.semantic   # the baseline switch: no relevance in, nothing relevant out
        plan = self.core.replan(self._now_s(), self.robot, self.graph if semantic else None,
                                self.local_rel if semantic else None, self.info, self.task)
        self.plans += 1
        pts = np.zeros((len(plan.path), 3), np.float32)
        pts[:, :2] = plan.path
        self.send("reference_path", Path(header=self.ctx.header("world"), points=NDArray.of(pts),
                                         task=self.task, status=plan.status, utility=float(plan.utility),
                                         kind=plan.kind, note=plan.note))
        self.log.debug("plan %s (%s) in %.1f ms: %s", plan.kind, plan.status,
                       1e3 * (time.perf_counter() - t0), plan.note)
        self._send_goal(force=True)

    def _send_goal(self, force: bool) -> None:
        if self.robot is None:
            return
        xy, status = self.core.local_goal(self.robot, self.info)
        last = self._sent_goal
        if not force and last is not None and last[2] == status and \
                math.hypot(xy[0] - last[0], xy[1] - last[1]) < self.params.goal_update_m:
            return
        self._sent_goal = (float(xy[0]), float(xy[1]), status)
        self.send("local_goal", LocalGoal(header=self.ctx.header("world"), x=float(xy[0]), y=float(xy[1]),
                                          status=status))
