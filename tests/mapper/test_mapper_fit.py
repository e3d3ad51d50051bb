"""Fitting: Gaussians fitted to a synthetic image converge; the mapping step fits a scene."""
import numpy as np
import torch

from mapper_synth import camera, pose, render
from operators.mapper.geometry import make_keyframe
from operators.mapper.mapping import GaussianMapper, MapperConfig
from operators.mapper.metrics import psnr
from operators.common.camera import PinholeCamera
from operators.mapper.raster import rasterize

torch.set_num_threads(1)


def test_fit_to_synthetic_image_converges():
    cam = PinholeCamera(40.0, 40.0, 15.5, 11.5, 32, 24)
    g = torch.Generator().manual_seed(0)
    n = 60
    z = torch.rand(n, generator=g) + 2
    m = torch.stack([(torch.rand(n, generator=g) - 0.5) * 1.6 * z / 2, (torch.rand(n, generator=g) - 0.5) * 1.2 * z / 2, z], 1)
    sig = torch.full((n,), 0.08)
    op = torch.full((n,), 0.8)
    col = torch.rand(n, 3, generator=g)
    target = rasterize(m, sig, op, col, cam).image.detach()
    # start from wrong colours, shifted centres, fainter and larger Gaussians
    p = {"m": (m + 0.05 * torch.randn(n, 3, generator=g)).requires_grad_(),
         "ls": torch.full((n,), float(np.log(0.12))).requires_grad_(),
         "lo": torch.zeros(n).requires_grad_(), "c": torch.full((n, 3), 0.5).requires_grad_()}
    opt = torch.optim.Adam([{"params": [p["m"]], "lr": 5e-3}, {"params": [p["ls"], p["lo"]], "lr": 3e-2},
                            {"params": [p["c"]], "lr": 3e-2}])
    losses = []
    for _ in range(150):
        r = rasterize(p["m"], p["ls"].exp(), torch.sigmoid(p["lo"]), p["c"], cam)
        loss = (r.image - target).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1])   # measured: ~30x


def test_mapping_step_fits_a_scene_and_renders_a_new_view():
    cam = camera(64, 48)
    cfg = MapperConfig(width=64, height=48, iterations=8)
    mapper = GaussianMapper(cfg)
    for i, (x, yaw) in enumerate([(-2.0, 0.0), (-2.0, 0.5), (-1.0, -0.4)]):
        T = pose(x, 0.3 * i, yaw)
        rgb, depth, _, feats = render(T, cam)
        r = mapper.update(make_keyframe(rgb, depth, cam, T, stamp=i, features=feats, max_depth=8.0))
        assert r.added > 0 and r.losses[-1] < r.losses[0]
    T = pose(-1.5, 0.2, 0.2)
    rgb, depth, _, feats = render(T, cam)
    out = mapper.render(T, cam)
    mask = (out["silhouette"] > 0.9).numpy() & (depth > 0) & (depth < 8.0)
    assert mask.mean() > 0.5
    assert psnr(out["color"].clamp(0, 1).numpy(), rgb / 255.0, mask) > 20.0
    err = np.abs(out["depth_norm"].numpy() - depth)[mask]
    assert np.median(err) < 0.05
    ferr = np.abs(out["features"].numpy() / out["silhouette"].numpy()[..., None] - feats)[mask].mean()
    assert ferr < 0.05


def test_pruning_removes_transparent_gaussians():
    cam = camera(32, 24)
    cfg = MapperConfig(width=32, height=24, iterations=1, prune_opacity=0.6)   # everything starts at 0.5
    mapper = GaussianMapper(cfg)
    T = pose(-2.0, 0.0, 0.0)
    rgb, depth, _, _ = render(T, cam)
    r = mapper.update(make_keyframe(rgb, depth, cam, T))
    assert r.added > 0 and r.pruned > 0.5 * r.added


def test_adam_matches_torch_adam():
    from operators.mapper.mapping import Adam
    g = torch.Generator().manual_seed(0)
    a = torch.randn(10, generator=g).requires_grad_()
    b = a.detach().clone().requires_grad_()
    ours = Adam([{"params": [a], "lr": 0.01}], eps=1e-15)
    ref = torch.optim.Adam([b], lr=0.01, eps=1e-15)
    for _ in range(20):
        for p, o in ((a, ours), (b, ref)):
            p.grad = None
            (p ** 3).sum().backward()
            o.step()
    assert torch.allclose(a, b, atol=1e-6)
