"""The global planner's decision logic, without the Operator shell (plain state machine).

Per plan it considers, in this order of preference by utility:
1. relevance in the region graph: budgeted max-utility submap path refined over regions;
2. relevance in the local map (``LocalRelevance``): the best local cell above the threshold —
   this is how the robot approaches a relevant thing it sees before any submap is clustered;
3. exploration of the coverage grid's frontiers (see :mod:`operators.planner.exploration`).
The better of 1 and 2 by distance-weighted utility wins; 3 only when neither has any utility.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import uniform_filter
from scipy.sparse.csgraph import dijkstra

from .exploration import (ExplorationConfig, GridInfo, OCCUPIED, choose_frontier, path_on_grid, scan_target,
                          traversable)
from .global_planner import (Layer, build_submap_graph, budgeted_search, local_goal_on_path,
                             refine_over_regions)
from .scores import RegionTable


@dataclass(frozen=True)
class GlobalConfig:
    adjacency_m: float = 4.0
    budget_m: float = 40.0
    distance_scale_m: float = 20.0
    relevance_threshold: float = 0.5
    local_relevance_threshold: float | None = None
    local_relevance_min_cells: int = 3
    score_normalisation: str = "mean"
    max_expansions: int = 2000
    max_targets: int = 32
    local_goal_distance: float = 5.0
    line_of_sight: bool = True
    reach_radius_m: float = 1.5
    explore_reach_m: float = 0.5
    approach_margin_m: float = 0.6
    visited_radius_m: float = 1.5
    dwell_s: float = 3.0
    stuck_timeout_s: float = 30.0
    stuck_progress_m: float = 0.5
    collapse_timeout_s: float = 5.0
    retry_after_s: float = 60.0
    target_hysteresis: float = 0.2
    explore: ExplorationConfig = field(default_factory=ExplorationConfig)


@dataclass
class Plan:
    kind: str                           # relevance | local | explore | none
    status: str                         # ok | explore | reached | none
    path: np.ndarray                    # N×2
    target: np.ndarray                  # xy
    utility: float = 0.0
    vantage: list[tuple[int, int, np.ndarray]] = field(default_factory=list)  # (region id, submap id, xy)
    note: str = ""
    approach: float = 0.0               # distance from the target to where the robot can stand


def _none_plan(robot: np.ndarray, note: str = "") -> Plan:
    return Plan("none", "none", robot[None, :2].copy(), robot[:2].copy(), 0.0, [], note)


class GlobalPlannerCore:
    def __init__(self, cfg: GlobalConfig) -> None:
        self.cfg = cfg
        self.reset_task()

    def reset_task(self) -> None:
        self.visited_regions: set[int] = set()
        self.visited_submaps: set[int] = set()
        self.visited_points: list[tuple[float, float, float]] = []
        self.blacklist: list[tuple[float, float, float]] = []
        self.deferred: list[tuple[float, float, float, float]] = []     # (x, y, radius, until)
        self._now = 0.0
        self._collapsed_since: float | None = None
        self.scans: list[tuple[float, float, float]] = []
        self.plan: Plan | None = None
        self.dwell_until: float = -math.inf
        self._progress = (math.inf, 0.0)        # (best distance to target, time it was reached)

    # ------------------------------------------------------------------ candidates
    def _deferred(self) -> list[tuple[float, float, float]]:
        return [(x, y, r) for x, y, r, until in self.deferred if until > self._now]

    def _excluded(self) -> list[tuple[float, float, float]]:
        """Places not to target now: looked at, given up, or deferred for a while."""
        return self.visited_points + self.blacklist + self._deferred()

    def _table(self, graph) -> RegionTable:
        """Per-message cache: the graph arrives at most every few seconds, plans come more often."""
        cached = getattr(self, "_cached_table", None)
        if cached is None or cached.graph is not graph:
            cached = self._cached_table = RegionTable(graph, self.cfg.score_normalisation)
        return cached

    def _edge_ok(self, info: GridInfo | None):
        if info is None or not self.cfg.line_of_sight:
            return None
        g = info.grid

        def ok(a: np.ndarray, b: np.ndarray) -> bool:
            n = max(2, int(np.linalg.norm(b - a) / (info.res / 2)) + 1)
            t = np.linspace(0.0, 1.0, n)[:, None]
            pts = a[None, :2] + t * (b[None, :2] - a[None, :2])
            c = np.floor((pts - info.origin) / info.res).astype(int)
            inside = (c[:, 0] >= 0) & (c[:, 0] < g.shape[1]) & (c[:, 1] >= 0) & (c[:, 1] < g.shape[0])
            return not np.any(g[c[inside, 1], c[inside, 0]] == OCCUPIED)

        return ok

    def relevance_plan(self, graph, robot: np.ndarray, info: GridInfo | None, task: str) -> Plan | None:
        cfg = self.cfg
        if graph is None or not graph.submaps:
            return None
        valid = not (graph.task and task and graph.task != task)
        sc = self._table(graph).scores(cfg.relevance_threshold, self.visited_regions, valid,
                                       self.visited_submaps, self._excluded())
        if not np.any(sc.utility > 0):
            return None
        edge_ok = self._edge_ok(info)
        g = build_submap_graph(sc.anchors[:, :2], cfg.adjacency_m, edge_ok)
        d = np.linalg.norm(sc.anchors[:, :2] - robot[:2], axis=1)
        order = np.argsort(d)
        start = int(order[0])
        if edge_ok is not None:
            for i in order[:10]:
                if edge_ok(robot[:2], sc.anchors[i, :2]):
                    start = int(i)
                    break
        # a relevant submap beyond the budget must not leave the robot exploring forever
        sp = dijkstra(g.csr(), directed=False, indices=start) + d[start]
        reach = np.flatnonzero((sc.utility > 0) & np.isfinite(sp))
        if reach.size == 0:
            return None
        budget = max(cfg.budget_m, float(sp[reach].min()) + 1e-6)
        res = budgeted_search(g, sc.utility, start, float(d[start]), budget, cfg.distance_scale_m,
                              cfg.max_expansions, cfg.max_targets)
        if res.utility <= 0 or not res.path:
            return None
        # cut the transit tail after the last submap that has utility
        last = max(k for k, j in enumerate(res.path) if sc.utility[j] > 0)
        seq = res.path[:last + 1]
        layers, seen = [], set()
        for j in seq:
            sid = sc.ids[j]
            if sc.utility[j] > 0 and j not in seen:
                seen.add(j)
                layers.append(Layer(sc.vantage[j][None, :2], [sc.vantage_id[j]], sid, True))
            else:
                regs = sc.regions.get(sid, [])
                pts = [sc.anchors[j, :2]] + [p[:2] for _, p, _ in regs]
                layers.append(Layer(np.asarray(pts), [-1] + [i for i, _, _ in regs], sid, False))
        ref = refine_over_regions(robot[:2], layers)
        vantage = [(rid, sid, ref.points[k + 1].copy()) for k, (rid, sid, v)
                   in enumerate(zip(ref.region_ids, ref.submaps, ref.valuable)) if v]
        path = self._densify(ref.points, info)
        return Plan("relevance", "ok", path, ref.points[-1].copy(), res.utility, vantage,
                    f"{len(seq)} submaps, {res.expansions} expansions, optimal={res.optimal}")

    def local_plan(self, lr, robot: np.ndarray, info: GridInfo | None, task: str) -> Plan | None:
        cfg = self.cfg
        if lr is None or (lr.task and task and lr.task != task):
            return None
        s = np.asarray(lr.score.array(), np.float64)
        if s.ndim != 2 or s.size == 0:
            return None
        thr = cfg.relevance_threshold if cfg.local_relevance_threshold is None else cfg.local_relevance_threshold
        valid = np.isfinite(s)
        vals = np.where(valid, s, 0.0)
        cnt = uniform_filter(valid.astype(np.float64), 3, mode="constant") * 9.0
        mean = uniform_filter(vals, 3, mode="constant") * 9.0 / np.maximum(cnt, 1e-9)
        mean[(cnt + 1e-6 < cfg.local_relevance_min_cells) | ~valid] = -np.inf
        rows, cols = np.indices(s.shape)
        x = lr.origin[0] + (cols + 0.5) * lr.resolution
        y = lr.origin[1] + (rows + 0.5) * lr.resolution
        for ex, ey, er in self._excluded():
            mean[np.hypot(x - ex, y - ey) <= er] = -np.inf
        dist = np.hypot(x - robot[0], y - robot[1])
        util = (mean - thr) * np.exp(-dist / cfg.distance_scale_m)
        k = int(np.argmax(util))
        if not np.isfinite(util.flat[k]) or util.flat[k] <= 0:
            return None
        target = np.array([x.flat[k], y.flat[k]])
        path = None
        if info is not None:
            # as near as known free space gets; seen through a door, it may be far from the target
            path = path_on_grid(info, robot[:2], target, cfg.explore, max_snap_m=math.inf)
        if path is None:
            path = np.stack([robot[:2], target])
        return Plan("local", "ok", path, target, float(util.flat[k]), [], f"local relevance {mean.flat[k]:.3f}")

    def explore_plan(self, graph, robot: np.ndarray, info: GridInfo | None, task: str) -> Plan | None:
        if info is None:
            return None
        sxy = srel = None
        if graph is not None and graph.submaps:
            valid = not (graph.task and task and graph.task != task)
            sc = self._table(graph).scores(self.cfg.relevance_threshold, self.visited_regions, valid,
                                           self.visited_submaps, self._excluded())
            sxy = sc.anchors[:, :2]
            srel = sc.relevance if valid else np.zeros(len(sc.ids))
        cur = self.plan.target if self.plan is not None and self.plan.kind == "explore" else None
        ch = choose_frontier(info, robot[:2], self.cfg.explore, sxy, srel, self.blacklist + self._deferred(), cur,
                             min_distance=self.cfg.explore_reach_m + 0.25)
        if ch is None:
            # nothing reachable to explore: look around once from here before giving up
            if self.plan is not None and self.plan.note == "look around" and self.plan.status == "explore":
                return self.plan                  # still on the way to look
            if any(np.hypot(robot[0] - x, robot[1] - y) <= r for x, y, r in self.scans):
                return None
            t = scan_target(info, robot[:2], float(robot[2]))
            if t is None:
                return None
            self.scans.append((float(robot[0]), float(robot[1]), 1.0))
            return Plan("explore", "explore", np.stack([robot[:2], t]), t, 0.0, [], "look around")
        return Plan("explore", "explore", ch.path, ch.target, ch.score, [],
                    f"frontier gain {ch.gain:.1f} m² at {ch.distance:.1f} m, semantic {ch.semantic:.2f}")

    def _densify(self, pts: np.ndarray, info: GridInfo | None, max_fix: int = 3) -> np.ndarray:
        """Replace segments that cross occupied coverage cells by a path round them."""
        edge_ok = self._edge_ok(info)
        if edge_ok is None or len(pts) < 2:
            return pts
        out = [pts[0]]
        fixes = 0
        for a, b in zip(pts[:-1], pts[1:]):
            if fixes < max_fix and not edge_ok(a, b):
                fixes += 1
                p = path_on_grid(info, a, b, self.cfg.explore)
                if p is not None:
                    out.extend(p[1:])
                    continue
            out.append(b)
        return np.asarray(out)

    # ------------------------------------------------------------------ the plan
    def replan(self, now: float, robot: np.ndarray, graph, lr, info: GridInfo | None, task: str) -> Plan:
        self._now = now
        if now < self.dwell_until and self.plan is not None:
            return self.plan
        rel = self.relevance_plan(graph, robot, info, task)
        loc = self.local_plan(lr, robot, info, task)
        best = None
        for p in (rel, loc):
            if p is None:
                continue
            if best is None or p.utility > best.utility * (1.0 + self._bias(p)) / (1.0 + self._bias(best)):
                best = p
        if best is None:
            best = self.explore_plan(graph, robot, info, task)
        if best is None:
            best = _none_plan(robot, "nothing relevant and no reachable frontier")
        if self.plan is None or self.plan.kind != best.kind or \
                np.linalg.norm(self.plan.target - best.target) > self.cfg.reach_radius_m:
            self._progress = (float(np.linalg.norm(best.target - robot[:2])), now)
            self._collapsed_since = None
        best.approach = self._approach(best.target, info) if best.kind in ("relevance", "local") else 0.0
        self.plan = best
        return best

    def _approach(self, target: np.ndarray, info: GridInfo | None) -> float:
        """How close the robot can get to a target: distance to the nearest traversable coverage
        cell (a relevant object's centre is inside the object; the robot stops at its edge)."""
        if info is None:
            return 0.0
        trav = traversable(info, target, self.cfg.explore, clear_start=False)
        if not trav.any():
            return 0.0
        r, c = info.cell(target)
        rc = np.argwhere(trav)
        xy = info.center(rc)
        return float(np.min(np.hypot(xy[:, 0] - target[0], xy[:, 1] - target[1])))

    def _bias(self, p: Plan) -> float:
        """Hysteresis: the current target keeps its place unless beaten by a margin."""
        cur = self.plan
        if cur is None or cur.kind != p.kind or np.linalg.norm(cur.target - p.target) > self.cfg.reach_radius_m:
            return 0.0
        return self.cfg.target_hysteresis

    def on_pose(self, now: float, robot: np.ndarray, info: GridInfo | None = None) -> bool:
        """Book-keeping as the robot moves; True when the plan must be redone now."""
        self._now = now
        p = self.plan
        if p is None or p.kind == "none":
            return False
        if p.status == "reached":
            if now >= self.dwell_until:
                self.plan = None
                return True
            return False
        cfg = self.cfg
        for rid, sid, xy in p.vantage:
            if np.linalg.norm(xy - robot[:2]) <= cfg.reach_radius_m:
                if rid >= 0:
                    self.visited_regions.add(rid)
                else:
                    self.visited_submaps.add(sid)
        d = float(np.linalg.norm(p.target - robot[:2]))
        reach = cfg.explore_reach_m if p.kind == "explore" else max(cfg.reach_radius_m, p.approach + cfg.approach_margin_m)
        if d <= reach:
            return self._reached(now, robot)
        best, t0 = self._progress
        if d < best - cfg.stuck_progress_m:
            self._progress = (d, now)
        elif now - t0 > cfg.stuck_timeout_s:
            return self._give_up(p, now, "no progress")
        # the path ends short of the target (it is not reachable through known free space yet):
        # the local goal sits on the robot and nothing moves — give it up for now
        goal, _ = self.local_goal(robot, info)
        if np.linalg.norm(goal - robot[:2]) < cfg.explore_reach_m:
            if self._collapsed_since is None:
                self._collapsed_since = now
            elif now - self._collapsed_since > cfg.collapse_timeout_s:
                return self._give_up(p, now, "path ends short of it")
        else:
            self._collapsed_since = None
        return False

    def _give_up(self, p: Plan, now: float, why: str) -> bool:
        x, y = float(p.target[0]), float(p.target[1])
        if p.kind == "explore":
            self.blacklist.append((x, y, self.cfg.explore_reach_m))
        else:
            # maybe reachable later, once more of the map is known
            self.deferred.append((x, y, self.cfg.visited_radius_m, now + self.cfg.retry_after_s))
        self.plan = None
        self._collapsed_since = None
        return True

    def _reached(self, now: float, robot: np.ndarray) -> bool:
        p = self.plan
        assert p is not None
        if p.kind == "explore":
            # standing on it and it is still a frontier (a sensing gap): do not come back for it
            self.blacklist.append((float(p.target[0]), float(p.target[1]), self.cfg.explore_reach_m))
            self.plan = None
            return True
        # the same thing may appear in several submaps and in the local map: remember the place
        self.visited_points.append((float(p.target[0]), float(p.target[1]), self.cfg.visited_radius_m))
        # relevance targets: stay a moment so the judge can look, then go on
        self.dwell_until = now + self.cfg.dwell_s
        self.plan = Plan(p.kind, "reached", robot[None, :2].copy(), robot[:2].copy(), p.utility, [], "reached")
        return True                      # publish the 'reached' path now

    def local_goal(self, robot: np.ndarray, info: GridInfo | None = None) -> tuple[np.ndarray, str]:
        p = self.plan
        if p is None:
            return robot[:2].copy(), "none"
        if p.status in ("reached", "none"):
            return robot[:2].copy(), p.status
        return local_goal_on_path(p.path, robot[:2], self.cfg.local_goal_distance, self._edge_ok(info)), p.status
