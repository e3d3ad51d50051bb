"""Message base types, ndarray fields, the type registry and wire encoding.

Every message is a ``msgspec.Struct`` subclass of :class:`Message` carrying a :class:`Header`.
Arrays travel as :class:`NDArray` (dtype, shape, raw bytes); decoding gives a ``memoryview``
over the received buffer, so ``.array()`` is a zero-copy ``np.frombuffer``.

A message type is named ``module:QualName`` (importable, so tools such as ``atlas-flow echo``
can decode a topic without knowing its types in advance) and identified on the wire by that
name plus a short hash of its JSON schema.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import math
from functools import lru_cache
from typing import Any, ClassVar

import msgspec
import numpy as np


class Header(msgspec.Struct, kw_only=True):
    stamp: int = 0  # nanoseconds on the graph clock
    seq: int = 0
    frame_id: str = ""


class Message(msgspec.Struct, kw_only=True):
    """Base of all messages. Subclasses add fields; all fields after ``header`` need defaults
    or the subclass passes ``kw_only=True`` (recommended: ``class Foo(Message, kw_only=True)``)."""

    header: Header = msgspec.field(default_factory=Header)


class NDArray(msgspec.Struct, array_like=True):
    """An n-dimensional array on the wire: dtype string (numpy ``dtype.str``), shape, bytes."""

    dtype: str
    shape: list[int]
    data: memoryview

    def __post_init__(self) -> None:
        # runs on decode too: a sample whose bytes do not fit its dtype and shape is rejected
        # (dropped and counted by the receiver) instead of failing later in .array()
        try:
            dt = np.dtype(self.dtype)
        except TypeError:
            raise ValueError(f"unknown dtype {self.dtype!r}") from None
        if dt.hasobject or dt.itemsize == 0:
            raise ValueError(f"dtype {self.dtype!r} cannot travel")
        if any(d < 0 for d in self.shape):
            raise ValueError(f"negative dimension in {self.shape}")
        if math.prod(self.shape) * dt.itemsize != len(self.data):
            raise ValueError(f"{len(self.data)} bytes do not fit shape {self.shape} of {self.dtype}")

    @classmethod
    def of(cls, a: Any) -> "NDArray":
        a = np.asarray(a)
        shape = list(a.shape)  # kept as given: a 0-d array stays 0-d
        a = np.ascontiguousarray(a)
        return cls(a.dtype.str, shape, memoryview(a).cast("B") if a.size else memoryview(b""))

    def array(self) -> np.ndarray:
        """Zero-copy view (read-only when it views a received buffer)."""
        return np.frombuffer(self.data, dtype=np.dtype(self.dtype)).reshape(self.shape)

    def __eq__(self, other: object) -> bool:  # memoryview equality is element-wise; keep it exact
        return (
            isinstance(other, NDArray)
            and self.dtype == other.dtype
            and list(self.shape) == list(other.shape)
            and bytes(self.data) == bytes(other.data)
        )


class Tick(Message, kw_only=True):
    """Delivered by the built-in timer sources ``timer/hz/N`` and ``timer/ms/N``."""

    count: int = 0


class Clock(Message, kw_only=True):
    """The graph clock, published by a sim or by replay: ``header.stamp`` is the time."""


class Diagnostics(Message, kw_only=True):
    """Published by every runner once a second on ``atlas/<graph>/<node>/_diag``."""

    node: str = ""
    pid: int = 0
    received: dict[str, int] = {}
    dropped: dict[str, int] = {}   # per input: malformed / wrong type / queue overflow
    sent: dict[str, int] = {}
    errors: int = 0


# ---------------------------------------------------------------- names, schemas, registry

def type_name(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def resolve_type(name: str) -> type[Message]:
    """Import a message type from its ``module:QualName``. Raises ``LookupError``."""
    module, _, qual = name.partition(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in qual.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError, ValueError) as e:
        raise LookupError(f"unknown message type {name!r}: {e}") from None
    if not (isinstance(obj, type) and issubclass(obj, msgspec.Struct)):
        raise LookupError(f"{name!r} is not a message type")
    return obj


def inline_schema(cls: type) -> dict:
    """JSON Schema of ``cls`` with the top level inlined (``type: object``), ``$defs`` kept."""
    schema = msgspec.json.schema(cls)
    ref = schema.get("$ref")
    defs = schema.get("$defs", {})
    if ref:
        top = dict(defs[ref.rsplit("/", 1)[-1]])
        rest = {k: v for k, v in defs.items() if f"#/$defs/{k}" != ref or _referenced(k, defs)}
        if rest:
            top["$defs"] = rest
        return top
    return schema


def _referenced(name: str, defs: dict) -> bool:
    needle = f'"#/$defs/{name}"'
    return any(needle in json.dumps(v) for v in defs.values())


@lru_cache(maxsize=None)
def schema_hash(cls: type) -> str:
    text = json.dumps(msgspec.json.schema(cls), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def attachment_for(cls: type) -> bytes:
    """What travels as the zenoh attachment of each sample: ``type_name#schema_hash``."""
    return f"{type_name(cls)}#{schema_hash(cls)}".encode()


def parse_attachment(att: bytes | None) -> tuple[str, str]:
    if not att:
        return "", ""
    name, _, h = bytes(att).decode("utf-8", "replace").partition("#")
    return name, h


_encoder = msgspec.msgpack.Encoder()


def encode(msg: msgspec.Struct) -> bytes:
    return _encoder.encode(msg)


@lru_cache(maxsize=None)
def decoder_for(cls: type) -> msgspec.msgpack.Decoder:
    return msgspec.msgpack.Decoder(cls)


def decode(cls: type, data: bytes | memoryview) -> Any:
    """Decode ``data`` as ``cls``. Raises ``msgspec.DecodeError``/``ValidationError`` on bad input."""
    return decoder_for(cls).decode(data)


class Ack(Message, kw_only=True):
    """Lockstep mode (deterministic replay): a runner publishes this on
    ``atlas/<graph>/<node>/_ack`` after it has fully handled one input (hook returned, all its
    sends published). ``received`` counts inputs handled so far (clock samples included),
    ``sent`` counts samples published per output so far."""

    node: str = ""
    received: int = 0
    sent: dict[str, int] = {}
    last_input: str = ""


class Step(Message, kw_only=True):
    """Gated lockstep (deterministic replay): tells runner ``node`` to handle its next sample of
    ``input`` (``__clock__`` for the graph clock), published on ``atlas/<graph>/<node>/_step``.
    ``count`` numbers the steps sent to that node."""

    node: str = ""
    input: str = ""
    count: int = 0
    k: int = 0        # the receive index of the sample to handle (replay by trace); 0: the next one
