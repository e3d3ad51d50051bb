"""Chance-constrained collision checking against a Gaussian map (paper, "Hierarchical Planning").

Model.  A robot at ``x`` (radius ``r0``) collides with Gaussian ``i`` (mean ``x_i``, isotropic std
``sigma_i``) when ``||Z|| <= c * r0`` for ``Z ~ N(x_i - x, (sigma_i^2 + r0^2) I_3)``.  With
``s = sqrt(sigma_i^2 + r0^2)``, ``lam = ||x_i - x|| / s`` and ``a = c r0 / s`` that probability is the
CDF of a non-central chi distribution with 3 degrees of freedom, which has a closed form:

    P_i = Phi(a - lam) - Phi(-a - lam) - (phi(a - lam) - phi(a + lam)) / lam

The first two terms are the paper's expression ``P(|Z_std - lam| <= a)`` (the probability along the
direction of the mean only); the last term is >= 0, so the paper's expression is an upper bound of
the exact probability.  We use the paper's expression where the paper does (the bound that gives
r*, :func:`collision_radius`) and the exact one for the per-Gaussian check.

Ground robot.  Obstacles are the Gaussians whose centre lies in a height band above the floor
(floor Gaussians are not obstacles).  The robot is a vertical body, so the distance that enters the
model is the horizontal one: the mean of ``Z`` is ``(x_i - x)`` projected on the ground plane.
That makes the index two-dimensional.

Check.  A point is safe when every obstacle Gaussian within ``r*`` has ``P_i <= delta`` (mode
``max``, the default), or when their sum is (mode ``sum``, the union bound).  Beyond ``r*`` the
union bound of the paper keeps the total below ``delta``.  Because ``P_i`` falls with distance, in
mode ``max`` a Gaussian can only fail the check inside its *safe distance* ``R(sigma_i)``
(:func:`safe_distance`), so the index only needs a ball query of radius ``min(r*, max_i R_i)``.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import ndtr

MODES = ("max", "sum")
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_LAM_EPS = 1e-6     # below this the closed form cancels badly; the limit lam -> 0 is smooth


def _phi(x: np.ndarray) -> np.ndarray:
    return _INV_SQRT_2PI * np.exp(-0.5 * x * x)


def collision_probability(dist: np.ndarray | float, sigma: np.ndarray | float, r0: float,
                          c: float) -> np.ndarray:
    """Exact ``P(||Z|| <= c r0)``, ``Z ~ N(mu, (sigma^2 + r0^2) I_3)``, ``||mu|| = dist`` (metres)."""
    _check_robot(r0, c)
    d = np.asarray(dist, np.float64)
    s = np.sqrt(np.asarray(sigma, np.float64) ** 2 + r0 * r0)
    lam = np.maximum(d / s, _LAM_EPS)
    a = c * r0 / s
    p = ndtr(a - lam) - ndtr(-a - lam) - (_phi(a - lam) - _phi(a + lam)) / lam
    return np.clip(p, 0.0, 1.0)


def paper_bound_probability(dist: np.ndarray | float, sigma: np.ndarray | float, r0: float,
                            c: float) -> np.ndarray:
    """The paper's ``P(|Z_std - dist/s| <= c r0 / s)``, an upper bound of :func:`collision_probability`."""
    _check_robot(r0, c)
    d = np.asarray(dist, np.float64)
    s = np.sqrt(np.asarray(sigma, np.float64) ** 2 + r0 * r0)
    a = c * r0 / s
    return ndtr(a - d / s) - ndtr(-a - d / s)


def union_bound(r: float, n: int, rho: float, r0: float, c: float, sigma_avg: float) -> float:
    """Right-hand side of the paper's bound: ``(n - 4/3 pi r^3 rho)^+ * P(|Z_std - r/s| <= c r0/s)``."""
    far = max(0.0, n - 4.0 / 3.0 * math.pi * r ** 3 * rho)
    return far * float(paper_bound_probability(r, sigma_avg, r0, c))


def collision_radius(n: int, rho: float, r0: float, c: float, sigma_avg: float, delta: float,
                     tol: float = 1e-6) -> float:
    """Smallest ``r*`` (metres) with ``union_bound(r*) <= delta``, by bisection.

    ``union_bound`` is non-increasing in ``r`` (both factors are), and it is 0 once the ball of
    radius ``(3 n / (4 pi rho))^(1/3)`` holds all ``n`` Gaussians, which brackets the root.
    """
    if n < 0 or not math.isfinite(n):
        raise ValueError(f"n must be a non-negative count, got {n}")
    if not rho > 0:
        raise ValueError(f"rho (Gaussians per m^3) must be > 0, got {rho}")
    if sigma_avg < 0:
        raise ValueError(f"sigma_avg must be >= 0, got {sigma_avg}")
    if not 0 < delta < 1:
        raise ValueError(f"delta must lie in (0, 1), got {delta}")
    _check_robot(r0, c)
    if union_bound(0.0, n, rho, r0, c, sigma_avg) <= delta:
        return 0.0
    lo, hi = 0.0, (3.0 * n / (4.0 * math.pi * rho)) ** (1.0 / 3.0)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if union_bound(mid, n, rho, r0, c, sigma_avg) <= delta:
            hi = mid
        else:
            lo = mid
    return hi


def check_radius(sigma: np.ndarray, rho: float, r0: float, c: float, delta: float) -> float:
    """r* for a map with these Gaussian sigmas: the paper's bound with ``n = len(sigma)`` and
    ``sigma_avg = mean(sigma)``, but never below the largest per-Gaussian safe distance.

    The bound counts ``n - 4/3 pi r^3 rho`` Gaussians beyond r, i.e. it assumes the density rho
    right around the robot; in a small or lumpy map that count is too low and r* too small (42
    Gaussians at rho = 1250 give r* = 0.2 m), which would drop a Gaussian that fails on its own."""
    sig = np.asarray(sigma, np.float64).reshape(-1)
    if sig.size == 0:
        return 0.0
    r = collision_radius(int(sig.size), rho, r0, c, float(sig.mean()), delta)
    return max(r, float(safe_distance(sig.max(), r0, c, delta)))


def safe_distance(sigma: np.ndarray | float, r0: float, c: float, delta: float,
                  tol: float = 1e-5) -> np.ndarray:
    """Distance beyond which one Gaussian's exact collision probability is <= delta (vectorised).

    Conservative: the returned value is at or above the true root (the upper end of the bracket).
    """
    if not 0 < delta < 1:
        raise ValueError(f"delta must lie in (0, 1), got {delta}")
    sig = np.atleast_1d(np.asarray(sigma, np.float64))
    s = np.sqrt(sig ** 2 + r0 * r0)
    lo = np.zeros_like(sig)
    # P <= delta certainly once the ball around the mean misses c r0 by 9 std
    hi = c * r0 + 9.0 * s
    ok0 = collision_probability(lo, sig, r0, c) <= delta
    while np.max(hi - lo) > tol:
        mid = 0.5 * (lo + hi)
        safe = collision_probability(mid, sig, r0, c) <= delta
        hi = np.where(safe, mid, hi)
        lo = np.where(safe, lo, mid)
    out = np.where(ok0, 0.0, hi)
    return out if np.ndim(sigma) else out.reshape(())


def _check_robot(r0: float, c: float) -> None:
    if not r0 > 0:
        raise ValueError(f"robot radius r0 must be > 0, got {r0}")
    if not c > 0:
        raise ValueError(f"inflation c must be > 0, got {c}")


# ---------------------------------------------------------------- obstacles and the index

@dataclass(frozen=True)
class CollisionModel:
    """Parameters of the chance constraint and of what counts as an obstacle."""

    r0: float = 0.7
    c: float = 1.5
    delta: float = 1e-3
    r_star: float = 5.0
    mode: str = "max"
    z_min: float = 0.1            # obstacle height band (floor at z = 0)
    z_max: float = 1.5
    min_opacity: float = 0.0

    def __post_init__(self) -> None:
        _check_robot(self.r0, self.c)
        if not 0 < self.delta < 1:
            raise ValueError(f"delta must lie in (0, 1), got {self.delta}")
        if self.mode not in MODES:
            raise ValueError(f"unknown collision mode {self.mode!r} (one of {', '.join(MODES)})")
        if not self.r_star > 0:
            raise ValueError(f"r_star must be > 0, got {self.r_star}")
        if self.z_max <= self.z_min:
            raise ValueError(f"empty obstacle height band [{self.z_min}, {self.z_max}]")


def select_obstacles(positions: np.ndarray, sigma: np.ndarray, opacity: np.ndarray | None,
                     model: CollisionModel) -> tuple[np.ndarray, np.ndarray]:
    """Ground-plane positions (M×2 float64) and sigmas (M) of the Gaussians that are obstacles."""
    pos = np.asarray(positions)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must be N×3, got shape {pos.shape}")
    sig = np.asarray(sigma).reshape(-1)
    if sig.shape[0] != pos.shape[0]:
        raise ValueError(f"sigma has {sig.shape[0]} entries for {pos.shape[0]} positions")
    keep = (pos[:, 2] >= model.z_min) & (pos[:, 2] <= model.z_max)
    if opacity is not None and model.min_opacity > 0:
        op = np.asarray(opacity).reshape(-1)
        if op.shape[0] != pos.shape[0]:
            raise ValueError(f"opacity has {op.shape[0]} entries for {pos.shape[0]} positions")
        keep &= op >= model.min_opacity
    return np.ascontiguousarray(pos[keep, :2], np.float64), np.ascontiguousarray(sig[keep], np.float64)


class GaussianIndex:
    """Obstacle Gaussians in a 2-D k-d tree, built once per local-map update.

    ``risk(points)`` gives, for each query point, the max (mode ``max``) or summed (mode ``sum``)
    collision probability over the obstacles within the query radius; ``safe(points)`` compares it
    with ``delta``.  Query cost grows with the number of Gaussians *near* the points, and only
    logarithmically with the map size.
    """

    def __init__(self, xy: np.ndarray, sigma: np.ndarray, model: CollisionModel, k_near: int = 32) -> None:
        self.model = model
        self.k_near = int(k_near)
        self.xy = np.asarray(xy, np.float64).reshape(-1, 2)
        self.sigma = np.asarray(sigma, np.float64).reshape(-1)
        if self.sigma.shape[0] != self.xy.shape[0]:
            raise ValueError("xy and sigma lengths differ")
        self.n = self.xy.shape[0]
        self.tree = cKDTree(self.xy, balanced_tree=False, compact_nodes=False) if self.n else None
        if self.n and model.mode == "max":
            # safe_distance grows with sigma, so the largest sigma bounds every Gaussian's radius
            self.reach = min(model.r_star, float(safe_distance(self.sigma.max(), model.r0, model.c, model.delta)))
        else:
            self.reach = model.r_star

    @classmethod
    def from_gaussians(cls, positions: np.ndarray, sigma: np.ndarray, opacity: np.ndarray | None,
                       model: CollisionModel) -> "GaussianIndex":
        xy, sig = select_obstacles(positions, sigma, opacity, model)
        return cls(xy, sig, model)

    def risk(self, points: np.ndarray) -> np.ndarray:
        """Collision risk (max or summed probability) at each point (…×2 or …×3, z ignored).

        Exact for every Gaussian within the query radius; in mode ``max`` Gaussians between the
        query radius and r* have probability <= delta and are left out (they cannot fail the check).
        """
        return self._eval(points, decide_only=False)

    def safe(self, points: np.ndarray) -> np.ndarray:
        """True where the chance constraint holds (risk <= delta)."""
        pts = np.asarray(points, np.float64)
        return self._eval(pts, decide_only=True) <= self.model.delta

    def _eval(self, points: np.ndarray, decide_only: bool) -> np.ndarray:
        pts = np.asarray(points, np.float64)
        shape = pts.shape[:-1]
        pts = pts.reshape(-1, pts.shape[-1])[:, :2]
        out = np.zeros(pts.shape[0])
        if self.tree is None or pts.shape[0] == 0 or self.reach <= 0:
            return out.reshape(shape)
        k = min(self.k_near, self.n)
        # k nearest within reach in one vectorised call; most points of a candidate trajectory
        # have none at all
        d, i = self.tree.query(pts, k=k, distance_upper_bound=self.reach)
        d = d.reshape(len(pts), k)
        i = i.reshape(len(pts), k)
        found = np.isfinite(d)
        rows = np.flatnonzero(found[:, 0])
        if rows.size == 0:
            return out.reshape(shape)
        dd, ii, ff = d[rows], i[rows], found[rows]
        p = np.zeros(dd.shape)
        p[ff] = collision_probability(dd[ff], self.sigma[ii[ff]], self.model.r0, self.model.c)
        agg = p.max(axis=1) if self.model.mode == "max" else p.sum(axis=1)
        out[rows] = agg
        # rows with k neighbours may have more: finish them exactly, unless already decided
        sat = ff[:, -1]
        if decide_only:
            sat &= agg <= self.model.delta
        more = rows[sat]
        if more.size:
            out[more] = self._ball(pts[more])
        return out.reshape(shape)

    def _ball(self, pts: np.ndarray) -> np.ndarray:
        lists = self.tree.query_ball_point(pts, self.reach, return_sorted=False)
        lens = np.fromiter((len(x) for x in lists), np.int64, len(lists))
        idx = np.fromiter(itertools.chain.from_iterable(lists), np.int64, int(lens.sum()))
        owner = np.repeat(np.arange(len(pts)), lens)
        dist = np.linalg.norm(self.xy[idx] - pts[owner], axis=1)
        p = collision_probability(dist, self.sigma[idx], self.model.r0, self.model.c)
        agg = np.zeros(len(pts))
        if self.model.mode == "max":
            np.maximum.at(agg, owner, p)
        else:
            np.add.at(agg, owner, p)
        return agg


def brute_force_risk(points: np.ndarray, xy, sigma, model: CollisionModel, reach: float | None = None,
                     chunk: int = 1 << 22, device: str = "cpu", dtype=None) -> np.ndarray:
    """Reference check with torch, no spatial index: the distance from every point to every
    obstacle Gaussian, then the exact probability where it is within ``reach`` (default r*; the
    index's query radius gives the same answer to ``<= delta`` in mode ``max``).  Default float64;
    ``xy``/``sigma`` may already be torch tensors (a benchmark leaves them on the device)."""
    import torch

    dt = dtype or torch.float64
    pts = torch.as_tensor(np.asarray(points, np.float64).reshape(-1, np.shape(points)[-1])[:, :2], device=device).to(dt)
    g = torch.as_tensor(xy, device=device).reshape(-1, 2).to(dt)
    sig = torch.as_tensor(sigma, device=device).reshape(-1).to(dt)
    out = torch.zeros(pts.shape[0], dtype=dt, device=device)
    if g.shape[0] == 0:
        return out.cpu().numpy().astype(np.float64)
    cut = float(model.r_star if reach is None else min(reach, model.r_star))
    step = max(1, chunk // max(1, pts.shape[0]))
    r0, c = model.r0, model.c
    for s0 in range(0, g.shape[0], step):
        d = torch.cdist(pts, g[s0:s0 + step])                      # P×G
        pi, gi = torch.nonzero(d <= cut, as_tuple=True)
        if pi.numel() == 0:
            continue
        dd = d[pi, gi]
        ss = sig[s0:s0 + step][gi]
        s = torch.sqrt(ss * ss + r0 * r0)
        lam = torch.clamp(dd / s, min=_LAM_EPS)
        a = c * r0 / s
        p = _ndtr_t(a - lam) - _ndtr_t(-a - lam) - (_phi_t(a - lam) - _phi_t(a + lam)) / lam
        p = torch.clamp(p, 0.0, 1.0)
        if model.mode == "max":
            out.scatter_reduce_(0, pi, p, reduce="amax")
        else:
            out.index_add_(0, pi, p)
    return out.cpu().numpy().astype(np.float64)


def _ndtr_t(x):
    import torch
    return 0.5 * torch.erfc(-x / math.sqrt(2.0))


def _phi_t(x):
    import torch
    return _INV_SQRT_2PI * torch.exp(-0.5 * x * x)
