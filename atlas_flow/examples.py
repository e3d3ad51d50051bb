"""Small real operators for examples, tests and benchmarks of the runtime itself."""

from __future__ import annotations

import json
import os
import time
from typing import Any

import msgspec
import numpy as np

from .messages import Message, NDArray, Tick
from .operator import Operator


class Scalar(Message, kw_only=True):
    value: float = 0.0


class Blob(Message, kw_only=True):
    """A payload of arbitrary size, with the sender's monotonic send time."""

    data: NDArray
    sent_ns: int = 0


class Counter(Operator):
    """Counts ticks and publishes the count."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        start: float = 0.0
        step: float = 1.0
        limit: int = 0  # stop (exit 0) after this many values; 0 = never

    inputs = {"tick": Tick}
    outputs = {"value": Scalar}

    def setup(self) -> None:
        self.n = 0

    def on_input(self, name: str, msg: Tick) -> None:
        if self.params.limit and self.n >= self.params.limit:
            self.ctx.request_stop(0)
            return
        self.send("value", Scalar(value=self.params.start + self.n * self.params.step, header=self.ctx.header()))
        self.n += 1


class Scale(Operator):
    class Params(msgspec.Struct, forbid_unknown_fields=True):
        factor: float = 2.0
        crash_after: int = 0  # raise on this input number (tests the restart policy); 0 = never

    inputs = {"x": Scalar}
    outputs = {"y": Scalar}

    def setup(self) -> None:
        self.n = 0

    def on_input(self, name: str, msg: Scalar) -> None:
        self.n += 1
        if self.params.crash_after and self.n >= self.params.crash_after:
            raise RuntimeError(f"crashing on purpose at input {self.n}")
        self.send("y", Scalar(value=msg.value * self.params.factor, header=self.ctx.header(stamp=msg.header.stamp)))


class Sum(Operator):
    """Adds the latest values of two inputs."""

    inputs = {"a": Scalar, "b": Scalar}
    outputs = {"sum": Scalar}

    def setup(self) -> None:
        self.last: dict[str, float] = {}

    def on_input(self, name: str, msg: Scalar) -> None:
        self.last[name] = msg.value
        if len(self.last) == 2:
            self.send("sum", Scalar(value=self.last["a"] + self.last["b"], header=self.ctx.header()))


class Collect(Operator):
    """Writes every input it gets as a JSON line (to ``path``) and stops after ``count``."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        path: str = ""
        count: int = 0

    inputs = {"x": Message}  # any type
    outputs = {}

    def setup(self) -> None:
        self.n = 0
        self.f = open(self.params.path, "a", encoding="utf-8") if self.params.path else None

    def on_input(self, name: str, msg) -> None:
        self.n += 1
        line: dict[str, Any] = {"n": self.n, "pid": os.getpid(), "now": self.ctx.now()}
        if isinstance(msg, bytes):
            line["bytes"] = len(msg)
        else:
            line["value"] = getattr(msg, "value", None)
            line["type"] = type(msg).__name__
        if self.f:
            self.f.write(json.dumps(line) + "\n")
            self.f.flush()
        else:
            self.log.info("got %s", line)
        if self.params.count and self.n >= self.params.count:
            self.ctx.request_stop(0)

    def teardown(self) -> None:
        if self.f:
            self.f.close()


class Pong(Operator):
    """Sends every Blob straight back (round-trip benchmarks)."""

    inputs = {"ping": Blob}
    outputs = {"pong": Blob}

    def on_input(self, name: str, msg: Blob) -> None:
        self.send("pong", msg)


class Ping(Operator):
    """Round-trip meter: sends Blobs of the given sizes to a Pong, one at a time, and writes
    the measured round trips (seconds) as JSON to ``out``; then stops the graph."""

    class Params(msgspec.Struct, forbid_unknown_fields=True):
        sizes: list[int] = msgspec.field(default_factory=lambda: [64])
        rounds: int = 200
        warmup: int = 20
        out: str = "pingpong.json"

    inputs = {"pong": Blob, "tick": Tick}
    outputs = {"ping": Blob}

    def setup(self) -> None:
        self.results: dict[str, list[float]] = {}
        self.plan = [(s, i) for s in self.params.sizes for i in range(self.params.warmup + self.params.rounds)]
        self.k = -1
        self.t0 = 0.0
        self.token = 0
        self.started = False
        self.heard = False
        self._payloads: dict[int, NDArray] = {}

    def _next(self) -> None:
        self.k += 1
        if self.k >= len(self.plan):
            with open(self.params.out, "w") as f:
                json.dump(self.results, f)
            self.ctx.request_stop(0)
            return
        self._send()

    def _send(self) -> None:
        size, _ = self.plan[self.k]
        # built once over a bytes buffer (as a raw zenoh sender keeps its bytes): sent as it is
        data = self._payloads.setdefault(size, NDArray.of(np.frombuffer(bytes(size), np.uint8)))
        self.t0 = time.perf_counter()
        self.token = time.perf_counter_ns()  # the echo must carry it: answers to a resent ping are told apart
        self.send("ping", Blob(data=data, sent_ns=self.token))

    def on_input(self, name: str, msg) -> None:
        if name == "tick":
            if not self.started:  # first tick: start
                self.started = True
                self._next()
            elif not self.heard and self.k < len(self.plan):
                # nothing came back for a whole tick: the ping was lost (sent before the pong
                # side had subscribed), so send it again
                self._send()
            self.heard = False
            return
        if msg.sent_ns != self.token:
            return
        dt = time.perf_counter() - self.t0
        self.heard = True
        size, i = self.plan[self.k]
        if i >= self.params.warmup:
            self.results.setdefault(str(size), []).append(dt)
        self._next()
