"""Mission bookkeeping: path length, success, SP/PL — plain code, no transport."""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field


@dataclass
class MissionRecord:
    task: str
    start_xy: tuple[float, float]
    started_sim_ns: int
    started_wall_s: float
    path_length_m: float = 0.0
    last_xy: tuple[float, float] | None = None
    shortest_path_m: float = float("nan")
    start_est_xy: tuple[float, float] | None = None     # where the robot thought it started
    trajectory: list[tuple[float, float]] = field(default_factory=list)   # true xy, every ~0.25 m

    def add_position(self, x: float, y: float, min_step: float = 0.02, keep_every: float = 0.25) -> None:
        """Integrate the travelled path; tiny steps (pose jitter) are merged."""
        if self.last_xy is None:
            self.last_xy = (x, y)
            self.trajectory.append((round(x, 3), round(y, 3)))
            return
        d = math.hypot(x - self.last_xy[0], y - self.last_xy[1])
        if d >= min_step:
            self.path_length_m += d
            self.last_xy = (x, y)
            tx, ty = self.trajectory[-1]
            if math.hypot(x - tx, y - ty) >= keep_every:
                self.trajectory.append((round(x, 3), round(y, 3)))


@dataclass
class Summary:
    task: str
    success: bool
    reason: str
    path_length_m: float
    shortest_path_m: float
    sp_pl: float
    collisions: int
    wall_s: float
    sim_s: float
    gaussians: int = 0
    submaps: int = 0
    peak_rss_mb: float = 0.0          # summed PSS of the graph's processes (RSS where no PSS)
    verdict: str = ""
    distance_to_target_m: float = float("nan")
    map_sp_m: float = float("nan")     # the paper's SP: on the robot's final planning graph
    segments: list[dict] = field(default_factory=list)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, default=float)


def sp_over_pl(success: bool, shortest: float, travelled: float) -> float:
    """Competitive ratio of one mission: SP/PL on success (capped at 1), else 0."""
    if not success or not math.isfinite(shortest) or travelled <= 0:
        return 0.0
    return min(1.0, shortest / max(travelled, 1e-6))


def graph_path_length(anchors: dict[int, tuple[float, float]], edges: list[tuple[int, int]],
                      a: tuple[float, float], b: tuple[float, float]) -> float:
    """Shortest path from ``a`` to ``b`` over a planning graph (node positions, undirected edges):
    straight to the node nearest ``a``, along edges (anchor to anchor), straight on to ``b``.
    NaN when the graph is empty or the two nodes are not connected."""
    import heapq

    if not anchors:
        return float("nan")

    def nearest(p):
        return min(anchors, key=lambda i: math.hypot(anchors[i][0] - p[0], anchors[i][1] - p[1]))

    s, t = nearest(a), nearest(b)
    nbrs: dict[int, list[int]] = {i: [] for i in anchors}
    for u, v in edges:
        if u in nbrs and v in nbrs:
            nbrs[u].append(v)
            nbrs[v].append(u)
    dist = {s: 0.0}
    heap = [(0.0, s)]
    while heap:
        d, u = heapq.heappop(heap)
        if u == t:
            break
        if d > dist[u]:
            continue
        for v in nbrs[u]:
            nd = d + math.hypot(anchors[u][0] - anchors[v][0], anchors[u][1] - anchors[v][1])
            if nd < dist.get(v, math.inf):
                dist[v] = nd
                heapq.heappush(heap, (nd, v))
    if t not in dist:
        return float("nan")
    return (math.hypot(a[0] - anchors[s][0], a[1] - anchors[s][1]) + dist[t]
            + math.hypot(b[0] - anchors[t][0], b[1] - anchors[t][1]))


def format_table(s: Summary, extra: list[tuple[str, str]] | None = None) -> str:
    rows = [
        ("task", s.task), ("success", "yes" if s.success else f"no ({s.reason})"),
        ("path length PL", f"{s.path_length_m:.1f} m"), ("shortest path SP", f"{s.shortest_path_m:.1f} m"),
        ("SP on the robot's map", f"{s.map_sp_m:.1f} m"),
        ("SP/PL", f"{s.sp_pl:.2f}"), ("collisions", str(s.collisions)),
        ("distance to target", f"{s.distance_to_target_m:.2f} m"),
        ("wall time", f"{s.wall_s:.0f} s"), ("sim time", f"{s.sim_s:.0f} s"),
        ("Gaussians", f"{s.gaussians:,}"), ("submaps", str(s.submaps)),
    ] + ([("peak memory (all operators, PSS)", f"{s.peak_rss_mb:.0f} MB")] if s.peak_rss_mb > 0 else []) + [
        ("judge", s.verdict),
    ] + list(extra or [])
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)

