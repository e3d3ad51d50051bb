"""Revisits: mapping the same views again adds (almost) nothing, a new view still adds; the
per-voxel density cap holds. Real mapping on the analytic room of mapper_synth, small frames."""

import numpy as np
import torch

from mapper_synth import camera, pose, render
from operators.mapper.density import under_cap, voxel_keys
from operators.mapper.geometry import make_keyframe
from operators.mapper.mapping import GaussianMapper, MapperConfig

torch.set_num_threads(1)

LOOP = [(-2.0, -0.3, -0.6), (-1.5, 0.0, -0.2), (-1.5, 0.3, 0.2), (-2.0, 0.6, 0.6)]  # x, y, yaw: towards x+


def _pass(mapper: GaussianMapper, cam, views, stamp: int) -> int:
    added = 0
    for i, (x, y, yaw) in enumerate(views):
        T = pose(x, y, yaw)
        rgb, depth, _, feats = render(T, cam)
        added += mapper.update(make_keyframe(rgb, depth, cam, T, stamp=stamp + i, features=feats, max_depth=8.0)).added
    return added


def test_revisiting_the_same_views_stops_adding_and_a_new_view_still_adds():
    cam = camera(64, 48)
    # max_k = 64: small frames overflow the per-tile lists as the soak's 160×120 frames do at 256
    # (the coverage render must not read the cut lists' holes as missing geometry)
    mapper = GaussianMapper(MapperConfig(width=64, height=48, iterations=3, max_k=64))
    first = _pass(mapper, cam, LOOP, 0)
    again = [_pass(mapper, cam, LOOP, 10 * k) for k in (1, 2)]
    assert first > 3000
    # measured: 6,901, then 0 and 0 (before the fix: 9,550, then +8,242 and +9,511)
    assert all(a < 0.03 * first for a in again), (first, again)
    n = mapper.store.stats()["num_gaussians"]
    # a view of the wall behind the loop (x-), never seen: most of its pixels are new
    added = _pass(mapper, cam, [(-2.0, 0.0, np.pi)], 100)
    assert added > 0.5 * cam.width * cam.height and mapper.store.stats()["num_gaussians"] > n


def test_density_cap_bounds_gaussians_per_voxel():
    cam = camera(64, 48)
    views = LOOP[:2] + [(-3.0, 0.0, 0.0)]  # the last view: further back, coarser Gaussians over the same walls

    def per_voxel(cap: int) -> torch.Tensor:
        cfg = MapperConfig(width=64, height=48, iterations=1, density_voxel=0.5, density_cap=cap)
        mapper = GaussianMapper(cfg)
        _pass(mapper, cam, views, 0)
        g, _ = mapper.store.world_gaussians()
        return torch.unique(voxel_keys(g.means, cfg.density_voxel), return_counts=True)[1]

    free, capped = per_voxel(0), per_voxel(20)
    assert int(free.max()) > 40  # uncapped, this view set puts more in a voxel
    # optimisation moves means a little, across a voxel face at most
    assert int(capped.max()) <= 20 + 2, int(capped.max())
    assert int((capped >= 20).sum()) >= 0.5 * int((free >= 20).sum())  # full voxels are filled, not starved


def test_under_cap_counts_old_points_and_takes_candidates_by_priority():
    new = torch.tensor([[0.01, 0.01, 0.01]] * 5 + [[1.01, 0.01, 0.01]] * 2)
    old = torch.tensor([[0.02, 0.02, 0.02]] * 2)
    priority = torch.tensor([4, 3, 2, 1, 0, 0, 1])
    keep = under_cap(new, old, 0.1, 4, priority)
    # voxel 0: 2 old → 2 of 5 candidates, the two of lowest priority; voxel 1: both
    assert keep.tolist() == [False, False, False, True, True, True, True]
    assert not under_cap(new, torch.zeros(0, 3), 0.1, 0, priority).any()
    assert under_cap(
        torch.tensor([[0.04, 0.0, 0.0]]), torch.tensor([[0.06, 0.0, 0.0]]), 0.1, 1, torch.zeros(1)
    ).all()  # across the voxel face at 0.05: separate voxels
