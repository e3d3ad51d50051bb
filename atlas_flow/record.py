"""The recorder: zenoh samples of a graph -> MCAP.

The zenoh callback only copies the payload and stamps the receive time into a queue bounded
in bytes; a writer thread encodes MCAP records, compresses chunks and closes one at least once
a second. When the queue is full the sample is counted as lost (per topic), logged and reported
at close — never dropped silently. A second, cheaper check compares the counts each node says
it sent (its ``_diag`` topic) with what arrived, which catches loss upstream of the recorder
(zenoh congestion drops on the publisher side).
"""

from __future__ import annotations

import fnmatch
import logging
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Iterable

from .mcapio import META_RUN, McapSink, package_version
from .messages import Diagnostics, decode
from .transport import sample_document

log = logging.getLogger("atlas.record")


def eager(ep: Any) -> Any:
    """Endpoints of a tool that joins a graph which may not be up yet: retry the connection
    every 0.1-0.5 s (zenoh's default backs off to 4 s, which would miss a graph's first
    seconds). The graph file's own zenoh settings win."""
    ep.extra.setdefault("connect/retry", {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5})
    return ep


class ByteQueue:
    """FIFO bounded by the total size of its items; ``put`` never blocks (returns False when
    full). One oversized item is still accepted into an empty queue."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._q: deque = deque()
        self._bytes = 0
        self.peak_bytes = 0
        self._cv = threading.Condition(threading.Lock())

    def put(self, item: Any, size: int) -> bool:
        with self._cv:
            if self._q and self._bytes + size > self.max_bytes:
                return False
            self._q.append((item, size))
            self._bytes += size
            if self._bytes > self.peak_bytes:
                self.peak_bytes = self._bytes
            self._cv.notify()
            return True

    def get_batch(self, timeout: float, max_items: int = 256) -> list[Any]:
        with self._cv:
            if not self._q:
                self._cv.wait(timeout)
            out: list[Any] = []
            while self._q and len(out) < max_items:
                item, size = self._q.popleft()
                self._bytes -= size
                out.append(item)
            return out

    def wake(self) -> None:
        with self._cv:
            self._cv.notify_all()

    def __len__(self) -> int:
        return len(self._q)

    @property
    def bytes(self) -> int:
        return self._bytes


class TopicFilter:
    """Which keys under ``prefix`` to record. Patterns are shell globs over the topic name
    relative to the prefix (``node/output``: ``*``, ``sim/*``, ``*/rgbd``). Topics whose output
    starts with ``_`` (``_diag``, ``_ack``) are left out unless ``private`` or a pattern names
    them explicitly (its last part starts with ``_``)."""

    def __init__(self, prefix: str, patterns: Iterable[str] = ("*",), private: bool = False) -> None:
        self.prefix = prefix.rstrip("/")
        self.depth = len(self.prefix.split("/"))
        self.patterns = list(patterns) or ["*"]
        self.private = private
        self._cache: dict[str, bool] = {}

    def relative(self, key: str) -> str | None:
        parts = key.split("/")
        if len(parts) <= self.depth or not fnmatch.fnmatchcase("/".join(parts[: self.depth]), self.prefix):
            return None
        return "/".join(parts[self.depth :])

    def __call__(self, key: str) -> bool:
        ok = self._cache.get(key)
        if ok is None:
            ok = self._cache[key] = self._decide(key)
        return ok

    def _decide(self, key: str) -> bool:
        rel = self.relative(key)
        if rel is None:
            return False
        private = rel.rsplit("/", 1)[-1].startswith("_")
        for p in self.patterns:
            if fnmatch.fnmatchcase(rel, p) or fnmatch.fnmatchcase(key, p):
                if not private or self.private or p.rsplit("/", 1)[-1].startswith("_"):
                    return True
        return False


@dataclass
class RecordSummary:
    path: str
    received: dict[str, int]
    written: dict[str, int]
    bytes: dict[str, int]
    lost_queue: dict[str, int]
    lost_upstream: dict[str, int]
    queue_peak_bytes: int
    start_ns: int
    end_ns: int
    types: dict[str, str] = field(default_factory=dict)
    first_rx_ns: int = 0  # first sample received
    last_write_ns: int = 0  # last sample handed to the file (with first_rx: writer throughput)

    @property
    def lost(self) -> int:
        return sum(self.lost_queue.values()) + sum(self.lost_upstream.values())

    def line(self) -> str:
        n = sum(self.written.values())
        mb = sum(self.bytes.values()) / 1e6
        dur = max(0, self.end_ns - self.start_ns) / 1e9
        text = f"recorded {n} messages on {len(self.written)} topics, {mb:.1f} MB in {dur:.1f} s -> {self.path}"
        if self.lost:
            parts = []
            if self.lost_queue:
                parts.append(
                    "recorder queue full: " + ", ".join(f"{k} {v}" for k, v in sorted(self.lost_queue.items()))
                )
            if self.lost_upstream:
                parts.append(
                    "missing vs publishers' counts: "
                    + ", ".join(f"{k} {v}" for k, v in sorted(self.lost_upstream.items()))
                )
            text += f"; LOST {self.lost} messages ({'; '.join(parts)})"
        else:
            text += "; lost 0"
        return text

    def to_metadata(self) -> dict[str, Any]:
        return {
            "end_time_ns": str(self.end_ns),
            "counts": {k: self.written.get(k, 0) for k in sorted(self.received)},
            "bytes": self.bytes,
            "lost_total": str(self.lost),
            "lost_queue_full": self.lost_queue,
            "lost_upstream": self.lost_upstream,
            "queue_peak_bytes": str(self.queue_peak_bytes),
            "first_receive_ns": str(self.first_rx_ns),
            "last_write_ns": str(self.last_write_ns),
        }


def run_metadata(
    *,
    graph_name: str = "",
    graph_path: str = "",
    graph_text: str = "",
    prefix: str = "",
    patterns: Iterable[str] = (),
    compression: str = "",
) -> dict[str, str]:
    now = time.time_ns()
    return {
        "graph_name": graph_name,
        "graph_path": graph_path,
        "graph_text": graph_text,
        "version": package_version(),
        "start_time_ns": str(now),
        "start_time": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(now / 1e9))
        + time.strftime("%z", time.localtime(now / 1e9)),
        "host": socket.gethostname(),
        "prefix": prefix,
        "topics": ",".join(patterns),
        "compression": compression,
        "command": " ".join(sys.argv),
    }


class Recorder:
    """Records the samples under ``prefix`` (``atlas/<graph>``) that ``patterns`` select.

    with Recorder(session, "out.mcap", prefix="atlas/g") as rec:
        ...
    print(rec.summary.line())
    """

    def __init__(
        self,
        session: Any,
        path: str,
        *,
        prefix: str,
        patterns: Iterable[str] = ("*",),
        private: bool = False,
        compression: str = "zstd",
        chunk_size: int = 4 << 20,
        flush_every_s: float = 1.0,
        max_queue_bytes: int = 128 << 20,
        metadata: dict[str, str] | None = None,
        check_upstream: bool = True,
    ) -> None:
        self.session = session
        self.path = path
        self.prefix = prefix.rstrip("/")
        self.filter = TopicFilter(self.prefix, patterns, private)
        self.sink = McapSink(path, compression=compression, chunk_size=chunk_size, flush_every_s=flush_every_s)
        meta = dict(
            metadata or run_metadata(prefix=self.prefix, patterns=self.filter.patterns, compression=compression)
        )
        self.sink.add_metadata(META_RUN, meta)
        self.start_ns = int(meta.get("start_time_ns") or time.time_ns())
        self.queue = ByteQueue(max_queue_bytes)
        self.received: dict[str, int] = {}
        self.lost_queue: dict[str, int] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._writer = threading.Thread(target=self._write_loop, name="mcap-writer", daemon=True)
        self._subs: list[Any] = []
        self._check_upstream = check_upstream
        self._diag_first: dict[str, tuple[dict[str, int], dict[str, int]]] = {}
        self._diag_last: dict[str, dict[str, int]] = {}
        self._last_rx: dict[str, float] = {}
        self._last_loss_log = 0.0
        self.first_rx_ns = 0
        self.last_write_ns = 0
        self._token: Any = None
        self.summary: RecordSummary | None = None
        self.error: BaseException | None = None

    # ---- zenoh side (keep cheap: it runs on zenoh's threads)
    def _on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        if not self.filter(key):
            return
        t = time.time_ns()
        payload, att = sample_document(sample)  # one msgpack document, whichever wire version
        ok = self.queue.put((key, payload, att, t), len(payload) + 200)
        if not self.first_rx_ns:
            self.first_rx_ns = t
        with self._lock:
            self.received[key] = self.received.get(key, 0) + 1
            self._last_rx[key] = time.monotonic()
            if not ok:
                self.lost_queue[key] = self.lost_queue.get(key, 0) + 1
        if not ok:
            now = time.monotonic()
            if now - self._last_loss_log > 2.0:
                self._last_loss_log = now
                log.warning(
                    "recorder falling behind: queue full (%.0f MB); lost so far: %s",
                    self.queue.bytes / 1e6,
                    dict(self.lost_queue),
                )

    def _on_diag(self, sample: Any) -> None:
        key = str(sample.key_expr)
        node_key = key.rsplit("/", 1)[0]
        try:
            d = decode(Diagnostics, sample.payload.to_bytes())
        except Exception:  # another type on a _diag key: not ours to judge
            return
        sent = {f"{node_key}/{o}": int(c) for o, c in d.sent.items()}
        now = time.monotonic()
        with self._lock:
            # The baseline is a report with no sample of that node just before it: a sample put
            # while the report was being made may be in the received count but not in ``sent``
            # (the runner counts after the put), which would read as a loss that never happened.
            if node_key not in self._diag_first and all(now - self._last_rx.get(k, -1.0) > 0.005 for k in sent):
                self._diag_first[node_key] = (sent, {k: self.received.get(k, 0) for k in sent})
            self._diag_last[node_key] = sent

    # ---- writer side
    def _write_loop(self) -> None:
        try:
            while True:
                batch = self.queue.get_batch(timeout=self.sink.flush_every_s / 2)
                for key, payload, att, t in batch:
                    self.sink.write(key, payload, att, t)
                if batch:
                    self.last_write_ns = time.time_ns()
                self.sink.maybe_flush()
                if not batch and self._stop.is_set() and len(self.queue) == 0:
                    return
        except BaseException as e:  # disk full, permissions...: report at stop, stop receiving
            self.error = e
            log.error("recorder writer failed: %r", e)

    # ---- lifecycle
    def start(self) -> "Recorder":
        self._writer.start()
        self._subs.append(self.session.declare_subscriber(f"{self.prefix}/**", self._on_sample))
        if self._check_upstream:
            self._subs.append(self.session.declare_subscriber(f"{self.prefix}/*/_diag", self._on_diag))
        if "*" not in self.prefix:
            # lets a launcher wait until the recorder listens before it starts the operators
            try:
                self._token = self.session.liveliness().declare_token(f"{self.prefix}/_recorder/ready")
            except Exception as e:  # liveliness disabled in the zenoh config: not essential
                log.debug("no liveliness token: %s", e)
        return self

    def counts(self) -> dict[str, int]:
        """Samples received so far per key (recorded or lost)."""
        with self._lock:
            return dict(self.received)

    def _upstream_loss(self) -> dict[str, int]:
        out: dict[str, int] = {}
        with self._lock:
            for node_key, (sent0, recv0) in self._diag_first.items():
                last = self._diag_last.get(node_key, sent0)
                for k, c in last.items():
                    if not self.filter(k):
                        continue
                    deficit = (c - sent0.get(k, 0)) - (self.received.get(k, 0) - recv0.get(k, 0))
                    if deficit > 0:
                        out[k] = deficit
        return out

    def stop(self) -> RecordSummary:
        if self.summary is not None:
            return self.summary
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # session already closed
                pass
        self._subs.clear()
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception:
                pass
            self._token = None
        self._stop.set()
        self.queue.wake()
        self._writer.join()
        end = time.time_ns()
        with self._lock:
            received = dict(self.received)
            lost_q = {k: v for k, v in self.lost_queue.items() if v}
        summary = RecordSummary(
            path=self.path,
            received=received,
            written=dict(self.sink.counts),
            bytes=dict(self.sink.bytes),
            lost_queue=lost_q,
            lost_upstream=self._upstream_loss(),
            queue_peak_bytes=self.queue.peak_bytes,
            start_ns=self.start_ns,
            end_ns=end,
            types=dict(self.sink.types),
            first_rx_ns=self.first_rx_ns,
            last_write_ns=self.last_write_ns,
        )
        if self.error is None:
            self.sink.close(summary.to_metadata())
        self.summary = summary
        if summary.lost:
            log.warning("%s", summary.line())
        return summary

    def __enter__(self) -> "Recorder":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
