"""Operator shells of the planners: ``GlobalPlanner`` (discrete, 0.2 Hz) and ``LocalPlanner``
(continuous, 1 Hz, with command tracking at odometry rate). The algorithms live in the sibling
modules; this file only keeps state between messages and converts messages."""
from __future__ import annotations

import math
import time

import msgspec
import numpy as np

from atlas_flow.messages import NDArray, Tick
from atlas_flow.operator import Operator
from operators.msgs import (RGBD, Coverage, LocalGoal, LocalMap, LocalRelevance, Odometry, Path,
                            RegionGraph, TaskEmbedding, Trajectory, Twist)

from .bumps import BumpConfig, BumpDetector
from .collision import CollisionModel, GaussianIndex, check_radius, safe_distance, select_obstacles
from .depth_guard import DepthGuardConfig, DepthObstacles
from .exploration import ExplorationConfig, GridInfo
from .global_operator import GlobalConfig, GlobalPlannerCore
from .local_planner import Checker, CostGrid, LocalPlanner as LocalPlannerCore, LocalPlannerConfig, PlanResult
from .primitives import wrap_angle
from .safety_grid import SafetyGrid
from .scores import NORMALISATIONS

NS = 1_000_000_000


def _grid_info(msg: Coverage) -> GridInfo:
    g = np.asarray(msg.grid.array())
    if g.ndim != 2:
        raise ValueError(f"Coverage.grid must be H×W, got shape {g.shape}")
    return GridInfo(grid=g, origin=np.asarray(msg.origin[:2], np.float64), res=float(msg.resolution))


def _pose(msg: Odometry) -> np.ndarray:
    return np.array([msg.x, msg.y, msg.theta], np.float64)


# ======================================================================= global planner

class GlobalPlanner(Operator):
    """Discrete planner. Re-plans on each tick (0.2 Hz in the graph) and at once when the task
    text changes; moves the local goal along the reference path as odometry comes in."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        adjacency_m: float = 4.0              # submap edge when anchors are closer than this
        budget_m: float = 40.0                # path-length budget of the submap path
        distance_scale_m: float = 20.0        # utility weight exp(-length / scale)
        relevance_threshold: float = 0.62     # relevance a target must exceed; on the clusterer's default
                                              # `calibrated` scale (1 = the task itself): sim-labels
                                              # couches score ~0.75 for cushions, chairs ~0.6, floors ≤ 0.5
        local_relevance_threshold: float | None = None   # default: relevance_threshold
        local_relevance_min_cells: int = 3
        local_relevance_filter: str = "max"   # a cell's relevance: its own (max; small things are one or two
                                              # cells) | second (2nd-largest of its 3×3) | mean (of its 3×3)
        score_normalisation: str = "mean"     # mean (mean_score, else score/leaves) | leaf_mean | sum
        max_expansions: int = 2000           # branch-and-bound expansions (anytime beyond)
        max_targets: int = 32                 # submaps with utility the search orders at most
        local_goal_distance: float = 5.0
        line_of_sight: bool = True            # veto submap edges through occupied coverage cells
        reach_radius_m: float = 1.2           # a target is reached this close (its vantage): inside the
                                              # judge's 1.3 m range and a task's 1.5 m target region
        approach_margin_m: float = 0.6        # ... or this close to where the robot can get nearest
        explore_reach_m: float = 0.5          # a frontier target is reached this close
        explore_giveup_radius_m: float = 1.5  # frontiers this close to one given up on are skipped too
        visited_radius_m: float = 1.5
        dwell_s: float = 3.0                  # pause at a reached relevant target (for the judge)
        stuck_timeout_s: float = 20.0         # no progress towards a target this long: give it up
        stuck_progress_m: float = 0.5
        collapse_timeout_s: float = 5.0       # give a target up when the path to it ends at the robot
        retry_after_s: float = 60.0           # ... and retry it after this long
        target_hysteresis: float = 0.2
        goal_update_m: float = 0.3            # resend the local goal when it moved this much
        explore_inflate_m: float = 0.25
        explore_info_radius_m: float = 2.0
        explore_distance_scale_m: float = 8.0
        explore_min_cells: int = 3
        explore_semantic_weight: float = 1.0
        explore_submap_radius_m: float = 3.0
        explore_hysteresis: float = 0.3
        explore_relevance_baseline: float = 0.5
        # --- semantic-blind baseline switch (tools/eval_nav.py): false = ignore the region graph
        # and the local relevance, plan only frontier exploration (no semantic prior); same judge
        semantic: bool = True
        explore_local_prior: bool = True      # frontier prior from the local relevance grid too
        explore_gain: str = "visible"         # visible: unknown area in line of sight | box (square)
        explore_view_radius_m: float = 3.0    # ... within this distance
        explore_near_m: float = 1.5           # frontiers nearer (path) than this score D/near of it
        explore_near_wall_cost: float = 4.0   # cost per metre of free cells within explore_inflate_m of
                                              # occupied ones (inf: forbidden; 0.25 m cells close doors)
        target_threshold: float | None = 0.76  # relevance of the thing itself: a tier above associations
                                              # (calibrated: targets' local-grid cells 0.77-0.95); None: off
        target_bonus: float = 1.0             # utility added to a target of that tier
        replan_on_local: bool = True          # a local relevance grid showing a candidate re-plans at once
        scan_at_start: bool = True            # turn a full circle on the spot before the first decision ...
        scan_on_arrival: bool = True          # ... and on reaching a target, when it would show unseen space
        scan_angle_rad: float = 5.2           # a scan ends after this much turning (2π less a field of view)
        scan_min_unseen: float = 0.25         # fraction of directions that must lead into unknown space
        scan_radius_m: float = 3.0            # ... within this distance
        scan_spacing_m: float = 1.5           # no scan this close to an earlier one
        scan_timeout_s: float = 15.0          # give a scan up when the turn stops growing this long
        wait_for_task: bool = True            # do not move before the task embedding arrives
        scan_while_exploring: float | None = 0.3   # scan on the way to a frontier when this fraction of
                                              # directions is unseen (entering a room); None: off

    inputs = {"region_graph": RegionGraph, "odom": Odometry, "coverage": Coverage, "tick": Tick,
              "task": TaskEmbedding, "local_relevance": LocalRelevance}
    outputs = {"reference_path": Path, "local_goal": LocalGoal}

    def setup(self) -> None:
        p = self.params
        if p.score_normalisation not in NORMALISATIONS:
            raise ValueError(f"score_normalisation must be one of {', '.join(NORMALISATIONS)}, "
                             f"got {p.score_normalisation!r}")
        if not (p.adjacency_m > 0 and p.budget_m > 0 and p.local_goal_distance > 0):
            raise ValueError("adjacency_m, budget_m and local_goal_distance must be > 0")
        if p.local_relevance_filter not in ("max", "second", "mean"):
            raise ValueError(f"local_relevance_filter must be max, second or mean, got {p.local_relevance_filter!r}")
        if not (p.explore_near_wall_cost >= 1.0):
            raise ValueError(f"explore_near_wall_cost must be >= 1 (inf: never), got {p.explore_near_wall_cost}")
        if p.explore_gain not in ("visible", "box"):
            raise ValueError(f"explore_gain must be 'visible' or 'box', got {p.explore_gain!r}")
        if p.scan_angle_rad <= 0 or not (0.0 < p.scan_min_unseen <= 1.0):
            raise ValueError("scan_angle_rad must be > 0 and scan_min_unseen in (0, 1]")
        ex = ExplorationConfig(inflate_m=p.explore_inflate_m, info_radius_m=p.explore_info_radius_m,
                               distance_scale_m=p.explore_distance_scale_m, min_cells=p.explore_min_cells,
                               semantic_weight=p.explore_semantic_weight, submap_radius_m=p.explore_submap_radius_m,
                               hysteresis=p.explore_hysteresis, relevance_baseline=p.explore_relevance_baseline,
                               gain=p.explore_gain, view_radius_m=p.explore_view_radius_m, near_m=p.explore_near_m,
                               near_wall_cost=p.explore_near_wall_cost)
        self.core = GlobalPlannerCore(GlobalConfig(
            adjacency_m=p.adjacency_m, budget_m=p.budget_m, distance_scale_m=p.distance_scale_m,
            relevance_threshold=p.relevance_threshold, local_relevance_threshold=p.local_relevance_threshold,
            local_relevance_min_cells=p.local_relevance_min_cells, local_relevance_filter=p.local_relevance_filter,
            score_normalisation=p.score_normalisation,
            max_expansions=p.max_expansions, max_targets=p.max_targets, local_goal_distance=p.local_goal_distance,
            line_of_sight=p.line_of_sight, reach_radius_m=p.reach_radius_m, approach_margin_m=p.approach_margin_m,
            explore_reach_m=p.explore_reach_m, explore_giveup_radius_m=p.explore_giveup_radius_m,
            visited_radius_m=p.visited_radius_m,
            dwell_s=p.dwell_s, stuck_timeout_s=p.stuck_timeout_s, stuck_progress_m=p.stuck_progress_m,
            collapse_timeout_s=p.collapse_timeout_s, retry_after_s=p.retry_after_s,
            target_hysteresis=p.target_hysteresis, target_threshold=p.target_threshold,
            target_bonus=p.target_bonus, local_prior=p.explore_local_prior, replan_on_local=p.replan_on_local,
            scan_at_start=p.scan_at_start, scan_on_arrival=p.scan_on_arrival, scan_angle_rad=p.scan_angle_rad,
            scan_min_unseen=p.scan_min_unseen, scan_radius_m=p.scan_radius_m, scan_spacing_m=p.scan_spacing_m,
            scan_timeout_s=p.scan_timeout_s, wait_for_task=p.wait_for_task,
            scan_while_exploring=p.scan_while_exploring, explore=ex))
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
            self.info = _grid_info(msg)
            if self.robot is not None and self.core.plan is not None and self.core.plan.kind == "none":
                self._replan()                    # e.g. the first grid: decide (or scan) now, not at the next tick
        elif name == "local_relevance":
            self.local_rel = msg
            if self.params.semantic and self.core.wants_replan(self._now_s(), self.robot, msg, self.info, self.task):
                self._replan()
        elif name == "odom":
            self.robot = _pose(msg)
            if self.core.plan is None or self.core.on_pose(self._now_s(), self.robot, self.info):
                self._replan()
            else:
                self._send_goal(force=False)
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
                                         task=self.task, status=plan.status, utility=float(plan.utility)))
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


# ======================================================================= local planner

class LocalPlanner(Operator):
    """Continuous planner: A* over motion primitives against the chance-constrained Gaussian map,
    re-planned every ``plan_period_s`` on ticks (receding horizon); between plans it tracks the
    current trajectory and sends a fresh ``cmd_vel`` at every odometry message and tick.

    Defaults are for the simulated indoor robot (footprint radius ~0.3 m, doors ~1.2 m):
    ``r0=0.1, c=1.5, delta=1e-3`` give each Gaussian (sigma 3 cm) a safe distance of 0.43 m,
    which clears the footprint by 13 cm and leaves ±17 cm of slack in a 1.2 m door.  The paper's
    robot (``r0=0.7``) would need 2.9 m from every Gaussian — wider than any door (docs/planning.md).
    """

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        r0: float = 0.1                    # robot radius in the collision model (paper: 0.7)
        c: float = 1.5                     # inflation
        delta: float = 1e-3                # chance-constraint tolerance
        r_star_m: float = 5.0              # r* (paper: 5 m); 0: from the paper's bound per map update
        rho: float = 1250.0                # Gaussian density for r* when computed (per m^3)
        collision_mode: str = "max"        # max: each Gaussian <= delta | sum: union bound <= delta
        z_min: float = 0.1                 # obstacle height band above the floor (z = 0)
        z_max: float = 1.5
        min_opacity: float = 0.0
        v_max: float = 0.5
        w_max: float = 1.0
        v_min: float = 0.0
        n_v: int = 3
        n_w: int = 5
        dt: float = 1.0
        lam: float = 1.0
        sample_spacing: float = 0.1
        xy_resolution: float = 0.15
        theta_bins: int = 16
        max_expansions: int = 1500
        window_m: float = 8.0
        goal_tolerance: float = 0.4
        unknown_cost: float = 1.0          # per second over unknown coverage cells (soft)
        occupied_cost: float = 0.0
        goal_snap_m: float = 2.5
        grid_resolution: float = 0.05      # safety-grid accelerator
        plan_period_s: float = 1.0
        replan_goal_shift_m: float = 1.0
        max_tracking_error_m: float = 0.5
        k_x: float = 1.0
        k_y: float = 3.0
        k_theta: float = 2.0
        scan_w: float = 0.8                # turn rate of a scan (local goal status "scan"); the mapper
                                           # takes ~1 frame/s, so 0.8 rad/s keeps views overlapping
        commit_margin: float = 0.15        # a new plan replaces the current trajectory only when it is
                                           # this much cheaper than what is left of it (0: always)
        turn_in_place_rad: float = 1.2     # a goal this far off the heading: first turn on the spot ...
        turn_until_rad: float = 0.6        # ... towards it until it is this close to straight ahead
                                           # (with the goal behind, A* re-planned every second flips
                                           # between turning left and right and the robot stays put)
        bump_s: float = 1.5                # driving commanded this long (sim s) with no motion measured:
                                           # an unseen obstacle ahead becomes a virtual one (0: off)
        bump_sigma: float = 0.03           # ... a Gaussian of this sigma at its safe distance ahead
        depth_guard: bool = True           # also avoid what the newest depth frames show (rgbd input)
        depth_range_m: float = 3.0         # ... within this range (see depth_guard.py)
        depth_keep_s: float = 3.0          # ... for this long after it left the view
        depth_min_hits: int = 2            # ... pixels of one frame per 5 cm cell for an obstacle
        depth_stride: int = 4
        depth_sigma: float = 0.03

    inputs = {"local_goal": LocalGoal, "odom": Odometry, "local_map": LocalMap, "coverage": Coverage,
              "rgbd": RGBD, "tick": Tick}
    outputs = {"trajectory": Trajectory, "cmd_vel": Twist}

    def setup(self) -> None:
        p = self.params
        if p.bump_s < 0 or p.bump_sigma <= 0:
            raise ValueError(f"bump_s must be >= 0 and bump_sigma > 0, got {p.bump_s}, {p.bump_sigma}")
        if p.collision_mode not in ("max", "sum"):
            raise ValueError(f"collision_mode must be max or sum, got {p.collision_mode!r}")
        self.cfg = LocalPlannerConfig(
            v_max=p.v_max, w_max=p.w_max, v_min=p.v_min, n_v=p.n_v, n_w=p.n_w, dt=p.dt, lam=p.lam,
            sample_spacing=p.sample_spacing, xy_resolution=p.xy_resolution, theta_bins=p.theta_bins,
            max_expansions=p.max_expansions, window_m=p.window_m, goal_tolerance=p.goal_tolerance,
            unknown_cost=p.unknown_cost, occupied_cost=p.occupied_cost, goal_snap_m=p.goal_snap_m)
        self.core = LocalPlannerCore(self.cfg)
        # validates r0, c, delta, band
        CollisionModel(r0=p.r0, c=p.c, delta=p.delta, r_star=p.r_star_m if p.r_star_m > 0 else 1.0,
                       mode=p.collision_mode, z_min=p.z_min, z_max=p.z_max, min_opacity=p.min_opacity)
        self.goal: LocalGoal | None = None
        self.robot: np.ndarray | None = None
        self.checker: Checker | None = None
        self.costs: CostGrid | None = None
        self.traj: PlanResult | None = None
        self.traj_t0 = 0
        self.status = "idle"
        self.last_plan_ns: int | None = None
        self.plan_ms: list[float] = []
        self.r_star = p.r_star_m
        self._turn_dir: float | None = None
        self.traj_goal: tuple[float, float] | None = None
        self.bumps = BumpDetector(BumpConfig(hold_s=p.bump_s),
                                  float(safe_distance(p.bump_sigma, p.r0, p.c, p.delta)) + 0.02)
        self.last_cmd_v = 0.0
        self._last_map: LocalMap | None = None
        self.depth = DepthObstacles(DepthGuardConfig(
            stride=p.depth_stride, max_range_m=p.depth_range_m, z_min=p.z_min, z_max=p.z_max,
            min_hits=p.depth_min_hits, keep_s=p.depth_keep_s, sigma_m=p.depth_sigma)) if p.depth_guard else None
        self._depth_replan_ns: int | None = None
        self.depth_stops = 0

    # ------------------------------------------------------------------ inputs
    def on_input(self, name: str, msg) -> None:
        if name == "odom":
            self.robot = _pose(msg)
            if self.bumps.update(self.ctx.now() / NS, self.robot, self.last_cmd_v) is not None:
                self._bumped()
            if self.status == "ok" and self._needs_replan() and \
                    self.ctx.now() - (self.last_plan_ns or 0) >= 0.25 * NS:
                self._plan()
            self._send_cmd()
        elif name == "local_goal":
            old = self.goal
            self.goal = msg
            if old is None or old.status != msg.status or \
                    math.hypot(old.x - msg.x, old.y - msg.y) > self.params.replan_goal_shift_m:
                self._plan()
        elif name == "local_map":
            self._last_map = msg
            self._build_index(msg)
            if self.status == "ok" and self.traj is not None and not self._trajectory_still_safe():
                self._plan()
        elif name == "rgbd":
            self._on_depth(msg)
        elif name == "coverage":
            g = np.asarray(msg.grid.array())
            self.costs = CostGrid(g, (float(msg.origin[0]), float(msg.origin[1])), float(msg.resolution))
        elif name == "tick":
            now = self.ctx.now()
            if self.last_plan_ns is None or now - self.last_plan_ns >= 0.9 * self.params.plan_period_s * NS:
                self._plan()
            else:
                self._send_cmd()

    def _build_index(self, msg: LocalMap) -> None:
        p = self.params
        pos = np.asarray(msg.positions.array(), np.float64).reshape(-1, 3)
        sig = np.asarray(msg.sigma.array(), np.float64).reshape(-1)
        op = np.asarray(msg.opacity.array(), np.float64).reshape(-1) if msg.opacity is not None else None
        probe = CollisionModel(r0=p.r0, c=p.c, delta=p.delta, r_star=1.0, mode=p.collision_mode,
                               z_min=p.z_min, z_max=p.z_max, min_opacity=p.min_opacity)
        xy, s = select_obstacles(pos, sig, op, probe)
        felt = self.bumps.array()
        if len(felt):
            xy = np.concatenate([xy, felt])
            s = np.concatenate([s, np.full(len(felt), p.bump_sigma)])
        seen = self.depth.points(self.ctx.now() / NS) if self.depth is not None else np.zeros((0, 2))
        if len(seen):
            xy = np.concatenate([xy, seen])
            s = np.concatenate([s, np.full(len(seen), p.depth_sigma)])
        r_star = p.r_star_m
        if r_star <= 0:
            r_star = max(check_radius(s, p.rho, p.r0, p.c, p.delta), 1e-3)
        self.r_star = r_star
        model = CollisionModel(r0=p.r0, c=p.c, delta=p.delta, r_star=r_star, mode=p.collision_mode,
                               z_min=p.z_min, z_max=p.z_max, min_opacity=p.min_opacity)
        index = GaussianIndex(xy, s, model)
        center = self.robot[:2] if self.robot is not None else np.asarray(msg.robot[:2], np.float64)
        grid = SafetyGrid(index, (float(center[0]), float(center[1])), self.cfg.window_m + 1.0,
                          p.grid_resolution)
        self.checker = Checker(index, grid)

    def _on_depth(self, msg: RGBD) -> None:
        """A new depth frame: when what it shows blocks the trajectory being driven (and the map
        did not know it), re-plan at once with the seen points, at most twice a second."""
        if self.depth is None:
            return
        now = self.ctx.now()
        cells = self.depth.add(now / NS, msg.depth.array(), msg.intrinsics, msg.pose)
        if not len(cells) or self.status != "ok" or self.traj is None or self.robot is None or \
                self._last_map is None or \
                (self._depth_replan_ns is not None and now - self._depth_replan_ns < 0.5 * NS):
            return
        p = self.params
        seen = GaussianIndex(cells, np.full(len(cells), p.depth_sigma),
                             CollisionModel(r0=p.r0, c=p.c, delta=p.delta, r_star=max(p.r_star_m, 1.0),
                                            mode=p.collision_mode, z_min=p.z_min, z_max=p.z_max))
        t = (now - self.traj_t0) / NS
        tr = self.traj
        ahead = tr.states[(tr.times >= t) & (tr.times <= t + 3.0)]
        if not len(ahead):
            return
        # a state counts only when it is riskier than where the robot is: passing close to a door
        # frame must not stop the robot on every frame, driving into a leaf must
        here = float(seen.risk(self.robot[None, :2])[0])
        risk = seen.risk(ahead[:, :2])
        if bool(np.any((risk > p.delta) & (risk > here + 1e-12))):
            self._depth_replan_ns = now
            self.depth_stops += 1
            self.log.info("depth guard: the trajectory runs into something the newest depth frame shows "
                          "(%d seen cells); re-planning", len(cells))
            self._build_index(self._last_map)
            self._plan()

    def _bumped(self) -> None:
        x, y = self.bumps.points[-1]
        self.log.warning("blocked: driving commanded for %.1f s without motion; obstacle ahead at (%.2f, %.2f) "
                         "(%d felt so far)", self.params.bump_s, x, y, len(self.bumps.points))
        if self._last_map is not None:
            self._build_index(self._last_map)
        self._plan()

    # ------------------------------------------------------------------ planning
    def _plan(self) -> None:
        now = self.ctx.now()
        self.last_plan_ns = now
        g = self.goal
        if self.robot is None or g is None or g.status == "none":
            self._set(None, "idle", now)
            return
        if g.status == "reached":
            self._set(None, "reached", now)
            return
        if g.status == "scan":
            self._set(None, "scan", now)             # turning on the spot: nothing to collide with
            return
        if self.checker is None:
            self._set(None, "idle", now)              # no local map yet: nothing known to plan in
            return
        turn = self._turn_towards(g)
        if turn is not None:
            self._set(turn, "ok", now)
            return
        t0 = time.perf_counter()
        res = self.core.plan(self.robot, np.array([g.x, g.y]), self.checker, self.costs)
        self.plan_ms.append(1e3 * (time.perf_counter() - t0))
        if self._keep_current(res, g, now):
            self._send_cmd()
            return
        self._set(res, res.status, now)
        self.traj_goal = (g.x, g.y)

    def _keep_current(self, res: PlanResult, g: LocalGoal, now: int) -> bool:
        """Receding horizon with commitment: keep following the current trajectory when the new
        plan is not better than what is left of it by ``commit_margin``.  A* from scratch every
        second, with two ways round nearly as cheap, otherwise flips between them and the robot
        only ever executes the first (turning) primitive of each — it stays where it is."""
        p = self.params
        tr = self.traj
        if p.commit_margin <= 0 or tr is None or self.status != "ok" or res.status != "ok" or \
                not tr.reached_goal or self.traj_goal is None or \
                math.hypot(g.x - self.traj_goal[0], g.y - self.traj_goal[1]) > p.replan_goal_shift_m or \
                self._needs_replan():
            return False
        t = (now - self.traj_t0) / NS
        k = int(np.searchsorted(tr.times, t, side="right")) - 1
        if k < 0 or k >= len(tr.times) - 2:
            return False
        rest = tr.states[k:]
        if not bool(self.checker.index.safe(rest[:, :2]).all()):
            return False
        u = tr.controls[k:-1]
        dts = np.diff(tr.times[k:])
        left = float(np.sum((p.lam + u[:, 0] ** 2 + u[:, 1] ** 2) * dts))
        return res.cost >= left * (1.0 - p.commit_margin)

    def _turn_towards(self, g: LocalGoal) -> PlanResult | None:
        """A turn on the spot towards a goal that lies behind the robot (committed to one direction
        until the goal is nearly ahead), as a trajectory; None when A* should plan."""
        p = self.params
        x, y, th = self.robot
        d = math.hypot(g.x - x, g.y - y)
        bearing = float(wrap_angle(math.atan2(g.y - y, g.x - x) - th))
        if d <= self.cfg.goal_tolerance or p.turn_in_place_rad <= 0 or not (
                abs(bearing) > p.turn_in_place_rad or (self._turn_dir is not None and abs(bearing) > p.turn_until_rad)):
            self._turn_dir = None
            return None
        if self._turn_dir is None:
            self._turn_dir = 1.0 if bearing >= 0 else -1.0
        w = self._turn_dir * p.w_max
        dur = max(0.2, (abs(bearing) - 0.5 * p.turn_until_rad) / p.w_max)
        t = np.append(np.arange(0.0, dur, 0.1), dur)
        states = np.stack([np.full_like(t, x), np.full_like(t, y), wrap_angle(th + w * t)], 1)
        controls = np.zeros((len(t), 2))
        controls[:-1, 1] = w
        return PlanResult(status="ok", states=states, times=t, controls=controls, note="turn on the spot")

    def _set(self, res: PlanResult | None, status: str, now: int) -> None:
        self.status = status
        self.traj = res if status == "ok" else None
        self.traj_t0 = now
        if res is None:
            st = (self.robot[None] if self.robot is not None else np.zeros((1, 3)))
            res = PlanResult(status=status, states=st, times=np.zeros(1), controls=np.zeros((1, 2)))
        self.send("trajectory", Trajectory(header=self.ctx.header("world", stamp=now),
                                           states=NDArray.of(res.states.astype(np.float32)),
                                           times=NDArray.of(res.times.astype(np.float32)),
                                           controls=NDArray.of(res.controls.astype(np.float32)),
                                           status=status))
        self._send_cmd()

    def _trajectory_still_safe(self) -> bool:
        tr = self.traj
        if tr is None or self.checker is None:
            return True
        t = (self.ctx.now() - self.traj_t0) / NS
        rest = tr.states[tr.times >= t - 1e-9]
        return bool(self.checker.index.safe(rest[:, :2]).all()) if len(rest) else True

    def _reference(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        tr = self.traj
        if tr is None or t > tr.times[-1]:
            return None
        i = int(np.clip(np.searchsorted(tr.times, t, side="right") - 1, 0, len(tr.times) - 2))
        a, b = tr.states[i], tr.states[i + 1]
        span = max(tr.times[i + 1] - tr.times[i], 1e-9)
        f = float(np.clip((t - tr.times[i]) / span, 0.0, 1.0))
        ref = a + f * np.array([b[0] - a[0], b[1] - a[1], float(wrap_angle(b[2] - a[2]))])
        return ref, tr.controls[i]

    def _needs_replan(self) -> bool:
        t = (self.ctx.now() - self.traj_t0) / NS
        r = self._reference(t)
        if r is None:
            return True                       # ran off the end of the trajectory
        ref, _ = r
        return math.hypot(ref[0] - self.robot[0], ref[1] - self.robot[1]) > self.params.max_tracking_error_m

    def _send_cmd(self) -> None:
        v = w = 0.0
        if self.status == "scan":
            w = float(np.clip(self.params.scan_w, -self.params.w_max, self.params.w_max))
        elif self.status == "ok" and self.robot is not None:
            t = (self.ctx.now() - self.traj_t0) / NS
            r = self._reference(t)
            if r is not None:
                v, w = self._track(r[0], r[1])
        self.last_cmd_v = float(v)
        self.send("cmd_vel", Twist(header=self.ctx.header(), v=float(v), w=float(w)))

    def _track(self, ref: np.ndarray, u: np.ndarray) -> tuple[float, float]:
        """Kanayama-style tracking of the reference state with its feed-forward control."""
        p = self.params
        x, y, th = self.robot
        dx, dy = ref[0] - x, ref[1] - y
        ex = math.cos(th) * dx + math.sin(th) * dy
        ey = -math.sin(th) * dx + math.cos(th) * dy
        eth = float(wrap_angle(ref[2] - th))
        vr, wr = float(u[0]), float(u[1])
        v = vr * math.cos(eth) + p.k_x * ex
        w = wr + vr * (p.k_y * ey + p.k_theta * math.sin(eth)) + (p.k_theta * math.sin(eth) if vr == 0 else 0.0)
        return float(np.clip(v, p.v_min, p.v_max)), float(np.clip(w, -p.w_max, p.w_max))
