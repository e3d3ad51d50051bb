"""One target region per task for SP and success: a successful run is never shorter than its SP.

Small world (indoor, seed 3, scale 0.4). A robot path counts as a success from its first point
inside the region's success cells; the shortest path ends in the region's SP cells. The best a
robot can do is to follow that shortest path (or any other): it still has to travel at least SP.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from operators.sim import groundtruth as gt
from operators.sim.world import generate

TASKS = ["find cushions", "find plants", "exit the building", "find a chair", "find a table"]


@pytest.fixture(scope="module")
def world():
    return generate("indoor", 3, 0.4)


def densify(points: np.ndarray, step: float = 0.02) -> np.ndarray:
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:]):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / step)))
        out += [a + (b - a) * k / n for k in range(1, n + 1)]
    return np.array(out)


def travelled_until_inside(world, region, path: np.ndarray) -> float | None:
    """Path length up to the first sample inside the region's success cells (None: never)."""
    length = 0.0
    for i, p in enumerate(path):
        if i:
            length += float(np.hypot(*(p - path[i - 1])))
        if region.contains(world, p):
            return length
    return None


def free_starts(world, n: int, seed: int) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    free = gt._free_inflated(world, 0.3)
    rr, cc = np.nonzero(free)
    spec = world.grid
    pick = rng.choice(len(rr), n, replace=False)
    return [(spec.origin[0] + (cc[k] + 0.5) * spec.resolution, spec.origin[1] + (rr[k] + 0.5) * spec.resolution)
            for k in pick]


@pytest.mark.parametrize("task", TASKS)
def test_a_successful_run_is_never_shorter_than_its_sp(world, task):
    region = gt.target_region(world, task)
    checked = 0
    for start in free_starts(world, 60, sum(map(ord, task))):
        if checked >= 8:
            break
        if region.contains(world, start):
            continue
        sp = gt.region_shortest_path(world, start, region)
        if not math.isfinite(sp.length):
            continue
        # the optimal robot: along the shortest path itself, then on into the region
        inside = gt.nearest_inside(world, region, sp.points[-1])
        path = densify(np.vstack([sp.points, inside]))
        pl = travelled_until_inside(world, region, path)
        assert pl is not None, f"{task}: the shortest path from {start} never enters the region"
        assert pl >= sp.length, f"{task} from {start}: success after {pl:.2f} m, SP {sp.length:.2f} m"
        # a straight line at the nearest success cell (through walls, if it must) is no shorter either
        line = densify(np.array([start, gt.nearest_inside(world, region, start)]))
        pl_line = travelled_until_inside(world, region, line)
        if pl_line is not None and all(world.free(x, y, 0.3) for x, y in line[:: 5]):
            assert pl_line >= sp.length - 1e-9
        checked += 1
    assert checked >= 5


def test_region_uses_the_tasks_radius_and_line_of_sight(world):
    cushions = gt.target_region(world, "find cushions")
    assert cushions.radius == gt.task_for("find cushions").success_radius == 1.5
    spec = world.grid
    rr, cc = np.nonzero(cushions.sp_mask)
    pts = np.stack([spec.origin[0] + (cc + 0.5) * spec.resolution, spec.origin[1] + (rr + 0.5) * spec.resolution], 1)
    d = np.array([gt.distance_to_target(world, p, ["cushion"]) for p in pts[::7]])
    assert d.max() <= 1.5 + spec.resolution
    # a free cell 1 m from a cushion with a wall between is not in the region
    free = gt._free_inflated(world, 0.3)
    behind = [(r, c) for r, c in zip(*np.nonzero(free & ~cushions.sp_mask))
              if gt.distance_to_target(world, (spec.origin[0] + (c + 0.5) * spec.resolution,
                                               spec.origin[1] + (r + 0.5) * spec.resolution), ["cushion"]) < 1.0]
    assert behind, "expected a cushion behind a wall in this world"
    # success cells lie inside the SP cells' region (one cell in from its edge)
    assert not (cushions.success_mask & ~gt._goal_mask(world, ("cushion",), np.ones_like(free), 1.5)).any()


def test_missing_targets_and_unknown_prompts_are_clear_errors(world):
    with pytest.raises(ValueError, match="none of its targets"):
        gt.target_region(world, "find the parking lot")           # an outdoor target, indoors
    with pytest.raises(KeyError, match="no known target"):
        gt.target_region(world, "find a unicorn")


def test_distance_field_matches_the_shortest_path(world):
    region = gt.target_region(world, "find plants")
    field = gt.distance_field(world, region)
    for start in free_starts(world, 6, 5):
        r, c = world.grid.cell_of(*start)
        sp = gt.region_shortest_path(world, start, region).length
        if math.isfinite(sp):
            # the field is the 8-connected grid length: never shorter than the taut path, at most 8 % longer
            assert sp - 0.15 <= field[r, c] <= sp * 1.09 + 0.15
