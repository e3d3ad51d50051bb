"""Continuous local planner: A* over unicycle motion primitives (paper, "Continuous trajectory
planning using motion primitives").

Graph: nodes are end states of primitives (constant (v, w) for dt) started from the robot state;
an edge costs ``lam*dt + (v^2 + w^2)*dt`` plus an optional soft penalty for the time spent over
unknown cells of the coverage grid.  Every sample along an edge must satisfy the chance constraint
(:mod:`operators.planner.collision`).  The closed set is a lattice (x, y cells and heading bins),
and the search is bounded in expansions and in a window around the robot.

Heuristic (admissible and consistent).  To cover a distance D with |v| <= v_max during time T,
the cost is at least ``lam*T + integral(v^2) >= lam*T + D^2/T`` (Cauchy-Schwarz), and the w^2 term
and the penalties are >= 0.  Minimising over T >= D/v_max gives ``h = k*D`` with
``k = 2*sqrt(lam)`` when ``v_max >= sqrt(lam)`` and ``k = lam/v_max + v_max`` otherwise, where D is
the distance to the goal disk.  One primitive moves the robot at most ``|v|*dt`` and costs at
least ``(lam + v^2)*dt >= k*|v|*dt`` (the difference factors as (sqrt(lam) - v)^2 or as
(v_max - v)(lam/v_max - v) >= 0), so ``h`` never drops by more than an edge costs: consistent, hence
admissible.

Outcomes: ``ok`` (a trajectory into the goal disk, or, when the expansion budget runs out, the
best partial one that gets closer), ``reached`` (already in the goal disk), ``blocked`` (no safe
trajectory makes progress: every primitive collides, or the reachable set was exhausted without
getting closer).  A start that already violates the constraint is never a reason to block: from an
unsafe state, motions along which the risk does not grow are allowed, so the robot can back away.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import msgspec
import numpy as np

from operators.common.geometry import wrap_angle

from .collision import GaussianIndex
from .primitives import PrimitiveSet
from .safety_grid import SafetyGrid


class LocalPlannerConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The A* search's settings, defined once: the local planner operator's Params extend this
    struct (``operators.planner.local_operator``); the defaults are what the graphs run."""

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
    unknown_cost: float = 1.0        # extra cost per second spent over unknown coverage cells
    occupied_cost: float = 0.0       # extra cost per second over cells the coverage calls occupied
    goal_snap_m: float = 2.5         # how far an unsafe goal may be moved to a safe point
    min_progress_m: float = 0.05

    def primitives(self) -> PrimitiveSet:
        return PrimitiveSet.grid(self.v_max, self.w_max, self.n_v, self.n_w, self.dt, self.lam,
                                 v_min=self.v_min, sample_spacing=self.sample_spacing)

    def heuristic_rate(self) -> float:
        """Lower bound of cost per metre to go (see the module docstring)."""
        v = max(abs(self.v_min), self.v_max)
        if self.lam <= 0:
            return 0.0
        return 2.0 * math.sqrt(self.lam) if v >= math.sqrt(self.lam) else self.lam / v + v


@dataclass
class CostGrid:
    """The coverage grid as the planner needs it: 0 unknown, 1 free, 2 occupied."""

    grid: np.ndarray
    origin: tuple[float, float]
    resolution: float

    def classes(self, xy: np.ndarray) -> np.ndarray:
        ij = np.floor((np.asarray(xy)[..., :2] - np.asarray(self.origin)) / self.resolution).astype(np.int64)
        h, w = self.grid.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < w) & (ij[..., 1] >= 0) & (ij[..., 1] < h)
        out = np.zeros(ij.shape[:-1], np.uint8)            # outside the grid: unknown
        out[inside] = self.grid[ij[..., 1][inside], ij[..., 0][inside]]
        return out


@dataclass
class PlanResult:
    status: str                          # ok | reached | blocked
    states: np.ndarray                   # N×3 (first = start)
    times: np.ndarray                    # N seconds from the plan start
    controls: np.ndarray                 # N×2 control held from states[i] to states[i+1] (last = 0)
    cost: float = 0.0
    expansions: int = 0
    reached_goal: bool = False
    goal: tuple[float, float] = (0.0, 0.0)
    note: str = ""
    stats: dict = field(default_factory=dict)

    @property
    def first_control(self) -> tuple[float, float]:
        if self.status != "ok" or len(self.controls) == 0:
            return 0.0, 0.0
        return float(self.controls[0, 0]), float(self.controls[0, 1])


class Checker:
    """Risk / safety of points, through the safety grid when there is one."""

    def __init__(self, index: GaussianIndex, grid: SafetyGrid | None = None) -> None:
        self.index = index
        self.grid = grid
        self.delta = index.model.delta

    def safe(self, xy: np.ndarray) -> np.ndarray:
        return self.grid.safe(xy) if self.grid is not None else self.index.safe(xy)

    def risk(self, xy: np.ndarray) -> np.ndarray:
        return self.index.risk(xy)


class LocalPlannerCore:
    """A* over motion primitives (the local planner operator's core, no messages)."""

    def __init__(self, config: LocalPlannerConfig | None = None) -> None:
        self.cfg = config or LocalPlannerConfig()
        self.prims = self.cfg.primitives()
        self.h_rate = self.cfg.heuristic_rate()

    # ------------------------------------------------------------ goal
    def snap_goal(self, goal: np.ndarray, start: np.ndarray, checker: Checker) -> np.ndarray | None:
        """The goal itself when it is safe, else the nearest safe point within ``goal_snap_m``
        (ties go towards the robot); None when there is none."""
        g = np.asarray(goal, np.float64)[:2]
        if checker.safe(g[None])[0]:
            return g
        step = self.cfg.xy_resolution / 2
        n = int(math.ceil(self.cfg.goal_snap_m / step))
        ax = np.arange(-n, n + 1) * step
        dx, dy = np.meshgrid(ax, ax)
        cand = np.stack([g[0] + dx.ravel(), g[1] + dy.ravel()], axis=1)
        dg = np.hypot(dx.ravel(), dy.ravel())
        keep = dg <= self.cfg.goal_snap_m
        cand, dg = cand[keep], dg[keep]
        score = dg + 0.25 * np.linalg.norm(cand - start[:2], axis=1)
        order = np.argsort(score)
        cand = cand[order]
        ok = checker.safe(cand)
        if not ok.any():
            return None
        return cand[int(np.argmax(ok))]

    # ------------------------------------------------------------ search
    def plan(self, start: np.ndarray, goal: np.ndarray, checker: Checker,
             costs: CostGrid | None = None) -> PlanResult:
        cfg = self.cfg
        s0 = np.asarray(start, np.float64).reshape(3).copy()
        s0[2] = float(wrap_angle(s0[2]))
        goal_in = np.asarray(goal, np.float64).reshape(-1)[:2]
        if np.hypot(*(s0[:2] - goal_in)) <= cfg.goal_tolerance:
            return self._single(s0, "reached", goal_in)
        g = self.snap_goal(goal_in, s0, checker)
        if g is None:
            g = goal_in           # nothing safe near it: head for it as far as safety allows
        if np.hypot(*(s0[:2] - g)) <= cfg.goal_tolerance:
            return self._single(s0, "reached", g, note="goal snapped next to the robot")

        prims = self.prims
        K, S = prims.offsets.shape[:2]
        tol = cfg.goal_tolerance
        res, nb = cfg.xy_resolution, cfg.theta_bins
        bin_w = 2 * math.pi / nb

        def key(x: float, y: float, th: float) -> tuple[int, int, int]:
            return (int(math.floor(x / res)), int(math.floor(y / res)), int(np.round(th / bin_w)) % nb)

        def h_of(x: float, y: float) -> float:
            return self.h_rate * max(0.0, math.hypot(x - g[0], y - g[1]) - tol)

        states = [s0]
        gcost = [0.0]
        parent = [-1]
        prim_of = [-1]
        risk0 = float(checker.risk(s0[None, :2])[0])
        node_risk = [risk0 if risk0 > checker.delta else 0.0]
        best_g = {key(*s0): 0.0}
        h0 = h_of(s0[0], s0[1])
        open_ = [(h0, 0, 0)]
        best_node, best_d = 0, math.hypot(s0[0] - g[0], s0[1] - g[1])
        counter = 1
        expansions = 0
        goal_node = -1
        exhausted = False
        unknown_pen = cfg.unknown_cost * prims.dt / S
        occ_pen = cfg.occupied_cost * prims.dt / S
        while True:
            if not open_:
                exhausted = True
                break
            f, _, ni = heapq.heappop(open_)
            st = states[ni]
            if gcost[ni] > best_g.get(key(*st), math.inf) + 1e-12:
                continue                                       # stale entry
            if math.hypot(st[0] - g[0], st[1] - g[1]) <= tol:
                goal_node = ni
                break
            if expansions >= cfg.max_expansions:
                break
            expansions += 1
            samples = prims.apply(st)                          # K×S×3
            pts = samples[..., :2].reshape(-1, 2)
            if node_risk[ni] > 0.0:
                # escaping an unsafe state: allow motions that never make the risk worse
                r = checker.risk(pts).reshape(K, S)
                ok = np.all(r <= node_risk[ni] + 1e-15, axis=1)
                end_risk = r[:, -1]
            else:
                ok = checker.safe(pts).reshape(K, S).all(axis=1)
                end_risk = np.zeros(K)
            ends = samples[:, -1, :]
            ok &= np.hypot(ends[:, 0] - s0[0], ends[:, 1] - s0[1]) <= cfg.window_m
            if not ok.any():
                continue
            step_cost = prims.cost.copy()
            if costs is not None and (unknown_pen > 0 or occ_pen > 0):
                cls = costs.classes(pts).reshape(K, S)
                step_cost += unknown_pen * (cls == 0).sum(axis=1) + occ_pen * (cls == 2).sum(axis=1)
            base = gcost[ni]
            th_all = wrap_angle(ends[:, 2])
            kx = np.floor(ends[:, 0] / res).astype(np.int64).tolist()
            ky = np.floor(ends[:, 1] / res).astype(np.int64).tolist()
            kt = (np.round(th_all / bin_w).astype(np.int64) % nb).tolist()
            dg = np.hypot(ends[:, 0] - g[0], ends[:, 1] - g[1])
            h_all = (self.h_rate * np.maximum(0.0, dg - tol)).tolist()
            d_all = dg.tolist()
            sc = step_cost.tolist()
            er = end_risk.tolist()
            for k in np.flatnonzero(ok).tolist():
                kk = (kx[k], ky[k], kt[k])
                gc = base + sc[k]
                if gc >= best_g.get(kk, math.inf):
                    continue
                best_g[kk] = gc
                e = ends[k]
                states.append(np.array([e[0], e[1], th_all[k]]))
                gcost.append(gc)
                parent.append(ni)
                prim_of.append(k)
                node_risk.append(er[k] if er[k] > checker.delta else 0.0)
                hc = h_all[k]
                heapq.heappush(open_, (gc + hc, counter, len(states) - 1))
                counter += 1
                # the partial answer: the node nearest the goal (cheapest among equals)
                dc = d_all[k]
                if dc < best_d - 1e-12 or (abs(dc - best_d) <= 1e-12 and gc < gcost[best_node]):
                    best_node, best_d = len(states) - 1, dc

        stats = {"expansions": expansions, "nodes": len(states), "exhausted": exhausted}
        if goal_node >= 0:
            return self._trace(goal_node, states, parent, prim_of, gcost, "ok", True, g, expansions, stats)
        bx, by = states[best_node][0], states[best_node][1]
        progress = math.hypot(s0[0] - g[0], s0[1] - g[1]) - math.hypot(bx - g[0], by - g[1])
        if best_node == 0 or progress < cfg.min_progress_m:
            why = "no safe motion" if len(states) == 1 else "no safe trajectory gets closer to the goal"
            res_ = self._single(s0, "blocked", g, note=why)
            res_.expansions, res_.stats = expansions, stats
            return res_
        out = self._trace(best_node, states, parent, prim_of, gcost, "ok", False, g, expansions, stats)
        out.note = "partial: goal not reached within the search budget" if not exhausted else \
            "partial: goal unreachable, closest reachable point"
        return out

    # ------------------------------------------------------------ output
    def _single(self, s0: np.ndarray, status: str, goal: np.ndarray, note: str = "") -> PlanResult:
        return PlanResult(status=status, states=s0[None].copy(), times=np.zeros(1),
                          controls=np.zeros((1, 2)), goal=(float(goal[0]), float(goal[1])), note=note)

    def _trace(self, node: int, states: list, parent: list, prim_of: list, gcost: list, status: str,
               reached: bool, goal: np.ndarray, expansions: int, stats: dict) -> PlanResult:
        chain = []
        while node > 0:
            chain.append(node)
            node = parent[node]
        chain.reverse()
        prims = self.prims
        pts = [states[0][None]]
        ctrl = []
        for n in chain:
            k = prim_of[n]
            samples = prims.apply(states[parent[n]])[k]
            samples[:, 2] = wrap_angle(samples[:, 2])
            pts.append(samples)
            ctrl.append(np.repeat(prims.controls[k][None], samples.shape[0], axis=0))
        xs = np.concatenate(pts, axis=0)
        S = prims.sample_t.shape[0]
        t_local = np.concatenate([[0.0]] + [prims.sample_t + i * prims.dt for i in range(len(chain))])
        u = np.concatenate(ctrl + [np.zeros((1, 2))], axis=0)
        assert xs.shape[0] == 1 + S * len(chain)
        return PlanResult(status=status, states=xs, times=t_local, controls=u,
                          cost=float(gcost[chain[-1]]) if chain else 0.0, expansions=expansions,
                          reached_goal=reached, goal=(float(goal[0]), float(goal[1])), stats=stats)
