"""In-process test harness: run one operator without zenoh, feed inputs, collect outputs.

    h = Harness(Doubler, {"factor": 3})
    h.feed("x", Scalar(value=2.0))
    assert h.outputs["y"][0].value == 6.0

Messages are round-tripped through the wire encoding by default, so a harness test also
checks that the operator's messages encode and decode.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from typing import Any

from .messages import Message, decode, encode
from .operator import Context, Operator


class HarnessContext(Context):
    def __init__(self, harness: "Harness", node_id: str) -> None:
        self._h = harness
        self.node_id = node_id
        self.graph = "harness"
        self.log = logging.getLogger(f"atlas.{node_id}")
        self.time_ns = 0
        self.stop_code: int | None = None

    def now(self) -> int:
        return self.time_ns

    def send(self, output: str, msg: Message) -> None:
        if self._h.roundtrip:
            msg = decode(type(msg), encode(msg))
        self._h.outputs[output].append(msg)

    def stopping(self) -> bool:
        return self.stop_code is not None

    def request_stop(self, code: int = 0) -> None:
        self.stop_code = code


class Harness:
    def __init__(
        self,
        op_cls: type[Operator],
        params: dict | None = None,
        *,
        node_id: str = "node",
        roundtrip: bool = True,
        setup: bool = True,
    ) -> None:
        self.roundtrip = roundtrip
        self.outputs: dict[str, list[Any]] = defaultdict(list)
        self.ctx = HarnessContext(self, node_id)
        self.op = op_cls(self.ctx, op_cls.parse_params(params))
        if setup:
            self.op.setup()

    def feed(self, name: str, msg: Message, *, at_ns: int | None = None) -> None:
        if name not in self.op.inputs:
            raise KeyError(f"{type(self.op).__name__} has no input {name!r}")
        if at_ns is not None:
            self.ctx.time_ns = at_ns
        if self.roundtrip:  # an input declared as Message takes any type, as in the runner
            want = self.op.inputs[name]
            msg = decode(type(msg) if want is Message else want, encode(msg))
        self.op.on_input(name, msg)

    def set_time(self, ns: int) -> None:
        self.ctx.time_ns = ns

    def take(self, output: str) -> list[Any]:
        out = self.outputs.pop(output, [])
        return out

    def close(self) -> None:
        self.op.teardown()
