"""A tiny analytic z-up world for mapper tests: a 10 m × 10 m room (floor z = 0, four walls)
with one box on the floor, ray-cast exactly (numpy), checkerboard colours and a fixed random
24-d feature per surface."""
from __future__ import annotations

import numpy as np

from operators.common.camera import PinholeCamera

SURFACES = ("floor", "wall_x+", "wall_x-", "wall_y+", "wall_y-", "box")
BASE = np.array([[0.55, 0.45, 0.35], [0.8, 0.8, 0.7], [0.7, 0.75, 0.85], [0.6, 0.8, 0.6], [0.85, 0.7, 0.7],
                 [0.9, 0.3, 0.2]])
FEATS = np.random.default_rng(7).normal(size=(len(SURFACES), 24)).astype(np.float32) * 0.3
BOX = (np.array([1.5, -0.5, 0.0]), np.array([2.5, 0.5, 1.0]))


def camera(width: int = 64, height: int = 48, fov_deg: float = 70.0) -> PinholeCamera:
    f = float(0.5 * width / np.tan(np.radians(fov_deg) / 2))
    return PinholeCamera(f, f, (width - 1) / 2, (height - 1) / 2, width, height)


def pose(x: float, y: float, yaw: float, z: float = 1.0) -> np.ndarray:
    """T_wc of a level OpenCV camera at (x, y, z) looking along yaw (world z-up)."""
    f = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    r = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    d = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.stack([r, d, f], 1)
    T[:3, 3] = [x, y, z]
    return T


def render(T_wc: np.ndarray, cam: PinholeCamera, room: float = 5.0):
    """rgb uint8 H×W×3, depth float32 (z along the camera axis), label int H×W, features H×W×24."""
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(np.float64)
    dc = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], -1)   # t = z depth
    dw = dc @ T_wc[:3, :3].T
    o = T_wc[:3, 3]
    best = np.full(u.shape, np.inf)
    lab = np.full(u.shape, -1)
    planes = [(2, 0.0, 0), (0, room, 1), (0, -room, 2), (1, room, 3), (1, -room, 4)]
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, val, li in planes:
            t = (val - o[axis]) / dw[..., axis]
            ok = (t > 1e-6) & (t < best)
            best = np.where(ok, t, best)
            lab = np.where(ok, li, lab)
        lo, hi = BOX
        t0 = (lo - o) / dw
        t1 = (hi - o) / dw
        tn = np.nanmax(np.minimum(t0, t1), -1)
        tf = np.nanmin(np.maximum(t0, t1), -1)
        hit = (tn <= tf) & (tn > 1e-6) & (tn < best)
        best = np.where(hit, tn, best)
        lab = np.where(hit, 5, lab)
    p = o + dw * best[..., None]
    check = ((np.floor(p[..., 0] * 2) + np.floor(p[..., 1] * 2) + np.floor(p[..., 2] * 2)) % 2)[..., None]
    rgb = BASE[np.clip(lab, 0, 5)] * (0.75 + 0.25 * check)
    depth = np.where(np.isfinite(best), best, 0.0).astype(np.float32)
    return (rgb * 255).astype(np.uint8), depth, lab, FEATS[np.clip(lab, 0, 5)]
