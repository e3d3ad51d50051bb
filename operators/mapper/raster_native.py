"""The ``native`` backend of :func:`operators.mapper.raster.rasterize`: the tile rasteriser in C.

Same model as the ``torch`` tile path: :func:`operators.mapper.raster_base.project` runs in torch
(so autograd carries the gradients on to the means and sigma), then C code (``csrc/raster.c``)
bins the footprints (box of half-width ``cutoff``·sigma_pi, at most ``max_k`` Gaussians per tile,
nearest first), composites every pixel front to back, and has the 3DGS-style backward: per
pixel the forward walk is redone and then traversed back, giving the gradients w.r.t. the
pixel centre ``u``, ``v``, the inverse pixel std, the opacity and the channels.

Differences from the torch path, both within ``t_min``: each *pixel* stops once its
transmittance is at or below ``t_min`` (the torch path stops a whole tile, after a chunk of
``k``), and ``k`` is not used (chunks are how the torch path batches its tensor ops). With
``t_min`` = 0 and the same ``max_k`` the two agree to rounding (tests/mapper/test_mapper_raster_native.py).
The median depth (``median_of``) is given as by the torch path. CPU only; float32 and float64.

``threads`` > 1 shares the tiles of the forward and the backward among POSIX threads. Tiles are
independent in the forward; in the backward each tile's per-Gaussian sums go to slots of their
own and are then added up per Gaussian in tile order, as the single thread adds them, so the
result is the same bits for any thread count (no atomics on the gradients).

The shared library is built on first use with the system C compiler (``$CC``, else ``cc``)
into ``$ATLAS_FLOW_CACHE/native`` (default ``~/.cache/atlas-flow/native``), named by the hash
of the sources and flags, and moved into place atomically, so concurrent first uses are safe.
``python -m operators.mapper.raster_native --build`` builds it up front (scripts/bootstrap.sh).
There is no fallback: without a compiler, asking for this backend raises an error saying so.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import torch
from torch import Tensor

from operators.common.cache import cache_dir
from operators.common.camera import PinholeCamera

from .raster_base import MAX_ALPHA, Raster, project

SOURCES = [Path(__file__).with_name("csrc") / "raster.c", Path(__file__).with_name("csrc") / "raster_impl.h"]
# no -ffast-math: the visibility test relies on NaN comparisons and the parity tests on IEEE rounding.
# -fno-trapping-math (we never trap on FP exceptions) lets the exp's clamp vectorise; -fopenmp-simd
# only enables the channel dot product's `omp simd` reduction (no OpenMP runtime).
FLAGS = ["-O3", "-std=c99", "-fPIC", "-shared", "-pthread", "-fno-trapping-math", "-fopenmp-simd"] + (["-march=x86-64-v2"] if platform.machine() in ("x86_64", "AMD64") else [])

MAX_TILE = 32                            # as csrc/raster.c: the per-Gaussian factor rows are sized by it
MAX_THREADS = 64                         # as csrc/raster.c
_lib: ctypes.CDLL | None = None


class NativeBuildError(RuntimeError):
    """The native rasteriser could not be built (no C compiler, or the compile failed)."""


def build() -> Path:
    """Path of the compiled library, compiling it first if this source/flags/compiler has no build yet."""
    cc = os.environ.get("CC", "cc")
    cc_path = shutil.which(cc)
    if cc_path is None:
        raise NativeBuildError(f"rasteriser backend 'native' needs a C compiler: {cc!r} is not on PATH "
                               "(install gcc, set CC, or use backend='torch')")
    h = hashlib.sha256()
    for p in SOURCES:
        h.update(p.read_bytes())
    h.update(" ".join([cc_path] + FLAGS).encode())
    out = cache_dir("native") / f"raster-{h.hexdigest()[:16]}.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".raster-", suffix=".so", dir=out.parent)
    os.close(fd)
    try:
        res = subprocess.run([cc_path, *FLAGS, "-o", tmp, str(SOURCES[0]), "-lm"], capture_output=True, text=True)
        if res.returncode != 0:
            raise NativeBuildError(f"compiling the native rasteriser failed ({cc_path}): {res.stderr.strip()[-2000:]}")
        os.chmod(tmp, 0o755)             # mkstemp made it 0600: readable by whoever shares the cache
        os.replace(tmp, out)             # atomic: a concurrent build of the same key just replaces it
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _load() -> ctypes.CDLL:
    global _lib
    if _lib is None:
        lib = ctypes.CDLL(str(build()))
        p, i32, i64, dbl = ctypes.c_void_p, ctypes.c_int, ctypes.c_int64, ctypes.c_double
        for suf in ("f32", "f64"):
            f = getattr(lib, f"raster_bin_count_{suf}")
            f.argtypes, f.restype = [i64, p, p, p, p, p, dbl, i32, i32, i32, i32, p, p], i64
            f = getattr(lib, f"raster_bin_fill_{suf}")
            f.argtypes, f.restype = [i64, p, p, i32, p, p, p, p], None
            f = getattr(lib, f"raster_forward_{suf}")
            f.argtypes, f.restype = [i32] * 5 + [p] * 8 + [i32, dbl, dbl, i32, p, p, p, p, i32], i32
            f = getattr(lib, f"raster_backward_{suf}")
            f.argtypes, f.restype = [i32] * 5 + [p] * 8 + [i32, dbl, p, p, p, p, p, p, p, p, i64, i32], i32
        _lib = lib
    return _lib


def _ptr(t: Tensor) -> int:
    if not t.is_contiguous() or t.device.type != "cpu":       # a checked error, not an assert: -O drops those
        raise ValueError("native rasteriser: internal tensor is not a contiguous CPU tensor")
    return t.data_ptr()


class _Bins:
    """Per-tile lists: ``list`` int32 of Gaussian indices, tile t's at ``offsets[t]``, ``counts[t]`` long."""

    def __init__(self, u: Tensor, v: Tensor, r: Tensor, z: Tensor, cam: PinholeCamera, tile: int, max_k: int,
                 near: float, suf: str):
        lib = _load()
        W, H = cam.width, cam.height
        self.tile, self.ntx, self.nty = tile, (W + tile - 1) // tile, (H + tile - 1) // tile
        nt, n = self.ntx * self.nty, u.shape[0]
        order = torch.sort(z, stable=True).indices          # depth order; invisible ones are skipped in C
        box = torch.empty(n, 4, dtype=torch.int32)
        counts = torch.zeros(nt, dtype=torch.int32)
        visible = getattr(lib, f"raster_bin_count_{suf}")(n, _ptr(order), _ptr(u), _ptr(v), _ptr(r), _ptr(z), near,
                                                          W, H, tile, self.ntx, _ptr(box), _ptr(counts))
        self.counts = counts.clamp(max=max_k)
        self.offsets = (torch.cumsum(self.counts, 0, dtype=torch.int64) - self.counts).contiguous()
        self.list = torch.empty(int(self.counts.sum()), dtype=torch.int32)
        fill = torch.zeros(nt, dtype=torch.int32)          # held here: a pointer does not keep a tensor alive
        getattr(lib, f"raster_bin_fill_{suf}")(n, _ptr(order), _ptr(box), self.ntx, _ptr(self.offsets),
                                              _ptr(self.counts), _ptr(fill), _ptr(self.list))
        max_count = int(counts.max()) if nt else 0
        self.stats = {"visible": int(visible), "pairs": int(counts.sum()), "tiles": nt, "max_per_tile": max_count,
                      "overflow_tiles": int((counts > max_k).sum())}


class _NativeRaster(torch.autograd.Function):
    @staticmethod
    def forward(ctx, u, v, inv, o, ch, bins: _Bins, cam: PinholeCamera, cutoff: float, t_min: float, median_ch: int,
                threads: int):
        u, v, inv, o, ch = (t.contiguous() for t in (u, v, inv, o, ch))
        H, W, C = cam.height, cam.width, ch.shape[1]
        suf = "f64" if u.dtype == torch.float64 else "f32"
        img = torch.empty(H, W, C, dtype=u.dtype)
        t_end = torch.empty(H, W, dtype=u.dtype)
        n_done = torch.empty(H, W, dtype=torch.int32)
        med = torch.zeros(H, W, dtype=u.dtype) if median_ch >= 0 else torch.zeros(0, dtype=u.dtype)
        rc = getattr(_load(), f"raster_forward_{suf}")(
            W, H, bins.tile, bins.ntx, bins.nty, _ptr(bins.offsets), _ptr(bins.counts), _ptr(bins.list),
            _ptr(u), _ptr(v), _ptr(inv), _ptr(o), _ptr(ch), C, cutoff, t_min, median_ch,
            _ptr(img), _ptr(t_end), _ptr(n_done), _ptr(med), threads)
        if rc != 0:
            raise MemoryError("native rasteriser: could not allocate its work buffers")
        ctx.save_for_backward(u, v, inv, o, ch, n_done)
        ctx.bins, ctx.cam, ctx.cutoff, ctx.suf, ctx.threads = bins, cam, cutoff, suf, threads
        ctx.mark_non_differentiable(med)
        return img, 1.0 - t_end, med

    @staticmethod
    def backward(ctx, g_img, g_acc, g_med=None):
        u, v, inv, o, ch, n_done = ctx.saved_tensors
        bins, cam = ctx.bins, ctx.cam
        H, W, C = cam.height, cam.width, ch.shape[1]
        g_img = torch.zeros(H, W, C, dtype=u.dtype) if g_img is None else g_img.contiguous()
        # acc = 1 - T_end: the C code takes dL/d(acc)
        g_acc = torch.zeros(H, W, dtype=u.dtype) if g_acc is None else g_acc.contiguous()
        gu, gv, ginv, go = (torch.zeros_like(u) for _ in range(4))
        gch = torch.zeros_like(ch)
        rc = getattr(_load(), f"raster_backward_{ctx.suf}")(
            W, H, bins.tile, bins.ntx, bins.nty, _ptr(bins.offsets), _ptr(bins.counts), _ptr(bins.list),
            _ptr(u), _ptr(v), _ptr(inv), _ptr(o), _ptr(ch), C, ctx.cutoff, _ptr(n_done), _ptr(g_img), _ptr(g_acc),
            _ptr(gu), _ptr(gv), _ptr(ginv), _ptr(go), _ptr(gch), u.shape[0], ctx.threads)
        if rc != 0:
            raise MemoryError("native rasteriser: could not allocate its work buffers")
        return gu, gv, ginv, go, gch, None, None, None, None, None, None


def rasterize_native(means_cam: Tensor, sigma: Tensor, opacity: Tensor, channels: Tensor, cam: PinholeCamera, *,
                     tile: int = 8, max_k: int = 256, t_min: float = 1e-3, cutoff: float = 3.0, near: float = 0.05,
                     median_of: int | None = None, threads: int = 1) -> Raster:
    """The tile rasteriser in C; arguments as :func:`operators.mapper.raster.rasterize` (``k`` has no role).
    ``threads``: how many threads share the tiles of the forward and the backward (1: the calling
    thread only); the result does not depend on it."""
    if not 1 <= tile <= MAX_TILE or max_k < 1:
        raise ValueError(f"native rasteriser: tile must be in 1..{MAX_TILE} and max_k >= 1 (got {tile}, {max_k})")
    if not 1 <= threads <= MAX_THREADS:
        raise ValueError(f"native rasteriser: threads must be in 1..{MAX_THREADS} (got {threads})")
    for t in (means_cam, sigma, opacity, channels):
        if t.device.type != "cpu":
            raise RuntimeError("the native rasteriser runs on CPU tensors (use backend='gsplat' or 'torch' on CUDA)")
    dt = means_cam.dtype
    if dt not in (torch.float32, torch.float64):
        raise TypeError(f"the native rasteriser takes float32 or float64 tensors, got {dt}")
    median_ch = -1 if median_of is None else int(median_of)
    if median_ch >= channels.shape[1]:
        raise ValueError(f"median_of={median_ch} but there are {channels.shape[1]} channels")
    u, v, s, z = project(means_cam, sigma, cam, near)
    with torch.no_grad():
        bins = _Bins(u.detach().contiguous(), v.detach().contiguous(), (cutoff * s.detach()).contiguous(),
                     z.detach().contiguous(), cam, tile, max_k, near, "f64" if dt == torch.float64 else "f32")
    img, acc, med = _NativeRaster.apply(u, v, 1.0 / s, opacity.clamp(max=MAX_ALPHA).to(dt), channels.to(dt), bins,
                                        cam, float(cutoff), float(t_min), median_ch, int(threads))
    return Raster(img, acc, bins.stats, med if median_ch >= 0 else None)


def main(argv: list[str] | None = None) -> int:
    import argparse
    ap = argparse.ArgumentParser(description="Build the native rasteriser's shared library into the cache.")
    ap.add_argument("--build", action="store_true", help="compile (if not cached) and print the library's path")
    a = ap.parse_args(argv)
    if not a.build:
        ap.print_help()
        return 2
    try:
        path = build()
        _load()
    except NativeBuildError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
