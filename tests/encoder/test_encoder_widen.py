"""Growing a trained learned-encoder network into a wider one: same codes at step 0, the new
channels train, narrowing and other changes are refused."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from operators.encoder.learned import net as N
from operators.encoder.learned.widen import widen

torch.set_num_threads(2)


def _trained_like(cfg: N.NetConfig, seed: int = 0) -> N.DenseEncoderNet:
    """A network whose batch-norm statistics and weights are all non-trivial (as after training)."""
    torch.manual_seed(seed)
    net = N.DenseEncoderNet(cfg)
    net.train()
    with torch.no_grad():
        for _ in range(3):
            net(torch.randn(2, cfg.in_channels, 96, 128))
        for p in net.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return net.eval()


def test_wider_network_computes_the_same_codes():
    small = N.NetConfig(widths=(8, 12, 16), decoder=12, decoder4=8)
    wide_cfg = N.NetConfig(widths=(10, 20, 32), decoder=16, decoder4=12)
    net = _trained_like(small)
    wide = widen(net, wide_cfg).eval()
    assert wide.cfg == wide_cfg
    assert sum(p.numel() for p in wide.parameters()) > sum(p.numel() for p in net.parameters())
    x = torch.randn(2, small.in_channels, 96, 128)
    with torch.no_grad():
        a, b = net(x), wide(x)
    assert a.shape == b.shape
    assert torch.allclose(a, b, atol=1e-5), float((a - b).abs().max())


def test_new_channels_learn():
    small = N.NetConfig(widths=(8, 12, 16), decoder=12, decoder4=8)
    wide = widen(_trained_like(small), N.NetConfig(widths=(8, 16, 24), decoder=12, decoder4=8)).train()
    x = torch.randn(2, small.in_channels, 64, 96)
    wide(x).square().mean().backward()
    # the weights carrying new 1/16 channels into the old ones start at zero but get gradients
    g = wide.up8[0].weight.grad                   # reads [1/16 features (24) | 1/8 skip (16)]
    assert g is not None and g[:, 16:24].abs().sum() > 0
    assert torch.count_nonzero(widen(_trained_like(small), wide.cfg).up8[0].weight[:12, 16:24]) == 0


def test_only_growth_of_the_widths():
    cfg = N.NetConfig(widths=(8, 12, 16), decoder=12, decoder4=8)
    net = _trained_like(cfg)
    with pytest.raises(ValueError, match="narrow"):
        widen(net, dataclasses.replace(cfg, widths=(8, 12, 8)))
    with pytest.raises(ValueError, match="only the widths"):
        widen(net, dataclasses.replace(cfg, code_dim=16))
