"""Hot pixels that lie on the view's dominant plane: a thing has volume, a wall does not.

Why: with the learned encoder, the judge's false "yes" of the full-size indoor missions came from
a wall 0.5–1.1 m ahead that filled the view (session 10: tuning seed 3 and report seeds 8, 9):
a patch of its texture read as "cushion" at 3–5 % of the view. Relevance and the nearest class
both said cushion; the depth says otherwise — every hot pixel lies on the plane that holds the
whole frame. An object (cushion, chair, plant) stands out of the surface it is on by
centimetres at least, so hot pixels within a small distance of the dominant plane are not
evidence for a task that names things — when the rest of that plane is not hot: the front of a
refrigerator that fills the view is a plane too, and all of it is the target. Tasks that name a
surface (floor, rug, road, parking lot, …: ``vocabulary.SURFACE_CLASSES``) skip the check.

Plain numpy; RANSAC with a fixed seed, so a frame always gives the same answer.
"""
from __future__ import annotations

import numpy as np


def plane_distance(points: np.ndarray, iterations: int = 64, inlier_m: float = 0.02, max_points: int = 2000,
                   seed: int = 0) -> tuple[np.ndarray, float]:
    """Distance (m) of each point (N×3, camera frame) to the dominant plane, and the share of
    points within ``inlier_m`` of it. RANSAC over triples, refitted by least squares on its inliers."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    n = len(p)
    if n < 3:
        return np.full(n, np.inf), 0.0
    rng = np.random.default_rng(seed)
    sample = p if n <= max_points else p[rng.choice(n, max_points, replace=False)]
    best_share, best = -1.0, None
    for _ in range(iterations):
        a, b, c = sample[rng.choice(len(sample), 3, replace=False)]
        normal = np.cross(b - a, c - a)
        norm = np.linalg.norm(normal)
        if norm < 1e-9:
            continue
        normal /= norm
        share = float(np.mean(np.abs((sample - a) @ normal) <= inlier_m))
        if share > best_share:
            best_share, best = share, (normal, a)
    if best is None:
        return np.full(n, np.inf), 0.0
    normal, a = best
    inl = sample[np.abs((sample - a) @ normal) <= inlier_m]
    if len(inl) >= 3:                        # least-squares refit: the normal is the smallest singular vector
        centre = inl.mean(0)
        normal = np.linalg.svd(inl - centre, full_matrices=False)[2][-1]
        a = centre
    dist = np.abs((p - a) @ normal)
    return dist, float(np.mean(dist <= inlier_m))


def on_dominant_plane(points: np.ndarray, hot: np.ndarray, relief_m: float = 0.03, min_support: float = 0.5,
                      max_hot_share: float = 0.5) -> np.ndarray:
    """Of the in-range points (N×3) and their hot mask (N), the hot ones lying within ``relief_m``
    of a plane that holds at least ``min_support`` of all the points, when at most
    ``max_hot_share`` of that plane's points are hot: a patch on a surface that is otherwise
    something else. All False when no plane dominates (a cluttered view has no surface to explain
    the hot pixels away) or when the plane is mostly hot (the front of a refrigerator filling the
    view is the target, not a patch on it)."""
    hot = np.asarray(hot, bool)
    out = np.zeros(len(hot), bool)
    if not hot.any():
        return out
    dist, support = plane_distance(points)
    on = dist <= relief_m
    if support < min_support or hot[on].mean() > max_hot_share:
        return out
    return hot & on
