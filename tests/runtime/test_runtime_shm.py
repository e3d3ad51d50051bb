"""Large arrays published from shared memory (atlas_flow.shm), in real processes over zenoh: a
subscriber on the same machine gets a shared-memory sample, one that cannot map it (shared
memory off in its config, as for a peer on another machine) gets the same bytes over TCP, and
``ATLAS_FLOW_SHM=0`` sends bytes as before. zenoh's own copy into shared memory (its transport
optimisation) is off in the publisher, so a shared-memory sample can only come from ours."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import numpy as np
import zenoh

from atlas_flow.examples import Blob
from atlas_flow.graph_network import free_port
from atlas_flow.transport import DropCounter, Endpoints, open_session, subscribe_typed

N = 1_000_000  # over ATLAS_FLOW_SHM_MIN's default
PUBLISHER = """
import sys, time
import numpy as np
from atlas_flow.examples import Blob
from atlas_flow.messages import NDArray
from atlas_flow.transport import Endpoints, TypedPublisher, open_session
port, n = int(sys.argv[1]), int(sys.argv[2])
ep = Endpoints(listen=[f"tcp/127.0.0.1:{port}"], multicast=False,
               extra={"transport/shared_memory/transport_optimization/enabled": False})
s = open_session(ep)
pub = TypedPublisher(s, "t/blob", Blob)
data = NDArray.of(np.arange(n, dtype=np.uint32).astype(np.uint8))  # from numpy: not over bytes
end = time.monotonic() + 30
while time.monotonic() < end:
    pub.put(Blob(data=data, sent_ns=pub.count))
    time.sleep(0.05)
"""


def subscriber(port: int, shm: bool) -> zenoh.Session:
    extra = {} if shm else {"transport/shared_memory/enabled": False}
    return open_session(Endpoints(connect=[f"tcp/127.0.0.1:{port}"], multicast=False, extra=extra))


def receive(shm_env: str) -> dict[str, list[tuple[bool, bool]]]:
    """(bytes as sent, came in shared memory) of the first samples at a subscriber with shared
    memory on and one with it off."""
    port = free_port()
    env = dict(os.environ, ATLAS_FLOW_SHM=shm_env)
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(port), str(N)], env=env)
    want = np.arange(N, dtype=np.uint32).astype(np.uint8)
    got: dict[str, list[tuple[bool, bool]]] = {"on": [], "off": []}
    done = threading.Event()
    sessions = []
    try:
        for name, shm in (("on", True), ("off", False)):
            s = subscriber(port, shm)
            sessions.append(s)

            def on_msg(msg: Blob, sample: zenoh.Sample, name: str = name) -> None:
                got[name].append((bool(np.array_equal(msg.data.array(), want)), sample.payload.as_shm() is not None))
                if all(len(v) >= 3 for v in got.values()):
                    done.set()

            subscribe_typed(s, "t/blob", Blob, on_msg, DropCounter(name))
        assert done.wait(25), f"samples received: { {k: len(v) for k, v in got.items()} }"
    finally:
        for s in sessions:
            s.close()
        pub.kill()
        pub.wait()
    return got


def test_large_array_goes_in_shared_memory_and_falls_back_to_bytes_for_a_peer_without():
    got = receive("1")
    assert all(ok for ok, _ in got["on"] + got["off"]), json.dumps(got)
    assert all(shm for _, shm in got["on"]), "same-machine subscriber: shared-memory samples"
    assert not any(shm for _, shm in got["off"]), "subscriber without shared memory: bytes over TCP"


def test_shared_memory_off_sends_bytes():
    got = receive("0")
    assert all(ok for ok, _ in got["on"] + got["off"]), json.dumps(got)
    assert not any(shm for _, shm in got["on"] + got["off"])


def test_full_pool_or_oversized_payload_falls_back_to_bytes(monkeypatch):
    from atlas_flow import shm

    monkeypatch.setattr(shm, "POOL_BYTES", 2 << 20)
    monkeypatch.setattr(shm, "MIN_BYTES", 1024)
    monkeypatch.setattr(shm, "_state", {"provider": None, "failed": False})
    held = [shm.shm_payload(bytes(900_000)), shm.shm_payload(bytes(900_000))]
    assert all(b is not None for b in held)
    assert shm.shm_payload(bytes(900_000)) is None  # full while receivers hold the others: no wait
    assert shm.shm_payload(bytes(3 << 20)) is None  # larger than the pool
    assert shm.shm_payload(bytes(100)) is None  # under the threshold
    held.clear()  # let go: the pool has room again
    assert shm.shm_payload(bytes(900_000)) is not None


def test_a_received_payload_passed_on_is_put_as_the_zenoh_buffer_it_came_in():
    from atlas_flow import transport
    from atlas_flow.messages import NDArray, pack

    payload, att = pack(Blob(data=NDArray.of(np.arange(300_000, dtype=np.uint32).astype(np.uint8))))
    callbacks = []

    class FakeSession:  # only what subscribe_typed uses
        def declare_subscriber(self, key, cb):
            callbacks.append(cb)

    class FakeSample:
        def __init__(self):
            self.payload, self.attachment = zenoh.ZBytes(payload), zenoh.ZBytes(att)

    got: list[Blob] = []
    subscribe_typed(FakeSession(), "k", Blob, lambda m, s: got.append(m), DropCounter("k"))
    first = FakeSample()
    callbacks[0](first)
    out, _ = pack(got[0])  # passed on unchanged: its payload is the received bytes object
    z = transport._zenoh_payload(out)
    assert isinstance(z, zenoh.ZBytes) and z.to_bytes() == payload
    changed, _ = pack(Blob(data=NDArray.of(got[0].data.array() + 1)))  # new bytes: not that buffer
    assert not isinstance(transport._zenoh_payload(changed), zenoh.ZBytes)
    callbacks[0](FakeSample())  # the subscription's next sample replaces the entry
    assert not isinstance(transport._zenoh_payload(out), zenoh.ZBytes)
