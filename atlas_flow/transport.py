"""zenoh sessions from a graph's network section, typed publishers and subscribers.

Wire format (versioned, see docs/transport.md; recorder, replay and outside tools rely on it):
- key expression ``atlas/<graph>/<node>/<output>``, inside the run's zenoh namespace
  ``run/<run>`` (see :func:`run_namespace`): a session opened for one run sees the keys
  without that prefix, a session without a namespace sees ``run/<run>/atlas/...``
- v1: payload = the message as one msgpack document (msgspec); attachment =
  ``<module>:<QualName>#<schema hash>`` (``messages.attachment_for``)
- v2, for messages with a large array: payload = that array's bytes; attachment = the v1
  attachment, a NUL byte and a frame with the rest of the message (``messages.pack``)
Recordings always hold v1 documents (:func:`sample_document`).
"""

from __future__ import annotations

import json
import logging
import os
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import msgspec
import zenoh
import zenoh.ext as zext

from .messages import (
    FRAME_SEP,
    SPLIT_MIN_BYTES,
    WireError,
    attachment_for,
    decoder_for,
    from_document,
    pack,
    resolve_type,
    schema_hash,
    split_attachment,
    to_document,
    type_name,
    unpack,
)
from .shm import shm_payload

log = logging.getLogger("atlas.transport")

PREFIX = "atlas"


def topic_key(graph: str, node: str, output: str) -> str:
    return f"{PREFIX}/{graph}/{node}/{output}"


RUN_PREFIX = "run"
RUN_TOKEN = "_run"  # liveliness token atlas/<graph>/_run/<machine|all> of each launcher of a run
_BAD_RUN_CHARS = set("/*$?#@ \t\n")


def check_run_name(run: str) -> str:
    """``run`` if it can name a run (one key chunk), else ValueError with a one-line reason."""
    if not run or any(c in _BAD_RUN_CHARS for c in run) or run in (".", ".."):
        raise ValueError(f"run name {run!r}: must be non-empty, without '/', '*', '$', '?', '#', '@' or spaces")
    return run


def run_namespace(run: str) -> str:
    """The zenoh namespace of run ``run``: every key a session of that run declares gets this
    prefix on the wire, and loses it again on receive."""
    return f"{RUN_PREFIX}/{check_run_name(run)}"


def strip_run(key: str) -> tuple[str | None, str]:
    """``run/<run>/atlas/...`` (as a session without namespace sees it) -> (run, ``atlas/...``);
    any other key -> (None, key)."""
    parts = str(key).split("/", 2)
    if len(parts) == 3 and parts[0] == RUN_PREFIX:
        return parts[1], parts[2]
    return None, str(key)


def run_token_key(graph: str, machine: str | None) -> str:
    return f"{PREFIX}/{graph}/{RUN_TOKEN}/{machine or 'all'}"


def split_key(key: str) -> tuple[str, str, str] | None:
    """``atlas/<graph>/<node>/<output>`` -> (graph, node, output), else None."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != PREFIX:
        return None
    return parts[1], parts[2], parts[3]


@dataclass
class Endpoints:
    """The resolved zenoh settings of one process."""

    mode: str = "peer"
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    multicast: bool = False
    gossip: bool = True
    tls: dict | None = None  # {root_ca_certificate, listen_certificate, listen_private_key,
    #  connect_certificate, connect_private_key, enable_mtls}
    access_control: dict | None = None  # zenoh ACL section, passed through
    extra: dict = field(default_factory=dict)  # raw zenoh config keys ("a/b/c": value)
    namespace: str | None = None  # zenoh namespace of the run (run_namespace), None: none

    def to_json(self) -> str:
        return json.dumps(self.__dict__)

    @classmethod
    def from_json(cls, text: str) -> "Endpoints":
        return cls(**json.loads(text))


def _insert(c: zenoh.Config, key: str, value: Any) -> None:
    try:
        c.insert_json5(key, json.dumps(value))
    except Exception as e:  # zenoh says only "unknown key"; say which, and with what
        raise ValueError(f"zenoh config {key!r} = {json.dumps(value)}: {e}") from None


def _acl_in_namespace(acl: dict, namespace: str | None) -> dict:
    """zenoh checks access control rules against the keys on the wire, namespace included; the
    graph file's rules name keys as the run's processes see them (``atlas/**``): prefix them."""
    if not namespace or not isinstance(acl, dict) or not isinstance(acl.get("rules"), list):
        return acl
    rules = []
    for r in acl["rules"]:
        if isinstance(r, dict) and isinstance(r.get("key_exprs"), list):
            r = dict(r, key_exprs=[f"{namespace}/{k}" for k in r["key_exprs"]])
        rules.append(r)
    return dict(acl, rules=rules)


def zenoh_config(ep: Endpoints) -> zenoh.Config:
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(ep.mode))
    c.insert_json5("listen/endpoints", json.dumps(list(ep.listen)))
    c.insert_json5("connect/endpoints", json.dumps(list(ep.connect)))
    c.insert_json5("scouting/multicast/enabled", json.dumps(bool(ep.multicast)))
    c.insert_json5("scouting/gossip/enabled", json.dumps(bool(ep.gossip)))
    # latched topics (publisher cache + subscriber history) need timestamps
    c.insert_json5("timestamping/enabled", json.dumps({"router": True, "peer": True, "client": True}))
    # keep retrying endpoints: a peer on the other machine may start later
    c.insert_json5("connect/timeout_ms", "-1")
    c.insert_json5("connect/exit_on_failure", "false")
    c.insert_json5("listen/exit_on_failure", "true")
    if ep.namespace:
        c.insert_json5("namespace", json.dumps(ep.namespace))
    if ep.tls:
        for k, v in ep.tls.items():
            _insert(c, f"transport/link/tls/{k}", v)
    if ep.access_control:
        _insert(c, "access_control", _acl_in_namespace(ep.access_control, ep.namespace))
    for k, v in ep.extra.items():
        _insert(c, k, v)
    return c


def _no_linger_loop(period_s: float = 0.2, full_every_s: float = 1.0) -> None:
    off = struct.pack("ii", 0, 0)
    seen: set[str] = set()
    last_full = 0.0
    while True:
        fds = os.listdir("/proc/self/fd")
        now = time.monotonic()
        # only new descriptors need a look (a readlink each, in every process of a graph, five
        # times a second, was a few % of a core); a full pass each second catches a number reused
        # and a linger zenoh set after our first look
        if now - last_full >= full_every_s:
            todo, last_full = fds, now
        else:
            todo = [fd for fd in fds if fd not in seen]
        seen = set(fds)
        for fd in todo:
            try:
                if not os.readlink(f"/proc/self/fd/{fd}").startswith("socket:"):
                    continue
                s = socket.socket(fileno=int(fd))
                try:
                    if s.type == socket.SOCK_STREAM and s.getsockopt(socket.SOL_SOCKET, socket.SO_LINGER, 8) != off:
                        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, off)
                finally:
                    s.detach()
            except OSError:
                pass
        time.sleep(period_s)


_lingerless = False


def keep_sockets_lingerless() -> None:
    """Work around zenoh 1.10 setting a 10 s SO_LINGER on its TCP/TLS sockets: when a lease
    expires over a dead link, its threads block in close() and stall every link of the process,
    local ones included (measured: 6-48 s stalls of on-robot traffic during a 10-20 s cut, vs
    < 0.1 s with this). Linux only; ``ATLAS_FLOW_KEEP_LINGER=1`` turns it off."""
    global _lingerless
    if _lingerless or not os.path.isdir("/proc/self/fd") or os.environ.get("ATLAS_FLOW_KEEP_LINGER") == "1":
        return
    _lingerless = True

    def start() -> None:
        threading.Thread(target=_no_linger_loop, daemon=True, name="no-linger").start()

    start()
    os.register_at_fork(after_in_child=start)  # forked runners (zygote) need their own


def open_session(ep: Endpoints) -> zenoh.Session:
    keep_sockets_lingerless()
    return zenoh.open(zenoh_config(ep))


class RunNotFound(LookupError):
    """No live run, or several, where a tool needs exactly one (the message says which)."""


def live_runs(session: zenoh.Session, graph: str = "*", timeout_s: float = 0.5) -> dict[str, dict[str, list[str]]]:
    """Live runs seen by ``session`` (one without namespace): run -> graph -> machines, from
    the liveliness tokens every launcher holds while it runs."""
    out: dict[str, dict[str, list[str]]] = {}
    key = f"{RUN_PREFIX}/*/{PREFIX}/{graph}/{RUN_TOKEN}/*"
    for r in session.liveliness().get(key, timeout=timeout_s):
        if r.ok is None:
            continue
        parts = str(r.ok.key_expr).split("/")
        if len(parts) == 6:
            out.setdefault(parts[1], {}).setdefault(parts[3], []).append(parts[5])
    return out


def find_run(ep: Endpoints, graph: str = "*", wait_s: float = 5.0, settle_s: float = 1.0) -> str:
    """The one live run of ``graph`` reachable through ``ep`` (its namespace is ignored); waits
    up to ``wait_s`` for one to appear, then ``settle_s`` more for the links to the others (a
    peer learns of further peers by gossip). Raises RunNotFound when there is none or several."""
    import dataclasses

    raw = dataclasses.replace(ep, namespace=None)
    session = open_session(raw)
    what = f"graph {graph}" if graph != "*" else "any graph"
    runs: dict[str, dict[str, set[str]]] = {}
    try:
        end = time.monotonic() + wait_s
        first = None
        while True:
            for r, gs in live_runs(session, graph).items():
                for g, ms in gs.items():
                    runs.setdefault(r, {}).setdefault(g, set()).update(ms)
            now = time.monotonic()
            if runs and first is None:
                first = now
            if (first is not None and now - first >= settle_s) or (first is None and now >= end):
                break
            time.sleep(0.1)
    finally:
        session.close()
    where = ", ".join(ep.connect) or "the local network"
    if not runs:
        raise RunNotFound(f"no live run of {what} found at {where} within {wait_s:g} s (is it running? --run NAME)")
    if len(runs) > 1:
        desc = "; ".join(
            f"{r} ({', '.join(f'{g} on {m}' for g, ms in sorted(gs.items()) for m in sorted(ms))})"
            for r, gs in sorted(runs.items())
        )
        raise RunNotFound(f"{len(runs)} live runs of {what} at {where}: {desc}; pick one with --run NAME")
    return next(iter(runs))


class TypedPublisher:
    """Publishes messages of one type on one key; ``latched`` keeps the last sample for late
    or restarted subscribers (zenoh.ext publisher cache)."""

    def __init__(
        self, session: zenoh.Session, key: str, msg_type: type, *, latched: bool = False, block: bool = False
    ) -> None:
        self.key = key
        self.msg_type = msg_type
        self.latched = latched
        self._att = attachment_for(msg_type)
        cc = zenoh.CongestionControl.BLOCK if block or latched else zenoh.CongestionControl.DROP
        self._pub: Any
        if latched:
            self._pub = zext.declare_advanced_publisher(
                session, key, cache=zext.CacheConfig(max_samples=1), publisher_detection=True, congestion_control=cc
            )
        else:
            self._pub = session.declare_publisher(key, congestion_control=cc)
        self.count = 0

    def put(self, msg: msgspec.Struct) -> None:
        payload, att = pack(msg, att=self._att)
        self._pub.put(_zenoh_payload(payload), attachment=att)
        self.count += 1

    def put_document(self, doc: bytes, attachment: bytes) -> None:
        """Publish a recorded message (one msgpack document, v1 attachment) as a live sample."""
        put_document(self._pub, doc, attachment)
        self.count += 1

    def put_raw(self, payload: bytes, attachment: bytes) -> None:
        self._pub.put(payload, attachment=attachment)
        self.count += 1

    def undeclare(self) -> None:
        try:
            self._pub.undeclare()
        except Exception:  # session may already be closed at shutdown
            pass


class DropCounter:
    """Counts and rate-limits logging of dropped samples, per reason."""

    def __init__(self, what: str, logger: logging.Logger | None = None, every_s: float = 5.0) -> None:
        self.what = what
        self.counts: dict[str, int] = {}
        self._log = logger or log
        self._every = every_s
        self._last = 0.0
        self._lock = threading.Lock()

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def drop(self, reason: str, detail: str = "") -> None:
        with self._lock:
            self.counts[reason] = self.counts.get(reason, 0) + 1
            now = time.monotonic()
            if now - self._last >= self._every:
                self._last = now
                self._log.warning(
                    "%s: dropped a sample (%s%s); dropped so far: %s",
                    self.what,
                    reason,
                    f": {detail}" if detail else "",
                    self.counts,
                )


# The newest large payload of each subscription: id of its bytes -> (those bytes, the zenoh
# buffer they were copied from). A message passed on (a relay, a ping-pong) whose payload is
# still that very bytes object is put as the zenoh buffer it came in: no copy back into zenoh,
# and a shared-memory sample stays where it is. One entry per subscription, replaced by its
# next sample: at most that one buffer is held (a sender's shared-memory chunk among them).
_received: dict[int, tuple[bytes, Any]] = {}


def _zenoh_payload(payload: bytes) -> Any:
    """What to put for a payload: the zenoh buffer it was received in, else a shared-memory
    copy when large enough, else the bytes."""
    got = _received.get(id(payload))
    if got is not None and got[0] is payload:
        return got[1]
    buf = shm_payload(payload)
    return payload if buf is None else buf


def sample_bytes(sample: zenoh.Sample) -> tuple[bytes, bytes | None]:
    """``(payload, attachment)`` of a received sample as bytes (the one copy out of zenoh)."""
    return sample.payload.to_bytes(), (sample.attachment.to_bytes() if sample.attachment is not None else None)


def sample_document(sample: zenoh.Sample) -> tuple[bytes, bytes]:
    """A received sample as what a recording stores: ONE msgpack document and its
    ``type#hash`` attachment, whichever wire version it came in. A v2 sample whose frame is
    broken is returned as it came (the recorder keeps what was on the wire)."""
    payload, att = sample_bytes(sample)
    try:
        return to_document(payload, att)
    except WireError:
        return payload, att or b""


def put_document(pub: Any, doc: bytes, attachment: bytes) -> None:
    """Publish a recorded document on a zenoh publisher in the live wire format (split when
    its type is importable and holds a large array)."""
    payload, att = from_document(doc, attachment)
    pub.put(_zenoh_payload(payload), attachment=att)


def decode_sample(msg_type: type | None, payload: bytes, att: bytes | None) -> Any:
    """The message in a sample. ``msg_type=None``: the type the sample names if importable,
    else the sample as one msgpack document (bytes). Raises ``LookupError`` (wrong type or
    schema; see :class:`Rejected`), msgspec's errors or
    :class:`WireError` for a bad sample."""
    if msg_type is not None and att:
        # the usual case, without parsing the attachment: exactly this type and schema
        v1 = attachment_for(msg_type)
        if att == v1:
            return decoder_for(msg_type).decode(payload)
        if att.startswith(v1) and att[len(v1) : len(v1) + 1] == FRAME_SEP:
            return unpack(msg_type, payload, att[len(v1) + 1 :])
    name, h, frame = split_attachment(att)
    if msg_type is None:
        try:
            return unpack(resolve_type(name), payload, frame) if name else payload
        except (LookupError, msgspec.DecodeError, msgspec.ValidationError, WireError):
            return payload if frame is None else _document_or_payload(payload, att)
    want = type_name(msg_type)
    if name != want:
        raise Rejected("wrong-type", f"got {name or 'no type'}, want {want}")
    if h != schema_hash(msg_type):
        raise Rejected("schema-mismatch", f"{name} hash {h} != {schema_hash(msg_type)}")
    return unpack(msg_type, payload, frame)


def _document_or_payload(payload: bytes, att: bytes | None) -> bytes:
    try:
        return to_document(payload, att)[0]
    except WireError:
        return payload


class Rejected(LookupError):
    """A sample of another type or schema than the subscriber's (``reason``: the drop counter)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason, self.detail = reason, detail


_rx = threading.local()


def rx_started() -> float:
    """``time.perf_counter()`` when the zenoh callback running on this thread began (before the
    sample was copied and decoded); 0.0 outside such a callback."""
    return getattr(_rx, "t", 0.0)


def subscribe_typed(
    session: zenoh.Session,
    key: str,
    msg_type: type | None,
    on_msg: Callable[[Any, zenoh.Sample], None],
    drops: DropCounter,
    *,
    latched: bool = False,
) -> Any:
    """Subscribe to ``key``; decode each sample as ``msg_type`` and call ``on_msg(msg, sample)``.
    Samples of another type, with a stale schema, or that fail to decode are dropped and counted.
    ``msg_type=None`` accepts any type: decoded as the type the sample names when importable,
    else passed on as raw payload bytes."""

    newest: list[int] = [0]  # id of this subscription's entry in _received

    def cb(sample: zenoh.Sample) -> None:
        _rx.t = time.perf_counter()
        try:
            z = sample.payload
            payload = z.to_bytes()
            att = sample.attachment.to_bytes() if sample.attachment is not None else None
            if len(payload) >= SPLIT_MIN_BYTES:
                _received.pop(newest[0], None)
                newest[0] = id(payload)
                _received[newest[0]] = (payload, z)
            try:
                msg = decode_sample(msg_type, payload, att)
            except Rejected as r:
                drops.drop(r.reason, r.detail)
                return
            except (msgspec.DecodeError, msgspec.ValidationError, WireError) as e:
                drops.drop("malformed", str(e)[:120])
                return
            on_msg(msg, sample)
        except Exception as e:  # never let a bad sample kill the zenoh callback thread
            drops.drop("error", repr(e)[:120])

    if latched:
        return zext.declare_advanced_subscriber(
            session,
            key,
            cb,
            history=zext.HistoryConfig(detect_late_publishers=True, max_samples=1),
            subscriber_detection=True,
        )
    return session.declare_subscriber(key, cb)
