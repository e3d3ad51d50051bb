"""Coverage grid: obstacles occupied, floor and ray-traversed cells free, the rest unknown."""
import numpy as np
import pytest

from mapper_synth import camera, pose, render
from operators.mapper.coverage import CoverageGrid
from operators.msgs import COVERAGE_FREE as FREE, COVERAGE_OCCUPIED as OCCUPIED, COVERAGE_UNKNOWN as UNKNOWN


def cell(c: CoverageGrid, x, y):
    g = c.grid()
    return g[int((y - c.origin[1]) / c.res), int((x - c.origin[0]) / c.res)]


def test_points_and_rays():
    c = CoverageGrid(resolution=0.5)
    pts = np.array([[3.0, 0.0, 0.5],      # obstacle
                    [2.0, 2.0, 0.0],      # floor
                    [0.0, 4.0, 2.5]])     # above the band: clears nothing
    c.integrate(pts, np.array([0.0, 0.0, 1.0]))
    assert cell(c, 3.1, 0.1) == OCCUPIED
    assert cell(c, 2.1, 2.1) == FREE and cell(c, 1.1, 1.1) == FREE     # the floor ray clears its path
    assert cell(c, 1.6, 0.1) == UNKNOWN                                   # the obstacle ray does not
    assert cell(c, 0.1, 2.6) == UNKNOWN
    assert cell(c, -2.0, -2.0) == UNKNOWN


def test_a_drop_below_the_floor_is_occupied_and_frees_nothing():
    """A bank at y < 3 m and water 0.35 m below it beyond (outdoor-1's river): the water's cells are
    occupied, the bank's free; a ray to the far bank over the water does not clear it."""
    c = CoverageGrid(resolution=0.5)
    bank = [[x, y, 0.0] for x in (-1.0, 0.0, 1.0) for y in (1.0, 2.0, 2.6)]
    water = [[x, y, -0.35] for x in (-1.0, 0.0, 1.0) for y in (3.2, 4.1, 5.1)]
    c.integrate(np.array(bank + water), np.array([0.0, 0.0, 0.6]))
    assert cell(c, 0.1, 2.1) == FREE and cell(c, 0.1, 4.1) == OCCUPIED and cell(c, 1.1, 5.1) == OCCUPIED
    c.integrate(np.array([[0.0, 9.0, 0.0]] * 3), np.array([0.0, 0.0, 0.6]))    # the far bank, over the water
    assert cell(c, 0.1, 4.1) == OCCUPIED and cell(c, 0.1, 9.1) == FREE
    with pytest.raises(ValueError):
        CoverageGrid(z_min=0.1, z_drop=0.2)


def test_free_evidence_outvotes_a_stray_hit_and_the_grid_grows():
    c = CoverageGrid(resolution=0.5)
    c.integrate(np.array([[2.0, 0.0, 1.0]]), np.zeros(3))          # stray hit
    for _ in range(4):                                              # then seen through, repeatedly
        c.integrate(np.array([[5.0, 0.0, 0.0]]), np.array([0.0, 0.0, 1.0]))
    assert cell(c, 2.1, 0.1) == FREE
    c.integrate(np.array([[-30.0, 12.0, 0.5]]), np.zeros(3))
    assert cell(c, -29.9, 12.1) == OCCUPIED and cell(c, 2.1, 0.1) == FREE


def test_synthetic_room_view():
    cam = camera(64, 48)
    T = pose(-3.0, 0.0, 0.0)
    _, depth, _, _ = render(T, cam)
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    pc = np.stack([(u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z], 1)
    pw = pc @ T[:3, :3].T + T[:3, 3]
    c = CoverageGrid(resolution=0.25)
    c.integrate(pw, T[:3, 3])
    assert cell(c, 1.6, 0.0) == OCCUPIED              # the box's front face
    assert cell(c, 0.0, 0.0) == FREE and cell(c, -2.0, 0.0) == FREE
    assert cell(c, 2.2, 0.0) != FREE                  # behind the front face: never seen free
