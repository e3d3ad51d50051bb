"""The judge's relevance gate: score the pixels of a frame that lie within range.

Plain numpy: features (H'×W'×d compressed) and depth (H×W) of the same frame -> a relevance
map at feature resolution, masked beyond ``max_depth`` and where depth is missing.

With the camera's ``intrinsics`` (fx, fy, cx, cy in image pixels) the range test is on the
distance from the camera along each pixel's ray, ``depth·|K⁻¹(u, v, 1)|``, rather than on the z
depth: at the edge of a 75° view a pixel of depth 3 m is 3.8 m away, and "the target is this close"
is what a task judge must mean (a mission counts a "yes" only within a radius of the target).

``named_classes`` (indices into the task's vocabulary, ``relevance.task_classes``, computed once per
task by the judge): a pixel is hot only if, besides scoring above the threshold, the vocabulary class
it is most similar to is among them. Relevance alone is one number: a feature halfway between two things
can clear the threshold for a task that names neither — with the learned encoder, the foot of a
wall read as a kitchen counter scored 0.85 for "find a chair" and ended three honest missions with
a false "yes" within 3 s.

``flat_relief_m`` (> 0, with intrinsics): hot pixels within that distance of the plane that holds
most of the in-range view are not hot (:mod:`.flatness`: a thing stands out of the surface it is
on; a wall's texture read as a cushion does not).

``look_depth`` (> ``max_depth``): the pixels between the two ranges are scored too, and
``beyond_peak`` is the best of them. A view whose best match lies beyond the range has not
reached the target yet: a cushion on a couch scores above the couch, and a judge that takes the
couch at 1.2 m for the cushion 1.5 m behind it says "yes" outside the target region (three of
ten tuning missions in session 9 ended that way).  With ``intrinsics``, ``beyond_point`` is where
that best match is (camera frame): the judge tells the planner, which takes the robot closer
(:mod:`operators.planner.sightings`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from operators.common.relevance import TaskSpace, nearest_class, relevance

from .flatness import on_dominant_plane


@dataclass
class GateResult:
    score: float            # high quantile of the in-range relevance
    hot_fraction: float     # fraction of in-range pixels above the threshold
    valid_fraction: float   # fraction of pixels within range
    peak_uv: tuple[int, int]  # image pixel (u, v) of the best-scoring in-range cell
    peak_depth: float
    rel: np.ndarray         # H'×W' relevance, NaN where masked
    peak: float = float("-inf")         # best relevance in range
    beyond_peak: float = float("-inf")  # best relevance between max_depth and look_depth
    look: np.ndarray | None = None      # H'×W' relevance out to look_depth (in range and beyond), NaN elsewhere
    flat_fraction: float = 0.0          # of the in-range pixels above threshold, the share left out as lying
                                        # on the view's dominant plane (flat_relief_m)
    beyond_point: np.ndarray | None = None  # camera-frame xyz of the best cell beyond range (with intrinsics)
    beyond_rc: tuple[int, int] | None = None  # ... and its (row, column) in the feature grid

    def best_is_beyond(self, margin: float) -> bool:
        """True when something out of range matches the task better than anything in range
        (by more than ``margin``): the view's best match has not been reached yet."""
        return self.beyond_peak > self.peak + margin


def sample_pixels(shape: tuple[int, int], image_shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Image rows and columns that the feature grid's cells (``shape``) sample: their centres."""
    h, w = image_shape
    fh, fw = shape
    rows = (np.arange(fh) * h / fh + h / fh / 2).astype(int).clip(0, h - 1)
    cols = (np.arange(fw) * w / fw + w / fw / 2).astype(int).clip(0, w - 1)
    return rows, cols


def downsample_depth(depth: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resample of a depth image to the feature grid."""
    rows, cols = sample_pixels(shape, depth.shape[:2])
    return depth[np.ix_(rows, cols)]


def ray_factor(shape: tuple[int, int], image_shape: tuple[int, int],
               intrinsics: tuple[float, float, float, float]) -> np.ndarray:
    """|K⁻¹(u, v, 1)| at the image pixels that :func:`downsample_depth` samples for ``shape``:
    range = depth × factor."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    if fx <= 0 or fy <= 0:
        raise ValueError(f"focal lengths must be > 0, got fx={fx}, fy={fy}")
    rows, cols = sample_pixels(shape, image_shape)
    x = (cols - cx) / fx
    y = (rows - cy) / fy
    return np.sqrt(1.0 + x[None, :] ** 2 + y[:, None] ** 2).astype(np.float32)


def cell_points(z: np.ndarray, image_shape: tuple[int, int], intrinsics: tuple[float, float, float, float]) -> np.ndarray:
    """H'×W'×3 camera-frame points of the feature cells from their z depth (H'×W', the image
    pixels :func:`sample_pixels` picks)."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    rows, cols = sample_pixels(z.shape, image_shape)
    x = (cols[None, :] - cx) / fx * z
    y = (rows[:, None] - cy) / fy * z
    return np.stack([x, y, z], -1)


def gate(features: np.ndarray, depth: np.ndarray, task: TaskSpace, *, threshold: float,
         max_depth: float = 5.0, mode: str = "pairwise", quantile: float = 0.98,
         intrinsics: tuple[float, float, float, float] | None = None,
         named_classes: np.ndarray | None = None, look_depth: float = 0.0,
         flat_relief_m: float = 0.0) -> GateResult:
    fh, fw, _ = features.shape
    z = downsample_depth(np.asarray(depth, np.float32), (fh, fw))
    d = z
    if intrinsics is not None:
        d = z * ray_factor((fh, fw), np.asarray(depth).shape[:2], intrinsics)     # ray length
    valid = (d > 0.05) & (d <= max_depth)
    beyond = (d > max_depth) & (d <= look_depth)
    scored = valid | beyond
    rel = np.full((fh, fw), np.nan, np.float32)
    named = np.ones((fh, fw), bool)          # the pixel's nearest class is one the task names
    if scored.any():
        rel[scored] = relevance(np.asarray(features, np.float32)[scored], task, mode=mode)
        if named_classes is not None and valid.any():
            named[valid] = np.isin(nearest_class(np.asarray(features, np.float32)[valid], task), named_classes)
    flat = np.zeros((fh, fw), bool)         # hot, but on the view's dominant plane (judge/flatness.py)
    if flat_relief_m > 0 and intrinsics is not None and valid.any():
        hot = valid & (np.nan_to_num(rel, nan=-np.inf) > threshold) & named
        if hot.any():
            pts = cell_points(z, np.asarray(depth).shape[:2], intrinsics)[valid]
            flat[valid] = on_dominant_plane(pts, hot[valid], flat_relief_m)
    beyond_peak, beyond_point, beyond_rc = float("-inf"), None, None
    if beyond.any():
        kb = int(np.nanargmax(np.where(beyond, rel, -np.inf)))
        beyond_peak, beyond_rc = float(rel.flat[kb]), divmod(kb, fw)
        if intrinsics is not None:
            beyond_point = cell_points(z, np.asarray(depth).shape[:2], intrinsics)[beyond_rc].astype(np.float64)
    look = rel.copy() if beyond.any() else rel
    rel[beyond] = np.nan                     # the returned map is the range's only
    n_valid = int(valid.sum())
    if n_valid == 0:
        return GateResult(0.0, 0.0, 0.0, (0, 0), 0.0, rel, beyond_peak=beyond_peak, look=look,
                          beyond_point=beyond_point, beyond_rc=beyond_rc)
    vals = rel[valid]
    above = (vals > threshold) & named[valid]
    k = int(np.nanargmax(np.where(valid, rel, -np.inf)))
    r, c = divmod(k, fw)
    h, w = depth.shape
    return GateResult(
        score=float(np.quantile(vals, quantile)),
        hot_fraction=float((above & ~flat[valid]).mean()),
        valid_fraction=n_valid / valid.size,
        peak_uv=(int((c + 0.5) * w / fw), int((r + 0.5) * h / fh)),
        peak_depth=float(d[r, c]),
        rel=rel,
        peak=float(rel[r, c]),
        beyond_peak=beyond_peak,
        look=look,
        flat_fraction=float(flat[valid].sum() / max(1, above.sum())),
        beyond_point=beyond_point,
        beyond_rc=beyond_rc,
    )
