"""Stereo-like depth from a clean rendered depth image: what a stereo camera would report.

A stereo camera measures disparity ``d = f·b / z`` (focal length ``f`` in pixels, baseline ``b``)
with a roughly constant matching error ``σ_d`` in pixels, so the depth error grows with the
square of the range: ``σ_z ≈ z² σ_d / (f b)``. Block matching finds nothing where the image has
no texture and gives no reliable value where a window straddles a depth edge. The model here:

- noise: disparity + N(0, σ_d), back to depth — σ_z ∝ z² (0.15 px on a 12 cm baseline: 6 mm at
  1 m, 15 cm at 5 m for the 320×240, 60° camera; ZED-class stereo heads quote ~1 % at 1-2 m);
- holes on low-texture surfaces: pixels whose ``window``×``window`` neighbourhood in the grey
  image varies by less than ``texture_min`` grey levels (of 255);
- holes at object edges: pixels within ``edge_px`` of a depth jump larger than ``edge_rel``·z;
- nothing outside [``min_depth``, ``max_depth``] (0 = no depth, as the sim already reports).

With the defaults, over a 150 s drive in the seed-6 worlds (320×240), the texture test blanks
about 37 % of the valid pixels indoors (plain rendered walls and floors) and 17 % outdoors; edges
add 1–2 %. Plain numpy, seeded by the caller's generator, so a run repeats exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class StereoDepthParams:
    baseline_m: float = 0.12          # ZED 2 class stereo baseline
    disparity_std_px: float = 0.15    # sub-pixel matching error (typical SGM/learned matchers: 0.1–0.3 px)
    min_depth: float = 0.3            # closer than this the views do not overlap
    texture_min: float = 1.0          # grey-level std (0..255) below which matching fails
    window: int = 11                  # matching (aggregation) window, pixels, for the texture test
    edge_rel: float = 0.05            # a depth jump above 5 % of the range is an edge
    edge_px: int = 1                  # holes this many pixels either side of an edge

    def check(self) -> None:
        if self.baseline_m <= 0 or self.disparity_std_px < 0 or self.min_depth < 0:
            raise ValueError("stereo depth: baseline_m must be > 0, disparity_std_px and min_depth >= 0")
        if self.window < 1 or self.edge_px < 0 or self.edge_rel <= 0 or self.texture_min < 0:
            raise ValueError("stereo depth: window >= 1, edge_px >= 0, edge_rel > 0 and texture_min >= 0 required")


def depth_std(z: np.ndarray | float, fx: float, p: StereoDepthParams) -> np.ndarray | float:
    """The model's 1-σ depth error (m) at range ``z``: z² σ_d / (f b)."""
    return np.asarray(z) ** 2 * p.disparity_std_px / (fx * p.baseline_m)


def low_texture(rgb: np.ndarray, p: StereoDepthParams) -> np.ndarray:
    """Pixels whose matching window has (almost) no intensity variation."""
    grey = rgb[..., :3].astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    mean = ndimage.uniform_filter(grey, p.window, mode="nearest")
    sq = ndimage.uniform_filter(grey * grey, p.window, mode="nearest")
    std = np.sqrt(np.maximum(sq - mean * mean, 0.0))
    return std < p.texture_min


def depth_edges(depth: np.ndarray, p: StereoDepthParams) -> np.ndarray:
    """Pixels within ``edge_px`` of a jump in depth (or of the border of valid depth)."""
    z = depth.astype(np.float32)
    valid = z > 0
    jump = np.zeros(z.shape, bool)
    for axis in (0, 1):
        a = np.take(z, range(0, z.shape[axis] - 1), axis=axis)
        b = np.take(z, range(1, z.shape[axis]), axis=axis)
        near = np.minimum(a, b)
        e = (np.abs(a - b) > p.edge_rel * np.maximum(near, 1e-3)) & (near > 0)
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        e0 = np.pad(e, pad)
        pad[axis] = (1, 0)
        e1 = np.pad(e, pad)
        jump |= e0 | e1
    jump &= valid
    if p.edge_px > 1:
        jump = ndimage.binary_dilation(jump, iterations=p.edge_px - 1)
    return jump if p.edge_px > 0 else np.zeros_like(jump)


def stereo_depth(depth: np.ndarray, rgb: np.ndarray, fx: float, max_depth: float, p: StereoDepthParams,
                 rng: np.random.Generator) -> np.ndarray:
    """A stereo-like copy of ``depth`` (float32, metres, 0 = none)."""
    z = np.asarray(depth, np.float32)
    if z.shape != rgb.shape[:2]:
        raise ValueError(f"stereo depth: depth {z.shape} and rgb {rgb.shape[:2]} differ in size")
    fb = fx * p.baseline_m
    valid = z > 0
    disp = np.where(valid, fb / np.maximum(z, 1e-6), 0.0)
    disp = disp + rng.normal(0.0, p.disparity_std_px, z.shape) * valid
    out = np.where(disp > 1e-6, fb / np.maximum(disp, 1e-6), 0.0).astype(np.float32)
    holes = ~valid | (disp <= 1e-6) | low_texture(rgb, p) | depth_edges(z, p)
    holes |= (out < p.min_depth) | (out > max_depth)
    out[holes] = 0.0
    return out
