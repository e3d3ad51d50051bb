"""The task judge: gates each frame by task relevance, then asks a backend whether the task is
done. A "yes" verdict ends the current task (the mission node moves on).  A frame whose best
match is hot but beyond the range carries where it is (``Verdict.sighting``, world frame by
the frame's odometry pose): the global planner goes closer to it."""
from __future__ import annotations

import math
from collections import OrderedDict, deque

import msgspec
import numpy as np

from atlas_flow.messages import NDArray
from atlas_flow.operator import Operator
from operators.common.geometry import quat_to_matrix
from operators.common.relevance import TaskSpace, nearest_class, task_classes
from operators.msgs import RGBD, FeatureMap, Path, TaskEmbedding, Verdict

from .backends import Answer, LlavaOneVisionJudge, RelevanceJudge, SimOracleJudge
from .gate import gate
from .ground import GroundMemory


class Judge(Operator):
    class Params(msgspec.Struct, forbid_unknown_fields=True):
        backend: str = "relevance"          # relevance | llava-onevision | sim-oracle
        threshold: float = 0.79             # calibrated relevance above which a pixel is "hot"
        mode: str = "calibrated"            # see operators.common.relevance
        max_depth: float = 1.0              # the target must be this close to the camera to count:
                                            # along the pixel's ray (range_gate). The camera is 0.15 m
                                            # ahead of the base centre and a task's target region 1.5 m
                                            # (scored on 0.1 m cells, shrunk by one); at 1.2 m every "yes"
                                            # of sessions 12-13 came as the thing entered the range,
                                            # 1.16-1.66 m from it, and those past ~1.3 m (8 of 17) scored
                                            # as failures — the hot pixels are often the chair or couch
                                            # it lies on; at 1.0 m, 1.02-1.06 m (session 14 tuning)
        range_gate: bool = True             # max_depth bounds the ray length, not the z depth
        look_depth: float = 3.0             # relevance backend: the pixels out to here are scored too
                                            # (<= max_depth: none), and a frame whose best match lies
        beyond_margin: float = 0.02         # beyond max_depth (by more than this) is not hot: the target
                                            # is further on (gate.py)
        class_check: bool = False           # a hot pixel's nearest vocabulary class must be one the task
                                            # names (judge/gate.py; needs the task's vocabulary)
        ground_memory: bool = False         # relevance backend: a frame is hot also when the robot stands on
                                            # ground it saw hot (judge/ground.py: a place such as a parking lot
                                            # is never in range: the camera sees no ground within 1.2 m). Off by
                                            # default: with encoder run 6 it said a false yes on a street in all
                                            # four outdoor-3 tuning missions (88 % of the cells under the robot
                                            # hot); on in graphs/sim_outdoor.yaml since run 7 (session 18: tuning
                                            # seed 1 found the lot, 100 % under the robot hot; seed 2 no yes)
        flat_relief_m: float = 0.03         # hot pixels within this of the view's dominant plane, the rest of
                                            # which is not hot, do not count (judge/flatness.py: a wall's texture
                                            # read as a cushion); only for tasks that name no surface; 0: off
        at_target_m: float = 4.0            # with the global planner's path wired (input ``plan``), a yes only within
        at_target_s: float = 10.0           # this of the end of a path (to a target, a frontier, a scan) the planner
                                            # sent in the last at_target_s, not in transit to a target farther off:
                                            # the paper asks its VLM at vantage points. Driving past, a tree trunk
                                            # 0.9 m off read as "the entrance of the pier" ended outdoor-1 tuning seed
                                            # 1 86 m short; all 26 yeses recorded in indoor-1 missions (sessions
                                            # 15-17) pass (one at a frontier). With the current path alone a cushion 0.9 m
                                            # away was refused a second after the planner had turned to a target
                                            # 5.5 m off (indoor-1 tuning seed 5, session 17). 0: off
        frames: int = 3                     # relevance backend: consecutive hot frames
        min_hot_fraction: float = 0.02
        min_valid_fraction: float = 0.05
        model_path: str = ""                # llava-onevision weights directory
        device: str = "cpu"
        oracle_min_pixels: int = 200
        evidence_width: int = 160

    inputs = {"rgbd": RGBD, "features": FeatureMap, "task": TaskEmbedding, "plan": Path}
    outputs = {"verdict": Verdict}

    def setup(self) -> None:
        p = self.params
        if p.backend == "relevance":
            self.backend = RelevanceJudge(p.frames, p.min_hot_fraction, p.min_valid_fraction, p.beyond_margin)
        elif p.backend == "sim-oracle":
            self.backend = SimOracleJudge(p.oracle_min_pixels)
        elif p.backend == "llava-onevision":
            self.backend = LlavaOneVisionJudge(p.model_path, p.device)
        else:
            raise ValueError(f"unknown judge backend {p.backend!r} (relevance, llava-onevision, sim-oracle)")
        self.frames: OrderedDict[int, RGBD] = OrderedDict()
        self.task: TaskSpace | None = None
        self.task_text = ""
        self.named = None
        self.said_yes = False
        self.ground = GroundMemory() if p.ground_memory and p.backend == "relevance" else None
        self.named_classes: np.ndarray | None = None
        self.flat_relief = 0.0
        self.targets: deque[tuple[float, float, float]] = deque()   # (stamp s, x, y): where the planner's paths
        self.heard_planner = False                                  # end (not `none`), newest last

    def on_input(self, name: str, msg) -> None:
        if name == "task":
            if msg.text != self.task_text:
                self.backend.reset()
                self.said_yes = False
                if self.ground is not None:
                    self.ground.reset()
            self.task, self.task_text = TaskSpace.from_msg(msg), msg.text
            # the class check's classes, once per task (None: no check, or no vocabulary sent)
            vocab = self.task.vocabulary
            named = task_classes(self.task, self.params.threshold) if vocab is not None and len(vocab) else None
            self.named = named if self.params.class_check else None
            self.named_classes = named       # the ground memory and the sightings always check the class
            self.flat_relief = _flat_relief(self.params.flat_relief_m, named, msg.vocabulary_surface)
        elif name == "plan":
            self.heard_planner = True
            pts = msg.points.array()
            if msg.status in ("ok", "reached", "scan", "explore") and len(pts):
                self.targets.append((msg.header.stamp / 1e9, float(pts[-1, 0]), float(pts[-1, 1])))
                while len(self.targets) > 64:
                    self.targets.popleft()
        elif name == "rgbd":
            self.frames[msg.header.stamp] = msg
            while len(self.frames) > 8:
                self.frames.popitem(last=False)
        elif name == "features":
            frame = self.frames.pop(msg.header.stamp, None)
            if frame is not None and self.task is not None and not self.said_yes:
                self._judge(frame, msg)

    def _judge(self, frame: RGBD, fm: FeatureMap) -> None:
        p = self.params
        depth = frame.depth.array()
        rgb = frame.rgb.array()
        k = frame.intrinsics
        intr = (k.fx, k.fy, k.cx, k.cy) if p.range_gate and k.fx > 0 and k.fy > 0 else None
        g = gate(fm.features.array(), depth, self.task, threshold=p.threshold, max_depth=p.max_depth, mode=p.mode,
                 intrinsics=intr, named_classes=self.named, look_depth=p.look_depth, flat_relief_m=self.flat_relief)
        label_name = self._label_at(frame, g.peak_uv)
        if isinstance(self.backend, SimOracleJudge):
            if frame.labels is None:
                raise ValueError("sim-oracle judge needs frames with labels (a simulator)")
            ans = self.backend.judge_labels(self.task_text, frame.labels.array(), frame.classes, depth, p.max_depth)
        elif g.hot_fraction < p.min_hot_fraction and isinstance(self.backend, LlavaOneVisionJudge):
            return  # the gate keeps the VLM for frames that look relevant
        else:
            standing = None
            if self.ground is not None and self.named_classes is not None and g.look is not None and k.fx > 0:
                self.ground.add(*self._ground_hot(fm.features.array(), g.look), depth, (k.fx, k.fy, k.cx, k.cy),
                                frame.pose.t, frame.pose.q)
                standing = self.ground.under(frame.pose.t[:2])
            ans = self.backend.judge(self.task_text, g, rgb, label_name, standing)
        if ans.done and not self._at_target(frame):
            ans = Answer(False, f"not at a target: {ans.description}", ans.score)
        if ans.done:
            self.said_yes = True
            self.log.info("task %r: YES — %s", self.task_text, ans.description)
        seen = None
        if not ans.done and g.beyond_point is not None and g.beyond_peak > p.threshold and \
                g.best_is_beyond(p.beyond_margin) and self._named_at(fm.features.array(), g.beyond_rc):
            seen = (quat_to_matrix(frame.pose.q) @ g.beyond_point + np.asarray(frame.pose.t, np.float64)).tolist()
        self.send("verdict", Verdict(done=ans.done, task=self.task_text, description=ans.description, score=ans.score,
                                     backend=p.backend, evidence=NDArray.of(_thumbnail(rgb, p.evidence_width)) if ans.done else None,
                                     sighting=seen, sighting_score=g.beyond_peak if seen is not None else 0.0,
                                     header=self.ctx.header(stamp=frame.header.stamp)))

    def _at_target(self, frame: RGBD) -> bool:
        """``at_target_m``: the frame was taken this close to the end of a path that the planner sent
        within ``at_target_s`` before it (True with the rule off or no planner heard from)."""
        p = self.params
        if p.at_target_m <= 0 or not self.heard_planner:
            return True
        t = frame.header.stamp / 1e9
        x, y = float(frame.pose.t[0]), float(frame.pose.t[1])
        return any(t - p.at_target_s <= ts <= t + 1.0 and math.hypot(x - tx, y - ty) <= p.at_target_m
                   for ts, tx, ty in self.targets)

    def _named_at(self, features: np.ndarray, rc: tuple[int, int] | None) -> bool:
        """A sighting's class check: the feature cell's nearest vocabulary class is one the task
        names (True without a vocabulary).  Session 15's first sightings without it: 3 of 92 frames
        within 0.5 m of a cushion, the rest walls and benches in the yard (indoor-1 tuning seeds 1, 2)."""
        if self.named_classes is None or rc is None:
            return True
        cell = np.asarray(features[rc[0], rc[1]], np.float32)[None]
        return bool(np.isin(nearest_class(cell, self.task), self.named_classes)[0])

    def _ground_hot(self, features: np.ndarray, look: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scored and hot pixels for the ground memory: above the threshold and nearest a named class."""
        scored = np.isfinite(look)
        hot = scored & (np.nan_to_num(look, nan=-np.inf) > self.params.threshold)
        if hot.any():
            hot[hot] = np.isin(nearest_class(np.asarray(features, np.float32)[hot], self.task), self.named_classes)
        return scored, hot

    @staticmethod
    def _label_at(frame: RGBD, uv: tuple[int, int]) -> str | None:
        """Name of the sim class at the peak pixel, when the frame has (privileged) labels."""
        if frame.labels is None or not frame.classes:
            return None
        lab = frame.labels.array()
        u, v = uv
        k = int(lab[min(v, lab.shape[0] - 1), min(u, lab.shape[1] - 1)])
        return frame.classes[k] if 0 <= k < len(frame.classes) else None


def _flat_relief(relief_m: float, named: np.ndarray | None, surface: list[bool]) -> float:
    """The gate's flatness relief for a task: ``relief_m`` when the task names only things (its
    vocabulary says which rows are surfaces), else 0 (off: a rug lies flat on the floor)."""
    if relief_m <= 0 or named is None or len(surface) == 0 or max(named, default=-1) >= len(surface):
        return 0.0
    return 0.0 if any(surface[int(i)] for i in named) else float(relief_m)


def _thumbnail(rgb: np.ndarray, width: int) -> np.ndarray:
    h, w = rgb.shape[:2]
    step = max(1, w // width)
    return np.ascontiguousarray(rgb[::step, ::step])
