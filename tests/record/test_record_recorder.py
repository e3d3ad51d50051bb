"""The recorder on real zenoh sessions (two sessions in this process, linked over loopback)."""
from __future__ import annotations

import time

import numpy as np
import pytest

from atlas_flow.mcapio import META_STATS, McapReader, read_info
from atlas_flow.messages import Diagnostics, Header, NDArray, Tick
from atlas_flow.record import ByteQueue, Recorder, TopicFilter
from atlas_flow.transport import Endpoints, TypedPublisher, open_session
from operators.msgs import FeatureMap, Odometry, Pose

import recplay_helpers as H


@pytest.fixture()
def sessions():
    port = H.free_port()
    a = open_session(Endpoints(mode="peer", listen=[f"tcp/127.0.0.1:{port}"]))
    b = open_session(Endpoints(mode="peer", connect=[f"tcp/127.0.0.1:{port}"]))
    yield a, b
    b.close()
    a.close()


def _matched(*pubs: TypedPublisher, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not all(p._pub.matching_status.matching for p in pubs):
        assert time.monotonic() < end, "recorder never subscribed"
        time.sleep(0.02)


def test_topic_filter():
    f = TopicFilter("atlas/g", ["sim/*", "*/twist"])
    assert f("atlas/g/sim/rgbd") and f("atlas/g/planner/twist")
    assert not f("atlas/g/mapper/local_map") and not f("atlas/other/sim/rgbd")
    assert not f("atlas/g/sim/_diag")                       # private unless named
    assert TopicFilter("atlas/g", ["*/_diag"])("atlas/g/sim/_diag")
    assert TopicFilter("atlas/g", ["*"], private=True)("atlas/g/sim/_ack")
    assert TopicFilter("atlas/*", ["sim/*"])("atlas/any/sim/odom")


def test_byte_queue_bounds_memory():
    q = ByteQueue(1000)
    assert q.put("a", 600) and not q.put("b", 600) and q.put("c", 400)
    assert q.bytes == 1000 and q.get_batch(0.01) == ["a", "c"] and q.bytes == 0
    assert q.put("huge", 5000)       # one oversized item still goes into an empty queue


def test_records_everything_published_and_nothing_else(sessions, tmp_path):
    a, b = sessions
    out = str(tmp_path / "r.mcap")
    rec = Recorder(b, out, prefix="atlas/g", patterns=["sim/*"], flush_every_s=0.2).start()
    odom = TypedPublisher(a, "atlas/g/sim/odom", Odometry, block=True)
    feat = TypedPublisher(a, "atlas/g/sim/features", FeatureMap, block=True)
    other = TypedPublisher(a, "atlas/g/planner/tick", Tick, block=True)
    diag = TypedPublisher(a, "atlas/g/sim/_diag", Diagnostics, block=True)
    _matched(odom, feat, other, diag)
    big = NDArray.of(np.arange(60 * 80 * 24, dtype=np.float16).reshape(60, 80, 24))
    for i in range(200):
        odom.put(Odometry(header=Header(stamp=i, seq=i), pose=Pose(), x=float(i)))
        if i % 10 == 0:
            feat.put(FeatureMap(header=Header(stamp=i, seq=i), features=big, dim=24))
        other.put(Tick(count=i))
    diag.put(Diagnostics(node="sim"))
    time.sleep(0.5)
    s = rec.stop()
    assert s.lost == 0 and s.written == {"atlas/g/sim/odom": 200, "atlas/g/sim/features": 20}
    got = [m for m in McapReader(out).records()]
    xs = [m.publish_time for m in got if m.topic.endswith("odom")]
    assert xs == list(range(200))                       # in order, none missing, stamps as publish time
    assert {m.topic for m in got} == {"atlas/g/sim/odom", "atlas/g/sim/features"}
    st = McapReader(out)
    list(st.records())
    assert st.state.complete and st.metadata(META_STATS)["lost_total"] == "0"
    assert "lost 0" in s.line()


def test_queue_overflow_is_counted_never_silent(sessions, tmp_path):
    a, b = sessions
    out = str(tmp_path / "r.mcap")
    # a 1 MB queue against a burst of 40 x 0.9 MB: the writer cannot keep up, the rest is counted
    rec = Recorder(b, out, prefix="atlas/g", max_queue_bytes=1 << 20, compression="zstd").start()
    pub = TypedPublisher(a, "atlas/g/sim/features", FeatureMap, block=True)
    _matched(pub)
    rng = np.random.default_rng(0)
    big = NDArray.of(rng.random((120, 160, 24)).astype(np.float16))
    for i in range(40):
        pub.put(FeatureMap(header=Header(stamp=i, seq=i), features=big, dim=24))
    time.sleep(1.0)
    s = rec.stop()
    key = "atlas/g/sim/features"
    assert s.received[key] == 40                               # the transport delivered all of them
    assert s.lost_queue.get(key, 0) > 0                        # the recorder could not keep them all ...
    assert s.written[key] + s.lost_queue[key] == 40            # ... and says exactly how many it lost
    assert "LOST" in s.line() and key in s.line()
    assert s.queue_peak_bytes <= (1 << 20) + big.data.nbytes + 1000
    info = read_info(out)
    assert info.topics[key].count == s.written[key]
    assert int(info.stats["lost_total"]) == s.lost_queue[key]


def test_loss_upstream_detected_from_publishers_diag(sessions, tmp_path):
    a, b = sessions
    out = str(tmp_path / "r.mcap")
    rec = Recorder(b, out, prefix="atlas/g").start()
    odom = TypedPublisher(a, "atlas/g/sim/odom", Odometry, block=True)
    diag = TypedPublisher(a, "atlas/g/sim/_diag", Diagnostics, block=True)
    _matched(odom, diag)
    diag.put(Diagnostics(node="sim", sent={"odom": 10}))
    time.sleep(0.2)
    for i in range(15):
        odom.put(Odometry(pose=Pose(), x=float(i)))
    time.sleep(0.2)
    # the node says it sent 20 more since its last report; 15 arrived: 5 were lost before us
    diag.put(Diagnostics(node="sim", sent={"odom": 30}))
    time.sleep(0.3)
    s = rec.stop()
    assert s.written["atlas/g/sim/odom"] == 15
    assert s.lost_upstream == {"atlas/g/sim/odom": 5}
    assert "missing vs publishers' counts" in s.line()
