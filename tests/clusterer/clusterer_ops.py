"""Operators for the clusterer's real-process test (imported by runner processes via PYTHONPATH):
a feed that plays a mapper and an encoder (synthetic submaps, then two tasks), and a tap."""
from __future__ import annotations

import json

import msgspec

from atlas_flow.messages import NDArray, Tick
from atlas_flow.operator import Operator
from operators.testing.submaps import SynthWorld, synthetic_submap
from operators.msgs import Pose, RegionGraph, SubmapSummary, TaskEmbedding

WORLD = SynthWorld.make(classes=8, seed=2)


class Feed(Operator):
    """Plays mapper and encoder: sends submap k (again on each tick, so a late subscriber still
    gets it) until the clusterer's graph holds it, then task A likewise, then task B once."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        submaps: int = 3

    inputs = {"tick": Tick, "graph": RegionGraph}
    outputs = {"submaps": SubmapSummary, "task": TaskEmbedding}

    def setup(self) -> None:
        self.seen_submaps: set[int] = set()
        self.seen_task = ""
        self.sent_b = False

    def on_input(self, name, msg) -> None:
        if name == "graph":
            self.seen_submaps = {s.id for s in msg.submaps}
            self.seen_task = msg.task
            return
        todo = [k for k in range(self.params.submaps) if k not in self.seen_submaps]
        if todo:
            k = todo[0]
            sub = synthetic_submap(WORLD, n=1500, seed=k, origin=(4.0 * k, 0.0))
            self.send("submaps", SubmapSummary(header=self.ctx.header("world"), submap_id=k,
                                               anchor=Pose(t=[4.0 * k + 2, 2.0, 0.0]),
                                               positions=NDArray.of(sub.positions),
                                               features=NDArray.of(sub.features), num_gaussians=1500))
        elif self.seen_task not in ("task A", "task B"):
            self._task(3, "task A")
        elif self.seen_task == "task A" and not self.sent_b:
            self.sent_b = True
            self._task(5, "task B")

    def _task(self, cls: int, text: str) -> None:
        t = WORLD.task_msg(cls, text)
        t.header = self.ctx.header()
        self.send("task", t)


class Tap(Operator):
    """Writes one JSON line per region graph (received time, task, per-region ids and scores);
    ends the graph once it has both the task ``until`` and a graph scored for it."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        path: str = ""
        until: str = "task B"

    inputs = {"graph": RegionGraph, "task": TaskEmbedding}
    outputs = {}

    def setup(self) -> None:
        self.seen: set[str] = set()          # which inputs have carried the task ``until``

    def on_input(self, name, msg) -> None:
        rec = {"input": name, "now": self.ctx.now(), "stamp": msg.header.stamp, "task": getattr(msg, "task", msg.text if name == "task" else "")}
        if name == "graph":
            rec.update(submaps=[s.id for s in msg.submaps], ids=[r.id for r in msg.regions],
                       parents=[r.parent for r in msg.regions], scores=[r.score for r in msg.regions])
        with open(self.params.path, "a", encoding="utf-8") as f:
            f.write(json.dumps(rec) + "\n")
        # the two inputs are separate subscriptions: the re-scored graph can arrive before the task
        # that caused it, so stop only once both are in
        if rec["task"] == self.params.until:
            self.seen.add(name)
        if self.seen == {"graph", "task"}:
            self.ctx.request_stop(0)
