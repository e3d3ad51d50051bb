"""Small operators for the record/replay tests (imported by runner processes via PYTHONPATH)."""
from __future__ import annotations

import threading

import msgspec

from atlas_flow.messages import Clock, Tick
from atlas_flow.operator import Operator
from operators.msgs import Odometry, Pose, Twist


class Source(Operator):
    """Publishes an odometry sample per tick (x = tick count, y = clock time in s)."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        limit: int = 0           # stop the node after this many samples (0: never)
        delay_s: float = 0.0     # publish nothing during the first seconds (a recorder connects)

    inputs = {"tick": Tick}
    outputs = {"odom": Odometry}

    def setup(self) -> None:
        self.n = 0
        self.t0: int | None = None

    def on_input(self, name, msg) -> None:
        if self.t0 is None:
            self.t0 = self.ctx.now()
        if self.ctx.now() - self.t0 < self.params.delay_s * 1e9:
            return
        self.n += 1
        now = self.ctx.now()
        self.send("odom", Odometry(header=self.ctx.header("world"), pose=Pose(t=[float(self.n), 0.0, 0.0]),
                                   x=float(self.n), y=now / 1e9))
        if self.params.limit and self.n >= self.params.limit:
            self.ctx.request_stop(0)


class SimClock(Operator):
    """A sim clock that advances 10 ms every 10 ms of wall time, from its own thread (like a
    simulator's loop: on a sim-clock graph its timers would wait for the clock it publishes)."""

    inputs = {}
    outputs = {"clock": Clock}

    def setup(self) -> None:
        self.t = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(0.01):
            self.t += 10_000_000
            c = Clock()
            c.header.stamp = self.t
            self.send("clock", c)

    def teardown(self) -> None:
        self._stop.set()
        self._thread.join()


class Double(Operator):
    """twist.v = factor * odom.x; twist.w = graph time (s) when handled."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        factor: float = 2.0

    inputs = {"odom": Odometry}
    outputs = {"twist": Twist}

    def on_input(self, name, msg) -> None:
        self.send("twist", Twist(header=self.ctx.header(), v=msg.x * self.params.factor, w=self.ctx.now() / 1e9))


class Twice(Double):
    """``Double`` under another name: a graph of another version (tests/replay)."""


class Mix(Operator):
    """Order-sensitive: on every input, emits the last odom x and last twist v it has seen, so
    its output depends on how the two streams interleave (deterministic only in lockstep)."""

    inputs = {"odom": Odometry, "twist": Twist}
    outputs = {"mixed": Odometry}

    def setup(self) -> None:
        self.x = -1.0
        self.v = -1.0
        self.count = 0

    def on_input(self, name, msg) -> None:
        if name == "odom":
            self.x = msg.x
        else:
            self.v = msg.v
        self.count += 1
        self.send("mixed", Odometry(header=self.ctx.header(), pose=Pose(), x=self.x, y=self.v,
                                    theta=float(self.count)))
