"""Discrete (global) planner: budgeted max-utility path over submaps, refined over region nodes
(paper, "Discrete planner").

Coarse level.  Nodes are submaps (anchor positions); two submaps are adjacent when their anchors
are closer than ``adjacency_m`` (and, optionally, the segment between them is not blocked).  A
path is a simple path ``s_0, s_1, ..., s_k`` in that graph starting at the submap nearest to the
robot; its length ``l_k`` at ``s_k`` counts the robot-to-``s_0`` distance plus the anchor-to-anchor
distances.  Its utility is the distance-weighted sum of submap utilities

    U = sum_k  u(s_k) * exp(-l_k / L)

and it must satisfy ``l_k <= budget``.  The search is a best-first branch and bound over partial
paths in a priority queue: every partial path is itself a feasible answer (the incumbent is the
best seen), and a partial path is ordered and pruned by an optimistic bound — its utility plus, for
every not-yet-visited submap ``j`` with ``u(j) > 0`` that is still within budget along a shortest
path, ``u(j) * exp(-(l + sp(end, j)) / L)``.  Visiting ``j`` later can only be longer than the
shortest path, so the bound never underestimates: when the best bound in the queue is no better
than the incumbent, the incumbent is optimal.  ``max_expansions`` makes it an anytime search for
large graphs (the result then says ``optimal=False``).

Fine level.  The chosen submap sequence becomes a layered graph over region nodes (one layer per
submap, in order; a submap with utility contributes only its vantage region, a transit submap
contributes its regions and its anchor), edges between consecutive layers weighted by Euclidean
distance, and Dijkstra from the robot gives the reference path.  The local goal is the point on
the reference path ``local_goal_distance`` ahead of the robot.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree


# ---------------------------------------------------------------- coarse graph

@dataclass
class SubmapGraph:
    anchors: np.ndarray                    # M×2
    neighbors: list[list[int]]
    lengths: list[list[float]]

    @property
    def size(self) -> int:
        return self.anchors.shape[0]

    def csr(self) -> csr_matrix:
        rows, cols, w = [], [], []
        for i, (nb, ln) in enumerate(zip(self.neighbors, self.lengths)):
            rows += [i] * len(nb)
            cols += nb
            w += ln
        m = self.size
        return csr_matrix((np.asarray(w, float) + 1e-12, (rows, cols)), shape=(m, m))


def build_submap_graph(anchors: np.ndarray, adjacency_m: float,
                       edge_ok: Callable[[np.ndarray, np.ndarray], bool] | None = None) -> SubmapGraph:
    """Edges between anchors closer than ``adjacency_m``; ``edge_ok(a, b)`` may veto an edge."""
    a = np.asarray(anchors, np.float64).reshape(-1, np.shape(anchors)[-1] if np.size(anchors) else 2)[:, :2]
    if not adjacency_m > 0:
        raise ValueError(f"adjacency distance must be > 0, got {adjacency_m}")
    m = a.shape[0]
    nb: list[list[int]] = [[] for _ in range(m)]
    ln: list[list[float]] = [[] for _ in range(m)]
    if m > 1:
        pairs = cKDTree(a).query_pairs(adjacency_m, output_type="ndarray")
        for i, j in pairs:
            if edge_ok is not None and not edge_ok(a[i], a[j]):
                continue
            d = float(np.linalg.norm(a[i] - a[j]))
            nb[i].append(int(j)); ln[i].append(d)
            nb[j].append(int(i)); ln[j].append(d)
    return SubmapGraph(a, nb, ln)


# ---------------------------------------------------------------- budgeted search

@dataclass
class SearchResult:
    path: list[int]
    utility: float
    length: float
    optimal: bool
    expansions: int = 0
    budget: float = 0.0


def path_utility(graph: SubmapGraph, path: Sequence[int], utility: np.ndarray, start_dist: float,
                 distance_scale: float) -> tuple[float, float]:
    """(utility, length) of a simple path, as the search defines them."""
    ell, total = start_dist, 0.0
    for k, j in enumerate(path):
        if k:
            ell += float(np.linalg.norm(graph.anchors[path[k - 1]] - graph.anchors[j]))
        total += float(utility[j]) * math.exp(-ell / distance_scale)
    return total, ell


def _better(u: float, ell: float, bu: float, bl: float) -> bool:
    return u > bu + 1e-12 or (u > bu - 1e-12 and ell < bl - 1e-12)


def budgeted_search(graph: SubmapGraph, utility: np.ndarray, start: int, start_dist: float,
                    budget: float, distance_scale: float, max_expansions: int = 20000) -> SearchResult:
    """Max-utility simple path from ``start`` within ``budget`` (branch and bound, see module doc)."""
    u = np.asarray(utility, np.float64)
    m = graph.size
    if u.shape != (m,):
        raise ValueError(f"utility has shape {u.shape}, expected ({m},)")
    if np.any(u < 0) or not np.all(np.isfinite(u)):
        raise ValueError("utilities must be finite and >= 0")
    if not 0 <= start < m:
        raise ValueError(f"start {start} is not a submap index (0..{m - 1})")
    if not distance_scale > 0:
        raise ValueError("distance_scale must be > 0")
    if start_dist > budget:
        return SearchResult([], 0.0, 0.0, True, 0, budget)
    L = distance_scale
    valuable = np.flatnonzero(u > 0)
    if valuable.size:
        sp = dijkstra(graph.csr(), directed=False, indices=valuable)   # |K|×M
        spT = np.ascontiguousarray(sp.T)                                # M×|K|: row = from node
    else:
        spT = np.zeros((m, 0))
    uK = u[valuable]
    kpos = {int(j): i for i, j in enumerate(valuable)}

    def bound(end: int, ell: float, visK: np.ndarray) -> float:
        if uK.size == 0:
            return 0.0
        d = ell + spT[end]
        ok = (d <= budget) & ~visK
        return float(np.sum(uK[ok] * np.exp(-d[ok] / L)))

    vis0 = np.zeros(uK.size, bool)
    if start in kpos:
        vis0[kpos[start]] = True
    u0 = float(u[start]) * math.exp(-start_dist / L)
    best = (u0, start_dist, (start,))
    root_b = u0 + bound(start, start_dist, vis0)
    heap = [(-root_b, 0, u0, start_dist, start, 1 << start, (start,), vis0)]
    counter, expansions, optimal = 1, 0, True
    adj_n, adj_l = graph.neighbors, graph.lengths
    while heap:
        nb_, _, uc, ell, end, mask, path, visK = heapq.heappop(heap)
        if -nb_ <= best[0] + 1e-12:
            break                                   # nothing left can beat the incumbent
        if expansions >= max_expansions:
            optimal = False
            break
        expansions += 1
        for j, w in zip(adj_n[end], adj_l[end]):
            if mask >> j & 1:
                continue
            ell2 = ell + w
            if ell2 > budget:
                continue
            if j in kpos:
                gain = float(u[j]) * math.exp(-ell2 / L)
                vis2 = visK.copy()
                vis2[kpos[j]] = True
            else:
                gain, vis2 = 0.0, visK
            u2 = uc + gain
            p2 = path + (j,)
            if _better(u2, ell2, best[0], best[1]):
                best = (u2, ell2, p2)
            b = u2 + bound(j, ell2, vis2)
            if b <= best[0] + 1e-12:
                continue
            heapq.heappush(heap, (-b, counter, u2, ell2, j, mask | (1 << j), p2, vis2))
            counter += 1
    return SearchResult(list(best[2]), best[0], best[1], optimal, expansions, budget)


def exhaustive_search(graph: SubmapGraph, utility: np.ndarray, start: int, start_dist: float,
                      budget: float, distance_scale: float) -> SearchResult:
    """Every simple path from ``start`` within budget (for checking on tiny graphs only)."""
    u = np.asarray(utility, np.float64)
    L = distance_scale
    if start_dist > budget:
        return SearchResult([], 0.0, 0.0, True, 0, budget)
    best = [float(u[start]) * math.exp(-start_dist / L), start_dist, [start]]
    count = 0

    def dfs(path: list[int], on: set[int], uc: float, ell: float) -> None:
        nonlocal count
        count += 1
        end = path[-1]
        for j, w in zip(graph.neighbors[end], graph.lengths[end]):
            if j in on or ell + w > budget:
                continue
            u2 = uc + float(u[j]) * math.exp(-(ell + w) / L)
            path.append(j); on.add(j)
            if _better(u2, ell + w, best[0], best[1]):
                best[0], best[1], best[2] = u2, ell + w, list(path)
            dfs(path, on, u2, ell + w)
            path.pop(); on.discard(j)

    dfs([start], {start}, best[0], start_dist)
    return SearchResult(best[2], best[0], best[1], True, count, budget)


# ---------------------------------------------------------------- refinement over regions

@dataclass
class Layer:
    """Candidate waypoints of one submap of the sequence (positions K×2 with their region ids;
    id -1 for the anchor)."""

    points: np.ndarray
    ids: list[int]
    submap: int = -1
    valuable: bool = False


@dataclass
class Refined:
    points: np.ndarray                     # waypoints N×2 starting at the robot
    region_ids: list[int]                  # per waypoint after the robot (-1 = anchor)
    submaps: list[int]
    length: float = 0.0
    valuable: list[bool] = field(default_factory=list)


def refine_over_regions(robot_xy: np.ndarray, layers: Sequence[Layer]) -> Refined:
    """Dijkstra over the layered region graph (robot -> layer 0 -> layer 1 -> ...)."""
    r = np.asarray(robot_xy, np.float64)[:2]
    layers = [ly for ly in layers if len(ly.ids)]
    if not layers:
        return Refined(r[None].copy(), [], [], 0.0, [])
    # node 0 = robot; layer k's nodes follow in order
    offs = np.cumsum([1] + [len(ly.ids) for ly in layers])
    n = int(offs[-1])
    pos = np.concatenate([r[None]] + [np.asarray(ly.points, np.float64)[:, :2] for ly in layers])
    dist = np.full(n, np.inf)
    prev = np.full(n, -1, np.int64)
    dist[0] = 0.0
    layer_of = np.concatenate([[-1]] + [[k] * len(ly.ids) for k, ly in enumerate(layers)])
    heap = [(0.0, 0)]
    last = len(layers) - 1
    while heap:
        d, i = heapq.heappop(heap)
        if d > dist[i]:
            continue
        k = layer_of[i] + 1
        if k > last:
            continue
        lo, hi = offs[k], offs[k + 1]
        nd = d + np.linalg.norm(pos[lo:hi] - pos[i], axis=1)
        for j in np.flatnonzero(nd < dist[lo:hi]):
            dist[lo + j] = nd[j]
            prev[lo + j] = i
            heapq.heappush(heap, (float(nd[j]), int(lo + j)))
    lo, hi = offs[last], offs[last + 1]
    end = int(lo + np.argmin(dist[lo:hi]))
    chain = []
    i = end
    while i > 0:
        chain.append(i)
        i = int(prev[i])
    chain.reverse()
    ids, sms, val = [], [], []
    for i in chain:
        k = int(layer_of[i])
        ids.append(layers[k].ids[i - offs[k]])
        sms.append(layers[k].submap)
        val.append(layers[k].valuable)
    pts = np.concatenate([r[None], pos[chain]])
    return Refined(pts, ids, sms, float(dist[end]), val)


# ---------------------------------------------------------------- local goal

def local_goal_on_path(path_xy: np.ndarray, robot_xy: np.ndarray, distance: float) -> np.ndarray:
    """The point of the polyline ``distance`` ahead of the robot: project the robot on the path,
    then walk forward to the first point that is ``distance`` away from the robot (Euclidean, so
    the goal is never farther than ``distance``); the path's end when it is nearer."""
    p = np.asarray(path_xy, np.float64)[:, :2]
    r = np.asarray(robot_xy, np.float64)[:2]
    if p.shape[0] == 0:
        return r.copy()
    if p.shape[0] == 1:
        v = p[0] - r
        n = np.linalg.norm(v)
        return p[0].copy() if n <= distance else r + v * (distance / n)
    a, b = p[:-1], p[1:]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(1), 1e-18)
    t = np.clip(((r - a) * ab).sum(1) / L2, 0.0, 1.0)
    proj = a + t[:, None] * ab
    seg = int(np.argmin(np.linalg.norm(proj - r, axis=1)))
    start = proj[seg]
    if np.linalg.norm(start - r) >= distance:
        v = start - r
        return r + v * (distance / np.linalg.norm(v))
    pts = [start] + list(p[seg + 1:])
    for q0, q1 in zip(pts[:-1], pts[1:]):
        if np.linalg.norm(q1 - r) >= distance:
            # first crossing of the circle |x - r| = distance on segment q0 -> q1
            d = q1 - q0
            f = q0 - r
            A = float(d @ d)
            B = 2 * float(f @ d)
            C = float(f @ f) - distance ** 2
            disc = max(0.0, B * B - 4 * A * C)
            s = (-B + math.sqrt(disc)) / (2 * A) if A > 0 else 1.0
            return q0 + min(max(s, 0.0), 1.0) * d
    return np.asarray(pts[-1]).copy()
