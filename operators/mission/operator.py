"""The mission node: hands the robot its task(s), watches the judge, and scores the run.

It is the task source of a mission graph (output ``task``, latched; changed from outside with
``atlas-flow task PROMPT``, which publishes on ``external/task``). Scoring uses the simulator's
ground truth and never feeds the robot: each task has ONE target region (its target instances,
the task's radius, line of sight; :func:`operators.sim.groundtruth.target_region`); SP is the
ground-truth shortest path from where the task began into that region, and a task succeeds when
the judge says yes while the robot (its true position) is inside it. ``map_sp_m`` is the paper's
SP: the shortest path on the robot's own final planning graph (the clusterer's region graph,
in the robot's estimated frame) from where the task began to where it ended.

A restarted mission node goes on where its previous process was: it checkpoints its task list
position, the current task's progress and the tasks scored so far into the run directory
(:mod:`operators.mission.checkpoint`) whenever a task starts or ends and once a graph second,
restores them in ``setup`` (saying so in its log) and publishes the current task again (its
latched output died with the old process).
"""
from __future__ import annotations

import json
import math
import os
import time

import msgspec

from atlas_flow.messages import Tick
from atlas_flow.operator import Operator
from operators.msgs import Collisions, MapStats, MissionSummary, Odometry, RegionGraph, TaskPrompt, Verdict

from . import checkpoint as ck
from .summary import MissionRecord, Summary, format_table, graph_path_length, sp_over_pl


class MissionMonitor(Operator):
    class Params(msgspec.Struct, forbid_unknown_fields=True):
        tasks: list[str] = msgspec.field(default_factory=lambda: ["find cushions"])
        world: str = "indoor"          # must match the sim's world/seed/scale (YAML anchors)
        seed: int = 1
        scale: float = 1.0
        robot_radius: float = 0.3
        success_radius: float = -1.0   # < 0: the task's own radius (catalogue); else metres from a target
        timeout_s: float = 600.0       # sim seconds per task
        summary_path: str = ""         # default: <run dir>/summary.json
        stop_when_done: bool = True
        checkpoint: str = "auto"       # auto: <run dir>/mission-checkpoint.json when the launcher gives one; "": off
        checkpoint_every_s: float = 1.0  # graph seconds between progress checkpoints (task changes: at once)

    inputs = {"odom": Odometry, "collisions": Collisions, "verdict": Verdict, "map_stats": MapStats,
              "set_task": TaskPrompt, "tick": Tick, "region_graph": RegionGraph}
    outputs = {"task": TaskPrompt, "summary": MissionSummary}
    latched = {"task", "summary"}

    def setup(self) -> None:
        env_task = os.environ.get("ATLAS_FLOW_TASK")
        self.queue = [env_task] if env_task else list(self.params.tasks)
        self.world = None
        self.collisions = 0
        self.stats = MapStats()
        self.segments: list[dict] = []
        self.current: MissionRecord | None = None
        self.xy: tuple[float, float] | None = None        # true position (scoring only)
        self.est_xy: tuple[float, float] | None = None    # the robot's estimate
        self.region = None                                # the current task's TargetRegion
        self.graph: RegionGraph | None = None
        self.t0_wall = time.monotonic()
        self.t0_sim: int | None = None
        self.done = False
        self.checkpoint = ck.checkpoint_path(self.params.checkpoint)
        self._last_checkpoint_ns: int | None = None
        self._mission = {"tasks": list(self.queue), "world": self.params.world, "seed": self.params.seed,
                         "scale": self.params.scale}
        self._resend_task = False     # a restart: publish the current task again once running
        self._refinish = False
        self._replayed_task = ""      # a restart: the latched external/task comes again, not as a new order
        self._restore()

    # ---- checkpoints (a restart keeps the task and the progress)
    def _state(self) -> ck.MissionState:
        return ck.MissionState(mission=self._mission, queue=list(self.queue), current=self.current,
                               segments=self.segments, collisions=self.collisions, t0_wall=self.t0_wall,
                               t0_sim=self.t0_sim, done=self.done, gaussians=self.stats.num_gaussians,
                               submaps=self.stats.submaps_total)

    def _save(self) -> None:
        if self.checkpoint is None:
            return
        self._last_checkpoint_ns = self.ctx.now()
        try:
            ck.save(self.checkpoint, self._state())
        except OSError as e:
            self.log.warning("mission: cannot write checkpoint %s: %s", self.checkpoint, e)

    def _maybe_save(self) -> None:
        last = self._last_checkpoint_ns
        if last is None or self.ctx.now() - last >= self.params.checkpoint_every_s * 1e9:
            self._save()

    def _restore(self) -> None:
        if self.checkpoint is None:
            return
        state, why = ck.load(self.checkpoint, self._mission)
        if why:
            self.log.warning("mission: %s, starting fresh", why)
            return
        if state is None:
            return
        self.queue, self.current, self.segments = state.queue, state.current, state.segments
        self.collisions, self.t0_wall, self.t0_sim, self.done = (state.collisions, state.t0_wall, state.t0_sim,
                                                                 state.done)
        self.stats = MapStats(num_gaussians=state.gaussians, submaps_total=state.submaps)
        self._resend_task = self.current is not None
        self._replayed_task = self.current.task if self.current is not None else ""
        self._refinish = state.done     # killed after the summary, before it ended the graph: end it again
        self.log.info("mission: restored from checkpoint %s: %s", self.checkpoint, state.describe())

    # ---- ground truth (evaluation only)
    def _ground_truth(self):
        if self.world is None:
            from operators.sim.groundtruth import world_for
            self.world = world_for(self.params.world, self.params.seed, scale=self.params.scale)
        return self.world

    def _targets(self, prompt: str) -> list[str]:
        from operators.sim.groundtruth import targets_for
        return list(targets_for(prompt))

    def _start_task(self, prompt: str) -> None:
        from operators.sim.groundtruth import region_shortest_path, target_region
        assert self.xy is not None
        rec = MissionRecord(task=prompt, start_xy=self.xy, started_sim_ns=self.ctx.now(),
                            started_wall_s=time.monotonic())
        rec.add_position(*self.xy)   # the path is measured from here
        rec.start_est_xy = self.est_xy
        self.region = None
        try:
            self.region = target_region(self._ground_truth(), prompt, self.params.robot_radius,
                                        self.params.success_radius)
            rec.shortest_path_m = float(region_shortest_path(self._ground_truth(), self.xy, self.region).length)
        except (KeyError, ValueError) as e:  # an unknown prompt has no ground truth: the run still goes on
            self.log.warning("no ground truth for %r: %s", prompt, e)
        self.current = rec
        self._save()
        self.log.info("task %r: shortest path from (%.1f, %.1f) is %.1f m", prompt, *self.xy, rec.shortest_path_m)
        self.send("task", TaskPrompt(text=prompt, header=self.ctx.header()))

    def _distance_to_target(self, prompt: str) -> float:
        from operators.sim.groundtruth import distance_to_nearest
        if self.xy is None:
            return math.inf
        try:
            return float(distance_to_nearest(self._ground_truth(), self.xy, self._targets(prompt)))
        except Exception:
            return math.inf

    def _end_task(self, success_claimed: bool, reason: str, verdict: str = "") -> None:
        self._close_segment(success_claimed, reason, verdict)
        if self.queue:
            self._start_task(self.queue.pop(0))
        else:
            self._finish()

    def _restored_region(self) -> None:
        """The restored task's target region (ground truth, deterministic): computed again."""
        from operators.sim.groundtruth import target_region
        self._resend_task = False
        assert self.current is not None
        try:
            self.region = target_region(self._ground_truth(), self.current.task, self.params.robot_radius,
                                        self.params.success_radius)
        except (KeyError, ValueError) as e:
            self.log.warning("no ground truth for %r: %s", self.current.task, e)
        self.send("task", TaskPrompt(text=self.current.task, header=self.ctx.header()))

    def _in_region(self) -> bool:
        return self.region is not None and self.xy is not None and self.region.contains(self._ground_truth(), self.xy)

    def _map_sp(self, rec: MissionRecord) -> float:
        """The paper's SP: the robot's final region graph, from the task's start to here (estimates)."""
        g = self.graph
        if g is None or rec.start_est_xy is None or self.est_xy is None:
            return math.nan
        anchors = {n.id: (float(n.anchor[0]), float(n.anchor[1])) for n in g.submaps}
        return graph_path_length(anchors, [tuple(e) for e in g.adjacency], rec.start_est_xy, self.est_xy)

    def _close_segment(self, success_claimed: bool, reason: str, verdict: str = "") -> None:
        rec = self.current
        assert rec is not None
        dist = self._distance_to_target(rec.task)
        radius = self.region.radius if self.region is not None else self.params.success_radius
        success = success_claimed and self._in_region()
        if success_claimed and not success:
            reason = (f"judge said yes {dist:.1f} m from the nearest target, outside the task's target region "
                      f"({radius:.1f} m with line of sight)")
        seg = dict(task=rec.task, success=success, reason=reason, path_length_m=rec.path_length_m,
                   shortest_path_m=rec.shortest_path_m, sp_pl=sp_over_pl(success, rec.shortest_path_m, rec.path_length_m),
                   map_sp_m=self._map_sp(rec), distance_to_target_m=dist, success_radius_m=radius,
                   sim_s=(self.ctx.now() - rec.started_sim_ns) / 1e9,
                   wall_s=time.monotonic() - rec.started_wall_s, verdict=verdict,
                   trajectory=rec.trajectory + ([tuple(self.xy)] if self.xy is not None else []))
        self.segments.append(seg)
        self.log.info("task %r ended: %s", rec.task,
                      json.dumps({k: v for k, v in seg.items() if k != "trajectory"}, default=float))
        self.current = None
        self._save()

    def _finish(self, stop: bool = True) -> None:
        segs = self.segments
        # a task replaced from outside neither fails nor passes the mission
        scored = [s for s in segs if not s["reason"].startswith("re-tasked")]
        ok = bool(scored) and all(s["success"] for s in scored)
        pl = sum(s["path_length_m"] for s in scored)
        sp = sum(s["shortest_path_m"] for s in scored if math.isfinite(s["shortest_path_m"]))
        map_sp = sum(s["map_sp_m"] for s in scored) if scored else math.nan
        summary = Summary(
            task=" -> ".join(s["task"] for s in segs), success=ok,
            reason="; ".join(s["reason"] for s in segs if s["reason"]) or "done",
            path_length_m=pl, shortest_path_m=sp, sp_pl=sp_over_pl(ok, sp, pl), collisions=self.collisions,
            wall_s=time.monotonic() - self.t0_wall, sim_s=(self.ctx.now() - (self.t0_sim or 0)) / 1e9,
            gaussians=self.stats.num_gaussians, submaps=self.stats.submaps_total,
            verdict=segs[-1]["verdict"] if segs else "", distance_to_target_m=segs[-1]["distance_to_target_m"] if segs else math.nan,
            map_sp_m=map_sp,
            segments=segs)
        path = self.params.summary_path or os.path.join(os.environ.get("ATLAS_FLOW_RUN_DIR", "."), "summary.json")
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as f:
            f.write(summary.to_json())
        self.log.info("mission summary (%s):\n%s", path, format_table(summary))
        self.done = True
        self._save()
        if not stop:
            return
        self.send("summary", MissionSummary(
            task=summary.task, success=summary.success, reason=summary.reason, path_length_m=pl,
            shortest_path_m=sp, sp_pl=summary.sp_pl, collisions=self.collisions, wall_s=summary.wall_s,
            sim_s=summary.sim_s, gaussians=summary.gaussians, submaps=summary.submaps, header=self.ctx.header()))
        if self.params.stop_when_done:
            self.ctx.request_stop(0)

    def teardown(self) -> None:
        """Stopped from outside (a wall-clock limit, Ctrl-C) before the tasks ended: the summary
        is still written, with the unfinished task as a failure."""
        if getattr(self, "done", True) or (self.current is None and not self.segments):
            return
        if self.current is not None:
            self._close_segment(False, "stopped before the task ended")
        self._finish(stop=False)

    # ---- inputs
    def on_input(self, name: str, msg) -> None:
        if self._refinish:
            self._refinish = False
            self._finish()
        if self.done:
            return
        if self._resend_task:
            self._restored_region()
        if name == "odom":
            x = msg.true_x if msg.true_x is not None else msg.x
            y = msg.true_y if msg.true_y is not None else msg.y
            self.xy = (x, y)
            self.est_xy = (msg.x, msg.y)
            if self.t0_sim is None:
                self.t0_sim = self.ctx.now()
            if self.current is not None:
                self.current.add_position(x, y)
            elif self.queue:
                self._start_task(self.queue.pop(0))
        elif name == "collisions":
            self.collisions = msg.count
        elif name == "map_stats":
            self.stats = msg
        elif name == "region_graph":
            self.graph = msg
        elif name == "set_task":  # re-tasking from outside replaces the current task and the plan
            if not msg.text:
                return
            replayed, self._replayed_task = self._replayed_task, ""
            if replayed and msg.text == replayed and self.current is not None and self.current.task == replayed:
                self.log.info("mission: %r from external/task is the restored task itself (latched): kept", msg.text)
                return
            self.queue = [msg.text]
            if self.current is not None:
                self._close_segment(False, f"re-tasked to {msg.text!r}")
            if self.xy is not None:
                self._start_task(self.queue.pop(0))
        elif name == "verdict":
            if self.current is not None and msg.done and msg.task == self.current.task:
                self._end_task(True, "", msg.description)
        elif name == "tick":
            if self.current is not None and (self.ctx.now() - self.current.started_sim_ns) / 1e9 > self.params.timeout_s:
                self._end_task(False, f"timed out after {self.params.timeout_s:.0f} s")
            elif self.current is not None:
                self._maybe_save()


class EndOnSummary(Operator):
    """Ends the graph of its machine when the mission summary arrives (``ends_graph: true``).

    In a graph split over machines the mission node ends only its own machine's launcher; this
    node, on each other machine, ends that one too (the sim, driver, ... of the robot)."""

    inputs = {"summary": MissionSummary}
    outputs = {}

    def on_input(self, name: str, msg) -> None:
        self.log.info("mission over (%s): stopping this machine's graph",
                      "success" if msg.success else f"failed: {msg.reason}")
        self.ctx.request_stop(0)
