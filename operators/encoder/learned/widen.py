"""Grow a trained network into a wider one that computes exactly the same codes.

Every old weight keeps its place; the new channels get a fresh random initialisation, and the
weights that would carry a new channel into an old one start at zero, so the wider network's
output equals the old one's at step 0 and training goes on from there instead of from
scratch (the new zero weights still receive gradients, since the new channels are active).
Only the widths may grow; the input, the code size and the layer structure stay.
"""
from __future__ import annotations

import torch

from .net import DenseEncoderNet, NetConfig


def _in_index(name: str, old: NetConfig, new: NetConfig, n_in: int) -> torch.Tensor:
    """Where each of an old layer's input channels sits in the new layer. The first layer of
    each decoder stage reads a concatenation [upsampled deep features | skip], whose two parts
    both grow."""
    if name.startswith("up8.0."):
        return torch.cat([torch.arange(old.widths[2]), new.widths[2] + torch.arange(old.widths[1])])
    if name.startswith("up4.0."):
        return torch.cat([torch.arange(old.decoder), new.decoder + torch.arange(old.widths[0])])
    return torch.arange(n_in)


def widen(net: DenseEncoderNet, cfg: NetConfig) -> DenseEncoderNet:
    """A ``cfg``-shaped network holding ``net``'s weights (see the module docstring)."""
    old = net.cfg
    if (cfg.code_dim, cfg.use_depth, cfg.width, cfg.height) != (old.code_dim, old.use_depth, old.width, old.height):
        raise ValueError("only the widths can change when widening (code size, depth input and frame size stay)")
    if any(b < a for a, b in zip(old.widths + (old.decoder, old.decoder4), cfg.widths + (cfg.decoder, cfg.decoder4))):
        raise ValueError(f"cannot narrow a network: {old.to_json()} -> {cfg.to_json()}")
    wide = DenseEncoderNet(cfg)
    src = net.state_dict()
    state = wide.state_dict()
    with torch.no_grad():
        for k, dst in state.items():
            a = src[k]
            if a.shape == dst.shape:
                dst.copy_(a)
                continue
            out_idx = torch.arange(a.shape[0])
            if a.dim() >= 2:                          # conv / linear weight: out × in (× kh × kw)
                in_idx = _in_index(k, old, cfg, a.shape[1])
                dst[out_idx] = dst[out_idx].index_fill(1, _complement(in_idx, dst.shape[1]), 0.0)
                dst[out_idx[:, None], in_idx[None, :]] = a
            else:                                     # bias, batch-norm parameters and statistics
                dst[out_idx] = a
    wide.load_state_dict(state)
    return wide


def _complement(idx: torch.Tensor, n: int) -> torch.Tensor:
    keep = torch.ones(n, dtype=torch.bool)
    keep[idx] = False
    return torch.nonzero(keep)[:, 0]
