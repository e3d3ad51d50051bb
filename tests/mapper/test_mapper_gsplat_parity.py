"""The gsplat backend agrees with the torch rasteriser (runs only where CUDA and gsplat exist)."""
import pytest
import torch

from operators.common.camera import PinholeCamera
from operators.mapper.raster import rasterize
from operators.mapper.raster_gsplat import gsplat_available

pytestmark = pytest.mark.skipif(not gsplat_available(), reason="needs CUDA and the gsplat package")


def test_gsplat_matches_torch_backend():
    dev = torch.device("cuda")
    cam = PinholeCamera(300.0, 300.0, 63.5, 47.5, 128, 96)
    g = torch.Generator().manual_seed(0)
    n = 500
    z = torch.rand(n, generator=g) * 2 + 2
    # near the optical axis, where gsplat's Jacobian projection is close to our isotropic one
    m = torch.stack([(torch.rand(n, generator=g) - 0.5) * 0.4 * z / 1.5, (torch.rand(n, generator=g) - 0.5) * 0.3 * z / 1.5, z], 1)
    s = z / 300.0 * 2.0
    o = torch.rand(n, generator=g) * 0.6 + 0.2
    ch = torch.cat([torch.rand(n, 3, generator=g), z[:, None], torch.randn(n, 24, generator=g) * 0.2], 1)
    args = [t.to(dev) for t in (m, s, o, ch)]
    ref = rasterize(*args, cam, backend="torch", max_k=4096, t_min=1e-4)
    got = rasterize(*args, cam, backend="gsplat")
    assert got.image.shape == ref.image.shape and got.alpha.shape == ref.alpha.shape
    assert (got.alpha - ref.alpha).abs().mean() < 0.03
    assert (got.image - ref.image).abs().mean() < 0.03
    # gradients flow through gsplat too
    p = [t.clone().requires_grad_() for t in args]
    rasterize(*p, cam, backend="gsplat").image.sum().backward()
    assert all(t.grad is not None and torch.isfinite(t.grad).all() for t in p)
