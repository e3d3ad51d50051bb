"""Chance-constrained collision model, r* bisection, the index against brute force."""
import math

import numpy as np
import pytest
import torch
from scipy.stats import ncx2

from operators.planner.cli import main as cli_main
from operators.planner.collision import (CollisionModel, GaussianIndex, brute_force_risk, collision_probability,
                                         collision_radius, paper_bound_probability, safe_distance,
                                         select_obstacles, union_bound)
from operators.planner.safety_grid import SafetyGrid

torch.set_num_threads(1)


def test_closed_form_is_the_noncentral_chi_cdf_and_paper_bound_dominates():
    d = np.array([0.0, 1e-5, 0.05, 0.2, 0.5, 1.0, 2.0, 4.0])
    for sig, r0, c in [(0.02, 0.3, 1.5), (0.1, 0.7, 1.5), (0.05, 0.1, 2.0)]:
        s = math.sqrt(sig ** 2 + r0 ** 2)
        exact = ncx2.cdf((c * r0 / s) ** 2, 3, (d / s) ** 2)
        ours = collision_probability(d, sig, r0, c)
        np.testing.assert_allclose(ours, exact, rtol=1e-6, atol=1e-14)
        assert np.all(paper_bound_probability(d, sig, r0, c) >= ours - 1e-15)
        assert np.all(np.diff(ours) <= 1e-15)                    # non-increasing in distance


def test_r_star_bisection_is_tight_and_decreases_with_delta():
    n, rho, r0, c, sig = 1_000_000, 1250.0, 0.7, 1.5, 0.05
    prev = math.inf
    for delta in [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 0.1, 0.5]:
        r = collision_radius(n, rho, r0, c, sig, delta)
        assert union_bound(r, n, rho, r0, c, sig) <= delta
        assert union_bound(r - 1e-3, n, rho, r0, c, sig) > delta     # smallest such radius
        assert r < prev
        prev = r
    # the paper's setting: ~1 M Gaussians at 1250/m^3 gives r* ~ 5 m
    assert 4.5 < collision_radius(n, rho, r0, c, sig, 1e-3) < 5.5


def test_r_star_edge_cases_and_errors():
    assert collision_radius(0, 1250.0, 0.7, 1.5, 0.05, 1e-3) == 0.0
    with pytest.raises(ValueError):
        collision_radius(10, -1.0, 0.7, 1.5, 0.05, 1e-3)
    with pytest.raises(ValueError):
        collision_radius(10, 1.0, 0.7, 1.5, 0.05, 1.5)


def test_cli_prints_r_star_last(capsys):
    assert cli_main(["collision-radius", "--n", "1e6", "--rho", "1250", "--r0", "0.7", "--c", "1.5",
                     "--sigma-avg", "0.05", "--delta", "1e-3", "-v"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert float(last) == pytest.approx(collision_radius(10 ** 6, 1250, 0.7, 1.5, 0.05, 1e-3), abs=1e-4)
    assert cli_main(["collision-radius", "--n", "100", "--delta", "2"]) == 2


def test_safe_distance_brackets_the_root():
    for sig in [0.01, 0.05, 0.2]:
        R = float(safe_distance(sig, 0.1, 1.5, 1e-3))
        assert collision_probability(R, sig, 0.1, 1.5) <= 1e-3
        assert collision_probability(R - 1e-3, sig, 0.1, 1.5) > 1e-3
    assert np.all(np.diff(safe_distance(np.linspace(0.01, 0.3, 8), 0.1, 1.5, 1e-3)) > 0)


def test_floor_gaussians_are_not_obstacles():
    pos = np.array([[0, 0, 0.0], [1, 0, 0.02], [2, 0, 0.5], [3, 0, 1.4], [4, 0, 1.8]], np.float32)
    xy, s = select_obstacles(pos, np.full(5, 0.03), np.ones(5), CollisionModel(z_min=0.1, z_max=1.5))
    np.testing.assert_allclose(xy[:, 0], [2, 3])
    with pytest.raises(ValueError):
        select_obstacles(pos[:, :2], np.ones(5), None, CollisionModel())


@pytest.mark.parametrize("mode", ["max", "sum"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_index_agrees_with_brute_force(mode, seed):
    rng = np.random.default_rng(seed)
    n = 200
    pos = np.concatenate([rng.uniform(-4, 4, (n, 2)), rng.uniform(-0.2, 2.0, (n, 1))], 1)
    sig = rng.uniform(0.01, 0.15, n)
    model = CollisionModel(r0=0.1, c=1.5, delta=1e-3, r_star=1.0 if mode == "sum" else 5.0, mode=mode)
    index = GaussianIndex.from_gaussians(pos, sig, None, model)
    index.k_near = 3                      # force the exact fallback on crowded points too
    pts = rng.uniform(-4, 4, (400, 2))
    frac = (brute_force_risk(pts, index.xy, index.sigma, model) <= model.delta).mean()
    assert 0.1 < frac < 0.9               # a scene with both answers
    bf = brute_force_risk(pts, index.xy, index.sigma, model)
    np.testing.assert_array_equal(index.safe(pts), bf <= model.delta)
    risk = index.risk(pts)
    if mode == "sum":
        np.testing.assert_allclose(risk, bf, rtol=1e-9, atol=1e-12)
    else:                                 # identical wherever it matters (above delta)
        hi = bf > model.delta
        np.testing.assert_allclose(risk[hi], bf[hi], rtol=1e-9)
        assert np.all(risk[~hi] <= model.delta)
    # the coarse grid in front of it changes nothing
    grid = SafetyGrid(index, (0.0, 0.0), 3.0, 0.05)
    np.testing.assert_array_equal(grid.safe(pts), bf <= model.delta)
    assert (grid.label == 1).any() and (mode == "sum" or (grid.label == 0).any())


def test_empty_map_is_safe_everywhere():
    idx = GaussianIndex(np.zeros((0, 2)), np.zeros(0), CollisionModel())
    assert idx.safe(np.random.default_rng(0).uniform(-1, 1, (10, 2))).all()


def test_check_radius_never_drops_a_gaussian_that_fails_alone():
    from operators.planner.collision import check_radius
    small = np.full(42, 0.03)
    assert collision_radius(42, 1250.0, 0.1, 1.5, 0.03, 1e-3) < 0.25          # the bound's density guess
    r = check_radius(small, 1250.0, 0.1, 1.5, 1e-3)
    assert r >= float(safe_distance(0.03, 0.1, 1.5, 1e-3))
    big = np.full(2_000_000, 0.05)
    assert check_radius(big, 1250.0, 0.7, 1.5, 1e-3) == pytest.approx(
        collision_radius(2_000_000, 1250.0, 0.7, 1.5, 0.05, 1e-3))
