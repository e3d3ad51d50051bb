"""Operators used only by the runtime tests (imported by the test graphs' child processes,
which get this folder on PYTHONPATH)."""
from __future__ import annotations

import json
import os
import time

import msgspec

from atlas_flow.examples import Blob, Scalar
from atlas_flow.messages import Clock, NDArray, Tick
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


class BigSource(Operator):
    """On every tick, sends a Blob of ``size`` bytes whose content is a function of its
    sequence number (``(seq + i) % 251``), so a receiver can check every byte."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        size: int = 300_000

    inputs = {"tick": Tick}
    outputs = {"blob": Blob}

    def setup(self) -> None:
        import numpy as np

        self.base = np.arange(self.params.size, dtype=np.int64)
        self.n = 0

    def on_input(self, name: str, msg: Tick) -> None:
        import numpy as np

        self.n += 1
        data = ((self.base + self.n) % 251).astype(np.uint8)
        self.send("blob", Blob(data=NDArray.of(data), sent_ns=self.n, header=self.ctx.header()))


class BlobCheck(Operator):
    """Checks every byte of each Blob from BigSource and writes one JSON line per Blob."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        path: str

    inputs = {"blob": Blob}
    outputs: dict = {}

    def setup(self) -> None:
        self.f = open(self.params.path, "a", encoding="utf-8")

    def on_input(self, name: str, msg: Blob) -> None:
        import numpy as np

        a = msg.data.array()
        want = ((np.arange(a.size, dtype=np.int64) + msg.sent_ns) % 251).astype(np.uint8)
        self.f.write(json.dumps({"n": msg.sent_ns, "size": int(a.size), "ok": bool(np.array_equal(a, want)),
                                 "readonly": not a.flags.writeable}) + "\n")
        self.f.flush()

    def teardown(self) -> None:
        self.f.close()


class OrderSink(Operator):
    """Records, for every value and tick, its order, the thread its hook ran on, and whether a
    hook ever started while another was running (the runtime promises never)."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        path: str

    inputs = {"x": Scalar, "tick": Tick}
    outputs: dict = {}

    def setup(self) -> None:
        import threading

        self.threading = threading
        self.busy = False
        self.f = open(self.params.path, "a", encoding="utf-8")

    def on_input(self, name: str, msg) -> None:
        overlap = self.busy
        self.busy = True
        try:
            time.sleep(0.0002)   # a window in which a second, concurrent hook would be seen
            line = {"in": name, "v": getattr(msg, "value", None), "overlap": overlap,
                    "main": self.threading.current_thread() is self.threading.main_thread()}
            self.f.write(json.dumps(line) + "\n")
            self.f.flush()
        finally:
            self.busy = False

    def teardown(self) -> None:
        self.f.close()
