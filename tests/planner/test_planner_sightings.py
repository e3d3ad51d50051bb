"""The judge's sightings beyond its range: the planner goes closer to what the judge saw hot,
once two frames agree, before the map's relevance, and never twice to the same place."""
import numpy as np

from atlas_flow.harness import Harness
from atlas_flow.messages import NDArray, Tick
from operators.msgs import Coverage, LocalRelevance, Verdict
from operators.planner.global_operator import GlobalPlanner
from operators.planner.grid import FREE
from operators.planner.sightings import Sightings
from planner_msgs import odom, task

NS = 1_000_000_000
TASK = "find cushions"


def test_a_sighting_counts_once_frames_agree_and_is_forgotten_after_its_ttl():
    s = Sightings(ttl_s=10.0, frames=2, cluster_m=0.5)
    s.add(0.0, 3.0, 1.0, 0.85)
    assert s.best(0.5, []) is None                              # one frame: maybe noise
    s.add(1.0, 3.2, 1.1, 0.88)
    b = s.best(1.0, [], robot=(0.0, 0.0))
    assert b is not None and b.frames == 2 and abs(b.x - 3.1) < 1e-9 and b.score == 0.88 and b.seen_s == 1.0
    s.add(1.5, 8.0, 1.0, 0.90)                                  # one frame elsewhere: not a sighting
    assert s.best(1.5, [], robot=(0.0, 0.0)).x < 4.0
    assert s.best(1.5, [(3.0, 1.0, 1.5)]) is None               # a place already looked at
    assert s.best(1.5, [(3.0, 1.0, 1.5, 0.76)]) is not None     # visited for an association: a match still counts
    assert s.best(1.5, [(3.0, 1.0, 1.5, 0.95)]) is None
    assert s.best(12.0, []) is None                             # older than the ttl


def _planner(**cfg):
    h = Harness(GlobalPlanner, {"scan_at_start": False, "scan_on_arrival": False, "face_on_arrival": False,
                                "follow_sightings": True, "sighting_min_score": 0.0, **cfg})
    h.feed("task", task(TASK))
    g = np.full((40, 40), FREE, np.uint8)                       # an open 10 m x 10 m room
    h.feed("coverage", Coverage(origin=[0.0, 0.0], resolution=0.25, grid=NDArray.of(g)))
    s = np.full((100, 100), 0.3, np.float32)
    s[18:22, 78:82] = 0.95                                      # mapped relevance at (8, 2)
    h.feed("local_relevance", LocalRelevance(origin=[0.0, 0.0], resolution=0.1, score=NDArray.of(s), task=TASK))
    return h


def _seen(h, x, y, t_s, score=0.87):
    h.feed("verdict", Verdict(task=TASK, sighting=[x, y, 0.5], sighting_score=score), at_ns=int(t_s * NS))


def test_the_planner_goes_to_what_the_judge_saw_before_the_map_and_only_once():
    h = _planner()
    h.feed("odom", odom(2.0, 5.0), at_ns=0)
    assert h.op.core.plan.kind == "local"                       # the map's target first
    _seen(h, 3.6, 6.6, 1.0)
    assert h.op.core.plan.kind == "local"                       # one frame is not enough
    _seen(h, 3.7, 6.5, 1.2)
    p = h.op.core.plan
    assert p.kind == "sighting" and p.tier and np.allclose(p.target, [3.65, 6.55])   # re-planned at once
    goal = h.take("local_goal")[-1]
    assert np.hypot(goal.x - 3.65, goal.y - 6.55) < 0.3
    h.feed("odom", odom(3.2, 6.0), at_ns=int(2 * NS))           # 0.71 m from it: reached
    assert h.op.core.plan.status == "reached"
    h.feed("odom", odom(3.2, 6.0), at_ns=int(6 * NS))           # the dwell is over
    _seen(h, 3.7, 6.6, 6.5)
    assert h.op.core.plan.kind == "local"                       # looked at it: not again
    _seen(h, 3.1, 3.0, 7.0, score=0.5)
    _seen(h, 3.1, 3.0, 7.2, score=0.5)                          # ... and another (the judge sends only hot ones,
    h.feed("tick", Tick(), at_ns=int(7.5 * NS))                 # whatever their score)
    assert h.op.core.plan.kind == "sighting" and np.allclose(h.op.core.plan.target, [3.1, 3.0])


def test_sightings_of_another_task_or_for_the_baseline_are_ignored():
    h = _planner()
    h.feed("odom", odom(2.0, 5.0), at_ns=0)
    h.feed("verdict", Verdict(task=TASK, sighting=[3.6], sighting_score=0.9), at_ns=int(0.5 * NS))   # no point: dropped
    for t in (1.0, 1.2):
        h.feed("verdict", Verdict(task="find plants", sighting=[3.6, 6.6, 0.5], sighting_score=0.9), at_ns=int(t * NS))
    assert h.op.core.plan.kind == "local"
    base = _planner(semantic=False)
    base.feed("odom", odom(2.0, 5.0), at_ns=0)
    _seen(base, 3.6, 6.6, 1.0)
    _seen(base, 3.6, 6.6, 1.2)
    base.feed("tick", Tick(), at_ns=int(2 * NS))
    assert base.op.core.plan.kind != "sighting"
    off = _planner(follow_sightings=False)
    off.feed("odom", odom(2.0, 5.0), at_ns=0)
    _seen(off, 3.6, 6.6, 1.0)
    _seen(off, 3.6, 6.6, 1.2)
    off.feed("tick", Tick(), at_ns=int(2 * NS))
    assert off.op.core.plan.kind == "local"


def test_sightings_scoring_under_the_minimum_are_not_followed():
    h = _planner(sighting_min_score=0.9)
    h.feed("odom", odom(2.0, 5.0), at_ns=0)
    for t in (1.0, 1.2, 1.4):
        _seen(h, 3.6, 6.6, t, score=0.87)                       # hot for the judge, not for the planner
    assert h.op.core.plan.kind == "local"
    _seen(h, 3.6, 6.6, 1.6, score=0.93)
    _seen(h, 3.7, 6.5, 1.8, score=0.91)
    assert h.op.core.plan.kind == "sighting"
