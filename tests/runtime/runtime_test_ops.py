"""Operators used only by the runtime tests (imported by the test graphs' child processes,
which get this folder on PYTHONPATH)."""
from __future__ import annotations

import json
import os
import time

import msgspec

from atlas_flow.examples import Scalar
from atlas_flow.messages import Clock, Tick
from atlas_flow.operator import Operator


class Burst(Operator):
    """On every tick, sends ``count`` Scalars back to back: value = burst * 1000 + i."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        count: int = 20

    inputs = {"tick": Tick}
    outputs = {"value": Scalar}

    def setup(self) -> None:
        self.burst = 0

    def on_input(self, name: str, msg: Tick) -> None:
        for i in range(self.params.count):
            self.send("value", Scalar(value=self.burst * 1000 + i, header=self.ctx.header()))
        self.burst += 1


class SlowSink(Operator):
    """Writes each value it handles as a JSON line, then spends ``work_s`` on it, so that
    a burst of inputs exercises the input's queue policy."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        path: str
        work_s: float = 0.01

    inputs = {"x": Scalar}
    outputs: dict = {}

    def setup(self) -> None:
        self.f = open(self.params.path, "a", encoding="utf-8")

    def on_input(self, name: str, msg: Scalar) -> None:
        self.f.write(json.dumps({"v": msg.value, "pid": os.getpid()}) + "\n")
        self.f.flush()
        time.sleep(self.params.work_s)

    def teardown(self) -> None:
        self.f.close()


class ClockSource(Operator):
    """Publishes the graph clock (for sim-clock graphs)."""

    inputs = {"tick": Tick}
    outputs = {"clock": Clock}

    def on_input(self, name: str, msg: Tick) -> None:
        self.send("clock", Clock(header=self.ctx.header(stamp=msg.header.stamp)))


class EnvProbe(Operator):
    """Writes, once, what its process looks like: pid, parent, a few variables, a draw from
    numpy's global RNG (forked siblings must not share it)."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        path: str

    inputs = {"tick": Tick}
    outputs: dict = {}

    def setup(self) -> None:
        import numpy as np

        with open(self.params.path, "a", encoding="utf-8") as f:
            f.write(json.dumps({"node": self.ctx.node_id, "pid": os.getpid(), "ppid": os.getppid(),
                                "pgid": os.getpgid(0), "cwd": os.getcwd(),
                                "env": {k: v for k, v in os.environ.items() if k.startswith(("ATLAS_", "PROBE_"))},
                                "draw": float(np.random.random())}) + "\n")
