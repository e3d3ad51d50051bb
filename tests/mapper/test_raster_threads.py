"""Native rasteriser with several threads: the forward and the backward give the same bits as
one thread (tiles are independent in the forward; the backward adds each Gaussian's per-tile
sums in tile order whatever the thread count), including empty tiles and more threads than tiles."""
import pytest
import torch

from mapper_synth import camera, pose, render
from operators.common.camera import PinholeCamera
from operators.mapper.geometry import make_keyframe
from operators.mapper.mapping import GaussianMapper, MapperConfig
from operators.mapper.raster import rasterize

from test_mapper_raster_native import CAM, scene

torch.set_num_threads(1)


def run(inputs, cam, threads, **kw):
    p = [t.clone().requires_grad_() for t in inputs]
    r = rasterize(*p, cam, backend="native", threads=threads, **kw)
    C = inputs[3].shape[1]
    w = torch.linspace(-1, 1, C, dtype=inputs[0].dtype)
    ((r.image * w).sum() + (r.alpha ** 2).sum()).backward()
    return [r.image, r.alpha, r.median] + [t.grad for t in p]


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("channels", [4, 28, 5])          # the two unrolled channel counts and the generic loop
def test_threads_give_the_same_result(dtype, channels):
    inputs = scene(500, dtype=dtype, channels=channels, seed=channels, behind=10)
    one = run(inputs, CAM, 1, median_of=1)
    assert one[1].max() > 0.9 and one[3].abs().max() > 0   # opaque overlaps, gradients flow
    for threads in (2, 3, 8):
        for name, a, b in zip(("image", "alpha", "median", "means", "sigma", "opacity", "channels"),
                              one, run(inputs, CAM, threads, median_of=1)):
            assert torch.equal(a, b), (threads, name)


def test_tiles_without_gaussians_and_more_threads_than_tiles():
    # all Gaussians in the left third of the image: most tiles have empty lists; 2x2 tiles of
    # 16 px for a 29x23 image, so 4 tiles for up to 64 threads
    cam = PinholeCamera(40.0, 40.0, 14.0, 11.0, 29, 23)
    m, s, o, c = scene(80, cam, seed=3, channels=4)
    m[:, 0] = -m[:, 2] * 14.0 / 40.0 + (m[:, 0] * 0.1).abs()
    one = run((m, s, o, c), cam, 1, tile=16, t_min=0.0)
    assert (one[1][:, -8:] == 0).all() and one[1].max() > 0.5  # the right-hand tiles are empty
    for threads in (2, 4, 5, 64):
        for a, b in zip(one, run((m, s, o, c), cam, threads, tile=16, t_min=0.0)):
            assert (a is None and b is None) or torch.equal(a, b), threads


def test_per_tile_bound_and_early_stop_with_threads():
    # tiles over max_k and pixels stopping at t_min: the backward's redone walk is per tile
    m, s, o, c = scene(600, dtype=torch.float32, channels=28, seed=7)
    inputs = (m, s, o * 0.1 + 0.89, c)
    one = run(inputs, CAM, 1, max_k=12)
    for a, b in zip(one, run(inputs, CAM, 2, max_k=12)):
        assert (a is None and b is None) or torch.equal(a, b)


def test_thread_count_is_checked():
    inputs = scene(5, dtype=torch.float32)
    for bad in (0, -1, 65):
        with pytest.raises(ValueError, match="threads must be in 1..64"):
            rasterize(*inputs, CAM, backend="native", threads=bad)


def test_mapper_updates_are_the_same_with_raster_threads():
    # the setting reaches the rasteriser (raster_kwargs) and does not change the map
    cam = camera(48, 36)
    maps = []
    for threads in (1, 2):
        mapper = GaussianMapper(MapperConfig(width=48, height=36, iterations=4, raster_threads=threads))
        assert mapper.cfg.raster_kwargs()["threads"] == threads
        for k, x in enumerate((-2.0, -1.7, -1.4)):
            T = pose(x, 0.1 * k, 0.2 * k)
            rgb, depth, _, feats = render(T, cam)
            mapper.update(make_keyframe(rgb, depth, cam, T, stamp=k, features=feats))
        maps.append(mapper.store.world_gaussians()[0].tensors())
    assert len(maps[0]["means"]) > 100
    assert all(torch.equal(maps[0][k], maps[1][k]) for k in maps[0])
