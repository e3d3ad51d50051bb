"""Global planner cores: budgeted search (budget, optimality), refinement, local goal, scores,
frontier exploration."""
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from operators.msgs import RegionGraph, RegionNode, SubmapNode
from operators.planner.exploration import ExplorationConfig, choose_frontier
from operators.planner.grid import GridInfo
from operators.planner.global_planner import (Layer, budgeted_search, build_submap_graph, exhaustive_search,
                                              exhaustive_walks, follow_path, local_goal_on_path, refine_over_regions,
                                              walk_utility)
from operators.planner.scores import RegionTable, leaf_counts


def _instance(seed: int, m_max: int = 12):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(3, m_max + 1))
    anchors = rng.uniform(0, 14, (m, 2))
    u = rng.uniform(0.05, 1, m) * (rng.uniform(size=m) < rng.uniform(0.3, 1.0))
    return anchors, u, float(rng.uniform(4, 9)), float(rng.uniform(5, 30)), float(rng.uniform(5, 25)), \
        int(rng.integers(m)), float(rng.uniform(0, 1))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_search_never_exceeds_budget_and_matches_exhaustive(seed):
    anchors, u, adj, budget, L, start, sd = _instance(seed)
    g = build_submap_graph(anchors, adj)
    r = budgeted_search(g, u, start, sd, budget, L)
    util, length = walk_utility(g, r.path, u, sd, L)      # also checks the walk uses graph edges
    assert length <= budget + 1e-9
    assert r.path[0] == start
    assert util >= r.utility - 1e-9
    e = exhaustive_search(g, u, start, sd, budget, L)
    assert r.optimal
    assert r.utility == pytest.approx(e.utility, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("seed", range(25))
def test_orders_over_shortest_paths_lose_nothing_against_all_walks(seed):
    anchors, u, adj, budget, L, start, sd = _instance(seed, m_max=6)
    g = build_submap_graph(anchors, adj)
    budget = min(budget, 14.0)
    best, walk = exhaustive_walks(g, u, start, sd, budget, L)
    r = budgeted_search(g, u, start, sd, budget, L)
    assert r.utility == pytest.approx(best, rel=1e-9, abs=1e-12)


def test_dead_end_rooms_need_a_walk():
    # a corridor 0-1-2 with two rooms 3 (off 1) and 4 (off 2): both rooms need coming back out
    anchors = np.array([[0, 0], [3, 0], [6, 0], [3, 3], [6, -3]], float)
    g = build_submap_graph(anchors, 3.5)
    u = np.array([0, 0, 0, 1.0, 1.0])
    r = budgeted_search(g, u, 0, 0.0, 20.0, 50.0)
    assert set(r.order) == {3, 4}
    assert r.path.count(1) == 2 or r.path.count(2) == 2            # it passes a corridor node twice


def test_budget_cut_and_errors():
    anchors = np.array([[0, 0], [3, 0], [6, 0]], float)
    g = build_submap_graph(anchors, 3.5)
    r = budgeted_search(g, np.array([0, 0, 1.0]), 0, 0.0, 5.0, 10.0)
    assert r.utility == 0 and r.path == [0]
    with pytest.raises(ValueError):
        budgeted_search(g, np.array([0, -1.0, 1.0]), 0, 0.0, 5.0, 10.0)
    with pytest.raises(ValueError):
        budgeted_search(g, np.array([0, 1.0]), 0, 0.0, 5.0, 10.0)


def test_edge_veto():
    anchors = np.array([[0, 0], [2, 0], [0, 2]], float)
    g = build_submap_graph(anchors, 3.0, edge_length=lambda a, b: None if (a[0] == 2 or b[0] == 2) else 2.5)
    assert g.neighbors[1] == [] and g.neighbors[0] == [2] and g.lengths[0] == [2.5]


def test_refinement_is_the_shortest_path_through_the_layers():
    rng = np.random.default_rng(0)
    robot = np.array([0.0, 0.0])
    layers = [Layer(rng.uniform(0, 10, (k, 2)), list(range(10 * i, 10 * i + k)), i, False)
              for i, k in enumerate([3, 4, 2, 3])]
    ref = refine_over_regions(robot, layers)
    best = math.inf
    for combo in itertools.product(*[range(len(ly.ids)) for ly in layers]):
        pts = [robot] + [ly.points[c] for ly, c in zip(layers, combo)]
        best = min(best, sum(np.linalg.norm(b - a) for a, b in zip(pts[:-1], pts[1:])))
    assert ref.length == pytest.approx(best)
    assert len(ref.points) == 5 and np.allclose(ref.points[0], robot)


def test_local_goal_is_at_most_the_distance_ahead_along_the_path():
    path = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float)
    g = local_goal_on_path(path, np.array([0.5, 0.2]), 5.0)
    assert np.linalg.norm(g - [0.5, 0.2]) <= 5.0 + 1e-9
    # arc length: 0.2 to the path, 3.5 along x, then up the second leg
    assert g[0] == pytest.approx(4.0) and g[1] == pytest.approx(5.0 - 0.2 - 3.5)
    assert np.allclose(local_goal_on_path(path, np.array([1.0, 3.9]), 5.0), [0, 4])  # near the end
    # a wall on x = 2 between y 1 and 5 hides the far part of the path
    seen = lambda a, b: not ((min(a[0], b[0]) < 2 < max(a[0], b[0])) and max(a[1], b[1]) > 1)  # noqa: E731
    g2 = local_goal_on_path(path, np.array([3.9, 3.0]), 5.0, visible=seen)
    assert g2[0] >= 2.0


def test_local_goal_follows_a_path_that_comes_back_past_the_robot_in_order():
    # in to a near target (north), then back out past the robot and east to the next one
    path = np.array([[0, 0], [0, 3], [0.2, 0.1], [5, 0]], float)
    robot = np.array([0.15, 0.08])          # nearer the way out (0.05 m) than the way in (0.15 m)
    g = local_goal_on_path(path, robot, 2.0)
    assert g[0] == pytest.approx(0.0, abs=1e-6) and g[1] > 1.5   # up into the room first, not east
    # once the robot is well along the way out, the later leg is the one it follows
    assert local_goal_on_path(path, np.array([2.0, 0.1]), 1.0)[0] > 2.5


def test_local_goal_stops_where_a_tour_turns_back_and_never_goes_back_along_it():
    # the default mission's tour (session 16): a stop 2 m west, then east past the robot, then west
    # again; 5 m of arc length put the goal on the way back beside the robot and the stop was skipped
    path = np.array([[2.7, 13.3], [1.1, 14.4], [0.9, 14.3], [2.9, 13.4], [5.9, 13.6], [6.4, 12.6],
                     [5.4, 13.4], [0.6, 12.6], [0.6, 13.3]])
    for robot in ([2.66, 13.32], [2.8, 13.34], [3.28, 13.25]):
        g = local_goal_on_path(path, np.array(robot), 5.0)
        assert g[0] < 1.2 and g[1] > 14.0, (robot, g)         # the stop first
    # at the stop, on the way back out: the goal runs ahead again (no fold ahead of it)
    assert local_goal_on_path(path, np.array([1.0, 14.3]), 5.0)[0] > 4.0
    # a spur shorter than 1 m (the first anchor just behind the robot) is cut, not visited
    spur = np.array([[1.5, 1.5], [1.0, 1.2], [3.0, 1.4], [9.0, 1.4]])
    assert local_goal_on_path(spur, np.array([1.5, 1.5]), 3.0)[0] > 3.0
    # with the progress kept, a robot back beside the start of the tour follows the way out
    g, along = follow_path(path, np.array([1.0, 14.3]), 5.0)
    assert along > 1.5
    g2, along2 = follow_path(path, np.array([2.7, 13.35]), 5.0, since=along)
    assert g2[0] > 4.0 and along2 >= along


def _graph(rels_per_submap, anchors):
    regs, subs, nid = [], [], 0
    for sid, (rels, a) in enumerate(zip(rels_per_submap, anchors)):
        root = nid; nid += 1
        kids, tot = [], 0.0
        for rel, nleaf in rels:
            rid = nid; nid += 1
            leaves = list(range(nid, nid + nleaf)); nid += nleaf
            for lid in leaves:
                regs.append(RegionNode(id=lid, submap_id=sid, level=2, parent=rid, score=rel, position=[a[0], a[1], 0]))
            regs.append(RegionNode(id=rid, submap_id=sid, level=1, parent=root, children=leaves, score=rel * nleaf,
                                   position=[a[0] + 0.5, a[1], 0]))
            kids.append(rid); tot += rel * nleaf
        regs.append(RegionNode(id=root, submap_id=sid, level=0, children=kids, score=tot, position=[a[0], a[1], 0]))
        subs.append(SubmapNode(id=sid, anchor=[a[0], a[1], 0], score=tot, root=root))
    return RegionGraph(submaps=subs, regions=regs, task="t")


def test_scores_are_mean_leaf_relevance_and_pick_the_vantage():
    g = _graph([[(0.5, 40), (0.9, 2)], [(0.55, 3), (0.5, 3)]], [(0, 0), (3, 0)])
    counts = leaf_counts(g.regions)
    assert counts[0] == 42
    sc = RegionTable(g, "mean").scores(0.6)
    assert sc.relevance[0] == pytest.approx(0.9) and sc.utility[0] == pytest.approx(0.3)
    assert sc.utility[1] == 0
    assert sc.vantage_id[0] in (42, 43, 44)                # the 0.9 region (id 42) or one of its leaves
    sc2 = RegionTable(g, "mean").scores(0.6, visited_regions={42})     # takes its leaves along
    assert sc2.utility[0] == 0 and sc2.relevance[0] == pytest.approx(0.5)
    raw = RegionTable(g, "sum").scores(0.6)
    assert raw.relevance[0] == pytest.approx(20.0)          # 40 x 0.5: why sums are normalised
    assert RegionTable(g).scores(0.6, scores_valid=False).utility.max() == 0
    assert RegionTable(g).scores(0.6, excluded_xy=[(0.25, 0.0, 0.6)]).utility[0] == 0


def test_scores_use_the_count_weighted_mean_when_the_clusterer_sends_it():
    g = _graph([[(0.5, 40), (0.9, 2)]], [(0, 0)])
    for r in g.regions:                                    # pretend the 0.9 leaves hold few samples
        r.mean_score = 0.7 if r.level == 2 and r.score == 0.9 else (0.52 if r.level < 2 else 0.5)
    t = RegionTable(g, "mean")
    assert t.weighted
    assert t.scores(0.6).relevance[0] == pytest.approx(0.7)
    assert RegionTable(g, "leaf_mean").scores(0.6).relevance[0] == pytest.approx(0.9)
    with pytest.raises(ValueError):
        RegionTable(g, "median")


def _rooms_grid():
    """Three rooms west to east, 0.25 m cells; only the middle one known, doors open to both."""
    g = np.zeros((20, 60), np.uint8)                       # 5 m x 15 m
    g[:, 20:40] = 1                                        # known free: middle room
    g[:, 20] = 2; g[:, 39] = 2                             # its walls
    g[0, 20:40] = 2; g[-1, 20:40] = 2
    g[8:13, 20] = 1                                        # west door (y 2.0 - 3.25)
    g[8:13, 39] = 1                                        # east door
    return GridInfo(g, np.array([0.0, 0.0]), 0.25)


def test_frontier_choice_prefers_the_near_door_and_reaches_it_through_free_space():
    info = _rooms_grid()
    cfg = ExplorationConfig(min_cells=2)
    robot = np.array([6.5, 2.5])                           # near the west door
    ch = choose_frontier(info, robot, cfg)
    assert ch is not None and ch.target[0] < 7.5           # the west door, not the east one
    # the path stays on traversable cells
    r, c = info.cell(ch.path[-1])
    assert info.grid[r, c] == 1
    robot2 = np.array([8.5, 2.5])                          # now nearer the east door
    ch2 = choose_frontier(info, robot2, cfg)
    assert ch2.target[0] > 7.5
    # a semantic prior near the far door flips the choice
    ch3 = choose_frontier(info, robot, ExplorationConfig(min_cells=2, semantic_weight=20.0),
                          submaps_xy=np.array([[9.5, 2.5]]), submap_rel=np.array([0.95]))
    assert ch3.target[0] > 7.5
    # blacklisting the west door sends it east
    ch4 = choose_frontier(info, robot, cfg, exclude=[(ch.target[0], ch.target[1], 1.5)])
    assert ch4.target[0] > 7.5


def test_frontier_behind_a_wall_is_unreachable():
    info = _rooms_grid()
    g = info.grid.copy()
    g[8:13, 20] = 2                                        # close the west door
    g[8:13, 39] = 2                                        # and the east one
    ch = choose_frontier(GridInfo(g, info.origin, info.res), np.array([7.0, 2.5]), ExplorationConfig())
    assert ch is None


def test_best_first_plans_to_the_maps_best_however_far_and_ignores_what_is_near_and_less():
    """A loaded map (outdoor-1): a chain of submaps every 5 m along a 170 m road, an 'entrance' at
    0.81 33 m from the robot, the pier's entrance at 1.04 at the end; everything else 0.2."""
    from operators.planner.global_core import GlobalConfig, GlobalPlannerCore

    anchors = [(5.0 * k, 0.0) for k in range(35)]
    rels = [[(0.2, 10)] for _ in anchors]
    rels[7] = [(0.2, 10), (0.81, 2)]
    rels[34] = [(0.2, 10), (1.04, 2)]
    g = _graph(rels, anchors)
    robot = np.array([0.0, 0.0, 0.0])
    kw = dict(adjacency_m=6.0, budget_m=120.0, distance_scale_m=40.0, line_of_sight=False, scan_at_start=False,
              wait_for_task=False)
    near = GlobalPlannerCore(GlobalConfig(**kw)).replan(0.0, robot, g, None, None, "t")
    assert near.kind == "relevance" and near.target[0] < 40.0            # the distance decay: the near 0.81
    core = GlobalPlannerCore(GlobalConfig(best_first=True, **kw))
    far = core.replan(0.0, robot, g, None, None, "t")
    assert far.kind == "relevance" and far.target[0] > 165.0             # beyond the 120 m budget
    assert far.path[:, 0].max() > 165.0 and np.all(np.diff(far.path[:, 0]) >= -1.0)   # straight there
    assert core.plan.vantage and all(v[2][0] > 165.0 for v in core.plan.vantage)     # nothing stops it on the way
    # what the judge sees as relevant elsewhere (a tree 6 m short of the pier) is not a target ...
    for k in range(3):
        core.on_sighting(1.0 + k, robot, 164.0, 3.0, 1.05)
    assert core.replan(4.0, robot, g, None, None, "t").kind == "relevance"
    # ... the thing seen at the map's best place is
    for k in range(3):
        core.on_sighting(5.0 + k, robot, 171.0, 0.5, 1.04)
    assert core.replan(8.0, robot, g, None, None, "t").kind == "sighting"
    # with nothing at the target tier the map's scores stand as they are
    rels[34] = [(0.2, 10), (0.74, 2)]
    rels[7] = [(0.2, 10), (0.70, 2)]
    p = GlobalPlannerCore(GlobalConfig(best_first=True, **kw)).replan(0.0, robot, _graph(rels, anchors), None, None, "t")
    assert p.kind == "relevance" and p.target[0] < 40.0


def test_a_submap_edge_blocked_by_a_fence_takes_the_way_round_its_end():
    """Two anchors either side of a fence that ends 2 m north of them: the edge is the way round
    (longer than the straight line, at most detour_factor times it); a fence with no end near: no edge."""
    from operators.planner.global_core import GlobalConfig, GlobalPlannerCore
    from operators.planner.grid import detour_length

    g = np.ones((40, 40), np.uint8)                         # 10 x 10 m known free, 0.25 m cells
    g[0:24, 20] = 2                                         # a fence at x = 5 m from y = 0 to y = 6 m
    info = GridInfo(g, np.array([0.0, 0.0]), 0.25)
    a, b = np.array([3.0, 4.0]), np.array([7.0, 4.0])
    way = detour_length(info, a, b, 1.5 * 4.0)
    assert way is not None and 4.0 + 0.5 < way <= 6.0
    assert detour_length(info, a, b, 4.2) is None           # the straight line is blocked
    edge = GlobalPlannerCore(GlobalConfig())._edge_length(info)
    assert edge(a, b) == pytest.approx(way) and edge(a, np.array([3.0, 8.0])) == pytest.approx(4.0)
    g[:, 20] = 2                                            # the fence runs through the whole map
    assert edge(a, b) is None
    assert GlobalPlannerCore(GlobalConfig(detour_factor=0.0))._edge_length(GridInfo(g, info.origin, 0.25))(a, b) is None


def test_a_gap_the_robot_stood_at_until_it_gave_up_is_routed_round_afterwards():
    """A wall at x = 5 m with two gaps (y 4.5-5.5 m and 8.5-9.5 m); the target beyond it. The robot
    stands at the near gap, wanting through, until the target is given up: that gap is blocked in the
    planner's grid from then on and the next plan goes through the other one."""
    from operators.planner.global_core import GlobalConfig, GlobalPlannerCore

    g = np.ones((40, 48), np.uint8)                          # 12 x 10 m known free, 0.25 m cells
    g[:, 20] = 2
    g[18:22, 20] = 1                                         # gap at y 4.5-5.5 m
    g[34:38, 20] = 1                                         # gap at y 8.5-9.5 m
    info = GridInfo(g, np.array([0.0, 0.0]), 0.25)
    anchors = [(3.0, 5.0), (5.0, 5.0), (5.0, 9.0), (3.0, 9.0), (8.0, 5.0), (8.0, 9.0)]
    rels = [[(0.2, 10)] for _ in anchors]
    rels[4] = [(0.2, 10), (0.9, 2)]
    graph = _graph(rels, anchors)
    kw = dict(adjacency_m=4.5, line_of_sight=True, scan_at_start=False, wait_for_task=False, stuck_timeout_s=5.0,
              commit_to_target=False, retry_after_s=0.0)
    core = GlobalPlannerCore(GlobalConfig(blocked_radius_m=0.5, **kw))
    robot = np.array([4.3, 5.0, 0.0])
    first = core.replan(0.0, robot, graph, None, info, "t")
    assert first.kind == "relevance" and first.path[:, 1].max() < 6.0        # straight through the near gap
    gave_up = [t for t in np.arange(0.0, 12.0, 0.5) if core.on_pose(float(t), robot, info)]
    assert gave_up and core.blocked.places
    (bx, by), = core.blocked.places
    assert 4.5 < bx < 5.5 and abs(by - 5.0) < 0.3                            # ahead of the robot, in the gap
    marked = core.blocked.mark(info)
    assert marked.grid[20, 20] == 2 and info.grid[20, 20] == 1               # the planner's copy only
    assert (marked.grid[18:23, 15:19] == 1).all()                           # never round the robot itself
    again = core.replan(13.0, robot, graph, None, marked, "t")
    assert again.kind == "relevance" and again.path[:, 1].max() > 8.0         # round by the far gap
    # a robot that moved about (no progress, but not standing still) marks nothing
    other = GlobalPlannerCore(GlobalConfig(blocked_radius_m=0.5, **kw))
    other.replan(0.0, robot, graph, None, info, "t")
    for k, t in enumerate(np.arange(0.5, 12.0, 0.5)):
        other.on_pose(float(t), robot + [0.0, 0.6 * (k % 2), 0.0], info)
    assert not other.blocked.places
