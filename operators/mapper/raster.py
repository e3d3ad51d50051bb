"""Differentiable rasteriser for isotropic Gaussians (colour, depth, features, silhouette).

The rendering equation is the paper's front-to-back alpha compositing: for a pixel ``u`` and the
Gaussians ``x_1..x_n`` sorted by camera depth,

    out(u) = sum_i  c_i * a_i(u) * prod_{j<i} (1 - a_j(u)),
    a_i(u) = o_i * exp(-|u - x_i,pi|^2 / (2 sigma_i,pi^2)),      sigma_i,pi = f * sigma_i / z_i

and the silhouette is the accumulated alpha ``sum_i a_i prod_{j<i}(1 - a_j)``. Any number of
channels ``c`` is composited at once (RGB, camera depth, the language features, ...).

Backends, one function (:func:`rasterize`):

- ``"torch"`` (default, CPU or CUDA): tile-based. Gaussians are projected, their 2-D footprint
  (a box of half-width ``cutoff``·sigma_pi) is binned into ``tile``×``tile`` tiles, and each tile
  keeps a depth-sorted list of **at most ``max_k`` Gaussians, nearest first** — the documented
  approximation: where more Gaussians touch a tile, the farther ones are dropped for the whole
  tile (harmless behind an opaque surface; :func:`tile_stats` counts such tiles). Each list is
  composited in chunks of ``k`` behind the transmittance the earlier chunks left, and a tile
  stops early once every one of its pixels has transmittance below ``t_min`` (as 3DGS's CUDA
  kernels stop a pixel; exact to within ``t_min``). With ``max_k`` ≥ the largest per-tile count
  and ``t_min`` = 0 the result equals the dense reference to rounding (tested).

  Why chunks rather than one bounded list of ``k``: on real data the per-tile bound alone is
  a poor approximation. Rendering held-out ICL view 5 from the back-projected frames 1–4
  (17k visible Gaussians, 160×120), a single list of 32 per 16-px tile gave 6.7 dB PSNR and
  1 % coverage where the exact image gives 28.3 dB and 91 % — the 32 nearest Gaussians of a
  tile sit on its near side and the rest of the tile is empty. Chunked lists with early
  termination reproduce the exact image at 8 px tiles in about the same time.
  ``k = max_k = 32`` at ``tile = 16`` is the fast bounded setting (kept for benchmarks).
- ``"dense"``: every Gaussian against every pixel (chunked over pixels, checkpointed). Exact;
  the baseline for benchmarks and the cross-check in tests. Slow.
- ``"gsplat"`` (CUDA only): nerfstudio's gsplat kernels. gsplat projects with the full
  perspective Jacobian and a 0.3 px low-pass, so it agrees with the torch path to within those
  effects (see the CUDA parity test), not bit for bit.

Both torch paths use the same footprint and clamp alpha below 0.99 (via the opacity) as 3DGS
does. The tile path has a hand-written backward (:class:`_TileRaster`): per chunk it keeps
one (tiles × pixels × k) tensor and recomputes alpha from its separable factors, which
measured ~1.5× faster than autograd over the same ops (and far lighter in memory). The dense
path composites with :class:`_Composite` (same formula, one chunk).
"""
from __future__ import annotations

import torch
from torch import Tensor
from torch.utils.checkpoint import checkpoint

from operators.common.camera import PinholeCamera

from .raster_base import MAX_ALPHA, Raster, check_camera, project

BACKENDS = ("torch", "dense", "gsplat", "native")


def _check(means_cam: Tensor, sigma: Tensor, opacity: Tensor, channels: Tensor) -> None:
    n = means_cam.shape[0]
    if means_cam.ndim != 2 or means_cam.shape[1] != 3:
        raise ValueError(f"means must be N×3, got {tuple(means_cam.shape)}")
    if sigma.shape != (n,) or opacity.shape != (n,):
        raise ValueError(f"sigma and opacity must be ({n},), got {tuple(sigma.shape)}, {tuple(opacity.shape)}")
    if channels.ndim != 2 or channels.shape[0] != n:
        raise ValueError(f"channels must be N×C with N={n}, got {tuple(channels.shape)}")


def rasterize(means_cam: Tensor, sigma: Tensor, opacity: Tensor, channels: Tensor, cam: PinholeCamera, *,
              backend: str = "torch", tile: int = 8, k: int = 32, max_k: int = 256,
              t_min: float = 1e-3, cutoff: float = 3.0, near: float = 0.05, median_of: int | None = None,
              threads: int = 1) -> Raster:
    """Render camera-frame Gaussians: ``means_cam`` N×3, ``sigma`` N (metres), ``opacity`` N in
    (0, 1), ``channels`` N×C. Differentiable w.r.t. all four tensors (backend permitting).

    ``tile``: tile size in pixels; ``k``: Gaussians composited per chunk; ``max_k``: the per-tile
    bound (nearest first); ``t_min``: a tile stops once all its pixels' transmittance is below.
    ``median_of`` (torch backend): also return, per pixel, that channel of the Gaussian at which
    the transmittance crosses 0.5 (e.g. the "median depth", which does not blend across edges).
    ``threads`` (native backend): threads sharing its tiles, same result for any count; the
    torch paths use torch's own intra-op threads (``torch.set_num_threads``)."""
    _check(means_cam, sigma, opacity, channels)
    check_camera(cam)
    if backend == "torch":
        return _rasterize_tiles(means_cam, sigma, opacity, channels, cam, tile, k, max_k, t_min, cutoff, near,
                                -1 if median_of is None else int(median_of))
    if backend == "dense":
        return _rasterize_dense(means_cam, sigma, opacity, channels, cam, cutoff, near)
    if backend == "gsplat":
        from .raster_gsplat import rasterize_gsplat
        return rasterize_gsplat(means_cam, sigma, opacity, channels, cam, tile=tile, near=near)
    if backend == "native":
        from .raster_native import rasterize_native
        return rasterize_native(means_cam, sigma, opacity, channels, cam, tile=tile, max_k=max_k, t_min=t_min,
                                cutoff=cutoff, near=near, median_of=median_of, threads=threads)
    raise ValueError(f"unknown rasteriser backend {backend!r} (one of {', '.join(BACKENDS)})")


# ------------------------------------------------------------------------------------ compositing

class _Composite(torch.autograd.Function):
    """out[b, p, :] = sum_k w[b,p,k] ch[b,k,:], w = a * prod_{j<k}(1 - a_j), alpha_acc = sum_k w.

    Backward (per pixel, g = dL/dout, gc_k = g·c_k, S_k = sum_{i>k} w_i gc_i):
        dL/da_k = T_k gc_k - S_k / (1 - a_k) + g_alpha * T_end / (1 - a_k)
    """

    @staticmethod
    def forward(ctx, a: Tensor, ch: Tensor) -> tuple[Tensor, Tensor]:
        # log-space scan: cumprod has a slow backward and breaks at a == 1
        lt = torch.log1p(-a)
        cs = torch.cumsum(lt, dim=-1)
        t_incl = torch.exp(cs)
        w = a * torch.exp(cs.sub_(lt))           # exclusive transmittance times alpha
        out = torch.bmm(w, ch)
        acc = 1.0 - t_incl[..., -1]
        ctx.save_for_backward(a, ch, w, t_incl)
        return out, acc

    @staticmethod
    def backward(ctx, g_out: Tensor, g_acc: Tensor) -> tuple[Tensor | None, Tensor | None]:
        a, ch, w, t_incl = ctx.saved_tensors
        g_ch = torch.bmm(w.transpose(1, 2), g_out) if ctx.needs_input_grad[1] else None
        if not ctx.needs_input_grad[0]:
            return None, g_ch
        gc = torch.bmm(g_out, ch.transpose(1, 2))             # B×P×K
        wg = w * gc
        suffix = wg.sum(-1, keepdim=True) - torch.cumsum(wg, dim=-1)   # sum over i > k
        inv1ma = 1.0 / (1.0 - a)
        # T_k gc_k, with T_k (exclusive) = w_k / a_k recovered as t_incl_k / (1 - a_k)
        g_a = (t_incl * gc).sub_(suffix).mul_(inv1ma)
        if g_acc is not None:
            g_a.add_(inv1ma * (g_acc.unsqueeze(-1) * t_incl[..., -1:]))
        return g_a, g_ch


def composite(a: Tensor, ch: Tensor) -> tuple[Tensor, Tensor]:
    """Front-to-back compositing of B batches of P pixels × K sorted Gaussians: ``a`` B×P×K alpha,
    ``ch`` B×K×C channels. Returns (B×P×C channels, B×P accumulated alpha)."""
    return _Composite.apply(a, ch)


def composite_reference(a: Tensor, ch: Tensor) -> tuple[Tensor, Tensor]:
    """Same as :func:`composite` with plain autograd (used to test the hand-written backward)."""
    t = torch.cumprod(torch.cat([torch.ones_like(a[..., :1]), 1.0 - a[..., :-1]], dim=-1), dim=-1)
    w = a * t
    return torch.bmm(w, ch), w.sum(-1)


# ------------------------------------------------------------------------------------ tiles

def _bin(u: Tensor, v: Tensor, r: Tensor, z: Tensor, cam: PinholeCamera, tile: int, max_k: int, near: float
         ) -> tuple[Tensor, Tensor, int, dict]:
    """Per-tile lists of Gaussian indices, nearest first: ``table`` tiles × L (padded with N),
    ``counts`` per tile (capped at ``max_k``)."""
    n = u.shape[0]
    W, H = cam.width, cam.height
    ntx, nty = (W + tile - 1) // tile, (H + tile - 1) // tile
    nt = ntx * nty
    x0 = torch.ceil(u - r).clamp_(min=0)
    x1 = torch.floor(u + r).clamp_(max=W - 1)
    y0 = torch.ceil(v - r).clamp_(min=0)
    y1 = torch.floor(v + r).clamp_(max=H - 1)
    vis = (z > near) & (x0 <= x1) & (y0 <= y1) & torch.isfinite(u) & torch.isfinite(v)
    idx = vis.nonzero().squeeze(1)
    idx = idx[torch.argsort(z[idx])]                        # pairs come out in depth order
    tx0 = (x0[idx] // tile).long(); tx1 = (x1[idx] // tile).long()
    ty0 = (y0[idx] // tile).long(); ty1 = (y1[idx] // tile).long()
    wt = tx1 - tx0 + 1
    cnt = wt * (ty1 - ty0 + 1)
    total = int(cnt.sum())
    stats = {"visible": int(idx.numel()), "pairs": total, "tiles": nt, "max_per_tile": 0, "overflow_tiles": 0}
    dev = u.device
    if total == 0:
        return torch.full((nt, 1), n, dtype=torch.long, device=dev), torch.zeros(nt, dtype=torch.long, device=dev), ntx, stats
    g = torch.repeat_interleave(torch.arange(idx.numel(), device=dev), cnt)
    start = torch.cumsum(cnt, 0) - cnt
    within = torch.arange(total, device=dev) - start[g]
    wg = wt[g]
    tid = (ty0[g] + within // wg) * ntx + (tx0[g] + within % wg)
    tid_sorted, perm = torch.sort(tid, stable=True)         # stable: keeps depth order inside a tile
    counts = torch.bincount(tid_sorted, minlength=nt)
    first = torch.cumsum(counts, 0) - counts
    rank = torch.arange(total, device=dev) - first[tid_sorted]
    max_count = int(counts.max())
    L = max(1, min(max_k, max_count))
    keep = rank < L
    table = torch.full((nt, L), n, dtype=torch.long, device=dev)
    table[tid_sorted[keep], rank[keep]] = idx[g[perm[keep]]]
    stats |= {"overflow_tiles": int((counts > max_k).sum()), "max_per_tile": max_count}
    return table, counts.clamp_(max=L), ntx, stats


class _TileRaster(torch.autograd.Function):
    """Chunked front-to-back compositing over per-tile depth-sorted lists, with a hand-written
    backward. Inputs are per-Gaussian (padded with one transparent Gaussian at index N): pixel
    centre ``u``, ``v``, inverse pixel std ``inv``, opacity ``o``, channels ``ch``.

    Chunk c of a tile composites its k Gaussians behind the transmittance ``T_c`` left by the
    chunks before it. With global exclusive transmittance T_i, weights w_i = a_i T_i, the
    backward per pixel is  dL/da_k = T_k g·c_k + (g_acc T_end − S_k) / (1 − a_k), where
    S_k = sum_{i>k} w_i g·c_i runs across chunks (accumulated from the last chunk back).
    The footprint is separable (a = o·gy(py)·gx(px)), so the alpha gradient reduces to
    per-row and per-column sums before it reaches u, v, inv and o.
    """

    @staticmethod
    def forward(ctx, u, v, inv, o, ch, table, counts, tile_x, tile_y, tile: int, k: int, t_min: float, lim: float,
                median_ch: int = -1):
        nt, P, C = table.shape[0], tile * tile, ch.shape[1]
        offs = torch.arange(tile, device=u.device, dtype=u.dtype)
        out = torch.zeros(nt, P, C, device=u.device, dtype=u.dtype)
        t_run = torch.ones(nt, P, device=u.device, dtype=u.dtype)
        med = torch.zeros(nt, P, device=u.device, dtype=u.dtype) if median_ch >= 0 else None
        med_done = torch.zeros(nt, P, device=u.device, dtype=torch.bool) if median_ch >= 0 else None
        saved = []
        active = torch.nonzero(counts > 0).squeeze(1)
        for c0 in range(0, table.shape[1], k):
            if active.numel() == 0:
                break
            ids = table.index_select(0, active)[:, c0:c0 + k].contiguous()
            A, kc = ids.shape
            flat = ids.view(-1)
            inv_i = inv.index_select(0, flat).view(A, kc)
            dx = ((tile_x[active, None] + offs)[:, :, None] - u.index_select(0, flat).view(A, 1, kc)) * inv_i[:, None, :]
            dy = ((tile_y[active, None] + offs)[:, :, None] - v.index_select(0, flat).view(A, 1, kc)) * inv_i[:, None, :]
            gx = torch.exp(-0.5 * dx * dx) * (dx.abs() <= lim)
            gy = torch.exp(-0.5 * dy * dy) * (dy.abs() <= lim)
            ogy = gy * o.index_select(0, flat).view(A, 1, kc)
            a = (ogy[:, :, None, :] * gx[:, None, :, :]).reshape(A, P, kc)
            lt = torch.log1p(-a)
            cs = torch.cumsum(lt, dim=-1)
            t_end_loc = torch.exp(cs[..., -1])
            tc = t_run.index_select(0, active)
            if med is not None:
                cross = cs < torch.log(0.5 / tc.clamp(min=1e-30)).unsqueeze(-1)
                first = cross.to(torch.uint8).argmax(-1)
                hit = cross.any(-1) & ~med_done.index_select(0, active)
                zc = ch.index_select(0, flat).view(A, kc, -1)[..., median_ch].gather(1, first)
                med[active] = torch.where(hit, zc, med.index_select(0, active))
                med_done[active] = med_done.index_select(0, active) | hit
            t_excl = torch.exp(cs.sub_(lt))
            t_excl.mul_(tc.unsqueeze(-1))                    # global exclusive transmittance
            out.index_add_(0, active, torch.bmm(a.mul_(t_excl), ch.index_select(0, flat).view(A, kc, -1)))
            t_new = tc * t_end_loc
            t_run[active] = t_new
            if ctx.needs_input_grad[0] or ctx.needs_input_grad[4]:
                saved.append((active, ids, dx, dy, gx, gy, t_excl))
            more = (counts[active] > c0 + k) & (t_new.amax(1) > t_min)
            active = active[more]
        ctx.chunks = saved
        ctx.tile = tile
        ctx.save_for_backward(inv, o, ch, t_run)
        ctx.n_chunks = len(saved)
        if med is None:
            med = torch.zeros(0, device=u.device, dtype=u.dtype)
        ctx.mark_non_differentiable(med)
        return out, 1.0 - t_run, med

    @staticmethod
    def backward(ctx, g_out, g_acc, g_med=None):
        inv, o, ch, t_end = ctx.saved_tensors
        tile = ctx.tile
        P = tile * tile
        n1, C = ch.shape
        dev, dt = ch.device, ch.dtype
        gu = torch.zeros(n1, device=dev, dtype=dt)
        gv = torch.zeros(n1, device=dev, dtype=dt)
        ginv = torch.zeros(n1, device=dev, dtype=dt)
        go = torch.zeros(n1, device=dev, dtype=dt)
        gch = torch.zeros(n1, C, device=dev, dtype=dt)
        g_out = g_out.contiguous()
        g_acc = torch.zeros_like(t_end) if g_acc is None else g_acc
        num = g_acc * t_end                                   # g_acc · T_end per pixel
        s_after = torch.zeros_like(t_end)
        for active, ids, dx, dy, gx, gy, tg in reversed(ctx.chunks):
            A, kc = ids.shape
            flat = ids.view(-1)
            o_i = o.index_select(0, flat).view(A, kc)
            inv_i = inv.index_select(0, flat).view(A, kc)
            ogy = gy * o_i[:, None, :]
            a = (ogy[:, :, None, :] * gx[:, None, :, :]).reshape(A, P, kc)
            gp = g_out.index_select(0, active)
            chs = ch.index_select(0, flat).view(A, kc, C)
            w = a * tg
            gch.index_add_(0, flat, torch.bmm(w.transpose(1, 2), gp).reshape(-1, C))
            gc = torch.bmm(gp, chs.transpose(1, 2))
            wg = w.mul_(gc)
            cs = torch.cumsum(wg, dim=-1)
            tot = cs[..., -1:].clone()
            s_a = s_after.index_select(0, active)
            # (g_acc T_end - S_k): S_k = (chunk total - cumsum) + later chunks
            rest = cs.sub_(tot).sub_(s_a.unsqueeze(-1)).add_(num.index_select(0, active).unsqueeze(-1))
            g_a = rest.div_(1.0 - a).add_(tg * gc)
            s_after[active] = s_a + tot.squeeze(-1)
            g4 = g_a.view(A, tile, tile, kc)                 # (tile, row py, col px, k)
            g_gx = (g4 * ogy[:, :, None, :]).sum(1)          # A × px × k
            g_ogy = (g4 * gx[:, None, :, :]).sum(2)          # A × py × k
            g_dx = -g_gx * dx * gx
            g_dy = -g_ogy * dy * ogy
            go.index_add_(0, flat, (g_ogy * gy).sum(1).reshape(-1))
            gu.index_add_(0, flat, (-g_dx.sum(1) * inv_i).reshape(-1))
            gv.index_add_(0, flat, (-g_dy.sum(1) * inv_i).reshape(-1))
            ginv.index_add_(0, flat, (((g_dx * dx).sum(1) + (g_dy * dy).sum(1)) / inv_i).reshape(-1))
        return gu, gv, ginv, go, gch, None, None, None, None, None, None, None, None, None


def _rasterize_tiles(means_cam: Tensor, sigma: Tensor, opacity: Tensor, channels: Tensor, cam: PinholeCamera,
                     tile: int, k: int, max_k: int, t_min: float, cutoff: float, near: float,
                     median_ch: int = -1) -> Raster:
    if tile < 1 or k < 1 or max_k < 1:
        raise ValueError(f"tile, k and max_k must be >= 1 (got {tile}, {k}, {max_k})")
    dev, dt = means_cam.device, means_cam.dtype
    u, v, s, z = project(means_cam, sigma, cam, near)
    with torch.no_grad():
        table, counts, ntx, stats = _bin(u.detach(), v.detach(), cutoff * s.detach(), z.detach(), cam, tile, max_k, near)
    nt = table.shape[0]
    nty = nt // ntx
    C = channels.shape[1]
    pad = lambda t, val: torch.cat([t, t.new_full((1,) + t.shape[1:], val)])  # noqa: E731
    tile_x = (torch.arange(nt, device=dev) % ntx).to(dt) * tile
    tile_y = (torch.arange(nt, device=dev) // ntx).to(dt) * tile
    out, acc, med = _TileRaster.apply(pad(u, -1e6), pad(v, -1e6), pad(1.0 / s, 1.0),
                                      pad(opacity.clamp(max=MAX_ALPHA), 0.0), pad(channels, 0.0),
                                      table, counts, tile_x, tile_y, tile, k, t_min, cutoff, median_ch)
    img = out.reshape(nty, ntx, tile, tile, C).permute(0, 2, 1, 3, 4).reshape(nty * tile, ntx * tile, C)
    sil = acc.reshape(nty, ntx, tile, tile).permute(0, 2, 1, 3).reshape(nty * tile, ntx * tile)
    median = None
    if median_ch >= 0:
        median = med.reshape(nty, ntx, tile, tile).permute(0, 2, 1, 3).reshape(nty * tile, ntx * tile)[: cam.height, : cam.width]
    return Raster(img[: cam.height, : cam.width], sil[: cam.height, : cam.width], stats, median)


def tile_stats(means_cam: Tensor, sigma: Tensor, cam: PinholeCamera, *, tile: int = 8, max_k: int = 256,
               cutoff: float = 3.0, near: float = 0.05) -> dict:
    """Binning statistics for a view: visible Gaussians, pairs, tiles over ``max_k``, max per tile."""
    with torch.no_grad():
        u, v, s, z = project(means_cam, sigma, cam, near)
        return _bin(u, v, cutoff * s, z, cam, tile, max_k, near)[3]


# ------------------------------------------------------------------------------------ dense

def _dense_chunk(px: Tensor, py: Tensor, u: Tensor, v: Tensor, inv: Tensor, o: Tensor, ch: Tensor,
                 lim: float) -> tuple[Tensor, Tensor]:
    dx2 = ((px[:, None] - u[None, :]) * inv[None, :]) ** 2
    dy2 = ((py[:, None] - v[None, :]) * inv[None, :]) ** 2
    a = o[None, :] * torch.exp(-0.5 * (dx2 + dy2)) * ((dx2 <= lim) & (dy2 <= lim))
    out, acc = composite(a[None], ch[None])
    return out[0], acc[0]


def _rasterize_dense(means_cam: Tensor, sigma: Tensor, opacity: Tensor, channels: Tensor, cam: PinholeCamera,
                     cutoff: float, near: float, chunk_elems: int = 4_000_000) -> Raster:
    dev, dt = means_cam.device, means_cam.dtype
    u, v, s, z = project(means_cam, sigma, cam, near)
    with torch.no_grad():
        order = torch.nonzero(z > near).squeeze(1)
        order = order[torch.argsort(z[order])]
    u, v, inv = u[order], v[order], 1.0 / s[order]
    o = opacity[order].clamp(max=MAX_ALPHA)
    ch = channels[order]
    ys, xs = torch.meshgrid(torch.arange(cam.height, device=dev, dtype=dt),
                            torch.arange(cam.width, device=dev, dtype=dt), indexing="ij")
    px, py = xs.reshape(-1), ys.reshape(-1)
    step = max(1, chunk_elems // max(1, order.numel()))
    outs, accs = [], []
    grad = torch.is_grad_enabled() and any(t.requires_grad for t in (means_cam, sigma, opacity, channels))
    for i in range(0, px.numel(), step):
        args = (px[i:i + step], py[i:i + step], u, v, inv, o, ch, cutoff * cutoff)
        res = checkpoint(_dense_chunk, *args, use_reentrant=False) if grad else _dense_chunk(*args)
        outs.append(res[0]); accs.append(res[1])
    img = torch.cat(outs).reshape(cam.height, cam.width, -1)
    sil = torch.cat(accs).reshape(cam.height, cam.width)
    return Raster(img, sil, {"visible": int(order.numel())})
