"""MCAP sink and scanning reader: round trip, schemas, truncation, outside readers."""
from __future__ import annotations

import base64
import json
import os
import subprocess

import msgspec
import numpy as np
import pytest

from atlas_flow.mcapio import META_RUN, META_STATS, McapReader, McapSink, header_of, read_info
from atlas_flow.messages import Header, NDArray, attachment_for, decode, encode
from operators.msgs import RGBD, Intrinsics, Odometry, Pose

import recplay_helpers as H


def _odom(i: int) -> Odometry:
    return Odometry(header=Header(stamp=1_000 + i, seq=i, frame_id="world"), pose=Pose(t=[float(i), 0.0, 0.0]), x=float(i))


def _rgbd(i: int) -> RGBD:
    rng = np.random.default_rng(i)
    return RGBD(header=Header(stamp=5_000 + i, seq=i), rgb=NDArray.of(rng.integers(0, 255, (12, 16, 3)).astype(np.uint8)),
                depth=NDArray.of(rng.random((12, 16)).astype(np.float32)), pose=Pose(),
                intrinsics=Intrinsics(fx=10.0, fy=10.0, cx=8.0, cy=6.0, width=16, height=12))


def _write(path: str, n: int = 300, compression: str = "zstd", chunk_size: int = 4096) -> list[tuple[str, bytes]]:
    sink = McapSink(path, compression=compression, chunk_size=chunk_size)
    sink.add_metadata(META_RUN, {"graph_text": "name: g\nnodes: []\n", "version": "test"})
    sent = []
    for i in range(n):
        key, msg = ("atlas/g/sim/rgbd", _rgbd(i)) if i % 5 == 0 else ("atlas/g/sim/odom", _odom(i))
        data = encode(msg)
        sink.write(key, data, attachment_for(type(msg)), log_time=1_000_000 + i * 1000)
        sent.append((key, data))
    sink.close({"lost_total": "0"})
    return sent


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_roundtrip_every_compression(tmp_path, compression):
    path = str(tmp_path / "a.mcap")
    sent = _write(path, compression=compression)
    r = McapReader(path)
    got = [(m.topic, m.data) for m in r.records()]
    assert got == sent
    assert r.state.complete and r.state.stop_reason == ""
    assert r.metadata(META_RUN)["graph_text"].startswith("name: g")
    assert r.metadata(META_STATS)["lost_total"] == "0"
    # publish_time is the header stamp, log_time what the writer was given
    ms = list(McapReader(path).records())
    assert ms[1].publish_time == 1_001 and ms[1].log_time == 1_001_000 and ms[1].sequence == 1


def test_schema_inlined_at_top_level_and_attachment_rebuilt(tmp_path):
    path = str(tmp_path / "a.mcap")
    _write(path, n=10)
    chans = {c.topic: c for c in McapReader(path).channels()}
    c = chans["atlas/g/sim/odom"]
    schema = json.loads(c.schema_data)
    assert c.schema_encoding == "jsonschema" and c.message_encoding == "msgpack"
    assert schema["type"] == "object" and "$ref" not in schema
    assert {"header", "pose", "x"} <= set(schema["properties"])
    assert c.schema_name == "operators.msgs:Odometry"
    assert c.attachment == attachment_for(Odometry)


def test_header_of_reads_only_the_header():
    assert header_of(encode(_odom(7))).seq == 7
    assert header_of(b"\x93\x01\x02\x03") is None   # a msgpack array, not a message


@pytest.mark.parametrize("keep", [-1, -9, -200, 0.6, 0.3, 0.05])
def test_truncated_file_yields_a_prefix(tmp_path, keep):
    path = str(tmp_path / "a.mcap")
    sent = _write(path, n=400, chunk_size=2048)
    data = open(path, "rb").read()
    bad = str(tmp_path / "cut.mcap")
    end = len(data) + keep if isinstance(keep, int) else int(len(data) * keep)
    open(bad, "wb").write(data[:end])
    r = McapReader(bad)
    got = [(m.topic, m.data) for m in r.records()]
    assert got == sent[: len(got)]            # what is read is exactly what was written, in order
    assert not r.state.complete
    if isinstance(keep, float):                # a cut inside the data section loses only the last chunks
        assert 0 < len(got) < len(sent)
        assert len(got) >= len(sent) * keep * 0.5
    info = read_info(bad)
    assert info.messages == len(got) and not info.complete and info.stop_reason


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_cut_inside_a_chunk_yields_a_prefix_for_every_compression(tmp_path, compression):
    path = str(tmp_path / "a.mcap")
    sent = _write(path, n=300, compression=compression, chunk_size=2048)
    data = open(path, "rb").read()
    bad = str(tmp_path / "cut.mcap")
    for keep in (0.3, 0.6, 0.9):
        open(bad, "wb").write(data[: int(len(data) * keep)])
        r = McapReader(bad)
        got = [(m.topic, m.data) for m in r.records()]
        assert 0 < len(got) < len(sent) and got == sent[: len(got)]
        assert not r.state.complete and r.state.stop_reason.startswith("truncated record at offset")


def test_unchunked_file_cut_mid_message_never_yields_a_short_message(tmp_path):
    """Messages outside chunks (another writer's file), cut anywhere: a message whose tail is
    missing is never read as a shorter message."""
    from mcap.writer import Writer

    path = tmp_path / "u.mcap"
    sent = [encode(_odom(i)) for i in range(40)]
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        cid = w.register_channel("atlas/g/sim/odom", "msgpack", 0)
        for i, d in enumerate(sent):
            w.add_message(cid, log_time=i, data=d, publish_time=i)
        w.finish()
    data = path.read_bytes()
    assert [m.data for m in McapReader(path).records()] == sent
    bad = tmp_path / "cut.mcap"
    lengths = set()
    for end in range(8, len(data), 5):
        bad.write_bytes(data[:end])
        r = McapReader(bad)
        got = [m.data for m in r.records()]
        assert got == sent[: len(got)], end
        assert not r.state.complete and r.state.stop_reason
        lengths.add(len(got))
    assert len(lengths) > 30                   # the cuts went through the messages, one by one


def test_corrupt_chunk_stops_at_that_chunk(tmp_path):
    path = str(tmp_path / "a.mcap")
    sent = _write(path, n=200, compression="none", chunk_size=2048)
    data = bytearray(open(path, "rb").read())
    data[len(data) // 2] ^= 0xFF               # flip a byte inside some chunk: its CRC fails
    open(path, "wb").write(bytes(data))
    r = McapReader(path)
    got = [(m.topic, m.data) for m in r.records()]
    assert got == sent[: len(got)] and len(got) < len(sent)
    assert "corrupt" in r.state.stop_reason


def test_info_rates_and_bytes(tmp_path):
    path = str(tmp_path / "a.mcap")
    sent = _write(path, n=100)
    info = read_info(path)
    odom = info.topics["atlas/g/sim/odom"]
    assert odom.count == sum(1 for k, _ in sent if k.endswith("odom"))
    assert odom.bytes == sum(len(d) for k, d in sent if k.endswith("odom"))
    assert odom.type_name == "operators.msgs:Odometry"
    assert info.duration_s == pytest.approx(99 * 1e-6)
    assert odom.rate_hz == pytest.approx((odom.count - 1) / ((odom.last_ns - odom.first_ns) / 1e9))


def _jsonable(v):
    """msgpack -> the JSON the schema describes (bin as base64, per its contentEncoding)."""
    if isinstance(v, bytes):
        return base64.b64encode(v).decode()
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    return v


@pytest.mark.parametrize("fixture", ["record_chain.mcap", "viewer_mission.mcap", "record_sim_clock.mcap"])
def test_official_mcap_reader_msgpack_and_jsonschema(fixture):
    """Outside tools: the official python reader, an independent msgpack library, and JSON
    Schema validation of every decoded message against its channel's schema."""
    mcap_reader = pytest.importorskip("mcap.reader")
    msgpack = pytest.importorskip("msgpack")
    jsonschema = pytest.importorskip("jsonschema")
    path = os.path.join(H.DATA, fixture)
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 0
        validators = {}
        n = 0
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "msgpack" and schema.encoding == "jsonschema"
            if schema.id not in validators:
                doc = json.loads(schema.data)
                assert doc["type"] == "object"
                validators[schema.id] = jsonschema.Draft202012Validator(doc)
            obj = msgpack.unpackb(message.data, raw=False)
            validators[schema.id].validate(_jsonable(obj))
            n += 1
        assert n == summary.statistics.message_count


def test_rerun_mcap_info_reads_our_files():
    """`rerun mcap info` (rerun-sdk 0.41 CLI) lists our channels with their schema encoding."""
    exe = os.path.join(os.path.dirname(H.PY), "rerun")
    if not os.path.exists(exe):
        pytest.skip("rerun CLI not installed")
    path = os.path.join(H.DATA, "record_chain.mcap")
    p = subprocess.run([exe, "mcap", "info", path], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "atlas/recplay/src/odom" in p.stdout and "jsonschema / msgpack" in p.stdout
    p = subprocess.run([exe, "mcap", "check", path], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr


def test_fixture_killed_recorder_is_readable():
    path = os.path.join(H.DATA, "record_killed.mcap")
    info = read_info(path)
    assert not info.complete and info.stats is None
    assert info.messages > 50 and info.run["graph_name"] == "recplay"
    seqs = [msgspec.msgpack.decode(m.data)["header"]["seq"] for m in McapReader(path).records()
            if m.topic.endswith("src/odom")]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    odoms = [decode(Odometry, m.data) for m in McapReader(path).records() if m.topic.endswith("src/odom")]
    assert [o.x for o in odoms] == [float(i) for i in range(int(odoms[0].x), int(odoms[0].x) + len(odoms))]
