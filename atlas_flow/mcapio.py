"""MCAP files of atlas-flow topics: a writer sink and a scanning reader.

Layout of a recording (readable by any MCAP tool):
- one channel per zenoh key (``atlas/<graph>/<node>/<output>``), message encoding ``msgpack``;
- the channel's schema is the message type's JSON Schema (encoding ``jsonschema``, top level
  inlined), named by the type (``module:QualName``); channel metadata keeps the wire identity
  (``atlas.type``, ``atlas.schema_hash``) so replay can rebuild the zenoh attachment;
- a metadata record ``atlas-flow`` written first (graph text, version, start time) and, when the
  recorder closes cleanly, ``atlas-flow.stats`` (per-topic counts, bytes, losses);
- chunked, compressed; chunks are closed at least once a second so that a killed recorder
  loses at most the last second.

The reader does not need the summary section: it scans records in file order and stops at
the first incomplete or corrupt one, so it also reads files whose writer was killed.
"""

from __future__ import annotations

import json
import os
import struct
import time
import zlib
from dataclasses import dataclass, field
from typing import IO, Any, Iterable, Iterator

import msgspec

from .messages import Header, inline_schema, parse_attachment, resolve_type, schema_hash

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
META_RUN = "atlas-flow"
META_STATS = "atlas-flow.stats"
MAGIC = b"\x89MCAP0\r\n"
COMPRESSIONS = ("zstd", "lz4", "none")

# record opcodes (MCAP spec)
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_ATTACHMENT, OP_METADATA, OP_DATA_END = 0x09, 0x0C, 0x0F


def package_version() -> str:
    try:
        from importlib.metadata import version

        return version("atlas-flow")
    except Exception:  # running from a source tree that is not installed
        return "unknown"


class _HeaderOnly(msgspec.Struct):
    header: Header | None = None


_header_decoder = msgspec.msgpack.Decoder(_HeaderOnly)


def header_of(payload: bytes | memoryview) -> Header | None:
    """The ``header`` of an encoded message, without decoding the rest (None if not a Message)."""
    try:
        return _header_decoder.decode(payload).header
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None


# ---------------------------------------------------------------- writing


class McapSink:
    """Writes samples as they arrive on the wire (payload bytes + attachment) to an MCAP file.

    Not thread-safe: one writer thread owns it."""

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        compression: str = "zstd",
        chunk_size: int = 4 << 20,
        flush_every_s: float = 1.0,
        profile: str = "atlas-flow",
    ) -> None:
        from mcap.writer import CompressionType, Writer

        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}")
        ctype = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self.path = os.fspath(path)
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        self._file = open(self.path, "wb")
        self._w = Writer(self._file, chunk_size=chunk_size, compression=ctype)
        self._w.start(profile=profile, library=f"atlas-flow/{package_version()}")
        self._channels: dict[tuple[str, bytes], int] = {}
        self._schemas: dict[bytes, int] = {}
        self.flush_every_s = flush_every_s
        self._last_flush = time.monotonic()
        self.counts: dict[str, int] = {}
        self.bytes: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.closed = False

    def _schema_id(self, attachment: bytes) -> int:
        sid = self._schemas.get(attachment)
        if sid is not None:
            return sid
        name, h = parse_attachment(attachment)
        sid = 0  # MCAP: no schema
        if name:
            try:
                cls = resolve_type(name)
                if schema_hash(cls) == h:
                    data = json.dumps(inline_schema(cls), sort_keys=True).encode()
                    sid = self._w.register_schema(name=name, encoding=SCHEMA_ENCODING, data=data)
            except LookupError:
                pass  # type not importable here (e.g. a non-Python node): keep the bytes, no schema
        self._schemas[attachment] = sid
        return sid

    def channel(self, key: str, attachment: bytes) -> int:
        cid = self._channels.get((key, attachment))
        if cid is None:
            name, h = parse_attachment(attachment)
            sid = self._schema_id(attachment)
            meta = {"atlas.type": name, "atlas.schema_hash": h, "atlas.schema": "local" if sid else "unavailable"}
            cid = self._w.register_channel(topic=key, message_encoding=MESSAGE_ENCODING, schema_id=sid, metadata=meta)
            self._channels[(key, attachment)] = cid
            self.types[key] = name
        return cid

    def write(
        self,
        key: str,
        payload: bytes,
        attachment: bytes,
        log_time: int,
        publish_time: int | None = None,
        sequence: int | None = None,
    ) -> None:
        if publish_time is None or sequence is None:
            h = header_of(payload)
            if publish_time is None:
                publish_time = h.stamp if h is not None and h.stamp >= 0 else log_time
            if sequence is None:
                sequence = h.seq if h is not None else 0
        cid = self.channel(key, attachment)
        self._w.add_message(
            channel_id=cid, log_time=log_time, data=payload, publish_time=publish_time, sequence=sequence & 0xFFFFFFFF
        )
        self.counts[key] = self.counts.get(key, 0) + 1
        self.bytes[key] = self.bytes.get(key, 0) + len(payload)
        if self.first_ns is None:
            self.first_ns = log_time
        self.last_ns = log_time if self.last_ns is None else max(self.last_ns, log_time)

    def maybe_flush(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS (survives a SIGKILL of this process)."""
        self._w.flush()
        self._last_flush = time.monotonic()

    def add_metadata(self, name: str, data: dict[str, Any]) -> None:
        self._w.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})
        self._file.flush()

    def close(self, stats: dict[str, Any] | None = None) -> None:
        if self.closed:
            return
        if stats is not None:
            self._w.flush()
            self.add_metadata(META_STATS, stats)
        self._w.finish()
        self._file.close()
        self.closed = True


# ---------------------------------------------------------------- reading


@dataclass
class ChannelInfo:
    id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]
    schema_name: str = ""
    schema_encoding: str = ""
    schema_data: bytes = b""

    @property
    def type_name(self) -> str:
        return self.metadata.get("atlas.type") or self.schema_name

    @property
    def attachment(self) -> bytes:
        """The zenoh attachment its samples had on the wire."""
        h = self.metadata.get("atlas.schema_hash", "")
        return f"{self.type_name}#{h}".encode() if self.type_name else b""


@dataclass(slots=True)
class RecordedMessage:
    channel: ChannelInfo
    log_time: int
    publish_time: int
    sequence: int
    data: bytes

    @property
    def topic(self) -> str:
        return self.channel.topic


@dataclass
class ScanState:
    """What a scan learned besides the messages."""

    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    header: tuple[str, str] | None = None
    complete: bool = False  # footer and closing magic present
    data_end: bool = False
    stopped_at: int | None = None  # offset of the first record that could not be read
    stop_reason: str = ""
    file_size: int = 0
    chunks: int = 0


class McapFormatError(ValueError):
    pass


def _str(b: memoryview, o: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", b, o)
    o += 4
    if o + n > len(b):
        raise McapFormatError("string runs past its record")
    return str(b[o : o + n], "utf-8"), o + n


def _map(b: memoryview, o: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", b, o)
    o += 4
    end = o + n
    out: dict[str, str] = {}
    while o < end:
        k, o = _str(b, o)
        v, o = _str(b, o)
        out[k] = v
    return out, end


def _decompress(compression: str, data: memoryview, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(bytes(data))
    raise McapFormatError(f"unsupported chunk compression {compression!r}")


class McapReader:
    """Sequential reader of an MCAP file that tolerates a missing summary and a cut-off tail.

    r = McapReader("run.mcap")
    for m in r.messages(topics={"atlas/g/sim/rgbd"}):
        ...
    r.state.complete, r.state.stop_reason
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = os.fspath(path)
        self.state = ScanState()

    def _records(self, f: IO[bytes]) -> Iterator[tuple[int, memoryview, int]]:
        st = self.state
        st.file_size = os.fstat(f.fileno()).st_size
        if f.read(8) != MAGIC:
            raise McapFormatError(f"{self.path}: not an MCAP file (bad magic)")
        while True:
            off = f.tell()
            head = f.read(9)
            if len(head) == 0:
                st.stopped_at, st.stop_reason = off, "end of file without footer"
                return
            if len(head) < 9:
                st.stopped_at, st.stop_reason = off, "truncated record header"
                return
            op, length = struct.unpack("<BQ", head)
            if length > st.file_size - off - 9:
                st.stopped_at, st.stop_reason = off, f"truncated record (opcode 0x{op:02x}, {length} bytes)"
                return
            body = memoryview(f.read(length))
            if len(body) < length:
                st.stopped_at, st.stop_reason = off, "truncated record"
                return
            yield op, body, off
            if op == OP_FOOTER:
                st.complete = f.read(8) == MAGIC
                if not st.complete:
                    st.stop_reason = "footer without closing magic"
                return

    def _on_schema(self, b: memoryview, schemas: dict[int, tuple[str, str, bytes]]) -> None:
        (sid,) = struct.unpack_from("<H", b, 0)
        name, o = _str(b, 2)
        enc, o = _str(b, o)
        (n,) = struct.unpack_from("<I", b, o)
        schemas[sid] = (name, enc, bytes(b[o + 4 : o + 4 + n]))

    def _on_channel(self, b: memoryview, schemas: dict[int, tuple[str, str, bytes]]) -> None:
        cid, sid = struct.unpack_from("<HH", b, 0)
        topic, o = _str(b, 4)
        enc, o = _str(b, o)
        meta, o = _map(b, o)
        sname, senc, sdata = schemas.get(sid, ("", "", b""))
        if cid not in self.state.channels:
            self.state.channels[cid] = ChannelInfo(cid, topic, enc, meta, sname, senc, sdata)

    def records(self, *, start_ns: int | None = None, end_ns: int | None = None) -> Iterator[RecordedMessage]:
        """Every readable message in file order (within ``[start_ns, end_ns)`` of log time)."""
        schemas: dict[int, tuple[str, str, bytes]] = {}
        st = self.state
        with open(self.path, "rb") as f:
            for op, b, off in self._records(f):
                try:
                    if op == OP_CHUNK:
                        t0, t1, usize, crc = struct.unpack_from("<QQQI", b, 0)
                        comp, o = _str(b, 28)
                        (n,) = struct.unpack_from("<Q", b, o)
                        raw = _decompress(comp, b[o + 8 : o + 8 + n], usize)
                        if crc and zlib.crc32(raw) != crc:
                            raise McapFormatError("chunk CRC mismatch")
                        st.chunks += 1
                        # chunks carry the schema/channel records they introduce, so they are
                        # parsed even when their messages are outside the time window
                        skip = (start_ns is not None and t1 < start_ns) or (end_ns is not None and t0 >= end_ns)
                        yield from self._inner(memoryview(raw), schemas, start_ns, end_ns, skip)
                    elif op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):
                        yield from self._inner_one(op, b, schemas, start_ns, end_ns, False)
                    elif op == OP_METADATA:
                        name, o = _str(b, 0)
                        meta, _ = _map(b, o)
                        st.metadata.append((name, meta))
                    elif op == OP_HEADER:
                        profile, o = _str(b, 0)
                        library, _ = _str(b, o)
                        st.header = (profile, library)
                    elif op == OP_DATA_END:
                        st.data_end = True
                except Exception as e:  # corrupt bytes (bad lengths, CRC, compression): stop here
                    st.stopped_at, st.stop_reason = off, f"corrupt record at offset {off}: {e}"
                    return

    def _inner(
        self, b: memoryview, schemas: dict, start_ns: int | None, end_ns: int | None, skip: bool
    ) -> Iterator[RecordedMessage]:
        o, n = 0, len(b)
        while o + 9 <= n:
            op, length = struct.unpack_from("<BQ", b, o)
            body = b[o + 9 : o + 9 + length]
            if len(body) < length:
                raise McapFormatError("record runs past its chunk")
            o += 9 + length
            yield from self._inner_one(op, body, schemas, start_ns, end_ns, skip)

    def _inner_one(
        self, op: int, b: memoryview, schemas: dict, start_ns: int | None, end_ns: int | None, skip: bool
    ) -> Iterator[RecordedMessage]:
        if op == OP_MESSAGE:
            if skip:
                return
            cid, seq, lt, pt = struct.unpack_from("<HIQQ", b, 0)
            if (start_ns is not None and lt < start_ns) or (end_ns is not None and lt >= end_ns):
                return
            ch = self.state.channels.get(cid)
            if ch is None:
                raise McapFormatError(f"message on unknown channel {cid}")
            yield RecordedMessage(ch, lt, pt, seq, bytes(b[22:]))
        elif op == OP_SCHEMA:
            self._on_schema(b, schemas)
        elif op == OP_CHANNEL:
            self._on_channel(b, schemas)

    def messages(
        self, topics: Iterable[str] | None = None, *, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[RecordedMessage]:
        want = set(topics) if topics is not None else None
        for m in self.records(start_ns=start_ns, end_ns=end_ns):
            if want is None or m.channel.topic in want:
                yield m

    def metadata(self, name: str) -> dict[str, str] | None:
        for n, d in self.state.metadata:
            if n == name:
                return d
        return None

    def channels(self) -> list[ChannelInfo]:
        """All channels: from the summary section when the file has one, else by a full scan."""
        try:
            from mcap.reader import make_reader

            with open(self.path, "rb") as f:
                summary = make_reader(f).get_summary()
            if summary is not None and summary.channels:
                out = []
                for c in summary.channels.values():
                    s = summary.schemas.get(c.schema_id)
                    out.append(
                        ChannelInfo(
                            c.id,
                            c.topic,
                            c.message_encoding,
                            dict(c.metadata),
                            s.name if s else "",
                            s.encoding if s else "",
                            s.data if s else b"",
                        )
                    )
                return sorted(out, key=lambda c: c.id)
        except Exception:  # no or damaged summary: fall back to scanning
            pass
        scan = McapReader(self.path)
        for _ in scan.records():
            pass
        return sorted(scan.state.channels.values(), key=lambda c: c.id)

    def time_range(self) -> tuple[int, int] | None:
        """(first, last) message log time from chunk headers, without decompressing; loads
        metadata records too. None when the file has no readable message."""
        lo: int | None = None
        hi = 0
        with open(self.path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if f.read(8) != MAGIC:
                raise McapFormatError(f"{self.path}: not an MCAP file (bad magic)")
            while True:
                off = f.tell()
                head = f.read(9)
                if len(head) < 9:
                    break
                op, length = struct.unpack("<BQ", head)
                if length > size - off - 9 or op == OP_FOOTER:
                    break
                if op == OP_CHUNK and length >= 16:
                    t0, t1 = struct.unpack("<QQ", f.read(16))
                    f.seek(length - 16, os.SEEK_CUR)
                elif op == OP_MESSAGE and length >= 22:
                    t0 = t1 = struct.unpack("<HIQ", f.read(14))[2]
                    f.seek(length - 14, os.SEEK_CUR)
                elif op == OP_METADATA:
                    b = memoryview(f.read(length))
                    try:
                        name, o = _str(b, 0)
                        self.state.metadata.append((name, _map(b, o)[0]))
                    except (struct.error, McapFormatError, UnicodeDecodeError):
                        break
                    continue
                else:
                    f.seek(length, os.SEEK_CUR)
                    continue
                lo = t0 if lo is None else min(lo, t0)
                hi = max(hi, t1)
        return None if lo is None else (lo, hi)


# ---------------------------------------------------------------- summary (atlas-flow info)


@dataclass
class TopicStats:
    topic: str
    type_name: str
    count: int = 0
    bytes: int = 0
    first_ns: int = 0
    last_ns: int = 0

    @property
    def rate_hz(self) -> float:
        span = (self.last_ns - self.first_ns) / 1e9
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass
class RecordingInfo:
    path: str
    file_size: int
    topics: dict[str, TopicStats]
    start_ns: int
    end_ns: int
    messages: int
    complete: bool
    stop_reason: str
    run: dict[str, str] | None
    stats: dict[str, str] | None
    chunks: int
    first_publish_ns: int = 0
    last_publish_ns: int = 0

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "file_size": self.file_size,
            "complete": self.complete,
            "stop_reason": self.stop_reason,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            "messages": self.messages,
            "chunks": self.chunks,
            "topics": {
                t: {"type": s.type_name, "count": s.count, "bytes": s.bytes, "rate_hz": s.rate_hz}
                for t, s in self.topics.items()
            },
            "run": {k: v for k, v in (self.run or {}).items() if k != "graph_text"},
            "stats": self.stats,
        }


def read_info(path: str | os.PathLike) -> RecordingInfo:
    """Scan a recording (complete or cut off) and summarise it per topic."""
    r = McapReader(path)
    topics: dict[str, TopicStats] = {}
    n = 0
    t0 = t1 = p0 = p1 = 0
    for m in r.records():
        s = topics.get(m.channel.topic)
        if s is None:
            s = topics[m.channel.topic] = TopicStats(m.channel.topic, m.channel.type_name, first_ns=m.log_time)
        s.count += 1
        s.bytes += len(m.data)
        s.first_ns = min(s.first_ns, m.log_time)
        s.last_ns = max(s.last_ns, m.log_time)
        t0 = m.log_time if n == 0 else min(t0, m.log_time)
        t1 = max(t1, m.log_time)
        p0 = m.publish_time if n == 0 else min(p0, m.publish_time)
        p1 = max(p1, m.publish_time)
        n += 1
    st = r.state
    return RecordingInfo(
        path=r.path,
        file_size=st.file_size,
        topics=topics,
        start_ns=t0,
        end_ns=t1,
        messages=n,
        complete=st.complete,
        stop_reason="" if st.complete else st.stop_reason,
        run=r.metadata(META_RUN),
        stats=r.metadata(META_STATS),
        chunks=st.chunks,
        first_publish_ns=p0,
        last_publish_ns=p1,
    )
