"""Property tests of the message decoders: whatever arrives on the wire, decoding either gives
a message of the type or raises msgspec's own errors (which the subscriber counts as drops),
and valid messages survive the round trip bit for bit."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from atlas_flow.messages import NDArray, attachment_for, decode, encode, parse_attachment, schema_hash, type_name
from tests.fuzz.msg_strategies import arrays, junk, message_types, valid_message

TYPES = message_types()
BAD = (msgspec.DecodeError, msgspec.ValidationError)
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _decode_or_bad(cls: type, data: bytes):
    try:
        return decode(cls, data)
    except BAD:
        return None


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@SETTINGS
@given(data=st.binary(max_size=600))
def test_random_bytes_decode_or_raise_msgspec_errors(cls, data):
    m = _decode_or_bad(cls, data)
    assert m is None or isinstance(m, cls)


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@SETTINGS
@given(value=junk)
def test_wrong_shaped_structures_decode_or_raise_msgspec_errors(cls, value):
    m = _decode_or_bad(cls, msgspec.msgpack.encode(value))
    assert m is None or isinstance(m, cls)


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@SETTINGS
@given(st.data())
def test_valid_messages_round_trip(cls, data):
    wire = data.draw(valid_message(cls))
    m = decode(cls, wire)
    again = encode(m)
    m2 = decode(cls, again)
    assert m2 == m
    assert encode(m2) == again          # the encoding is stable: recorder and replay rely on it


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@SETTINGS
@given(st.data())
def test_truncated_messages_never_decode(cls, data):
    wire = data.draw(valid_message(cls))
    cut = data.draw(st.integers(0, len(wire) - 1))
    with pytest.raises(BAD):
        decode(cls, wire[:cut])


class Holder(msgspec.Struct):
    x: NDArray


def _round_trip(a: np.ndarray) -> np.ndarray:
    return decode(Holder, encode(Holder(x=NDArray.of(a)))).x.array()


@SETTINGS
@given(a=arrays(max_side=6).filter(lambda a: a.ndim >= 1))
def test_ndarray_round_trip_is_exact(a):
    b = _round_trip(a)
    assert b.dtype == a.dtype and b.shape == a.shape
    assert np.array_equal(b, a, equal_nan=a.dtype.kind in "fc")
    assert not b.flags.writeable    # a view of the received buffer, as documented


def test_ndarray_round_trip_keeps_0d_shape():
    assert _round_trip(np.float32(1.5) * np.ones(())).shape == ()


@SETTINGS
@given(att=st.binary(max_size=200))
def test_any_attachment_parses_to_strings(att):
    name, h = parse_attachment(att)
    assert isinstance(name, str) and isinstance(h, str)


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
def test_attachment_names_type_and_schema(cls):
    assert parse_attachment(attachment_for(cls)) == (type_name(cls), schema_hash(cls))


@settings(max_examples=200, deadline=None)
@given(dtype=st.sampled_from(["<f4", "|u1", "<i8", "nonsense", "O", ""]),
       shape=st.lists(st.integers(-3, 5), max_size=3), data=st.binary(max_size=24))
def test_decoded_arrays_are_usable(dtype, shape, data):
    wire = msgspec.msgpack.encode({"x": [dtype, shape, data]})
    try:
        h = decode(Holder, wire)
    except BAD:
        return
    h.x.array()   # must not raise for anything decode accepted
