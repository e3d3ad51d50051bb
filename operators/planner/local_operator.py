"""The local planner operator (continuous, 1 Hz, with command tracking at odometry rate). The A*
over motion primitives is :mod:`operators.planner.local_planner`, the collision model
:mod:`operators.planner.collision`; this file only keeps state between messages and converts
messages."""
from __future__ import annotations

import math
import time

import numpy as np

from atlas_flow.messages import NDArray, Tick
from atlas_flow.operator import Operator
from operators.common.geometry import planar_pose, wrap_angle
from operators.common.memory import release_free_memory
from operators.msgs import RGBD, Coverage, LocalGoal, LocalMap, Odometry, Trajectory, Twist

from .bumps import BumpConfig, BumpDetector
from .collision import CollisionModel, GaussianIndex, check_radius, safe_distance, select_obstacles
from .command_guard import CommandGuardConfig, command_blocked
from .depth_guard import DepthGuardConfig, DepthObstacles
from .local_planner import Checker, CostGrid, LocalPlannerConfig, LocalPlannerCore, PlanResult
from .safety_grid import SafetyGrid

NS = 1_000_000_000


class LocalPlanner(Operator):
    """Continuous planner: A* over motion primitives against the chance-constrained Gaussian map,
    re-planned every ``plan_period_s`` on ticks (receding horizon); between plans it tracks the
    current trajectory and sends a fresh ``cmd_vel`` at every odometry message and tick.

    Defaults are for the simulated indoor robot (footprint radius ~0.3 m, doors ~1.2 m):
    ``r0=0.1, c=1.5, delta=1e-3`` give each Gaussian (sigma 3 cm) a safe distance of 0.43 m,
    which clears the footprint by 13 cm and leaves ±17 cm of slack in a 1.2 m door.  The paper's
    robot (``r0=0.7``) would need 2.9 m from every Gaussian — wider than any door (docs/planning.md).
    """

    class Params(LocalPlannerConfig, frozen=True, forbid_unknown_fields=True):
        """The A* search's settings (:class:`~operators.planner.local_planner.LocalPlannerConfig`)
        and the shell's own: collision model, tracking, scans, bumps, depth guard."""

        # the collision model (defaults from CollisionModel, except the robot radius)
        r0: float = 0.1                    # robot radius in the collision model (the paper's robot: 0.7)
        c: float = CollisionModel.c                  # inflation
        delta: float = CollisionModel.delta          # chance-constraint tolerance
        r_star_m: float = CollisionModel.r_star      # r* (paper: 5 m); 0: from the paper's bound per map update
        rho: float = 1250.0                # Gaussian density for r* when computed (per m^3)
        collision_mode: str = CollisionModel.mode    # max: each Gaussian <= delta | sum: union bound <= delta
        z_min: float = CollisionModel.z_min          # obstacle height band above the floor (z = 0)
        z_max: float = CollisionModel.z_max
        min_opacity: float = CollisionModel.min_opacity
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
        face_tolerance_rad: float = 0.15   # a "reached" goal (the target, x, y) is turned to until this close
                                           # to straight ahead (the global planner's face_tolerance_rad is wider)
        bump_s: float = 1.5                # driving commanded this long (sim s) with no motion measured:
                                           # an unseen obstacle ahead becomes a virtual one (0: off)
        bump_sigma: float = 0.03           # ... a Gaussian of this sigma at its safe distance ahead
        depth_guard: bool = True           # also avoid what the newest depth frames show (rgbd input)
        # ... within this range, for this long after it left the view, with this many pixels
        # of one frame per 5 cm cell for an obstacle (defaults from DepthGuardConfig, depth_guard.py)
        depth_range_m: float = DepthGuardConfig.max_range_m
        depth_keep_s: float = DepthGuardConfig.keep_s
        depth_min_hits: int = DepthGuardConfig.min_hits
        depth_stride: int = DepthGuardConfig.stride
        depth_sigma: float = DepthGuardConfig.sigma_m
        # each command is also checked as the arc it would drive if held this long (sim s; 0: off;
        # operators/planner/command_guard.py): forward speed that would take the robot into what
        # the map or the newest depth frames show is dropped, and the trajectory re-planned
        command_guard_s: float = CommandGuardConfig.horizon_s

    inputs = {"local_goal": LocalGoal, "odom": Odometry, "local_map": LocalMap, "coverage": Coverage,
              "rgbd": RGBD, "tick": Tick}
    outputs = {"trajectory": Trajectory, "cmd_vel": Twist}

    def setup(self) -> None:
        p = self.params
        if p.bump_s < 0 or p.bump_sigma <= 0:
            raise ValueError(f"bump_s must be >= 0 and bump_sigma > 0, got {p.bump_s}, {p.bump_sigma}")
        if p.collision_mode not in ("max", "sum"):
            raise ValueError(f"collision_mode must be max or sum, got {p.collision_mode!r}")
        self.cfg: LocalPlannerConfig = p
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
        self.guard = CommandGuardConfig(horizon_s=p.command_guard_s) if p.command_guard_s > 0 else None
        self._seen: GaussianIndex | None = None      # the recent depth frames' points, for the guard
        self._guard_replan_ns: int | None = None
        self.guard_stops = 0

    # ------------------------------------------------------------------ inputs
    def on_input(self, name: str, msg) -> None:
        if name == "odom":
            self.robot = planar_pose(msg)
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
        release_free_memory()   # each map's index and grid are big temporaries: see operators.common.memory

    def _on_depth(self, msg: RGBD) -> None:
        """A new depth frame: when what it shows blocks the trajectory being driven (and the map
        did not know it), re-plan at once with the seen points, at most twice a second."""
        if self.depth is None:
            return
        now = self.ctx.now()
        cells = self.depth.add(now / NS, msg.depth.array(), msg.intrinsics, msg.pose)
        p = self.params
        if self.guard is not None:
            recent = self.depth.points(now / NS)
            self._seen = GaussianIndex(recent, np.full(len(recent), p.depth_sigma), self._depth_model())
        if not len(cells) or self.status != "ok" or self.traj is None or self.robot is None or \
                self._last_map is None or \
                (self._depth_replan_ns is not None and now - self._depth_replan_ns < 0.5 * NS):
            return
        seen = GaussianIndex(cells, np.full(len(cells), p.depth_sigma), self._depth_model())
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
            self._replan_with_what_was_seen()

    def _depth_model(self) -> CollisionModel:
        p = self.params
        return CollisionModel(r0=p.r0, c=p.c, delta=p.delta, r_star=max(p.r_star_m, 1.0),
                              mode=p.collision_mode, z_min=p.z_min, z_max=p.z_max)

    def _bumped(self) -> None:
        x, y = self.bumps.points[-1]
        self.log.warning("blocked: driving commanded for %.1f s without motion; obstacle ahead at (%.2f, %.2f) "
                         "(%d felt so far)", self.params.bump_s, x, y, len(self.bumps.points))
        self._replan_with_what_was_seen()

    def _replan_with_what_was_seen(self) -> None:
        """Re-plan at once, the index rebuilt first so that it holds the newest depth points and
        felt obstacles (a map update alone would bring them only at its next arrival)."""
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
            face = self._face(g)                      # the global planner's dwell waits for this
            self._set(face, "ok" if face is not None else "reached", now)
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

    def _face(self, g: LocalGoal) -> PlanResult | None:
        """At a reached target (its x, y in the goal): a turn on the spot until it is straight
        ahead, within ``face_tolerance_rad``; None when it is (or the goal is the robot itself)."""
        x, y, th = self.robot
        bearing = float(wrap_angle(math.atan2(g.y - y, g.x - x) - th))
        if math.hypot(g.x - x, g.y - y) <= self.cfg.goal_tolerance or abs(bearing) <= self.params.face_tolerance_rad:
            return None
        return self._turn(bearing, abs(bearing), "face the target")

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
        return self._turn(self._turn_dir, abs(bearing) - 0.5 * p.turn_until_rad, "turn on the spot")

    def _turn(self, direction: float, angle: float, note: str) -> PlanResult:
        """A turn on the spot by ``angle`` (rad) at full rate, the sign of ``direction``, as a trajectory."""
        x, y, th = self.robot
        w = math.copysign(self.params.w_max, direction)
        dur = max(0.2, angle / self.params.w_max)
        t = np.append(np.arange(0.0, dur, 0.1), dur)
        states = np.stack([np.full_like(t, x), np.full_like(t, y), wrap_angle(th + w * t)], 1)
        controls = np.zeros((len(t), 2))
        controls[:-1, 1] = w
        return PlanResult(status="ok", states=states, times=t, controls=controls, note=note)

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
        blocked = False
        if self.status == "scan":
            w = float(np.clip(self.params.scan_w, -self.params.w_max, self.params.w_max))
        elif self.status == "ok" and self.robot is not None:
            t = (self.ctx.now() - self.traj_t0) / NS
            r = self._reference(t)
            if r is not None:
                v, w = self._track(r[0], r[1])
                if self.guard is not None and command_blocked(
                        (self.checker.index if self.checker is not None else None, self._seen),
                        self.robot, v, w, self.guard, float(self.traj.times[-1]) - t):
                    v, blocked = 0.0, True
        self.last_cmd_v = float(v)
        self.send("cmd_vel", Twist(header=self.ctx.header(), v=float(v), w=float(w)))
        if blocked:
            self._guard_stop()

    def _guard_stop(self) -> None:
        """The command just sent would have run into something (it went without its forward
        speed): re-plan from here, at most twice a second; the new plan sends the next command."""
        now = self.ctx.now()
        if self._guard_replan_ns is not None and now - self._guard_replan_ns < 0.5 * NS:
            return
        self._guard_replan_ns = now
        self.guard_stops += 1
        self.log.info("command guard: holding the command would run into an obstacle; stopped, re-planning")
        self._replan_with_what_was_seen()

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
