"""Compare two recordings message by message (``atlas-flow diff A.mcap B.mcap``).

Topics are matched by their name inside the graph (``node/output``), so recordings of graphs
with different names compare. The i-th message of a topic in A is compared with the i-th of
the same topic in B: equal payload bytes are equal; otherwise both are decoded (with the
recorded type when it is importable) and walked field by field to name the first difference.
"""

from __future__ import annotations

import fnmatch
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterable, Iterator

import msgspec
import numpy as np

from .mcapio import ChannelInfo, McapReader, RecordedMessage
from .messages import NDArray, decode, parse_attachment, resolve_type, schema_hash
from .record import TopicFilter


@dataclass
class Difference:
    topic: str
    index: int
    field: str
    a: str
    b: str

    def line(self) -> str:
        return f"{self.topic}[{self.index}]: {self.field}: {self.a} != {self.b}"


@dataclass
class DiffResult:
    compared: dict[str, int] = field(default_factory=dict)
    difference: Difference | None = None
    within_tolerance: int = 0  # messages that differ, but only by floats within the tolerance
    max_abs: float = 0.0  # the largest such difference

    @property
    def same(self) -> bool:
        return self.difference is None


def relative_topic(key: str) -> str:
    parts = key.split("/")
    return "/".join(parts[2:]) if len(parts) >= 4 and parts[0] == "atlas" else key


def _short(v: Any, n: int = 60) -> str:
    s = repr(v)
    return s if len(s) <= n else s[: n - 3] + "..."


def _join(path: str, part: str) -> str:
    return f"{path}.{part}" if path else part


def _ignored(path: str, ignore: list[str]) -> bool:
    return any(fnmatch.fnmatchcase(path, p) or fnmatch.fnmatchcase(_strip_index(path), p) for p in ignore)


def _strip_index(path: str) -> str:
    out, depth = [], 0
    for ch in path:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        elif depth == 0:
            out.append(ch)
    return "".join(out)


class _Tol:
    """Float tolerance of one comparison, and the largest difference it let through."""

    def __init__(self, abs_tol: float = 0.0) -> None:
        if not abs_tol >= 0:
            raise ValueError(f"tolerance must be >= 0, got {abs_tol!r}")
        self.abs = abs_tol
        self.seen = 0.0

    def close(self, x: float, y: float) -> bool:
        d = abs(x - y)
        if d <= self.abs:
            self.seen = max(self.seen, d)
            return True
        return False


def first_difference(
    a: Any, b: Any, path: str = "", ignore: list[str] | None = None, tol: _Tol | None = None
) -> tuple[str, str, str] | None:
    """(field path, value in a, value in b) of the first difference, or None. With ``tol``,
    floats (and float arrays) within ``tol.abs`` of each other are equal."""
    ignore = ignore or []
    if path and _ignored(path, ignore):
        return None
    if isinstance(a, NDArray) and isinstance(b, NDArray):
        if a.dtype != b.dtype:
            return _join(path, "dtype"), a.dtype, b.dtype
        if list(a.shape) != list(b.shape):
            return _join(path, "shape"), str(list(a.shape)), str(list(b.shape))
        if bytes(a.data) == bytes(b.data):
            return None
        x, y = a.array(), b.array()
        neq = ~((x == y) | (_isnan(x) & _isnan(y)))
        if tol is not None and tol.abs > 0 and x.dtype.kind == "f" and neq.any():
            d = np.abs(x.astype(np.float64) - y.astype(np.float64))
            neq &= ~(d <= tol.abs)
            within = d[np.isfinite(d) & (d <= tol.abs)]
            if within.size:
                tol.seen = max(tol.seen, float(within.max()))
            if not neq.any():
                return None
        if not neq.any():  # equal values, different bytes (e.g. -0.0 / 0.0, NaN payloads)
            i = next(i for i, (p, q) in enumerate(zip(bytes(a.data), bytes(b.data))) if p != q)
            return _join(path, f"data (byte {i})"), "", ""
        idx = tuple(int(v) for v in np.argwhere(neq)[0])
        return f"{path}[{','.join(map(str, idx))}]", _short(x[idx].item()), _short(y[idx].item())
    if isinstance(a, msgspec.Struct) or isinstance(b, msgspec.Struct):
        if type(a) is not type(b):
            return path or "(message)", type(a).__name__, type(b).__name__
        for f in a.__struct_fields__:
            d = first_difference(getattr(a, f), getattr(b, f), _join(path, f), ignore, tol)
            if d:
                return d
        return None
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                return (
                    _join(path, str(k)),
                    "missing" if k not in a else _short(a[k]),
                    "missing" if k not in b else _short(b[k]),
                )
            d = first_difference(a[k], b[k], _join(path, str(k)), ignore, tol)
            if d:
                return d
        return None
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, f"{path}[{i}]", ignore, tol)
            if d:
                return d
        if len(a) != len(b):
            return f"{path} (length)", str(len(a)), str(len(b))
        return None
    if isinstance(a, (bytes, bytearray, memoryview)) and isinstance(b, (bytes, bytearray, memoryview)):
        x, y = bytes(a), bytes(b)
        if x == y:
            return None
        i = next((i for i, (p, q) in enumerate(zip(x, y)) if p != q), min(len(x), len(y)))
        return f"{path} (byte {i})", f"{len(x)} bytes", f"{len(y)} bytes"
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return None
    if tol is not None and isinstance(a, float) and isinstance(b, float) and tol.close(a, b):
        return None
    if type(a) is not type(b) or a != b:
        return path or "(value)", _short(a), _short(b)
    return None


def _isnan(x: np.ndarray) -> np.ndarray:
    return np.isnan(x) if x.dtype.kind in "fc" else np.zeros(x.shape, bool)


def _decoder(ch: ChannelInfo):
    name, h = parse_attachment(ch.attachment)
    try:
        cls = resolve_type(name)
        if schema_hash(cls) == h:
            return lambda data: decode(cls, data)
    except LookupError:
        pass
    return msgspec.msgpack.decode


def compare_messages(
    ma: RecordedMessage, mb: RecordedMessage, ignore: list[str], tol: _Tol | None = None
) -> tuple[str, str, str] | None:
    if ma.data == mb.data and ma.channel.type_name == mb.channel.type_name:
        return None
    if ma.channel.type_name != mb.channel.type_name:
        return "(type)", ma.channel.type_name, mb.channel.type_name
    try:
        a, b = _decoder(ma.channel)(ma.data), _decoder(mb.channel)(mb.data)
    except (msgspec.DecodeError, msgspec.ValidationError):
        a, b = msgspec.msgpack.decode(ma.data), msgspec.msgpack.decode(mb.data)
    d = first_difference(a, b, "", ignore, tol)
    if d is None and not ignore and not (tol is not None and tol.abs > 0):
        return "(encoding)", f"{len(ma.data)} bytes", f"{len(mb.data)} bytes"
    return d


def diff_recordings(
    path_a: str, path_b: str, topics: Iterable[str] | None = None, ignore: Iterable[str] = (), tolerance: float = 0.0
) -> DiffResult:
    """Stop at the first difference (or a topic with more messages in one file). Floats that
    differ by at most ``tolerance`` count as equal (counted in ``within_tolerance``)."""
    tol = _Tol(tolerance)
    flt = TopicFilter("atlas/*", list(topics) if topics else ["*"])
    ign = list(ignore)
    pend: dict[str, tuple[deque, deque]] = {}
    res = DiffResult()
    streams = [_selected(McapReader(path_a), flt), _selected(McapReader(path_b), flt)]
    alive = [True, True]
    while any(alive):
        for side in (0, 1):
            if not alive[side]:
                continue
            m = next(streams[side], None)
            if m is None:
                alive[side] = False
                continue
            t = relative_topic(m.channel.topic)
            qa, qb = pend.setdefault(t, (deque(), deque()))
            mine, other = (qa, qb) if side == 0 else (qb, qa)
            if not other:
                mine.append(m)
                continue
            o = other.popleft()
            ma, mb = (m, o) if side == 0 else (o, m)
            i = res.compared.get(t, 0)
            seen = tol.seen
            tol.seen = 0.0
            d = compare_messages(ma, mb, ign, tol)
            if d is None and ma.data != mb.data and tol.abs > 0:
                res.within_tolerance += 1
            res.max_abs = max(seen, tol.seen, res.max_abs)
            tol.seen = 0.0
            if d is not None:
                res.difference = Difference(t, i, *d)
                return res
            res.compared[t] = i + 1
    for t, (qa, qb) in sorted(pend.items()):
        if qa or qb:
            n = res.compared.get(t, 0)
            res.difference = Difference(t, n, "(count)", f"{n + len(qa)} messages", f"{n + len(qb)} messages")
            return res
    return res


def _selected(reader: McapReader, flt: TopicFilter) -> Iterator[RecordedMessage]:
    for m in reader.records():
        if flt(m.channel.topic):
            yield m
