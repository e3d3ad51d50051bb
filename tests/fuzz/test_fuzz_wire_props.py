"""Property tests of the split (v2) wire format: every message survives ``pack``/``unpack`` as
it is, the document put back together for recordings is byte for byte the v1 encoding, and a
damaged frame is always rejected with the errors the subscriber counts as "malformed"."""
from __future__ import annotations

import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from atlas_flow.examples import Blob
from atlas_flow.messages import (FRAME_SEP, WIRE_VERSION, Frame, NDArray, WireError, attachment_for, decode, encode,
                                 from_document, largest_array, pack, split_attachment, to_document, unpack)
from tests.fuzz.msg_strategies import message_types, valid_message

TYPES = message_types()
ARRAY_TYPES = [c for c in TYPES if "NDArray" in str(msgspec.json.schema(c))]
BAD = (msgspec.DecodeError, msgspec.ValidationError, WireError)
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _split(msg) -> tuple[bytes, bytes | None]:
    payload, att = pack(msg, min_bytes=0)   # split whenever the message has an array at all
    return payload, split_attachment(att)[2]


@pytest.mark.parametrize("cls", ARRAY_TYPES, ids=lambda c: c.__name__)
@SETTINGS
@given(st.data())
def test_split_round_trip_and_document_are_exact(cls, data):
    m = decode(cls, data.draw(valid_message(cls)))
    payload, att = pack(m, min_bytes=0)
    name, h, frame = split_attachment(att)
    assert (name + "#" + h).encode() == attachment_for(cls)
    found = largest_array(m)
    assert (frame is None) == (found is None)
    back = unpack(cls, payload, frame)
    assert back == m and encode(back) == encode(m)
    # what the recorder stores: one msgpack document, the v1 attachment
    doc, doc_att = to_document(payload, att)
    assert doc == encode(m) and doc_att == attachment_for(cls)
    # and what replay publishes from it goes out split again
    assert from_document(doc, doc_att) == pack(m)


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@SETTINGS
@given(st.data())
def test_messages_without_large_arrays_stay_v1(cls, data):
    m = decode(cls, data.draw(valid_message(cls)))
    payload, att = pack(m, min_bytes=1 << 40)
    assert att == attachment_for(cls) and payload == encode(m)
    assert to_document(payload, att) == (payload, att)


def test_the_largest_array_is_the_payload_and_arrays_view_it():
    big = np.arange(200_000, dtype=np.float32).reshape(400, 500)
    m = Blob(data=NDArray.of(big), sent_ns=7)
    payload, att = pack(m)
    assert payload == big.tobytes() and FRAME_SEP in att
    assert len(att) < 200                    # the rest of the message is small
    back = unpack(Blob, payload, split_attachment(att)[2])
    a = back.data.array()
    assert np.array_equal(a, big) and not a.flags.writeable
    assert np.shares_memory(a, np.frombuffer(payload, np.uint8))   # a view, not a copy
    # passing a received message on sends its buffer as it is (no copy of the array)
    again, _ = pack(back)
    assert again is payload


@pytest.mark.parametrize("cls", ARRAY_TYPES, ids=lambda c: c.__name__)
@SETTINGS
@given(st.data())
def test_damaged_frames_are_rejected(cls, data):
    m = decode(cls, data.draw(valid_message(cls)))
    payload, frame = _split(m)
    if frame is None:
        return
    how = data.draw(st.sampled_from(["cut", "flip", "junk", "payload"]))
    if how == "cut":
        frame = frame[:data.draw(st.integers(0, len(frame) - 1))]
    elif how == "flip":
        i = data.draw(st.integers(0, len(frame) - 1))
        frame = frame[:i] + bytes([frame[i] ^ 0xFF]) + frame[i + 1:]
    elif how == "junk":
        frame = data.draw(st.binary(max_size=64))
    else:
        payload = payload + b"\0" * data.draw(st.integers(1, 9))
    try:
        got = unpack(cls, payload, frame)
    except BAD:
        return
    assert isinstance(got, cls)              # a flip may still describe a valid message
    for a in _arrays(got):
        a.array()                            # and then its arrays fit their bytes


def _arrays(obj):
    if isinstance(obj, NDArray):
        yield obj
    elif isinstance(obj, msgspec.Struct):
        for f in obj.__struct_fields__:
            yield from _arrays(getattr(obj, f))
    elif isinstance(obj, list):
        for v in obj:
            yield from _arrays(v)


def _frame(**kw) -> bytes:
    f = dict(version=WIRE_VERSION, path=["data"], dtype="|u1", shape=[4],
             rest=encode(Blob(data=NDArray.of(np.zeros(0, np.uint8)))))
    f.update(kw)
    return msgspec.msgpack.encode(Frame(**f))


@pytest.mark.parametrize("frame, why", [
    (_frame(version=3), "wire version 3"),
    (_frame(path=["sent_ns"]), "not an empty array"),
    (_frame(path=["nothing"]), "not in Blob"),
    (_frame(path=[]), "not an empty array"),
    (_frame(path=[0]), "not in Blob"),
    (_frame(shape=[5]), "do not fit"),
    (_frame(dtype="O"), "cannot travel"),
    (_frame(rest=encode(Blob(data=NDArray.of(np.zeros(2, np.uint8))))), "not an empty array"),
])
def test_bad_frames_say_why(frame, why):
    with pytest.raises(WireError, match=why):
        unpack(Blob, b"\x01\x02\x03\x04", frame)
    if "version" in why:
        with pytest.raises(WireError, match=why):
            to_document(b"\x01\x02\x03\x04", attachment_for(Blob) + FRAME_SEP + frame)
