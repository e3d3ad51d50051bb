"""From ATLAS messages to Rerun entities. No zenoh here: the live operator and the offline
MCAP converter both drive a :class:`RerunLogger`.

The entity layout is listed in :mod:`operators.viewer.blueprint`, which also arranges it.
Relevance is the task's calibrated relevance (:mod:`operators.common.relevance`) drawn on one
fixed colour scale (``RELEVANCE_RANGE``), so a frame with nothing relevant stays blue instead of
being stretched to red.
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

import rerun as rr

from atlas_flow.messages import NodeStats
from operators.common.geometry import yaw_quat
from operators.common.images import resize_nearest_centred
from operators.common.relevance import TaskSpace, relevance
from operators.msgs import (COVERAGE_FREE, COVERAGE_UNKNOWN, RGBD, Coverage, FeatureMap, LocalMap, LocalRelevance, MissionSummary, Odometry, Path,
                            RegionGraph, SubmapSummary, TaskEmbedding, Trajectory, Verdict)

WALL_CLOCK_NS = 10**17   # stamps above this are wall-clock times (epoch), below: sim time
RELEVANCE_RANGE = (0.5, 1.0)   # calibrated relevance drawn blue..red; below 0.5 is "unrelated"
COVERAGE_COLOURS = np.array([[40, 40, 48], [200, 200, 200], [20, 20, 20], [255, 140, 0]], np.uint8)  # unknown, free, occupied, frontier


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


def heat_colors(score: np.ndarray, lo: float = RELEVANCE_RANGE[0], hi: float = RELEVANCE_RANGE[1]) -> np.ndarray:
    """Like :func:`relevance_colors` but on a fixed scale [lo, hi] (clipped), so colours compare
    across frames and tasks."""
    s = np.asarray(score, np.float64)
    t = np.clip((s - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    t = np.where(np.isfinite(s), t, np.nan)
    flat = t.reshape(-1)
    # anchor the scale: relevance_colors stretches over the range it sees
    out = relevance_colors(np.concatenate([flat, [0.0, 1.0]]))[:-2]
    return out.reshape(s.shape + (3,))


def frontier_cells(grid: np.ndarray) -> np.ndarray:
    """Free cells with an unknown 4-neighbour (the exploration frontier), as a boolean grid."""
    g = np.asarray(grid)
    unknown = np.pad(g == COVERAGE_UNKNOWN, 1, constant_values=True)
    near = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    return (g == COVERAGE_FREE) & near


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
        self.feature_frames = 0
        self.track: list[list[float]] = []
        self.anchors: dict[int, list[float]] = {}
        self.counts: dict[str, int] = {}
        self._wall: bool | None = None
        self.task: TaskSpace | None = None
        self.task_text = ""
        self.camera_size: tuple[int, int] | None = None       # (width, height) of the last camera frame
        self.distance_m = 0.0
        self.view_relevance: float | None = None              # 98th percentile of the view's relevance
        self.last_verdict = ""
        self.summary = ""
        self.coverage_frame: tuple[float, float, float, int] | None = None   # origin x, y, resolution, rows
        self.plan_xy: np.ndarray | None = None
        self._stamp_ns = 0
        self._clock: tuple[int, int] | None = None            # (stamp, wall) at the start of the RTF window
        self.real_time_factor: float | None = None
        self.missing: list[str] = []
        self.notes: list[str] = []
        self._cpu_nodes: set[str] = set()
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        # series names a user reads in the plots' legends (the entity paths stay short)
        for path, label in (("plots/distance_travelled_m", "travelled (odometry)"),
                            ("plots/eval/distance_to_target", "to nearest target (EVALUATION ONLY: ground truth)"),
                            ("plots/real_time_factor", "real-time factor (graph time / wall time)"),
                            ("plots/relevance_in_view", "relevance in view (98th percentile)")):
            rec.log(path, rr.SeriesLines(names=label), static=True)
        self._log_status()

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
        self._stamp_ns = max(self._stamp_ns, int(stamp_ns))
        # the newest stamp, not this message's: inputs arrive with older stamps (a feature map
        # carries its frame's), which would restart the window and skew the ratio
        self._track_clock(self._stamp_ns, int(log_time_ns) if log_time_ns is not None else time.time_ns())

    def _track_clock(self, stamp_ns: int, wall_ns: int) -> None:
        """Real-time factor = graph time / wall time over windows of >= 2 s of wall time (sim
        clocks only: on a wall clock it is 1 by definition)."""
        if self._wall:
            return
        if self._clock is None:
            self._clock = (stamp_ns, wall_ns)
            return
        d_wall = wall_ns - self._clock[1]
        if d_wall >= 2_000_000_000:
            self.real_time_factor = (stamp_ns - self._clock[0]) / d_wall
            self._clock = (stamp_ns, wall_ns)
            self.rec.log("plots/real_time_factor", rr.Scalars(self.real_time_factor))
            self._log_status()

    def _log_status(self) -> None:
        rtf = f"{self.real_time_factor:.2f}" if self.real_time_factor is not None else "–"
        rel = f"{self.view_relevance:.2f}" if self.view_relevance is not None else "–"
        lines = [f"**task:** {self.task_text or 'none yet (encoder/task_embedding)'}", "",
                 f"graph time **{self._stamp_ns / 1e9:.1f} s** · real-time factor **{rtf}**  ",
                 f"travelled **{self.distance_m:.1f} m** · relevance in view **{rel}**  ",
                 f"last verdict **{self.last_verdict or '–'}**"]
        if self.summary:
            lines += ["", f"**mission:** {self.summary}"]
        if self.missing:
            lines += ["", "*not in this recording (their views stay empty):* " + ", ".join(self.missing)]
        for n in self.notes:
            lines += ["", f"*{n}*"]
        self.rec.log("status", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN))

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
        self.rec.log(f"{base}/image/depth", rr.DepthImage(msg.depth.array(), meter=1.0, colormap="turbo"))
        self.camera_size = (k.width, k.height)
        self._count("rgbd")

    def odom(self, msg: Odometry, name: str = "robot") -> None:
        self.rec.log(f"world/{name}/base", rr.Transform3D(translation=[msg.x, msg.y, 0.0],
                                                           quaternion=yaw_quat(msg.theta)))
        if self.track:
            self.distance_m += math.hypot(msg.x - self.track[-1][0], msg.y - self.track[-1][1])
        self.track.append([msg.x, msg.y, 0.02])
        if len(self.track) > self.trajectory_max:
            self.track = self.track[::2]   # thin the old part; the shape stays, memory stays bounded
        self.rec.log(f"world/{name}/path", rr.LineStrips3D([self.track], colors=[[255, 200, 0]], radii=0.03))
        self.rec.log("plots/distance_travelled_m", rr.Scalars(self.distance_m))
        self._log_map2d_robot()
        self._count("odom")

    # ---- language
    def task_embedding(self, msg: TaskEmbedding) -> None:
        self.task = TaskSpace.from_msg(msg)
        self.task_text = msg.text
        self._log_status()
        self._count("task")

    def features(self, msg: FeatureMap) -> None:
        """The view's relevance to the task as a heat image over the camera image (needs the task)."""
        self.feature_frames += 1
        if self.task is None or (self.feature_frames - 1) % self.image_every:
            return
        f = msg.features.array()
        if f.ndim != 3 or f.shape[2] != self.task.dim:
            return
        score = relevance(f.astype(np.float32), self.task, mode="calibrated")
        self.view_relevance = float(np.nanpercentile(score, 98))
        heat = heat_colors(score)
        if self.camera_size is not None and heat.shape[:2] != self.camera_size[::-1]:
            heat = resize_nearest_centred(heat, *self.camera_size)
        self.rec.log("world/camera/image/relevance", rr.Image(heat, opacity=0.6, draw_order=2.0))
        self.rec.log("plots/relevance_in_view", rr.Scalars(self.view_relevance))
        self._count("features")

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
        if self.task is not None:
            f = msg.features.array()[idx].astype(np.float32)
            if f.ndim == 2 and f.shape[1] == self.task.dim:
                rel = heat_colors(relevance(f, self.task, mode="calibrated"))
                self.rec.log("world/map/gaussians_relevance", rr.Points3D(pos[idx], colors=rel, radii=radii))
        self._count("local_map")

    def coverage(self, msg: Coverage) -> None:
        """Top-down map: unknown / free / occupied cells, frontiers in orange, north up."""
        g = msg.grid.array()
        img = COVERAGE_COLOURS[np.clip(g, 0, 2)]
        img[frontier_cells(g)] = COVERAGE_COLOURS[3]
        self.coverage_frame = (float(msg.origin[0]), float(msg.origin[1]), float(msg.resolution), int(g.shape[0]))
        self.rec.log("map2d/coverage", rr.Image(img[::-1], draw_order=0.0))
        self._log_map2d_robot()
        self._log_map2d_plan()
        self._count("coverage")

    def _to_map2d(self, xy: np.ndarray) -> np.ndarray:
        ox, oy, res, rows = self.coverage_frame  # type: ignore[misc]
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        return np.column_stack([(xy[:, 0] - ox) / res, rows - (xy[:, 1] - oy) / res])

    def _log_map2d_robot(self) -> None:
        if self.coverage_frame is None or not self.track:
            return
        path = self._to_map2d(np.array(self.track)[:, :2])
        self.rec.log("map2d/path", rr.LineStrips2D([path], colors=[[255, 200, 0]], radii=0.6, draw_order=3.0))
        self.rec.log("map2d/robot", rr.Points2D(path[-1:], colors=[[255, 60, 60]], radii=2.5, draw_order=4.0))

    def _log_map2d_plan(self) -> None:
        if self.coverage_frame is None or self.plan_xy is None:
            return
        pts = self._to_map2d(self.plan_xy) if len(self.plan_xy) >= 2 else np.zeros((0, 2))
        self.rec.log("map2d/plan", rr.LineStrips2D([pts] if len(pts) else [], colors=[[0, 200, 255]], radii=0.8,
                                                   draw_order=2.0))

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
            # sized by score, not extent: a submap's root spans the whole submap and would hide the rest
            lo, hi = float(np.nanmin(score)), float(np.nanmax(score))
            t = (np.nan_to_num(score, nan=lo) - lo) / (hi - lo) if hi > lo else np.full(len(score), 0.5)
            radii = (0.08 + 0.27 * t).astype(np.float32)
            labels = [f"{r.id} (L{r.level}) {v:.2f}" for r, v in zip(msg.regions, score)]
            self.rec.log("world/regions", rr.Points3D(pos, colors=relevance_colors(score), radii=radii, labels=labels))
        self._count("region_graph")

    # ---- planning
    def path(self, msg: Path) -> None:
        pts = msg.points.array()
        self.plan_xy = np.asarray(pts)[:, :2] if len(pts) else np.zeros((0, 2))
        self._log_map2d_plan()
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
        self.last_verdict = f"{state} ({msg.score:.2f})"
        self._log_status()
        self._count("verdict")

    # ---- runtime
    def node_stats(self, msg: NodeStats) -> None:
        """Per node CPU (% of one core, all threads) from its runner's ``<node>/_stats`` report."""
        node = msg.node or "unknown"
        if node not in self._cpu_nodes:
            self._cpu_nodes.add(node)
            self.rec.log(f"plots/cpu/{node}", rr.SeriesLines(names=node), static=True)
        self.rec.log(f"plots/cpu/{node}", rr.Scalars(float(msg.cpu_percent)))
        self._count("node_stats")

    def eval_distance(self, metres: float) -> None:
        """Distance from the robot's true position to the task's nearest target. Evaluation only:
        computed by scoring code from the simulator's ground truth (:mod:`operators.sim.groundtruth`),
        never by, or for, the robot."""
        if math.isfinite(metres):
            self.rec.log("plots/eval/distance_to_target", rr.Scalars(float(metres)))
            self._count("eval_distance")

    def note_missing(self, what: list[str]) -> None:
        """Say in the status panel which inputs a recording lacks (its views stay empty)."""
        self.missing = list(what)
        self._log_status()

    def note(self, text: str) -> None:
        """A one-line remark in the status panel (e.g. where an evaluation-only plot comes from)."""
        self.notes.append(text)
        self._log_status()

    def mission_summary(self, msg: MissionSummary) -> None:
        result = "**success**" if msg.success else f"**not found** ({msg.reason})"
        self.summary = (f"{msg.task}: {result}; path {msg.path_length_m:.1f} m, shortest {msg.shortest_path_m:.1f} m, "
                        f"SP/PL {msg.sp_pl:.2f}, collisions {msg.collisions}, {msg.sim_s:.0f} s sim / {msg.wall_s:.0f} s wall")
        self._log_status()
        self._count("summary")

    # ---- dispatch
    def log(self, msg: Any, name: str | None = None) -> bool:
        """Log any supported message by its type; False when the type is not drawn."""
        for typ, fn in ((RGBD, self.rgbd), (Odometry, self.odom)):
            if isinstance(msg, typ):
                fn(msg, name) if name else fn(msg)
                return True
        for typ, fn in ((LocalMap, self.local_map), (SubmapSummary, self.submap), (RegionGraph, self.region_graph),
                        (Path, self.path), (Trajectory, self.trajectory), (LocalRelevance, self.local_relevance),
                        (Verdict, self.verdict), (TaskEmbedding, self.task_embedding), (FeatureMap, self.features),
                        (Coverage, self.coverage), (MissionSummary, self.mission_summary),
                        (NodeStats, self.node_stats)):
            if isinstance(msg, typ):
                fn(msg)
                return True
        return False
