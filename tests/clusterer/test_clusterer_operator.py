import msgspec
import numpy as np
import pytest

from atlas_flow.harness import Harness
from atlas_flow.messages import Header, NDArray
from operators.clusterer.operator import Clusterer
from operators.testing.submaps import SynthWorld, synthetic_submap
from operators.msgs import LocalMap, Pose, SubmapSummary

WORLD = SynthWorld.make(classes=8, seed=2)
PARAMS = {"samples": 1500, "adjacency_distance": 5.0}


def summary(sid, origin, seed):
    sub = synthetic_submap(WORLD, n=1500, seed=seed, origin=origin)
    return SubmapSummary(submap_id=sid, anchor=Pose(t=[origin[0] + 2, origin[1] + 2, 0.0]),
                         positions=NDArray.of(sub.positions), features=NDArray.of(sub.features),
                         num_gaussians=1500), sub


def local_map(stamp, seed=0):
    sub = synthetic_submap(WORLD, n=3000, seed=seed)
    return LocalMap(header=Header(stamp=stamp), positions=NDArray.of(sub.positions),
                    sigma=NDArray.of(np.full(3000, 0.05, np.float32)),
                    opacity=NDArray.of(np.full(3000, 0.8, np.float32)),
                    features=NDArray.of(sub.features), robot=[2.0, 2.0, 0.0])


def structure(graph):
    return [(r.id, r.level, r.parent, r.children, r.position, r.count) for r in graph.regions]


def check_links(graph):
    by_id = {r.id: r for r in graph.regions}
    assert len(by_id) == len(graph.regions)               # ids unique across submaps
    for r in graph.regions:
        assert r.id // 1000 == r.submap_id
        if r.parent >= 0:
            assert r.id in by_id[r.parent].children and by_id[r.parent].level == r.level - 1
        for c in r.children:
            assert by_id[c].parent == r.id
    for s in graph.submaps:
        assert by_id[s.root].level == 0 and by_id[s.root].submap_id == s.id
        assert s.score == pytest.approx(by_id[s.root].score)


def test_region_graph_and_retasking():
    h = Harness(Clusterer, PARAMS)
    for sid, origin, seed in ((0, (0.0, 0.0), 1), (1, (3.0, 0.0), 2), (2, (30.0, 0.0), 3)):
        h.feed("submap_summary", summary(sid, origin, seed)[0], at_ns=sid * 10**9)
    graphs = h.take("region_graph")
    assert [len(g.submaps) for g in graphs] == [1, 2, 3]
    g = graphs[-1]
    check_links(g)
    assert g.task == "" and all(r.score == 0 for r in g.regions)
    assert g.adjacency == [(0, 1)]
    assert g.header.stamp == 2 * 10**9
    assert [s.anchor for s in g.submaps] == [[2.0, 2.0, 0.0], [5.0, 2.0, 0.0], [32.0, 2.0, 0.0]]
    levels = [r.level for r in g.regions if r.submap_id == 0]
    assert levels.count(0) == 1 and levels.count(1) == 4 and levels.count(2) <= 100
    assert len(g.regions[0].feature) == WORLD.dim

    h.feed("task", WORLD.task_msg(3, "find the class-3 thing"))
    a = h.take("region_graph")
    assert len(a) == 1 and a[0].task == "find the class-3 thing"
    assert structure(a[0]) == structure(g)               # re-tasking leaves the trees alone
    check_links(a[0])
    h.feed("task", WORLD.task_msg(5, "now class 5"))
    (b,) = h.take("region_graph")
    assert structure(b) == structure(g) and b.task == "now class 5"
    sa = np.array([r.score for r in a[0].regions])
    sb = np.array([r.score for r in b.regions])
    assert np.all(sa != 0) and not np.allclose(sa, sb)
    assert not h.take("local_relevance")                 # no local map yet
    h.close()


def test_reclustering_replaces_the_submap():
    h = Harness(Clusterer, {**PARAMS, "publish_features": False})
    h.feed("task", WORLD.task_msg(2))
    assert len(h.take("region_graph")) == 1              # empty graph for the task
    h.feed("submap_summary", summary(4, (0.0, 0.0), 1)[0])
    h.feed("submap_summary", summary(4, (0.0, 0.0), 9)[0])
    g = h.take("region_graph")[-1]
    assert [s.id for s in g.submaps] == [4] and g.regions[0].feature == []
    assert g.submaps[0].score > 0
    check_links(g)
    h.close()


def test_local_relevance_waits_for_the_task_and_keeps_the_map_stamp():
    h = Harness(Clusterer, PARAMS)
    h.feed("local_map", local_map(stamp=111), at_ns=500)
    assert not h.take("local_relevance")
    h.feed("task", WORLD.task_msg(4, "class four"), at_ns=900)
    (lr,) = h.take("local_relevance")                    # the new task re-scores the last map
    assert lr.header.stamp == 111 and lr.task == "class four" and lr.resolution == pytest.approx(0.1)
    s = lr.score.array()
    assert s.dtype == np.float32 and s.shape[0] >= 35 and s.shape[1] >= 35
    assert np.isnan(s).any() and (~np.isnan(s)).sum() > 100
    h.feed("local_map", local_map(stamp=222, seed=1), at_ns=1000)
    (lr2,) = h.take("local_relevance")
    assert lr2.header.stamp == 222
    h.close()


def test_bad_params_and_mismatched_task():
    with pytest.raises(msgspec.ValidationError):
        Harness(Clusterer, {"nonsense": 1})
    with pytest.raises(ValueError, match="mode"):
        Harness(Clusterer, {"mode": "dot"})
    with pytest.raises(ValueError, match="id range"):
        Harness(Clusterer, {"max_leaves": 600})
    h = Harness(Clusterer, PARAMS)
    h.feed("submap_summary", summary(0, (0.0, 0.0), 1)[0])
    h.take("region_graph")
    other = SynthWorld.make(d=16)
    h.feed("task", other.task_msg(1))                    # 16-d PCA against a 24-d map: ignored
    assert not h.take("region_graph")
    h.close()
