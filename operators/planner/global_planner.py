"""Discrete (global) planner: budgeted max-utility path over submaps, refined over region nodes
(paper, "Discrete planner").

Coarse level.  Nodes are submaps (anchor positions); two submaps are adjacent when their anchors
are closer than ``adjacency_m`` (and, optionally, the segment between them is not blocked).  A plan
is a walk ``s_0, s_1, ..., s_k`` in that graph from the submap nearest to the robot (a walk, not a
simple path: the robot may come back out of a dead-end room through the corridor it came by).
Its length ``l`` counts the robot-to-``s_0`` distance plus the anchor-to-anchor distances, and must
stay within ``budget``.  Each submap's utility counts once, at its first visit, weighted by the
distance travelled to get there:

    U = sum over distinct submaps j on the walk of  u(j) * exp(-l_first(j) / L)

Only submaps with ``u > 0`` change U, and between two of them a best walk takes a shortest path, so
the search runs over *visiting orders* of the submaps with utility on the metric closure
(shortest-path distances of the submap graph); the walk is the concatenation of the shortest
paths.  The search is a best-first branch and bound over partial orders in a priority queue: every
partial order is itself a feasible answer (the incumbent is the best seen); a partial order is
ordered by, and pruned on, an optimistic bound (its utility plus the tighter of a reach and a
fractional-knapsack relaxation, see ``_relaxations``); one that reaches the same last submap with
the same visited set as another, with no more utility and no less length, is dominated and
dropped.  When the best bound in the queue is no better than the incumbent, the incumbent is
optimal.  ``max_expansions`` makes it an anytime search for large graphs (``optimal=False``).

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
                       edge_length: Callable[[np.ndarray, np.ndarray], float | None] | None = None) -> SubmapGraph:
    """Edges between anchors closer than ``adjacency_m``, as long as their straight distance, or as
    ``edge_length(a, b)`` says (None: no edge, e.g. a wall between with no way round it)."""
    a = np.asarray(anchors, np.float64).reshape(-1, np.shape(anchors)[-1] if np.size(anchors) else 2)[:, :2]
    if not adjacency_m > 0:
        raise ValueError(f"adjacency distance must be > 0, got {adjacency_m}")
    m = a.shape[0]
    nb: list[list[int]] = [[] for _ in range(m)]
    ln: list[list[float]] = [[] for _ in range(m)]
    if m > 1:
        pairs = cKDTree(a).query_pairs(adjacency_m, output_type="ndarray")
        dist = np.linalg.norm(a[pairs[:, 0]] - a[pairs[:, 1]], axis=1).tolist() if len(pairs) else []
        for (i, j), d in zip(pairs.tolist(), dist):
            if edge_length is not None:
                d = edge_length(a[i], a[j])
                if d is None:
                    continue
            nb[i].append(j); ln[i].append(d)
            nb[j].append(i); ln[j].append(d)
    return SubmapGraph(a, nb, ln)


# ---------------------------------------------------------------- budgeted search

@dataclass
class SearchResult:
    path: list[int]              # the submap walk, start first (consecutive entries adjacent)
    utility: float
    length: float
    optimal: bool
    expansions: int = 0
    budget: float = 0.0
    order: list[int] = field(default_factory=list)   # the submaps with utility, in visiting order


def _better(u: float, ell: float, bu: float, bl: float) -> bool:
    return u > bu + 1e-12 or (u > bu - 1e-12 and ell < bl - 1e-12)


def _validate(graph: SubmapGraph, u: np.ndarray, start: int, distance_scale: float) -> None:
    m = graph.size
    if u.shape != (m,):
        raise ValueError(f"utility has shape {u.shape}, expected ({m},)")
    if np.any(u < 0) or not np.all(np.isfinite(u)):
        raise ValueError("utilities must be finite and >= 0")
    if not 0 <= start < m:
        raise ValueError(f"start {start} is not a submap index (0..{m - 1})")
    if not distance_scale > 0:
        raise ValueError("distance_scale must be > 0")


class _Closure:
    """Shortest-path distances among the start and the submaps with utility (the metric closure
    of the submap graph restricted to the nodes that matter), with predecessors to expand a visiting
    order back into a walk."""

    def __init__(self, graph: SubmapGraph, u: np.ndarray, start: int) -> None:
        self.start = start
        self.kn = np.asarray([j for j in np.flatnonzero(u > 0) if j != start], np.int64)
        src = np.concatenate([[start], self.kn]).astype(np.int64)
        dist, self.pred = dijkstra(graph.csr(), directed=False, indices=src, return_predecessors=True)
        self.src = src
        self.d0 = dist[0, self.kn]                           # start -> K
        self.dk = dist[1:][:, self.kn]                       # K -> K
        self.uk = u[self.kn]

    def walk(self, order: Sequence[int]) -> list[int]:
        """Submap walk start -> kn[order[0]] -> kn[order[1]] -> ... along shortest paths."""
        out = [self.start]
        row = 0
        for k in order:
            target = int(self.kn[k])
            seg = []
            i = target
            while i != self.src[row] and i >= 0:
                seg.append(i)
                i = int(self.pred[row, i])
            out.extend(reversed(seg))
            row = 1 + k
        return out


def budgeted_search(graph: SubmapGraph, utility: np.ndarray, start: int, start_dist: float,
                    budget: float, distance_scale: float, max_expansions: int = 20000,
                    max_targets: int | None = None) -> SearchResult:
    """Max-utility walk from ``start`` within ``budget`` (branch and bound, see the module doc).

    ``max_targets`` caps how many submaps with utility the search orders: beyond it only those
    with the largest ``u * exp(-shortest distance / L)`` are kept (the rest can still be passed on
    the way, they just do not steer), and the result is then not claimed optimal."""
    u = np.asarray(utility, np.float64)
    _validate(graph, u, start, distance_scale)
    if start_dist > budget:
        return SearchResult([], 0.0, 0.0, True, 0, budget)
    L = distance_scale
    truncated = False
    if max_targets is not None and np.count_nonzero(u > 0) > max_targets:
        sp0 = dijkstra(graph.csr(), directed=False, indices=start) + start_dist
        reach = (u > 0) & (sp0 <= budget)
        if np.count_nonzero(reach) > max_targets:
            pot = np.where(reach, u * np.exp(-np.minimum(sp0, 1e300) / L), -1.0)
            keep = np.argsort(-pot)[:max_targets]
            u2 = np.zeros_like(u)
            u2[keep] = u[keep]
            u2[start] = u[start]
            u, truncated = u2, True
    cl = _Closure(graph, u, start)
    nk = cl.kn.size
    u0 = float(u[start]) * math.exp(-start_dist / L)
    best = [u0, start_dist, ()]
    if nk == 0:
        return SearchResult([start], u0, start_dist, True, 0, budget, [start] if u0 > 0 else [])
    uk, dk, d0 = cl.uk, cl.dk, cl.d0
    # every newly visited submap is entered along a shortest path from a start or another submap
    entry = np.minimum(d0, np.where(np.eye(nk, dtype=bool), np.inf, dk).min(axis=1, initial=np.inf))
    entry = np.maximum(entry, 1e-9)

    def bounds(ends: np.ndarray, ells: np.ndarray, vis: np.ndarray) -> np.ndarray:
        """Optimistic utility still to collect after moving to each of ``ends`` (C), see
        ``_relaxations``."""
        d = ells[:, None] + dk[ends]                                  # C×K
        ok = (d <= budget) & ~vis[None, :]
        ok[np.arange(len(ends)), ends] = False
        return _relaxations(d, ok, uk, entry, budget - ells, L)

    heap: list = []
    labels: dict[tuple[int, int], list[tuple[float, float]]] = {}

    def dominated(end: int, mask: int, uc: float, ell: float) -> bool:
        lst = labels.setdefault((end, mask), [])
        for a, b in lst:
            if a >= uc - 1e-12 and b <= ell + 1e-12:
                return True
        lst[:] = [(a, b) for a, b in lst if not (uc >= a - 1e-12 and ell <= b + 1e-12)]
        lst.append((uc, ell))
        return False

    counter = 0

    def push_children(uc: float, ell: float, end: int, mask: int, seq: tuple, vis: np.ndarray) -> None:
        nonlocal counter
        dist_row = d0 if end < 0 else dk[end]
        cand = np.flatnonzero(~vis & (ell + dist_row <= budget))
        if cand.size == 0:
            return
        ells = ell + dist_row[cand]
        gains = uk[cand] * np.exp(-ells / L)
        b = uc + gains + bounds(cand, ells, vis)
        for c in np.argsort(-b).tolist():
            j = int(cand[c])
            u2, l2 = uc + float(gains[c]), float(ells[c])
            if _better(u2, l2, best[0], best[1]):
                best[0], best[1], best[2] = u2, l2, seq + (j,)
            if b[c] <= best[0] + 1e-12 or dominated(j, mask | (1 << j), u2, l2):
                continue
            v2 = vis.copy()
            v2[j] = True
            heapq.heappush(heap, (-float(b[c]), counter, u2, l2, j, mask | (1 << j), seq + (j,), v2))
            counter += 1

    vis0 = np.zeros(nk, bool)
    push_children(u0, start_dist, -1, 0, (), vis0)
    expansions, optimal = 1, True
    while heap:
        nb_, _, uc, ell, end, mask, seq, vis = heapq.heappop(heap)
        if -nb_ <= best[0] + 1e-12:
            heap.clear()
            break                                    # nothing left can beat the incumbent
        if expansions >= max_expansions:
            optimal = False
            break
        expansions += 1
        push_children(uc, ell, end, mask, seq, vis)
    order = list(best[2])
    walk = cl.walk(order)
    sm_order = ([start] if u[start] > 0 else []) + [int(cl.kn[k]) for k in order]
    return SearchResult(walk, best[0], best[1], optimal and not truncated, expansions, budget, sm_order)


def _relaxations(d: np.ndarray, ok: np.ndarray, uk: np.ndarray, entry: np.ndarray, cap: np.ndarray,
                 L: float) -> np.ndarray:
    """The tighter of two admissible bounds on what is still to collect (rows = partial paths):

    - reach: each still reachable submap j (``ok``) counted at its earliest possible discount
      ``exp(-d_j / L)``, ``d_j`` = length so far + shortest path to j;
    - knapsack: each newly visited j uses at least ``entry_j`` (its shortest distance from any
      other node) of the remaining budget ``cap``; the fractional knapsack of those values bounds
      the integer choice.
    """
    v = np.where(ok, uk[None, :] * np.exp(-np.minimum(d, 1e300) / L), 0.0)
    reach = v.sum(axis=1)
    wk = np.where(ok, entry[None, :], 0.0)
    if np.all(wk.sum(axis=1) <= cap):
        return reach                                                  # the budget binds nowhere
    n = d.shape[0]
    order = np.argsort(-(v / entry[None, :]), axis=1)
    vs = np.take_along_axis(v, order, axis=1)
    ws = np.take_along_axis(wk, order, axis=1)
    cw = np.cumsum(ws, axis=1)
    full = cw <= cap[:, None]
    knap = (vs * full).sum(axis=1)
    first = np.argmin(full, axis=1)                                   # first item that does not fit
    r = np.arange(n)
    has = ~full[r, first]
    prev = np.where(first > 0, cw[r, np.maximum(first - 1, 0)], 0.0)
    w1 = ws[r, first]
    frac = np.where(has & (w1 > 0), np.clip((cap - prev) / np.maximum(w1, 1e-300), 0.0, 1.0), 0.0)
    knap += frac * vs[r, first]
    return np.minimum(reach, knap)


def exhaustive_search(graph: SubmapGraph, utility: np.ndarray, start: int, start_dist: float,
                      budget: float, distance_scale: float) -> SearchResult:
    """Every visiting order of the submaps with utility within budget (tiny graphs only)."""
    u = np.asarray(utility, np.float64)
    _validate(graph, u, start, distance_scale)
    if start_dist > budget:
        return SearchResult([], 0.0, 0.0, True, 0, budget)
    L = distance_scale
    cl = _Closure(graph, u, start)
    best = [float(u[start]) * math.exp(-start_dist / L), start_dist, []]
    count = 0

    def dfs(seq: list[int], uc: float, ell: float) -> None:
        nonlocal count
        count += 1
        row = cl.d0 if not seq else cl.dk[seq[-1]]
        for j in range(cl.kn.size):
            if j in seq or ell + row[j] > budget:
                continue
            l2 = ell + float(row[j])
            u2 = uc + float(cl.uk[j]) * math.exp(-l2 / L)
            seq.append(j)
            if _better(u2, l2, best[0], best[1]):
                best[0], best[1], best[2] = u2, l2, list(seq)
            dfs(seq, u2, l2)
            seq.pop()

    dfs([], best[0], start_dist)
    order = best[2]
    return SearchResult(cl.walk(order), best[0], best[1], True, count, budget,
                        ([start] if u[start] > 0 else []) + [int(cl.kn[k]) for k in order])


def exhaustive_walks(graph: SubmapGraph, utility: np.ndarray, start: int, start_dist: float,
                     budget: float, distance_scale: float) -> tuple[float, list[int]]:
    """Brute force over every walk in the submap graph within budget (a handful of nodes only):
    checks that searching visiting orders over shortest paths loses nothing."""
    u = np.asarray(utility, np.float64)
    L = distance_scale
    if start_dist > budget:
        return 0.0, []
    best = [float(u[start]) * math.exp(-start_dist / L), [start]]

    def dfs(walk: list[int], got: frozenset, uc: float, ell: float) -> None:
        end = walk[-1]
        for j, w in zip(graph.neighbors[end], graph.lengths[end]):
            if ell + w > budget:
                continue
            u2 = uc if j in got else uc + float(u[j]) * math.exp(-(ell + w) / L)
            walk.append(j)
            if u2 > best[0] + 1e-12:
                best[0], best[1] = u2, list(walk)
            dfs(walk, got | {j}, u2, ell + w)
            walk.pop()

    dfs([start], frozenset([start]), best[0], start_dist)
    return best[0], best[1]


def walk_utility(graph: SubmapGraph, walk: Sequence[int], utility: np.ndarray, start_dist: float,
                 distance_scale: float) -> tuple[float, float]:
    """(utility, length) of a walk: each submap counts once, at its first visit; consecutive
    entries must be adjacent."""
    ell, total, seen = start_dist, 0.0, set()
    for k, j in enumerate(walk):
        if k:
            i = walk[k - 1]
            if j not in graph.neighbors[i]:
                raise ValueError(f"walk steps from {i} to {j}, which are not adjacent")
            ell += graph.lengths[i][graph.neighbors[i].index(j)]
        if j not in seen:
            seen.add(j)
            total += float(utility[j]) * math.exp(-ell / distance_scale)
    return total, ell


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

def local_goal_on_path(path_xy: np.ndarray, robot_xy: np.ndarray, distance: float,
                       visible: Callable[[np.ndarray, np.ndarray], bool] | None = None,
                       step: float = 0.25, slack: float = 0.5, fold: float = 0.5, spur: float = 1.0) -> np.ndarray:
    """The local goal on ``path_xy`` for a robot at ``robot_xy``: ``follow_path`` without memory."""
    return follow_path(path_xy, robot_xy, distance, visible, step, slack, fold, spur)[0]


def follow_path(path_xy: np.ndarray, robot_xy: np.ndarray, distance: float,
                visible: Callable[[np.ndarray, np.ndarray], bool] | None = None,
                step: float = 0.25, slack: float = 0.5, fold: float = 0.5, spur: float = 1.0,
                since: float = 0.0) -> tuple[np.ndarray, float]:
    """The local goal and how far along the path the robot is: project the robot on the polyline,
    walk ``distance`` along it (arc length, so the goal is never farther than ``distance`` in a
    straight line either), or to its end.  With ``visible(a, b)`` the goal backs off along the path
    until the robot can see it, so a path that bends round a wall never puts the goal behind the wall.

    The projection is on the nearest segment that ends beyond ``since`` (the progress returned by
    the previous call on the same path: the robot never goes back along it), except when an earlier
    one is within ``slack`` metres of it and more than ``2 * spur`` metres of path lie between: a
    path that comes back past the robot later (in at a door to a near target, out again to the
    next) is followed in order — on the nearest segment alone the goal flipped between the room and
    the way out at every pose (indoor-1 seed 6, session 12: the robot turned in a doorway for 90 s).
    A shorter spur (the first submap's anchor just behind the robot) is cut.

    Nor does the goal go past a fold: where the path, walked from the robot, has gone ``spur``
    metres or more from it and then comes back towards it by more than ``fold`` metres (a tour that
    visits a place and turns back), the goal stops at the farthest point before it.  Walking on by arc length put the goal on the way back, beside the
    robot, and the first stop was never visited (the default mission, session 16: 5 m of look-ahead
    past a stop 2 m away sent the robot east, away from the cushion, and it shuttled for 20 s)."""
    p = np.asarray(path_xy, np.float64)[:, :2]
    r = np.asarray(robot_xy, np.float64)[:2]
    if p.shape[0] == 0:
        return r.copy(), 0.0
    if p.shape[0] == 1:
        p = np.concatenate([r[None], p])
    a, b = p[:-1], p[1:]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(1), 1e-18)
    start = np.concatenate([[0.0], np.cumsum(np.sqrt(L2))])[:-1]
    t = np.clip(((r - a) * ab).sum(1) / L2, 0.0, 1.0)
    ahead = start + np.sqrt(L2) >= since - 1e-9
    if not ahead.any():
        ahead[-1] = True
    first = int(np.argmax(ahead))
    t[first] = max(t[first], min(1.0, (since - start[first]) / np.sqrt(L2[first])))
    proj = a + t[:, None] * ab
    off = np.where(ahead, np.linalg.norm(proj - r, axis=1), np.inf)
    seg = int(np.argmin(off))
    early = int(np.flatnonzero(off <= off[seg] + slack)[0])
    if early < seg:
        gap = (start[seg] + t[seg] * np.sqrt(L2[seg])) - (start[early] + t[early] * np.sqrt(L2[early]))
        if gap > 2.0 * spur:
            seg = early          # a loop comes back past the robot: in order
    along = float(start[seg] + t[seg] * np.sqrt(L2[seg]))

    pts = np.concatenate([proj[seg][None], p[seg + 1:]])
    # the robot may be off the path: the part from the robot to its projection counts too
    lead = float(np.linalg.norm(pts[0] - r))
    pts = np.concatenate([r[None], pts])
    seglen = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seglen)])
    total = float(cum[-1])

    def at(s_: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(cum, s_, side="right") - 1, 0, len(seglen) - 1))
        f = 0.0 if seglen[k] <= 0 else (s_ - cum[k]) / seglen[k]
        return pts[k] + min(max(f, 0.0), 1.0) * (pts[k + 1] - pts[k])

    s_goal = _before_the_fold(pts, cum, r, min(distance, total), fold, spur)
    g = at(s_goal)
    if visible is None:
        return g, along
    s_ = s_goal
    while s_ > min(lead, s_goal) + 1e-9 and not visible(r, g):
        s_ = max(min(lead, s_goal), s_ - step)
        g = at(s_)
    return g, along


def _before_the_fold(pts: np.ndarray, cum: np.ndarray, robot: np.ndarray, s_end: float, fold: float,
                     spur: float, step: float = 0.1) -> float:
    """Arc length (along the polyline ``pts`` with cumulative lengths ``cum``) of the farthest point
    (straight line from ``robot``) before the path, once at least ``spur`` metres away, first comes
    back towards the robot by more than ``fold`` metres; ``s_end`` when it never does."""
    if fold <= 0 or s_end <= 0:
        return s_end
    s = np.append(np.arange(0.0, s_end, step), s_end)
    d = np.hypot(np.interp(s, cum, pts[:, 0]) - robot[0], np.interp(s, cum, pts[:, 1]) - robot[1])
    peak = np.maximum.accumulate(d)
    back = np.flatnonzero((d < peak - fold) & (peak >= spur))
    if back.size == 0:
        return s_end
    k = int(back[0])
    return float(s[int(np.argmax(d[:k]))])
