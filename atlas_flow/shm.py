"""Large payloads published from zenoh shared memory (docs/transport.md, "Shared memory").

A ``put`` of ``bytes`` makes zenoh copy them into a buffer of its own and, for a peer on the same
machine, copy that again into shared memory (its transport optimisation); a ``put`` of a buffer
allocated here skips both: the array is written into shared memory once and zenoh passes a
reference. A peer that cannot map it (another machine, shared memory off in its config) gets the
bytes over the link as usual: zenoh falls back per link by itself.

One pool per process, made on first use (never inherited: a zygote's children each make their
own). Allocation never waits: when the pool is full (receivers still hold its buffers) or the
payload does not fit, :func:`shm_payload` returns None and the caller puts the bytes as before.

Settings (environment, read once): ``ATLAS_FLOW_SHM`` (``1`` on, the default; ``0`` off),
``ATLAS_FLOW_SHM_MIN`` (smallest payload sent this way, bytes), ``ATLAS_FLOW_SHM_POOL`` (the
pool's size, bytes).
"""

from __future__ import annotations

import logging
import os
import threading
from typing import Any

log = logging.getLogger("atlas.shm")

ENABLED = os.environ.get("ATLAS_FLOW_SHM", "1") != "0"
MIN_BYTES = int(os.environ.get("ATLAS_FLOW_SHM_MIN", 512 * 1024))
POOL_BYTES = int(os.environ.get("ATLAS_FLOW_SHM_POOL", 32 * 1024 * 1024))

_lock = threading.Lock()
_state: dict[str, Any] = {"provider": None, "failed": False}


def _forget() -> None:  # after fork: the parent's pool is not ours to hand out
    _state["provider"] = None
    _state["failed"] = False


os.register_at_fork(after_in_child=_forget)


def _provider() -> Any:
    p = _state["provider"]
    if p is not None or _state["failed"]:
        return p
    with _lock:
        if _state["provider"] is None and not _state["failed"]:
            try:
                import zenoh.shm as zshm

                _state["policy"] = zshm.GarbageCollect()  # reclaim what receivers let go, never block
                _state["provider"] = zshm.ShmProvider.default_backend(POOL_BYTES)
            except Exception as e:  # no /dev/shm, a zenoh without shared memory: bytes as before
                _state["failed"] = True
                log.info("shared memory unavailable, large payloads go as bytes: %s", e)
        return _state["provider"]


def shm_payload(data: bytes) -> Any:
    """``data`` copied into a shared-memory buffer ready to ``put`` (a ``ZShmMut``), or None
    when shared memory is off, ``data`` is under ``ATLAS_FLOW_SHM_MIN`` or the pool has no room."""
    n = len(data)
    if not ENABLED or n < MIN_BYTES or n > POOL_BYTES:
        return None
    p = _provider()
    if p is None:
        return None
    try:
        buf = p.alloc(n, _state["policy"])
    except Exception:  # pool full: receivers still hold its buffers
        return None
    buf[0:n] = data
    return buf
