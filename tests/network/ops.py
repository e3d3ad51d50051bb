"""Operators of the two-machine test graph (robot: sensor + the base driver; gpu: planner).

They are the split of the ATLAS graph reduced to its link (graphs/split_robot_gpu.yaml is the whole
mission): the robot streams
its odometry to the gpu machine, the gpu machine turns it into velocity commands, and the
robot's driver (the real ``operators.driver.operator:Driver``) forwards fresh commands to the
base and stops it when they go stale. ``Tap`` operators write what each side saw as JSON
lines with the receive time, which is what the link-loss test measures from.
"""
from __future__ import annotations

import json
import math

import msgspec

from atlas_flow.messages import Tick
from atlas_flow.operator import Operator
from operators.msgs import Odometry, Pose, Twist


class Sensor(Operator):
    """Robot side: a base moving on a circle; publishes its odometry on every tick."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        radius: float = 2.0
        speed: float = 0.5

    inputs = {"tick": Tick}
    outputs = {"odom": Odometry}

    def on_input(self, name: str, msg: Tick) -> None:
        t = msg.header.stamp / 1e9
        a = self.params.speed * t / self.params.radius
        x, y = self.params.radius * math.cos(a), self.params.radius * math.sin(a)
        self.send("odom", Odometry(pose=Pose(t=[x, y, 0.0]), x=x, y=y, theta=a + math.pi / 2,
                                   v=self.params.speed, header=self.ctx.header(frame_id="world")))


class Planner(Operator):
    """GPU side: steers back to the circle of ``radius`` around the origin (a proportional
    controller on the radial error); the command keeps the odometry's stamp and seq in
    ``frame_id`` so the robot side can tell which of its samples made it round trip."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        radius: float = 2.0
        speed: float = 0.5
        gain: float = 1.0

    inputs = {"odom": Odometry}
    outputs = {"cmd": Twist}

    def on_input(self, name: str, msg: Odometry) -> None:
        err = math.hypot(msg.x, msg.y) - self.params.radius
        w = self.params.speed / self.params.radius - self.params.gain * err
        self.send("cmd", Twist(v=self.params.speed, w=w,
                               header=self.ctx.header(frame_id=f"odom:{msg.header.seq}")))


class _Tap(Operator):
    """Writes one JSON line per input sample: input name, receive time (graph clock, ns),
    the sample's stamp/seq/frame and its main values."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        path: str

    outputs: dict = {}

    def setup(self) -> None:
        self.f = open(self.params.path, "a", encoding="utf-8")

    def on_input(self, name: str, msg) -> None:
        row = {"input": name, "rx": self.ctx.now(), "stamp": msg.header.stamp, "seq": msg.header.seq,
               "frame": msg.header.frame_id}
        for f in ("v", "w", "x", "y"):
            if hasattr(msg, f):
                row[f] = getattr(msg, f)
        self.f.write(json.dumps(row) + "\n")
        self.f.flush()

    def teardown(self) -> None:
        self.f.close()


class RobotTap(_Tap):
    inputs = {"cmd": Twist, "cmd_vel": Twist, "odom": Odometry}


class GpuTap(_Tap):
    inputs = {"odom": Odometry}


def read_tap(path: str) -> list[dict]:
    try:
        with open(path, encoding="utf-8") as f:
            return [json.loads(line) for line in f if line.strip()]
    except FileNotFoundError:
        return []
