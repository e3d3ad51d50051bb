"""Openings in mapped walls, and the frontier gain they add (operators/planner/doorways.py)."""
import numpy as np

from operators.planner.doorways import doorway_mask
from operators.planner.exploration import ExplorationConfig, choose_frontier
from operators.planner.grid import FREE, OCCUPIED, UNKNOWN, GridInfo

RES = 0.25


def building_outside(opening: bool = True) -> np.ndarray:
    """A wall along row 43 (x 2.5-22.5 m) with a 1.5 m opening at x 15-16.5 m; a 3 m strip of
    free ground south of it (rows 30-42), the yard beyond it and the building behind the wall
    unknown."""
    g = np.full((80, 100), UNKNOWN, np.uint8)
    g[30:43, 10:91] = FREE
    g[43, 10:91] = OCCUPIED
    if opening:
        g[43, 60:66] = UNKNOWN
    return g


def test_an_opening_in_a_wall_is_found_along_rows_and_columns():
    g = building_outside()
    m = doorway_mask(g, RES)
    assert m.any()
    cols = np.unique(np.argwhere(m)[:, 1])
    assert cols.min() == 60 and cols.max() == 65
    assert set(np.unique(np.argwhere(m)[:, 0])) <= {42, 43, 44}
    # the same wall turned 90°: the opening is found along the columns
    mt = doorway_mask(g.T.copy(), RES)
    assert np.array_equal(mt, m.T)


def test_no_opening_without_a_gap_or_with_both_sides_known():
    assert not doorway_mask(building_outside(opening=False), RES).any()
    g = building_outside()
    g[43, 60:66] = FREE
    g[44:60, 10:91] = FREE            # looked through: known space on both sides
    assert not doorway_mask(g, RES).any()


def test_gaps_too_wide_or_between_short_pieces_are_not_doors():
    g = building_outside(opening=False)
    g[43, 40:70] = UNKNOWN            # 7.5 m: no door
    assert not doorway_mask(g, RES).any()
    g = np.full((80, 100), UNKNOWN, np.uint8)
    g[30:43, 10:91] = FREE
    g[43, 56:60] = OCCUPIED           # two 1 m objects 1.5 m apart (e.g. furniture): shorter than a wall
    g[43, 66:70] = OCCUPIED
    assert not doorway_mask(g, RES).any()


def test_door_gain_draws_the_frontier_choice_to_the_opening():
    info = GridInfo(building_outside(), np.zeros(2), RES)
    robot = np.array([13.0, 9.0])     # on the free strip, 2 m from the opening
    plain = choose_frontier(info, robot, ExplorationConfig())
    door = choose_frontier(info, robot, ExplorationConfig(door_gain_m2=25.0))
    assert plain is not None and door is not None
    at_door = lambda ch: abs(ch.target[1] - 10.6) < 0.5 and 14.5 <= ch.target[0] <= 17.0
    assert not at_door(plain)         # without it the open yard wins: unknown behind a wall is no gain
    assert at_door(door), door.target
    assert door.gain >= 25.0


def test_an_open_door_beside_its_leaf_is_an_opening():
    """As mapped in session 11 (indoor-1 seed 2): the wall on one side, on the other only the
    door's leaf swung out (two cells of the wall's line) and a piece of wall seen in part."""
    g = building_outside(opening=False)
    g[43, 60:66] = UNKNOWN
    g[43, 66:68] = OCCUPIED            # the leaf where it crosses the wall's line
    g[43, 68:91] = UNKNOWN             # the wall beyond it not seen yet
    g[37:43, 66] = OCCUPIED            # the leaf, swung out towards the robot
    m = doorway_mask(g, RES)
    cols = np.unique(np.argwhere(m)[:, 1])
    assert cols.min() == 60 and cols.max() == 65


def test_an_opening_looked_through_keeps_its_gain_when_remembered():
    """Seen from outside the opening gets door_gain_m2; looked through (a corridor known 1.5 m in),
    it no longer is one and the yard wins, unless it is remembered as a passage (door_memory_m)
    until the robot has been through it."""
    from operators.planner.doorways import passages
    from operators.planner.global_core import GlobalConfig, GlobalPlannerCore

    g = building_outside()
    assert doorway_mask(g, RES).any()                                  # seen from outside: an opening
    seen = g.copy()
    seen[43:50, 60:66] = FREE                                          # looked through: 1.5 m of corridor
    seen[43:50, 59] = OCCUPIED
    seen[43:50, 66] = OCCUPIED
    info, robot = GridInfo(seen, np.zeros(2), RES), np.array([13.0, 9.0])
    cfg = ExplorationConfig(door_gain_m2=25.0, back_cost=0.0)
    assert not doorway_mask(seen, RES).any()
    (pr, pc, pdr, pdc), = passages(seen, RES, (36, 52))                 # looked through from the yard (row 36)
    assert (round(pr), pdr, pdc) == (43, 1.0, 0.0) and 60 <= pc <= 65   # the far side: north
    assert passages(seen, RES, (55, 62))[0][2] == -1.0                  # from inside, the far side is the yard
    assert passages(g, RES, (36, 52)) == []                             # an unknown gap: not looked through
    inside = lambda ch: ch.target[1] > 11.0
    assert not inside(choose_frontier(info, robot, cfg))
    door = (15.0 + 0.75, 43 * RES + RES / 2, 0.0, 1.0)
    remembering = ExplorationConfig(door_gain_m2=25.0, back_cost=0.0, door_memory_m=6.0)
    assert inside(choose_frontier(info, robot, remembering, doors=[door]))
    assert not inside(choose_frontier(info, robot, remembering, doors=[]))
    # the planner keeps what it found and forgets it once through
    # (only a gap looked through is a passage: an unknown one may be a tree's shadow on the wall)
    core = GlobalPlannerCore(GlobalConfig(scan_at_start=False, explore=remembering))
    core.explore_plan(None, np.array([13.0, 9.0, 0.0]), GridInfo(g, np.zeros(2), RES), "t")
    assert core.doors.open == []
    core.explore_plan(None, np.array([13.0, 9.0, 0.0]), info, "t")
    assert len(core.doors.open) == 1 and core.doors.open[0][3] == 1.0
    core.on_pose(1.0, np.array([core.doors.open[0][0], core.doors.open[0][1] + 0.2, 1.57]))
    assert core.doors.open == []
    # seen again from inside, the door it came in by is not a way in to the yard
    core.explore_plan(None, np.array([15.75, 12.0, -1.57]), info, "t")
    assert core.doors.open == []
    # ... nor one it drove through before it ever found it
    fresh = GlobalPlannerCore(GlobalConfig(scan_at_start=False, explore=remembering))
    for k, y in enumerate((9.0, 10.0, 10.9, 11.5, 12.0)):
        fresh.on_pose(float(k), np.array([15.75, y, 1.57]))
    fresh.explore_plan(None, np.array([15.75, 12.0, -1.57]), info, "t")
    assert fresh.doors.open == []
