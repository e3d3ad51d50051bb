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
import os
from functools import lru_cache
from typing import Any, Union, cast

import msgspec


class _LazyNumpy:
    """numpy, imported on first use: the launcher and the CLI never need it, and its import is
    a good part of a graph's start-up. The first use replaces this object by the module."""

    def __getattr__(self, name: str) -> Any:
        import numpy

        globals()["np"] = numpy
        return getattr(numpy, name)


np: Any = _LazyNumpy()


class Header(msgspec.Struct, kw_only=True):
    stamp: int = 0  # nanoseconds on the graph clock
    seq: int = 0
    frame_id: str = ""


class Message(msgspec.Struct, kw_only=True):
    """Base of all messages. Subclasses add fields; all fields after ``header`` need defaults
    or the subclass passes ``kw_only=True`` (recommended: ``class Foo(Message, kw_only=True)``)."""

    header: Header = msgspec.field(default_factory=Header)


_ITEMSIZE: dict[str, int] = {}  # dtype string -> item size, for the dtypes seen that can travel


def _itemsize(dtype: str) -> int:
    """Item size of a dtype that can travel (numpy ``dtype.str``), else ValueError."""
    try:
        dt = np.dtype(dtype)
    except TypeError:
        raise ValueError(f"unknown dtype {dtype!r}") from None
    if dt.hasobject or dt.itemsize == 0:
        raise ValueError(f"dtype {dtype!r} cannot travel")
    if len(_ITEMSIZE) < 1024:  # bounded: the strings come from the wire
        _ITEMSIZE[dtype] = dt.itemsize
    return int(dt.itemsize)


class NDArray(msgspec.Struct, array_like=True):
    """An n-dimensional array on the wire: dtype string (numpy ``dtype.str``), shape, bytes."""

    dtype: str
    shape: list[int]
    data: memoryview

    def __post_init__(self) -> None:
        # runs on decode too: a sample whose bytes do not fit its dtype and shape is rejected
        # (dropped and counted by the receiver) instead of failing later in .array(). Twice per
        # received split sample (the empty slot, then the array): the dtype's check is cached.
        itemsize = _ITEMSIZE.get(self.dtype) or _itemsize(self.dtype)
        shape = self.shape
        if shape and min(shape) < 0:
            raise ValueError(f"negative dimension in {shape}")
        if math.prod(shape) * itemsize != len(self.data):
            raise ValueError(f"{len(self.data)} bytes do not fit shape {shape} of {self.dtype}")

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
    dropped: dict[str, int] = {}  # per input: malformed / wrong type / queue overflow
    sent: dict[str, int] = {}
    errors: int = 0


class InputStats(msgspec.Struct, kw_only=True):
    """One input of a node over the last stats period (see :class:`NodeStats`)."""

    received: int = 0  # samples so far (cumulative)
    dropped: int = 0  # queue overflow + bad samples so far (cumulative)
    rate_hz: float = 0.0  # samples received per wall second, this period
    handled: int = 0  # hook calls this period
    inline: int = 0  # of those, run straight from the transport's thread (no hand-off)
    hook_ms_mean: float = 0.0
    hook_ms_max: float = 0.0
    busy: float = 0.0  # fraction of the period spent in this input's hook
    age_ms_p50: float = -1.0  # graph-clock age of the message at use (now - header.stamp); -1: none
    age_ms_max: float = -1.0


class NodeStats(Message, kw_only=True):
    """Published by every runner once a second on ``atlas/<graph>/<node>/_stats``: what
    ``atlas-flow top`` shows."""

    node: str = ""
    pid: int = 0
    period_s: float = 0.0  # wall seconds this report covers
    cpu_percent: float = 0.0  # process CPU time over the period, all threads (100 = one core)
    rss_bytes: int = 0
    threads: int = 0
    inputs: dict[str, InputStats] = {}
    sent: dict[str, int] = {}  # per output, cumulative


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
    return cast("type[Message]", obj)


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


@lru_cache(maxsize=None)
def attachment_for(cls: type) -> bytes:
    """What travels as the zenoh attachment of each sample: ``type_name#schema_hash``."""
    return f"{type_name(cls)}#{schema_hash(cls)}".encode()


def parse_attachment(att: bytes | None) -> tuple[str, str]:
    """``(type name, schema hash)`` of an attachment, of either wire version."""
    if not att:
        return "", ""
    head = bytes(att).split(FRAME_SEP, 1)[0]
    name, _, h = head.decode("utf-8", "replace").partition("#")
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
    k: int = 0  # the receive index of the sample to handle (replay by trace); 0: the next one


# ---------------------------------------------------------------- wire format (docs/transport.md)
#
# v1: payload = the whole message as one msgpack document; attachment = b"type#hash".
# v2 (split): payload = the raw bytes of the message's largest array; attachment =
#     b"type#hash" + FRAME_SEP + msgpack(Frame), the frame holding where that array sits, its
#     dtype and shape, and the rest of the message (msgpack, the array replaced by an empty one).
# Senders use v2 for messages with an array of at least SPLIT_MIN_BYTES; receivers take both.

WIRE_VERSION = 2
FRAME_SEP = b"\x00"
SPLIT_MIN_BYTES = int(os.environ.get("ATLAS_FLOW_SPLIT_MIN", 16 * 1024))


class WireError(ValueError):
    """A split (v2) sample that does not describe a message of its type."""


class Frame(msgspec.Struct, array_like=True):
    version: int
    path: list[Union[str, int]]
    dtype: str
    shape: list[int]
    rest: memoryview


_frame_decoder = msgspec.msgpack.Decoder(Frame)


def split_attachment(att: bytes | None) -> tuple[str, str, bytes | None]:
    """``(type name, schema hash, frame bytes or None for a v1 sample)``."""
    if not att:
        return "", "", None
    att = bytes(att)
    head, sep, frame = att.partition(FRAME_SEP)
    name, _, h = head.decode("utf-8", "replace").partition("#")
    return name, h, (frame if sep else None)


def largest_array(msg: Any, min_bytes: int = 0) -> tuple[list, NDArray] | None:
    """Path (field names / list indices) to the message's largest :class:`NDArray` of at least
    ``min_bytes``, and that array; None if there is none."""
    fixed = _array_fields(msg.__class__)
    if fixed is not None:  # arrays only in top-level NDArray fields: no walk
        top, top_n = None, min_bytes - 1
        for f in fixed:
            a = getattr(msg, f)
            if isinstance(a, NDArray) and len(a.data) > top_n:
                top, top_n = f, len(a.data)
        return ([top], getattr(msg, top)) if top is not None else None
    best: list[Any] = [None, None, min_bytes - 1]

    def walk(obj: Any, path: list, depth: int) -> None:
        if isinstance(obj, NDArray):
            n = len(obj.data)
            if n > best[2]:
                best[:] = [list(path), obj, n]
        elif isinstance(obj, msgspec.Struct) and depth < 6:
            for f in _container_fields(type(obj)):
                v = getattr(obj, f)
                if isinstance(v, (msgspec.Struct, list)):
                    walk(v, path + [f], depth + 1)
        elif isinstance(obj, list) and depth < 6 and obj and isinstance(obj[0], (msgspec.Struct, list)):
            for i, v in enumerate(obj):
                walk(v, path + [i], depth + 1)

    walk(msg, [], 0)
    return (best[0], best[1]) if best[1] is not None else None


@lru_cache(maxsize=None)
def _array_fields(cls: type) -> tuple[str, ...] | None:
    """The fields of a struct type typed exactly :class:`NDArray` when those are the only places
    an array can be (its other struct fields hold none, at any depth), else None (walk it)."""
    if not (isinstance(cls, type) and issubclass(cls, msgspec.Struct)):
        return None
    out = []
    for f in msgspec.structs.fields(cls):
        if f.name not in _container_fields(cls):
            continue
        if f.type is NDArray:
            out.append(f.name)
        elif not (isinstance(f.type, type) and issubclass(f.type, msgspec.Struct) and _array_fields(f.type) == ()):
            return None
    return tuple(out)


@lru_cache(maxsize=None)
def _container_fields(cls: type) -> tuple[str, ...]:
    """The fields of a struct type that can hold an array (a struct, a list, or untyped)."""
    out = []
    for f in msgspec.structs.fields(cls):
        t = repr(f.type)
        if (
            "NDArray" in t
            or "list" in t
            or "List" in t
            or "Any" in t
            or "Union" in t
            or "|" in t
            or (isinstance(f.type, type) and issubclass(f.type, msgspec.Struct))
        ):
            out.append(f.name)
    return tuple(out)


@lru_cache(maxsize=64)
def _placeholder(dtype: str) -> "NDArray":
    return NDArray(dtype, [0], memoryview(b""))


def _get_at(obj: Any, path: list) -> Any:
    for p in path:
        obj = obj[p] if isinstance(p, int) else getattr(obj, p)
    return obj


def _replace_at(obj: Any, path: list, value: Any) -> Any:
    """A copy of ``obj`` with the thing at ``path`` replaced (shallow copies along the path only;
    ``obj`` itself is not changed)."""
    if not path:
        return value
    p, rest = path[0], path[1:]
    if isinstance(p, int):
        if not isinstance(obj, list) or not -len(obj) <= p < len(obj):
            raise WireError(f"bad path element {p!r}")
        out = list(obj)
        out[p] = _replace_at(obj[p], rest, value)
        return out
    if not isinstance(obj, msgspec.Struct) or p not in obj.__struct_fields__:
        raise WireError(f"bad path element {p!r}")
    return msgspec.structs.replace(obj, **{p: _replace_at(getattr(obj, p), rest, value)})


def _bytes_of(data: memoryview) -> bytes:
    """``data`` as a ``bytes`` object: the buffer itself when it already is one (a received
    sample passed on, an array built over bytes), else one copy."""
    obj = data.obj
    if type(obj) is bytes and data.nbytes == len(obj):
        return obj
    if isinstance(obj, np.ndarray) and data.nbytes:
        base = obj
        while isinstance(base, np.ndarray) and base.base is not None:
            base = base.base
        # a C-contiguous view as large as the bytes it views is those bytes, from the start
        if isinstance(base, bytes) and len(base) == data.nbytes and obj.flags.c_contiguous:
            return base
    return data.tobytes()


def pack(msg: msgspec.Struct, min_bytes: int | None = None, att: bytes | None = None) -> tuple[bytes, bytes]:
    """``(payload, attachment)`` of ``msg`` on the wire: v2 (split) when it holds an array of at
    least ``min_bytes`` (default ``SPLIT_MIN_BYTES``), else v1. ``att``: the ``type#hash`` to
    send (default: that of ``type(msg)``)."""
    att = attachment_for(type(msg)) if att is None else att
    found = largest_array(msg, SPLIT_MIN_BYTES if min_bytes is None else min_bytes)
    if found is None:
        return _encoder.encode(msg), att
    path, arr = found
    hole = _placeholder(arr.dtype)
    if len(path) == 1 and not type(msg).__struct_config__.frozen:
        # a top-level field (the usual case): swap it out for the encoding, then back
        setattr(msg, path[0], hole)
        try:
            rest = _encoder.encode(msg)
        finally:
            setattr(msg, path[0], arr)
    else:
        rest = _encoder.encode(_replace_at(msg, path, hole))
    frame = _encoder.encode(Frame(WIRE_VERSION, path, arr.dtype, list(arr.shape), memoryview(rest)))
    return _bytes_of(arr.data), att + FRAME_SEP + frame


def _frame(frame: bytes) -> Frame:
    try:
        f = _frame_decoder.decode(frame)
    except (msgspec.DecodeError, msgspec.ValidationError) as e:
        raise WireError(f"bad frame: {e}") from None
    if f.version != WIRE_VERSION:
        raise WireError(f"wire version {f.version} (this build reads 1 and {WIRE_VERSION})")
    return f


def unpack(cls: type, payload: bytes | memoryview, frame: bytes | None) -> Any:
    """The message of type ``cls`` in a sample; its arrays view ``payload`` (no copy).
    Raises ``msgspec.DecodeError``/``ValidationError`` or :class:`WireError` on bad input."""
    if frame is None:
        return decoder_for(cls).decode(payload)
    f = _frame(frame)
    msg = decoder_for(cls).decode(f.rest)
    try:
        slot = _get_at(msg, f.path)
    except (AttributeError, IndexError, TypeError):
        raise WireError(f"frame path {f.path} not in {cls.__name__}") from None
    if not isinstance(slot, NDArray) or len(slot.data) or not f.path:
        raise WireError(f"frame path {f.path} of {cls.__name__} is not an empty array")
    try:
        arr = NDArray(f.dtype, f.shape, payload if isinstance(payload, memoryview) else memoryview(payload))
    except (ValueError, TypeError, OverflowError) as e:
        raise WireError(str(e)) from None
    if len(f.path) == 1 and not getattr(cls, "__struct_config__").frozen:
        setattr(msg, str(f.path[0]), arr)  # the message was just decoded: ours to change
        return msg
    return _replace_at(msg, f.path, arr)


def to_document(payload: bytes, attachment: bytes | None) -> tuple[bytes, bytes]:
    """A received sample as ONE msgpack document and its v1 attachment (``type#hash``): what
    recordings store, readable without atlas_flow. A v1 sample is returned as it is; a v2
    sample is put back together (byte for byte what v1 would have sent)."""
    att = bytes(attachment) if attachment else b""
    head, sep, frame = att.partition(FRAME_SEP)
    if not sep:
        return payload, att
    f = _frame(frame)
    obj = msgspec.msgpack.decode(f.rest)
    arr = [f.dtype, list(f.shape), payload]
    try:
        parent = _get_at_plain(obj, f.path[:-1])
        last = f.path[-1]
        slot = parent[last]
        if not (isinstance(slot, list) and len(slot) == 3 and slot[2] == b""):
            raise WireError(f"frame path {f.path} is not an empty array")
        parent[last] = arr
    except (KeyError, IndexError, TypeError):
        raise WireError(f"frame path {f.path} not in the message") from None
    return _encoder.encode(obj), head


def _get_at_plain(obj: Any, path: list) -> Any:
    for p in path:
        if isinstance(p, int) != isinstance(obj, list):
            raise TypeError(p)
        obj = obj[p]
    return obj


def from_document(doc: bytes, attachment: bytes) -> tuple[bytes, bytes]:
    """``(payload, attachment)`` to publish a recorded document: split (v2) when its type is
    importable and holds a large array, else the document as it is (v1)."""
    name, h, frame = split_attachment(attachment)
    if frame is None and name:
        try:
            cls = resolve_type(name)
            if schema_hash(cls) == h:
                return pack(decoder_for(cls).decode(doc))
        except (LookupError, msgspec.DecodeError, msgspec.ValidationError):
            pass
    return doc, attachment
