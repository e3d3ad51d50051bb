"""A kinematic 2-D closed loop for the two planner operators (tests, demos).

Not the MuJoCo simulator: a unicycle base on a floor of walls and boxes (:mod:`.floorplans`), a
forward range sensor that reveals the coverage grid by ray casting, a stand-in mapper that makes
the observed Gaussians the local map, spawns submaps (2 m radius) as the robot moves and
"clusters" them into a region graph when they are offloaded (anchor farther than ``offload_m``),
and a stand-in for local relevance (observed Gaussians of relevant objects, binned on 0.1 m).
Both operators run in :class:`atlas_flow.harness.Harness`, fed at their graph rates: odometry
10 Hz, local planner tick 1 Hz, global planner tick 0.2 Hz, map/coverage 1 Hz.  The base obeys
a driver watchdog: no command for 0.5 s and it stops.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray, Tick
from operators.msgs import (Coverage, LocalMap, LocalRelevance, Odometry, Pose, RegionGraph, RegionNode,
                            SubmapNode, TaskEmbedding)

from operators.planner.global_operator import GlobalPlanner
from operators.planner.grid import FREE, OCCUPIED, UNKNOWN
from operators.planner.local_operator import LocalPlanner
from operators.planner.primitives import integrate

from .floorplans import FloorPlan, surface_gaussians

NS = 1_000_000_000


@dataclass
class Relevant:
    """A thing in the world that matters for the task: a box of the world, with its relevance."""

    box: tuple[float, float, float, float]
    relevance: float


@dataclass
class PlannerSimConfig:
    start: tuple[float, float, float] = (1.0, 1.0, 0.0)
    duration_s: float = 120.0
    footprint_m: float = 0.3
    sensor_range_m: float = 4.0
    sensor_fov_deg: float = 120.0
    coverage_res: float = 0.25
    known_map: bool = False              # pre-built map: everything observed from the start
    prebuilt_graph: bool = False         # the whole region graph from the start (with known_map)
    anchors: list = field(default_factory=list)   # pre-built submap anchors (x, y)
    submap_radius_m: float = 2.0
    offload_m: float = 5.0
    local_map_radius_m: float = 10.0
    background_relevance: float = 0.2     # as in the sim-labels backend: well below the 0.5 tie
    task: str = "find the table"
    seed: int = 0
    global_params: dict = field(default_factory=dict)
    local_params: dict = field(default_factory=dict)
    stop_when_reached: bool = True       # end the run once the robot dwells at a relevant target


@dataclass
class SimResult:
    poses: np.ndarray                    # T×3
    times: np.ndarray
    collisions: int
    min_clearance: float                 # robot centre to nearest wall/box, minus footprint
    path_status: list[str]
    traj_status: list[str]
    reached: list[tuple[float, float, float]]   # (t, x, y) when the global planner said reached
    coverage_known: float                # fraction of the world's free cells observed
    plan_ms: list[float]
    submaps: int
    blocked_s: float


class PlannerSim:
    def __init__(self, world: FloorPlan, relevant: list[Relevant], cfg: PlannerSimConfig) -> None:
        self.world, self.relevant, self.cfg = world, relevant, cfg
        rng = np.random.default_rng(cfg.seed)
        self.pos, self.sig, self.op = surface_gaussians(world, rng)
        self.truth, self.origin = world.occupancy(cfg.coverage_res)
        self.cov = np.full(self.truth.shape, UNKNOWN, np.uint8)
        self.seen = np.zeros(len(self.pos), bool)
        self.rel_of = np.full(len(self.pos), cfg.background_relevance, np.float32)
        for r in relevant:
            x0, y0, x1, y1 = r.box
            inb = (self.pos[:, 0] >= x0 - 0.1) & (self.pos[:, 0] <= x1 + 0.1) & \
                  (self.pos[:, 1] >= y0 - 0.1) & (self.pos[:, 1] <= y1 + 0.1) & (self.pos[:, 2] > 0.05)
            self.rel_of[inb] = r.relevance
        self.anchors: list[np.ndarray] = []
        self.clustered: dict[int, tuple[SubmapNode, list[RegionNode]]] = {}
        self.next_region = 0
        if cfg.known_map:
            self.cov[:] = np.where(self.truth, OCCUPIED, FREE)
            self.seen[:] = True
        self.anchors.extend(np.asarray(a, np.float64)[:2] for a in cfg.anchors)

    # ------------------------------------------------------------ sensing and mapping
    def _cell(self, xy: np.ndarray) -> np.ndarray:
        return np.floor((xy - self.origin) / self.cfg.coverage_res).astype(np.int64)

    def sense(self, pose: np.ndarray) -> None:
        cfg = self.cfg
        fov = math.radians(cfg.sensor_fov_deg)
        angs = pose[2] + np.linspace(-fov / 2, fov / 2, max(8, int(cfg.sensor_fov_deg)))
        step = cfg.coverage_res / 2
        ts = np.arange(step, cfg.sensor_range_m + 1e-9, step)
        pts = pose[None, None, :2] + ts[None, :, None] * np.stack([np.cos(angs), np.sin(angs)], 1)[:, None, :]
        ij = self._cell(pts.reshape(-1, 2)).reshape(len(angs), len(ts), 2)
        h, w = self.truth.shape
        inside = (ij[..., 0] >= 0) & (ij[..., 0] < w) & (ij[..., 1] >= 0) & (ij[..., 1] < h)
        occ = np.zeros(inside.shape, bool)
        occ[inside] = self.truth[ij[..., 1][inside], ij[..., 0][inside]]
        first = np.where(occ.any(1), occ.argmax(1), len(ts))
        upto = np.arange(len(ts))[None, :] <= first[:, None]
        vis = upto & inside
        r, c = ij[..., 1][vis], ij[..., 0][vis]
        self.cov[r, c] = np.where(self.truth[r, c], OCCUPIED, FREE)
        gi = self._cell(self.pos[:, :2].astype(np.float64))
        ok = (gi[:, 0] >= 0) & (gi[:, 0] < w) & (gi[:, 1] >= 0) & (gi[:, 1] < h)
        known = np.zeros(len(self.pos), bool)
        known[ok] = self.cov[gi[ok, 1], gi[ok, 0]] != UNKNOWN
        near = np.hypot(self.pos[:, 0] - pose[0], self.pos[:, 1] - pose[1]) <= cfg.sensor_range_m + 0.5
        self.seen |= known & near

    def update_submaps(self, pose: np.ndarray) -> None:
        cfg = self.cfg
        p = pose[:2]
        if not self.anchors or min(np.linalg.norm(a - p) for a in self.anchors) > cfg.submap_radius_m:
            self.anchors.append(p.copy())
        for i, a in enumerate(self.anchors):
            if i not in self.clustered and (np.linalg.norm(a - p) > cfg.offload_m or cfg.prebuilt_graph):
                self.clustered[i] = self._cluster(i, a)

    def _cluster(self, sid: int, anchor: np.ndarray) -> tuple[SubmapNode, list[RegionNode]]:
        """Regions of a submap: one per relevant thing within its radius, plus the background;
        each region holds a few leaves; scores are sums over leaves (as the clusterer sends them)."""
        cfg = self.cfg
        near = self.seen & (np.hypot(self.pos[:, 0] - anchor[0], self.pos[:, 1] - anchor[1]) <= cfg.submap_radius_m + 0.5)
        groups = []
        for r in self.relevant:
            x0, y0, x1, y1 = r.box
            c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            sel = near & (self.rel_of == r.relevance) & (np.hypot(self.pos[:, 0] - c[0], self.pos[:, 1] - c[1]) < 1.5)
            if sel.sum() >= 5:
                groups.append((self.pos[sel].mean(0), r.relevance, int(sel.sum())))
        bg = near & (self.rel_of == cfg.background_relevance)
        groups.append((np.r_[anchor, 0.5], cfg.background_relevance, int(bg.sum()) + 1))
        root_id = self.next_region
        self.next_region += 1
        regions, leaves_total, root_kids = [], 0.0, []
        for pos, rel, cnt in groups[:4]:
            rid = self.next_region
            self.next_region += 1
            kids = []
            for _ in range(3):                       # three leaves of equal relevance
                lid = self.next_region
                self.next_region += 1
                kids.append(lid)
                regions.append(RegionNode(id=lid, submap_id=sid, level=2, parent=rid, position=list(map(float, pos)),
                                          count=cnt // 3, score=float(rel)))
            regions.append(RegionNode(id=rid, submap_id=sid, level=1, parent=root_id, children=kids,
                                      position=list(map(float, pos)), count=cnt, score=3 * float(rel)))
            root_kids.append(rid)
            leaves_total += 3 * float(rel)
        regions.append(RegionNode(id=root_id, submap_id=sid, level=0, children=root_kids,
                                  position=[float(anchor[0]), float(anchor[1]), 0.0], score=leaves_total))
        node = SubmapNode(id=sid, anchor=[float(anchor[0]), float(anchor[1]), 0.0], score=leaves_total, root=root_id)
        return node, regions

    def region_graph(self) -> RegionGraph:
        subs = [v[0] for v in self.clustered.values()]
        regs = [r for v in self.clustered.values() for r in v[1]]
        return RegionGraph(submaps=subs, regions=regs, task=self.cfg.task)

    def local_map(self, pose: np.ndarray) -> LocalMap:
        sel = self.seen & (np.hypot(self.pos[:, 0] - pose[0], self.pos[:, 1] - pose[1]) <= self.cfg.local_map_radius_m)
        n = int(sel.sum())
        return LocalMap(positions=NDArray.of(self.pos[sel]), sigma=NDArray.of(self.sig[sel]),
                        opacity=NDArray.of(self.op[sel]), features=NDArray.of(np.zeros((n, 1), np.float16)),
                        robot=[float(pose[0]), float(pose[1]), 0.0])

    def local_relevance(self, pose: np.ndarray) -> LocalRelevance:
        res = 0.1
        R = self.cfg.local_map_radius_m
        o = np.array([pose[0] - R, pose[1] - R])
        n = int(2 * R / res)
        sel = self.seen & (np.abs(self.pos[:, 0] - pose[0]) < R) & (np.abs(self.pos[:, 1] - pose[1]) < R) & (self.pos[:, 2] > 0.05)
        ij = np.floor((self.pos[sel, :2] - o) / res).astype(np.int64)
        ij = np.clip(ij, 0, n - 1)
        s = np.zeros((n, n)); c = np.zeros((n, n))
        np.add.at(s, (ij[:, 1], ij[:, 0]), self.rel_of[sel])
        np.add.at(c, (ij[:, 1], ij[:, 0]), 1.0)
        score = np.where(c > 0, s / np.maximum(c, 1), np.nan).astype(np.float32)
        return LocalRelevance(origin=[float(o[0]), float(o[1])], resolution=res, score=NDArray.of(score), task=self.cfg.task)

    def coverage(self) -> Coverage:
        return Coverage(origin=[float(self.origin[0]), float(self.origin[1])], resolution=self.cfg.coverage_res,
                        grid=NDArray.of(self.cov.copy()))

    # ------------------------------------------------------------ the loop
    def run(self) -> SimResult:
        cfg = self.cfg
        gp = Harness(GlobalPlanner, cfg.global_params, node_id="global_planner", roundtrip=False)
        lp = Harness(LocalPlanner, cfg.local_params, node_id="local_planner", roundtrip=False)
        dt = 0.1
        pose = np.array(cfg.start, np.float64)
        cmd = (0.0, 0.0)
        last_cmd_t = -1e9
        poses, times, pstat, tstat, reached = [], [], [], [], []
        collisions, in_collision, blocked_s = 0, False, 0.0
        emb = NDArray.of(np.zeros(1, np.float32))
        task = TaskEmbedding(text=cfg.task, embedding=emb, negatives=NDArray.of(np.zeros((0, 1), np.float32)),
                             pca_mean=emb, pca_components=NDArray.of(np.zeros((1, 1), np.float32)))
        steps = int(cfg.duration_s / dt)
        was_reached = False
        for k in range(steps + 1):
            t = k * dt
            ns = int(round(t * NS))
            for h in (gp, lp):
                h.set_time(ns)
            if k == 0:
                gp.feed("task", task)
            if k % 10 == 0:                                        # 1 Hz: sensing, maps, local planning
                self.sense(pose)
                self.update_submaps(pose)
                cov = self.coverage()
                gp.feed("coverage", cov)
                lp.feed("coverage", cov)
                lp.feed("local_map", self.local_map(pose))
                gp.feed("local_relevance", self.local_relevance(pose))
                if self.clustered:
                    gp.feed("region_graph", self.region_graph())
            odom = Odometry(pose=Pose(t=[float(pose[0]), float(pose[1]), 0.0]), x=float(pose[0]),
                            y=float(pose[1]), theta=float(pose[2]), v=cmd[0], w=cmd[1])
            gp.feed("odom", odom)
            if k % 50 == 0:
                gp.feed("tick", Tick(count=k // 50))
            for g in gp.take("local_goal"):
                lp.feed("local_goal", g)
            for pth in gp.take("reference_path"):
                pstat.append(pth.status)
                if pth.status == "reached" and not was_reached:
                    reached.append((t, float(pose[0]), float(pose[1])))
                was_reached = pth.status == "reached"
            lp.feed("odom", odom)
            if k % 10 == 5:
                lp.feed("tick", Tick(count=k // 10))
            for tr in lp.take("trajectory"):
                tstat.append(tr.status)
                if tr.status == "blocked":
                    blocked_s += 1.0
            cmds = lp.take("cmd_vel")
            if cmds:
                cmd = (cmds[-1].v, cmds[-1].w)
                last_cmd_t = t
            if t - last_cmd_t > 0.5:                               # driver watchdog
                cmd = (0.0, 0.0)
            poses.append(pose.copy())
            times.append(t)
            if cfg.stop_when_reached and reached:
                break
            pose = integrate(pose, cmd[0], cmd[1], dt)
            d = float(self.world.distance(pose[None, :2])[0])
            if d < cfg.footprint_m and not in_collision:
                collisions += 1
            in_collision = d < cfg.footprint_m
        P = np.asarray(poses)
        clear = float(self.world.distance(P[:, :2]).min() - cfg.footprint_m)
        segs = self.world.segments
        rows, cols = np.indices(self.truth.shape)
        cx = self.origin[0] + (cols + 0.5) * cfg.coverage_res
        cy = self.origin[1] + (rows + 0.5) * cfg.coverage_res
        free = ~self.truth & (cx > segs[:, [0, 2]].min()) & (cx < segs[:, [0, 2]].max()) & \
            (cy > segs[:, [1, 3]].min()) & (cy < segs[:, [1, 3]].max())
        known = float(((self.cov != UNKNOWN) & free).sum() / max(1, free.sum()))
        return SimResult(P, np.asarray(times), collisions, clear, pstat, tstat, reached, known,
                         list(lp.op.plan_ms), len(self.anchors), blocked_s)
