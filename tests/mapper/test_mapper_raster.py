"""Rasteriser: hand-written backward vs autograd and finite differences, tiles vs dense."""
import pytest
import torch

from operators.common.camera import PinholeCamera
from operators.mapper.raster import composite, composite_reference, rasterize, tile_stats

torch.set_num_threads(1)


def scene(n, cam, seed=0, dtype=torch.float64, size=(1.0, 2.5)):
    g = torch.Generator().manual_seed(seed)
    z = torch.rand(n, generator=g, dtype=dtype) * 2 + 1
    x = (torch.rand(n, generator=g, dtype=dtype) * cam.width - cam.width / 2) / cam.fx * z
    y = (torch.rand(n, generator=g, dtype=dtype) * cam.height - cam.height / 2) / cam.fy * z
    sig = z / cam.fx * (size[0] + torch.rand(n, generator=g, dtype=dtype) * (size[1] - size[0]))
    op = torch.rand(n, generator=g, dtype=dtype) * 0.8 + 0.1
    ch = torch.rand(n, 5, generator=g, dtype=dtype)
    return torch.stack([x, y, z], 1), sig, op, ch


def test_composite_backward_matches_autograd():
    g = torch.Generator().manual_seed(1)
    a = (torch.rand(3, 7, 9, generator=g, dtype=torch.float64) * 0.95).requires_grad_()
    ch = torch.randn(3, 9, 4, generator=g, dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(composite, (a, ch))
    o1, s1 = composite(a, ch)
    o2, s2 = composite_reference(a, ch)
    assert torch.allclose(o1, o2) and torch.allclose(s1, s2)


def test_dense_gradients_match_finite_differences():
    cam = PinholeCamera(30.0, 30.0, 7.5, 5.5, 16, 12)
    m, s, o, c = scene(6, cam, seed=3, size=(2.0, 3.0))
    w = torch.rand(12, 16, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(4))
    # a footprint wide enough that no pixel crosses the cutoff under the perturbation
    f = lambda m, s, o, c: (rasterize(m, s, o, c, cam, backend="dense", cutoff=50.0).image * w).sum()  # noqa: E731
    assert torch.autograd.gradcheck(f, tuple(t.clone().requires_grad_() for t in (m, s, o, c)), eps=1e-6, atol=1e-5)


def test_tile_gradients_match_finite_differences():
    cam = PinholeCamera(30.0, 30.0, 7.5, 5.5, 16, 12)
    m, s, o, c = scene(6, cam, seed=5, size=(2.0, 3.0))
    f = lambda m, s, o, c: (lambda r: r.image.sum() + (r.alpha ** 2).sum())(  # noqa: E731
        rasterize(m, s, o, c, cam, tile=4, k=2, max_k=64, t_min=0.0, cutoff=50.0))
    assert torch.autograd.gradcheck(f, tuple(t.clone().requires_grad_() for t in (m, s, o, c)), eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("tile,k", [(4, 3), (8, 32), (16, 5)])
def test_tiles_equal_dense_when_unbounded(tile, k):
    cam = PinholeCamera(60.0, 60.0, 19.5, 14.5, 40, 30)
    m, s, o, c = scene(80, cam)
    p1 = [t.clone().requires_grad_() for t in (m, s, o, c)]
    p2 = [t.clone().requires_grad_() for t in (m, s, o, c)]
    r1 = rasterize(*p1, cam, tile=tile, k=k, max_k=10_000, t_min=0.0)
    r2 = rasterize(*p2, cam, backend="dense")
    assert torch.allclose(r1.image, r2.image, atol=1e-12) and torch.allclose(r1.alpha, r2.alpha, atol=1e-12)
    wi = torch.rand_like(r1.image)
    ((r1.image * wi).sum() + r1.alpha.sum()).backward()
    ((r2.image * wi).sum() + r2.alpha.sum()).backward()
    for a, b in zip(p1, p2):
        assert torch.allclose(a.grad, b.grad, atol=1e-9, rtol=1e-9)


def test_bounded_tiles_and_early_stop_are_documented_approximations():
    cam = PinholeCamera(60.0, 60.0, 19.5, 14.5, 40, 30)
    m, s, o, c = scene(400, cam, dtype=torch.float32)
    exact = rasterize(m, s, o, c, cam, backend="dense")
    st = tile_stats(m, s, cam, tile=8, max_k=8)
    assert st["overflow_tiles"] > 0 and st["max_per_tile"] > 8
    bounded = rasterize(m, s, o, c, cam, tile=8, k=8, max_k=8)
    # dropping the far Gaussians of crowded tiles only ever removes opacity
    assert (bounded.alpha <= exact.alpha + 1e-5).all()
    early = rasterize(m, s, o, c, cam, tile=8, k=8, max_k=10_000, t_min=1e-3)
    assert (early.image - exact.image).abs().max() < 2e-3 * 5


def test_median_depth_picks_the_front_surface():
    cam = PinholeCamera(20.0, 20.0, 7.5, 7.5, 16, 16)
    # an opaque sheet at z = 1 in front of one at z = 3
    xs = torch.linspace(-0.4, 0.4, 9)
    gx, gy = torch.meshgrid(xs, xs, indexing="ij")
    front = torch.stack([gx.reshape(-1), gy.reshape(-1), torch.ones(81)], 1)
    back = front * 3.0
    m = torch.cat([front, back])
    s = torch.cat([torch.full((81,), 0.06), torch.full((81,), 0.18)])
    o = torch.full((162,), 0.9)
    ch = m[:, 2:3].clone()
    r = rasterize(m, s, o, ch, cam, median_of=0)
    centre = r.median[4:12, 4:12]
    assert torch.allclose(centre, torch.ones_like(centre))
    assert (r.image[4:12, 4:12, 0] / r.alpha[4:12, 4:12] < 1.2).all()


def test_camera_and_input_validation():
    with pytest.raises(ValueError, match="positive"):
        rasterize(torch.zeros(1, 3), torch.ones(1), torch.ones(1), torch.ones(1, 1), PinholeCamera(100.0, -100.0, 1, 1, 4, 4))
    cam = PinholeCamera(10.0, 10.0, 1.5, 1.5, 4, 4)
    with pytest.raises(ValueError, match="N×3"):
        rasterize(torch.zeros(3, 2), torch.ones(3), torch.ones(3), torch.ones(3, 1), cam)
    with pytest.raises(ValueError, match="unknown rasteriser backend"):
        rasterize(torch.zeros(1, 3), torch.ones(1), torch.ones(1), torch.ones(1, 1), cam, backend="nope")
    s = cam.scaled(8, 8)
    assert s.fx == 20.0 and s.cx == 3.5


def test_empty_and_behind_camera_render_transparent():
    cam = PinholeCamera(10.0, 10.0, 3.5, 3.5, 8, 8)
    m = torch.tensor([[0.0, 0.0, -1.0]], requires_grad=True)
    r = rasterize(m, torch.ones(1) * 0.1, torch.ones(1) * 0.5, torch.ones(1, 2), cam)
    assert r.alpha.abs().max() == 0 and r.image.shape == (8, 8, 2)
    r.image.sum().backward()
