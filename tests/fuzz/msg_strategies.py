"""Hypothesis strategies for message types, derived from their msgspec type information: valid
values (as msgpack builtins, so the decoder under test builds the messages itself) and
arbitrary msgpack-able structures (for type confusion)."""
from __future__ import annotations

import inspect as _inspect
from typing import Any

import msgspec
import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from atlas_flow import messages as _am
from atlas_flow.messages import Message, NDArray
from operators import msgs as _om

I = msgspec.inspect

DTYPES = [np.dtype(x) for x in ("<f4", "<f8", "<f2", "<i4", "<i8", "<u2", "|u1", "|i1", "|b1", "<c8")]


def message_types() -> list[type]:
    out = []
    for mod in (_om, _am):
        out += [c for _, c in _inspect.getmembers(mod, _inspect.isclass)
                if issubclass(c, Message) and c.__module__ == mod.__name__]
    return out


def arrays(max_side: int = 4) -> st.SearchStrategy[np.ndarray]:
    return st.sampled_from(DTYPES).flatmap(
        lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=max_side)))


def _ndarray_value() -> st.SearchStrategy[list]:
    return arrays().map(lambda a: [a.dtype.str, list(a.shape), np.ascontiguousarray(a).tobytes()])


def values(t: Any, depth: int = 0) -> st.SearchStrategy[Any]:
    """Valid msgpack builtins for msgspec type info ``t``."""
    small = 3 if depth < 3 else 0
    if isinstance(t, I.StructType):
        if t.cls is NDArray:
            return _ndarray_value()
        req = {f.encode_name: values(f.type, depth + 1) for f in t.fields if f.required}
        opt = {f.encode_name: values(f.type, depth + 1) for f in t.fields if not f.required}
        d = st.fixed_dictionaries(req, optional=opt)
        if t.array_like:
            names = [f.encode_name for f in t.fields]
            return d.filter(lambda v: all(n in v for n in names)).map(lambda v: [v[n] for n in names])
        return d
    if isinstance(t, I.UnionType):
        return st.one_of([values(a, depth) for a in t.types])
    if isinstance(t, (I.ListType, I.VarTupleType, I.SetType, I.FrozenSetType)):
        uniq = isinstance(t, (I.SetType, I.FrozenSetType))
        return st.lists(values(t.item_type, depth + 1), max_size=small, unique=uniq)
    if isinstance(t, I.TupleType):
        return st.tuples(*[values(a, depth + 1) for a in t.item_types]).map(list)
    if isinstance(t, I.DictType):
        return st.dictionaries(values(t.key_type, depth + 1), values(t.value_type, depth + 1), max_size=small)
    if isinstance(t, I.LiteralType):
        return st.sampled_from(list(t.values))
    if isinstance(t, I.BoolType):
        return st.booleans()
    if isinstance(t, I.IntType):
        lo = t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else -(2 ** 63))
        hi = t.le if t.le is not None else (t.lt - 1 if t.lt is not None else 2 ** 63 - 1)
        return st.integers(lo, hi)
    if isinstance(t, I.FloatType):
        return st.floats(allow_nan=False, allow_infinity=False, width=64)
    if isinstance(t, I.StrType):
        return st.text(max_size=12)
    if isinstance(t, (I.BytesType, I.ByteArrayType, I.MemoryViewType)):
        return st.binary(max_size=16)
    if isinstance(t, I.NoneType):
        return st.none()
    return st.one_of(st.none(), st.integers(-10, 10), st.text(max_size=4))   # Any


def valid_message(cls: type) -> st.SearchStrategy[bytes]:
    """msgpack encodings of valid ``cls`` messages."""
    return values(I.type_info(cls)).map(msgspec.msgpack.encode)


junk = st.recursive(
    st.none() | st.booleans() | st.integers(-(2 ** 63), 2 ** 64 - 1) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=20)
