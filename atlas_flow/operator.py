"""The Operator API: what an operator author writes against.

An operator is a class with declared ``inputs`` and ``outputs`` (name -> message type), a
``Params`` struct, and the hooks ``setup``, ``on_input`` and ``teardown``. The runtime calls
the hooks from one thread, one input at a time, so operator code needs no locks.

    class Doubler(Operator):
        class Params(msgspec.Struct, forbid_unknown_fields=True):
            factor: float = 2.0
        inputs = {"x": Scalar}
        outputs = {"y": Scalar}

        def on_input(self, name, msg):
            self.send("y", Scalar(value=msg.value * self.params.factor, header=self.ctx.header()))

The same class runs in its own process under the runner (over zenoh) or in-process under
``atlas_flow.harness.Harness`` (tests).
"""

from __future__ import annotations

import logging
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar, Generic, TypeVar

import msgspec

from .messages import Header, Message

RUN_DIR_ENV = "ATLAS_FLOW_RUN_DIR"  # set by the launcher: the run's directory, shared by a node's restarts
RESTART_ENV = "ATLAS_FLOW_RESTART"  # set by the launcher: how many times this node was restarted (0: first start)


def state_path(setting: str, name: str) -> Path | None:
    """Where a node keeps what must survive its restarts (a checkpoint file or folder): for
    ``auto``, ``name`` in the run directory the launcher gives (``$ATLAS_FLOW_RUN_DIR``: shared by
    the node's processes within one run, new for every run), None outside a launched run; ``""``:
    nowhere (off); anything else: that path."""
    if not setting:
        return None
    if setting == "auto":
        run_dir = os.environ.get(RUN_DIR_ENV)
        return Path(run_dir) / name if run_dir else None
    return Path(setting)


class NoParams(msgspec.Struct, forbid_unknown_fields=True):
    pass


P = TypeVar("P", bound=msgspec.Struct)


class Context(ABC):
    """What the runtime gives an operator. Subclassed by the runner and by the harness."""

    node_id: str = ""
    graph: str = ""
    log: logging.Logger

    @abstractmethod
    def now(self) -> int:
        """Graph-clock time in nanoseconds (wall, sim or replay clock)."""

    @abstractmethod
    def send(self, output: str, msg: Message) -> None:
        """Publish ``msg`` on this node's ``output``."""

    def stopping(self) -> bool:
        """True once a stop was requested; long-running work in a hook should return."""
        return False

    def request_stop(self, code: int = 0) -> None:
        """Ask the runtime to stop this operator (it exits with ``code``)."""

    def header(self, frame_id: str = "", stamp: int | None = None) -> Header:
        """A header stamped with the graph clock (or ``stamp``) and a per-node sequence number."""
        self._seq = getattr(self, "_seq", 0) + 1
        return Header(stamp=self.now() if stamp is None else stamp, seq=self._seq, frame_id=frame_id)


class Operator(Generic[P]):
    Params: ClassVar[type[msgspec.Struct]] = NoParams
    inputs: ClassVar[dict[str, type[Message]]] = {}
    outputs: ClassVar[dict[str, type[Message]]] = {}

    def __init__(self, ctx: Context, params: Any) -> None:
        self.ctx = ctx
        self.params: P = params
        self.log = ctx.log

    # ---- hooks
    def setup(self) -> None:
        """Called once before the first input."""

    def on_input(self, name: str, msg: Any) -> None:
        """Called for every input sample, in arrival order, never concurrently."""

    def teardown(self) -> None:
        """Called once on stop (also after an exception in a hook)."""

    # ---- helpers
    def send(self, output: str, msg: Message) -> None:
        if output not in self.outputs:
            raise KeyError(f"{type(self).__name__} has no output {output!r} (declared: {sorted(self.outputs)})")
        self.ctx.send(output, msg)

    @classmethod
    def parse_params(cls, raw: dict | None) -> msgspec.Struct:
        """Validate raw params (from YAML) into the Params struct; raises msgspec.ValidationError."""
        return msgspec.convert(raw or {}, cls.Params, strict=False)
