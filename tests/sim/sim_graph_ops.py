"""Operators for the sim + driver graph test: a planner that talks for a while, then goes
quiet, and a probe that writes what it saw to a JSON file when the graph stops."""
from __future__ import annotations

import json

import msgspec

from atlas_flow.messages import Clock, Tick
from atlas_flow.operator import Operator
from operators.msgs import RGBD, Collisions, Odometry, Twist


class QuietingPlanner(Operator):
    class Params(msgspec.Struct, forbid_unknown_fields=True):
        v: float = 0.4
        w: float = 0.0
        talk_s: float = 2.0

    inputs = {"tick": Tick}
    outputs = {"cmd": Twist}

    def on_input(self, name, msg) -> None:
        if self.ctx.now() <= self.params.talk_s * 1e9:
            self.send("cmd", Twist(header=self.ctx.header(), v=self.params.v, w=self.params.w))


class Probe(Operator):
    class Params(msgspec.Struct, forbid_unknown_fields=True):
        path: str = "probe.json"

    inputs = {"odom": Odometry, "rgbd": RGBD, "collisions": Collisions, "clock": Clock}

    def setup(self) -> None:
        self.seen = {"odom": [], "rgbd": 0, "rgbd_shapes": [], "collisions": 0, "clock": 0}

    def on_input(self, name, msg) -> None:
        if name == "odom":
            self.seen["odom"].append([msg.header.stamp, msg.true_x, msg.true_y, msg.v])
        elif name == "rgbd":
            self.seen["rgbd"] += 1
            self.seen["rgbd_shapes"] = list(msg.rgb.shape) + [len(msg.classes)]
        elif name == "collisions":
            self.seen["collisions"] += 1
        else:
            self.seen["clock"] = max(self.seen["clock"], msg.header.stamp)
        self.seen["now"] = self.ctx.now()

    def teardown(self) -> None:
        with open(self.params.path, "w") as f:
            json.dump(self.seen, f)
