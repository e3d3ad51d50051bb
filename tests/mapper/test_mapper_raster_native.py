"""Native (C) rasteriser: forward and gradients against the torch tile path and the dense
reference, the per-tile bound, the median depth, edge cases, and the build's failure mode."""
import pytest
import torch

from operators.common.camera import PinholeCamera
from operators.mapper import raster_native
from operators.mapper.raster import rasterize

torch.set_num_threads(1)

CAM = PinholeCamera(60.0, 60.0, 21.5, 14.5, 43, 29)      # not a multiple of any tile size used


def scene(n, cam=CAM, seed=0, dtype=torch.float64, channels=5, behind=0):
    g = torch.Generator().manual_seed(seed)
    z = torch.rand(n, generator=g, dtype=dtype) * 2 + 1
    x = (torch.rand(n, generator=g, dtype=dtype) * 1.2 - 0.6) * cam.width / cam.fx * z
    y = (torch.rand(n, generator=g, dtype=dtype) * 1.2 - 0.6) * cam.height / cam.fy * z
    sig = z / cam.fx * (0.6 + torch.rand(n, generator=g, dtype=dtype) * 2.5)
    op = torch.rand(n, generator=g, dtype=dtype) * 0.9 + 0.05
    ch = torch.randn(n, channels, generator=g, dtype=dtype)
    if behind:
        z[:behind] = -z[:behind]                            # behind the camera: must not render
    return torch.stack([x, y, z], 1), sig, op, ch


def render_and_grads(backend, inputs, w, **kw):
    p = [t.clone().requires_grad_() for t in inputs]
    r = rasterize(*p, CAM, backend=backend, **kw)
    ((r.image * w).sum() + (r.alpha ** 2).sum()).backward()
    return r, [t.grad for t in p]


@pytest.mark.parametrize("tile", [4, 8, 16])
def test_native_equals_torch_and_dense_when_exact(tile):
    inputs = scene(300, channels=6, behind=20)
    w = torch.rand(CAM.height, CAM.width, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    rn, gn = render_and_grads("native", inputs, w, tile=tile, max_k=100_000, t_min=0.0)
    rt, gt = render_and_grads("torch", inputs, w, tile=tile, k=7, max_k=100_000, t_min=0.0)
    rd, gd = render_and_grads("dense", inputs, w)
    assert rn.alpha.max() > 0.9                            # a scene with opaque parts and overlaps
    for ref in (rt, rd):
        assert torch.allclose(rn.image, ref.image, atol=1e-12) and torch.allclose(rn.alpha, ref.alpha, atol=1e-12)
    for name, a, b, c in zip(("means", "sigma", "opacity", "channels"), gn, gt, gd):
        scale = b.abs().max()
        assert scale > 0, name
        assert (a - b).abs().max() <= 1e-10 * scale, name
        assert (a - c).abs().max() <= 1e-10 * scale, name
    assert gn[0][:20].abs().max() == 0                     # the ones behind the camera get no gradient
    assert rn.stats == rt.stats


def test_native_gradients_match_finite_differences():
    cam = PinholeCamera(30.0, 30.0, 7.5, 5.5, 16, 12)
    m, s, o, c = scene(6, cam, seed=5, channels=3)
    s = s * 1.5
    f = lambda m, s, o, c: (lambda r: r.image.sum() + (r.alpha ** 2).sum())(  # noqa: E731
        rasterize(m, s, o, c, cam, backend="native", tile=4, max_k=64, t_min=0.0, cutoff=50.0))
    assert torch.autograd.gradcheck(f, tuple(t.clone().requires_grad_() for t in (m, s, o, c)), eps=1e-6, atol=1e-5)


def test_per_tile_bound_keeps_the_same_nearest_gaussians_as_torch():
    inputs = scene(400, channels=4)
    w = torch.rand(CAM.height, CAM.width, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    rn, gn = render_and_grads("native", inputs, w, tile=8, max_k=10, t_min=0.0)
    rt, gt = render_and_grads("torch", inputs, w, tile=8, k=4, max_k=10, t_min=0.0)
    assert rn.stats["overflow_tiles"] > 0 and rn.stats == rt.stats
    assert torch.allclose(rn.image, rt.image, atol=1e-12) and torch.allclose(rn.alpha, rt.alpha, atol=1e-12)
    for a, b in zip(gn, gt):
        assert (a - b).abs().max() <= 1e-10 * b.abs().max()


def test_default_settings_agree_with_torch_in_float32():
    # Defaults (t_min 1e-3, max_k 256) in float32. Both paths are within t_min·max|c| of the exact
    # image (native stops each pixel, torch whole tiles after a chunk), so they agree to 2·t_min·max|c|
    # plus float rounding. A Gaussian behind a pixel's stopping point gets no gradient from that
    # pixel in native (it does in torch until the tile stops), so gradients differ by up to
    # ~t_min of theirs: measured 0.03-0.4 % in norm here; asserted: 1 %.
    m, s, o, c = scene(600, dtype=torch.float32, channels=28, seed=3)
    o = o * 0.1 + 0.89                                     # opaque, so the early stop actually cuts
    inputs = (m, s, o, c)
    w = torch.rand(CAM.height, CAM.width, 28, generator=torch.Generator().manual_seed(4))
    rn, gn = render_and_grads("native", inputs, w)
    rt, gt = render_and_grads("torch", inputs, w)
    tol = 2 * 1e-3 * c.abs().max() + 1e-5
    assert (rn.image - rt.image).abs().max() <= tol and (rn.alpha - rt.alpha).abs().max() <= 2e-3
    for name, a, b in zip(("means", "sigma", "opacity", "channels"), gn, gt):
        assert (a - b).norm() <= 1e-2 * b.norm(), name


def test_median_depth_matches_torch():
    m, s, o, c = scene(300, channels=4)
    c[:, 3] = m[:, 2]
    rn = rasterize(m, s, o, c, CAM, backend="native", t_min=0.0, max_k=100_000, median_of=3)
    rt = rasterize(m, s, o, c, CAM, backend="torch", t_min=0.0, max_k=100_000, median_of=3)
    assert rn.median is not None and (rn.median > 0).float().mean() > 0.5
    assert torch.allclose(rn.median, rt.median)
    assert rasterize(m, s, o, c, CAM, backend="native").median is None


def test_empty_scene_and_all_behind_camera():
    for m in (torch.zeros(0, 3), torch.tensor([[0.0, 0.0, -1.0], [0.1, 0.0, 0.01]])):
        n = m.shape[0]
        p = [m.clone().requires_grad_(), torch.full((n,), 0.1, requires_grad=True),
             torch.full((n,), 0.5, requires_grad=True), torch.ones(n, 3, requires_grad=True)]
        r = rasterize(*p, CAM, backend="native")
        assert r.image.shape == (CAM.height, CAM.width, 3) and r.alpha.abs().max() == 0 and r.image.abs().max() == 0
        assert r.stats["visible"] == 0
        (r.image.sum() + r.alpha.sum()).backward()
        assert all(t.grad is not None and not t.grad.any() for t in p)


def test_rejects_other_dtypes():
    m, s, o, c = scene(5, dtype=torch.float32)
    with pytest.raises(TypeError, match="float32 or float64"):
        rasterize(m.half(), s.half(), o.half(), c.half(), CAM, backend="native")


def test_build_is_cached_and_a_missing_compiler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_CACHE", str(tmp_path))
    path = raster_native.build()
    assert path.parent == tmp_path / "native" and path.exists()
    assert raster_native.build() == path                    # cached: same name, nothing rebuilt
    assert [p.name for p in path.parent.iterdir()] == [path.name]   # no temporary left behind
    monkeypatch.setenv("CC", "no-such-cc-atlas")
    monkeypatch.setattr(raster_native, "_lib", None)
    with pytest.raises(raster_native.NativeBuildError, match="needs a C compiler: 'no-such-cc-atlas'"):
        rasterize(*scene(3, dtype=torch.float32), CAM, backend="native")
