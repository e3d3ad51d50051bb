"""From ATLAS messages to Rerun entities. No zenoh here: the live operator and the offline
MCAP converter both drive a :class:`RerunLogger`.

Entity layout (world frame z up, metres)::

    world/camera                  Transform3D (T_wc from the RGB-D pose)
    world/camera/image            Pinhole + rgb (Image) + depth (DepthImage)
    world/robot                   Transform3D of the base; world/trajectory/robot the path so far
    world/map/gaussians           Points3D: subsampled Gaussians, colour, radius = sigma
    world/map/submaps             Points3D: submap anchors (+ world/map/submap_graph edges)
    world/regions                 Points3D: region nodes coloured by task relevance (blue low, red high)
    world/plan/reference_path     LineStrips3D from the global planner
    world/plan/local_trajectory   LineStrips3D of the chosen motion primitive
    world/plan/local_relevance    Points3D: relevance grid around the robot
    verdict                       TextDocument; log/verdict TextLog
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from operators.common.geometry import yaw_quat
import rerun as rr

from operators.msgs import (RGBD, LocalMap, LocalRelevance, Odometry, Path, RegionGraph,
                            SubmapSummary, Trajectory, Verdict)

WALL_CLOCK_NS = 10**17   # stamps above this are wall-clock times (epoch), below: sim time


def relevance_colors(score: np.ndarray) -> np.ndarray:
    """Blue (low) -> cyan -> yellow -> red (high) for scores scaled to [0, 1] over their range;
    NaN is grey."""
    s = np.asarray(score, dtype=np.float64)
    out = np.full(s.shape + (3,), 128, np.uint8)
    ok = np.isfinite(s)
    if not ok.any():
        return out
    lo, hi = float(s[ok].min()), float(s[ok].max())
    t = (s[ok] - lo) / (hi - lo) if hi > lo else np.full(int(ok.sum()), 0.5)
    stops = np.array([[0, 0, 255], [0, 255, 255], [255, 255, 0], [255, 0, 0]], np.float64)
    x = t * (len(stops) - 1)
    i = np.clip(np.floor(x).astype(int), 0, len(stops) - 2)
    f = (x - i)[:, None]
    out[ok] = np.round(stops[i] * (1 - f) + stops[i + 1] * f).astype(np.uint8)
    return out


def feature_colors(features: np.ndarray) -> np.ndarray:
    """Colours from the first three feature dimensions, each scaled over its range (a cheap
    false-colour view of the language features when the map has no RGB)."""
    f = np.asarray(features, dtype=np.float32)
    if f.ndim != 2 or f.shape[0] == 0:
        return np.zeros((0, 3), np.uint8)
    f = f[:, :3] if f.shape[1] >= 3 else np.pad(f, ((0, 0), (0, 3 - f.shape[1])))
    lo, hi = f.min(0), f.max(0)
    return np.round((f - lo) / np.where(hi > lo, hi - lo, 1.0) * 255).astype(np.uint8)


def region_relevance(regions: list) -> np.ndarray:
    """Task relevance of each region node: the mean leaf relevance under it (``score`` sums the
    children's, so it grows with their number); graphs without mean scores fall back to ``score``."""
    mean = np.array([getattr(r, "mean_score", 0.0) for r in regions], np.float64)
    return mean if np.any(mean != 0) else np.array([r.score for r in regions], np.float64)


class RerunLogger:
    """Logs messages to one Rerun recording stream.

    ``max_points`` bounds the Gaussians drawn per map update (uniform subsample, fixed seed so
    replays draw the same points); ``image_every`` logs every n-th camera frame;
    ``trajectory_max`` bounds the stored robot path (older points are thinned, not dropped)."""

    def __init__(self, rec: rr.RecordingStream, *, max_points: int = 20000, image_every: int = 1,
                 trajectory_max: int = 5000) -> None:
        self.rec = rec
        self.max_points = max(1, max_points)
        self.image_every = max(1, image_every)
        self.trajectory_max = max(2, trajectory_max)
        self.frames = 0
        self.track: list[list[float]] = []
        self.anchors: dict[int, list[float]] = {}
        self.counts: dict[str, int] = {}
        self._wall: bool | None = None
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    # ---- time
    def set_time(self, stamp_ns: int, log_time_ns: int | None = None) -> None:
        if self._wall is None:
            self._wall = stamp_ns > WALL_CLOCK_NS
        if self._wall:
            self.rec.set_time("graph_time", timestamp=np.datetime64(int(stamp_ns), "ns"))
        else:
            self.rec.set_time("graph_time", duration=np.timedelta64(int(stamp_ns), "ns"))
        if log_time_ns is not None:
            self.rec.set_time("log_time", timestamp=np.datetime64(int(log_time_ns), "ns"))

    def _count(self, what: str) -> None:
        self.counts[what] = self.counts.get(what, 0) + 1

    # ---- sensors
    def rgbd(self, msg: RGBD, name: str = "camera") -> None:
        self.frames += 1
        base = f"world/{name}"
        p = msg.pose
        self.rec.log(base, rr.Transform3D(translation=p.t, quaternion=p.q))
        if (self.frames - 1) % self.image_every:
            return
        k = msg.intrinsics
        self.rec.log(f"{base}/image", rr.Pinhole(focal_length=[k.fx, k.fy], principal_point=[k.cx, k.cy],
                                                 width=k.width, height=k.height, camera_xyz=rr.ViewCoordinates.RDF))
        self.rec.log(f"{base}/image/rgb", rr.Image(msg.rgb.array()))
        self.rec.log(f"{base}/image/depth", rr.DepthImage(msg.depth.array(), meter=1.0))
        self._count("rgbd")

    def odom(self, msg: Odometry, name: str = "robot") -> None:
        self.rec.log(f"world/{name}", rr.Transform3D(translation=[msg.x, msg.y, 0.0],
                                                      quaternion=yaw_quat(msg.theta)))
        self.track.append([msg.x, msg.y, 0.02])
        if len(self.track) > self.trajectory_max:
            self.track = self.track[::2]   # thin the old part; the shape stays, memory stays bounded
        self.rec.log(f"world/trajectory/{name}", rr.LineStrips3D([self.track], colors=[[255, 200, 0]], radii=0.03))
        self._count("odom")

    # ---- map
    def local_map(self, msg: LocalMap) -> None:
        pos = msg.positions.array()
        n = len(pos)
        idx = np.arange(n) if n <= self.max_points else np.sort(
            np.random.default_rng(0).choice(n, self.max_points, replace=False))
        if msg.colors is not None:
            colors = msg.colors.array()[idx]
        else:
            colors = feature_colors(msg.features.array()[idx])
        radii = np.clip(msg.sigma.array()[idx].astype(np.float32), 0.005, None)
        self.rec.log("world/map/gaussians", rr.Points3D(pos[idx], colors=colors, radii=radii))
        self._count("local_map")

    def submap(self, msg: SubmapSummary) -> None:
        self.anchors[msg.submap_id] = list(msg.anchor.t)
        self._log_anchors()
        self._count("submap")

    def _log_anchors(self) -> None:
        ids = sorted(self.anchors)
        self.rec.log("world/map/submaps", rr.Points3D([self.anchors[i] for i in ids], radii=0.15,
                                                      colors=[[255, 255, 255]], labels=[f"submap {i}" for i in ids]))

    def region_graph(self, msg: RegionGraph) -> None:
        for s in msg.submaps:
            self.anchors[s.id] = list(s.anchor)
        if self.anchors:
            self._log_anchors()
        if msg.adjacency:
            strips = [[self.anchors[a], self.anchors[b]] for a, b in msg.adjacency
                      if a in self.anchors and b in self.anchors]
            self.rec.log("world/map/submap_graph", rr.LineStrips3D(strips, colors=[[200, 200, 200]], radii=0.02))
        if msg.regions:
            pos = np.array([r.position for r in msg.regions], np.float32)
            score = region_relevance(msg.regions)
            radii = np.array([max(0.05, 0.5 * float(np.linalg.norm(r.extent)) / math.sqrt(3)) for r in msg.regions],
                             np.float32)
            labels = [f"{r.id} (L{r.level}) {v:.2f}" for r, v in zip(msg.regions, score)]
            self.rec.log("world/regions", rr.Points3D(pos, colors=relevance_colors(score), radii=radii, labels=labels))
        self._count("region_graph")

    # ---- planning
    def path(self, msg: Path) -> None:
        pts = msg.points.array()
        self.rec.log("world/plan/reference_path",
                     rr.LineStrips3D([pts] if len(pts) >= 2 else [], colors=[[0, 200, 255]], radii=0.05,
                                     labels=[f"{msg.status} {msg.utility:.2f}"] if len(pts) >= 2 else None))
        self._count("path")

    def trajectory(self, msg: Trajectory) -> None:
        s = msg.states.array()
        pts = np.column_stack([s[:, 0], s[:, 1], np.full(len(s), 0.05, np.float32)]) if len(s) else np.zeros((0, 3))
        self.rec.log("world/plan/local_trajectory",
                     rr.LineStrips3D([pts] if len(pts) >= 2 else [], colors=[[0, 255, 0]], radii=0.04))
        self._count("trajectory")

    def local_relevance(self, msg: LocalRelevance) -> None:
        score = msg.score.array()
        rows, cols = np.nonzero(np.isfinite(score))
        pos = np.column_stack([msg.origin[0] + (cols + 0.5) * msg.resolution,
                               msg.origin[1] + (rows + 0.5) * msg.resolution,
                               np.zeros(len(rows))]).astype(np.float32)
        self.rec.log("world/plan/local_relevance",
                     rr.Points3D(pos, colors=relevance_colors(score[rows, cols]), radii=msg.resolution / 2))
        self._count("local_relevance")

    def verdict(self, msg: Verdict) -> None:
        state = "DONE" if msg.done else "not yet"
        text = (f"## Judge: {state}\n\n**task:** {msg.task}\n\n**score:** {msg.score:.3f} ({msg.backend})\n\n"
                f"{msg.description}")
        self.rec.log("verdict", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))
        self.rec.log("log/verdict", rr.TextLog(f"{state}: {msg.task} — {msg.description} ({msg.score:.2f})",
                                               level="INFO" if msg.done else "DEBUG"))
        if msg.evidence is not None:
            self.rec.log("verdict/evidence", rr.Image(msg.evidence.array()))
        self._count("verdict")

    # ---- dispatch
    def log(self, msg: Any, name: str | None = None) -> bool:
        """Log any supported message by its type; False when the type is not drawn."""
        for typ, fn in ((RGBD, self.rgbd), (Odometry, self.odom)):
            if isinstance(msg, typ):
                fn(msg, name) if name else fn(msg)
                return True
        for typ, fn in ((LocalMap, self.local_map), (SubmapSummary, self.submap), (RegionGraph, self.region_graph),
                        (Path, self.path), (Trajectory, self.trajectory), (LocalRelevance, self.local_relevance),
                        (Verdict, self.verdict)):
            if isinstance(msg, typ):
                fn(msg)
                return True
        return False
