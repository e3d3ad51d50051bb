"""MCAP files of atlas-flow topics: a writer sink and a scanning reader, both on the official
``mcap`` package (its ``Writer``, its ``StreamReader`` and record parsers).

Layout of a recording (readable by any MCAP tool):
- one channel per zenoh key (``atlas/<graph>/<node>/<output>``), message encoding ``msgpack``;
- the channel's schema is the message type's JSON Schema (encoding ``jsonschema``, top level
  inlined), named by the type (``module:QualName``); channel metadata keeps the wire identity
  (``atlas.type``, ``atlas.schema_hash``) so replay can rebuild the zenoh attachment;
- a metadata record ``atlas-flow`` written first (graph text, version, start time) and, when the
  recorder closes cleanly, ``atlas-flow.stats`` (per-topic counts, bytes, losses);
- chunked, compressed; chunks are closed at least once a second so that a killed recorder
  loses at most the last second.

The reader does not need the summary section: it streams records in file order and stops at
the first incomplete or corrupt one, so it also reads files whose writer was killed (up to
their last complete chunk).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from typing import IO, Any, Generator, Iterable, Iterator, cast

import msgspec
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, McapRecord, Message, Metadata, Schema
from mcap.records import Header as McapHeader
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary

from .messages import Header, inline_schema, parse_attachment, resolve_type, schema_hash

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
META_RUN = "atlas-flow"
META_STATS = "atlas-flow.stats"
MAGIC = b"\x89MCAP0\r\n"
COMPRESSIONS = ("zstd", "lz4", "none")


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

    @classmethod
    def of(cls, channel: Channel, schema: Schema | None) -> ChannelInfo:
        return cls(
            channel.id,
            channel.topic,
            channel.message_encoding,
            dict(channel.metadata),
            schema.name if schema else "",
            schema.encoding if schema else "",
            schema.data if schema else b"",
        )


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


class _Cut(EOFError):
    pass


class _WholeReads:
    """A file whose reads return all the bytes asked for or raise :class:`_Cut`, for the
    official stream reader: a cut file ends the scan as "truncated" (not as a corrupt record),
    and a damaged length never makes it ask for more bytes than the file holds."""

    def __init__(self, f: IO[bytes]) -> None:
        self._f = f
        self.size = os.fstat(f.fileno()).st_size

    def read(self, n: int = -1) -> bytes:
        left = self.size - self._f.tell()
        if n < 0 or n > left:
            raise _Cut(f"{left} bytes left, {n} needed")
        return self._f.read(n)

    def tell(self) -> int:
        return self._f.tell()


def _check_magic(f: IO[bytes], path: str) -> None:
    if f.read(8) != MAGIC:
        raise McapFormatError(f"{path}: not an MCAP file (bad magic)")
    f.seek(0)


class McapReader:
    """Sequential reader of an MCAP file that tolerates a missing summary and a cut-off tail.

    r = McapReader("run.mcap")
    for m in r.messages(topics={"atlas/g/sim/rgbd"}):
        ...
    r.state.complete, r.state.stop_reason

    Records come from the official reader (:class:`mcap.stream_reader.StreamReader`) in file
    order; the scan stops at the first cut, corrupt (chunk CRC) or unreadable record and says
    where and why in ``state``, so a file whose writer was killed reads to its last chunk.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = os.fspath(path)
        self.state = ScanState()

    def _scan(self) -> Generator[tuple[int, McapRecord], None, None]:
        """(offset, record) of the top-level records (chunks whole) in file order, until the
        footer, the end of the data or the first record that cannot be read."""
        st = self.state
        with open(self.path, "rb") as f:
            _check_magic(f, self.path)
            src = _WholeReads(f)
            st.file_size = src.size
            off, last = 8, None  # where the record being read starts; the one before it
            try:
                for rec in StreamReader(cast(IO[bytes], src), emit_chunks=True).records:
                    end = src.tell()
                    yield off, rec
                    off, last = end, rec
                st.complete = True  # the footer and the closing magic
            except _Cut:
                st.stopped_at = off
                if isinstance(last, Footer):
                    st.stop_reason = "footer without closing magic"
                elif off == src.size:
                    st.stop_reason = "end of file without footer"
                else:
                    st.stop_reason = f"truncated record at offset {off}"
            except Exception as e:  # corrupt bytes (bad lengths, strings): stop here
                st.stopped_at, st.stop_reason = off, f"corrupt record at offset {off}: {e}"

    def records(self, *, start_ns: int | None = None, end_ns: int | None = None) -> Iterator[RecordedMessage]:
        """Every readable message in file order (within ``[start_ns, end_ns)`` of log time)."""
        st = self.state
        schemas: dict[int, Schema] = {}

        def inner(rec: McapRecord, skip: bool) -> Iterator[RecordedMessage]:
            if isinstance(rec, Message):
                lt = rec.log_time
                if skip or (start_ns is not None and lt < start_ns) or (end_ns is not None and lt >= end_ns):
                    return
                ch = st.channels.get(rec.channel_id)
                if ch is None:
                    raise McapFormatError(f"message on unknown channel {rec.channel_id}")
                yield RecordedMessage(ch, lt, rec.publish_time, rec.sequence, rec.data)
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel) and rec.id not in st.channels:
                st.channels[rec.id] = ChannelInfo.of(rec, schemas.get(rec.schema_id))

        scan = self._scan()
        for off, rec in scan:
            try:
                if isinstance(rec, Chunk):
                    inside = breakup_chunk(rec, validate_crc=True)
                    st.chunks += 1
                    # chunks carry the schema/channel records they introduce, so they are
                    # parsed even when their messages are outside the time window
                    skip = (start_ns is not None and rec.message_end_time < start_ns) or (
                        end_ns is not None and rec.message_start_time >= end_ns
                    )
                    for r in inside:
                        yield from inner(r, skip)
                elif isinstance(rec, Metadata):
                    st.metadata.append((rec.name, dict(rec.metadata)))
                elif isinstance(rec, McapHeader):
                    st.header = (rec.profile, rec.library)
                elif isinstance(rec, DataEnd):
                    st.data_end = True
                else:
                    yield from inner(rec, False)
            except Exception as e:  # a chunk that fails its CRC or does not decompress: stop here
                scan.close()
                st.complete = False
                st.stopped_at, st.stop_reason = off, f"corrupt record at offset {off}: {e}"
                return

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

    def _summary(self) -> tuple[Summary, list[tuple[str, dict[str, str]]]] | None:
        """The summary section and the metadata records it indexes; None when the file has
        none (a writer that was killed) or it does not read."""
        try:
            with open(self.path, "rb") as f:
                f.seek(-8, os.SEEK_END)
                if f.read(8) != MAGIC:
                    return None
                f.seek(0)
                reader = make_reader(f)
                summary = reader.get_summary()
                if summary is None:
                    return None
                return summary, [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        except Exception:  # short file, damaged summary: the caller scans
            return None

    def channels(self) -> list[ChannelInfo]:
        """All channels: from the summary section when the file has one, else by a full scan."""
        got = self._summary()
        if got is not None and got[0].channels:
            summary = got[0]
            out = [ChannelInfo.of(c, summary.schemas.get(c.schema_id)) for c in summary.channels.values()]
            return sorted(out, key=lambda c: c.id)
        scan = McapReader(self.path)
        for _ in scan.records():
            pass
        return sorted(scan.state.channels.values(), key=lambda c: c.id)

    def time_range(self) -> tuple[int, int] | None:
        """(first, last) message log time, from the summary's statistics when the file has them,
        else from the chunk headers (without decompressing); loads the metadata records too.
        None when the file has no readable message."""
        got = self._summary()
        if got is not None and got[0].statistics is not None:
            stats = got[0].statistics
            self.state.metadata.extend(got[1])
            return (stats.message_start_time, stats.message_end_time) if stats.message_count else None
        lo: int | None = None
        hi = 0
        for _, rec in McapReader(self.path)._scan():
            if isinstance(rec, Chunk):
                t0, t1 = rec.message_start_time, rec.message_end_time
            elif isinstance(rec, Message):
                t0 = t1 = rec.log_time
            else:
                if isinstance(rec, Metadata):
                    self.state.metadata.append((rec.name, dict(rec.metadata)))
                continue
            lo = t0 if lo is None else min(lo, t0)
            hi = max(hi, t1)
        return None if lo is None else (lo, hi)


# ---------------------------------------------------------------- summary (atlas-flow info)


@dataclass
class TopicStats:
    """Count, bytes and log-time span of one topic of a recording (``info``, ``top``)."""

    topic: str
    type_name: str
    count: int = 0
    bytes: int = 0
    first_ns: int = 0
    last_ns: int = 0

    def add(self, m: RecordedMessage) -> None:
        if self.count == 0:
            self.first_ns = m.log_time
        self.count += 1
        self.bytes += len(m.data)
        self.first_ns = min(self.first_ns, m.log_time)
        self.last_ns = max(self.last_ns, m.log_time)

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
            s = topics[m.channel.topic] = TopicStats(m.channel.topic, m.channel.type_name)
        s.add(m)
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
