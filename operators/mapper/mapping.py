"""Online mapping step (SplaTAM-style, poses from odometry: no tracking).

One :meth:`GaussianMapper.update` per keyframe (1 Hz in the graph):

1. the submaps within R_map of the camera become the local map (others are offloaded);
   the keyframe goes into the submap whose anchor is within the submap radius (spawned if none);
2. densify: the current map is rendered from the keyframe and new Gaussians are back-projected
   at pixels where the silhouette is below ``sil_threshold`` or where the map lies behind the
   observed surface by more than ``depth_error_factor`` × the median depth error (SplaTAM's
   rule), with radius depth / focal, opacity 0.5 and the pixel's colour and feature. The
   coverage render never cuts a tile's list at ``max_k`` (a cut list looks like missing
   geometry, and filling it overflows the tile again: revisits would add without end), and a
   world-fixed voxel grid (``density_voxel``) takes at most ``density_cap`` Gaussians per voxel,
   so the map's size is bounded by the space seen, not by the time spent in it;
3. a few Adam iterations on the visible Gaussians of the local map against the keyframe (and,
   every other iteration, a recent keyframe of the window): L1 colour + L1 depth + L1 feature
   over valid-depth pixels, with SplaTAM's weights and learning rates as defaults;
4. Gaussians whose opacity fell below ``prune_opacity`` (or that grew past ``max_sigma``) are
   removed. Optionally (``carve_margin`` > 0, off by default: SplaTAM has no such step)
   Gaussians that the keyframe's depth shows to float in free space are removed first.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import msgspec
import numpy as np
import torch
from torch import Tensor

from operators.common.camera import PinholeCamera

from .density import under_cap
from .gaussians import GaussianSet
from .geometry import Keyframe, backproject, invert
from .raster import rasterize
from .raster_base import focal
from .store import SubmapStore


class MapperConfig(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The mapping core's settings, defined once: the mapper operator's Params extend this struct
    (``operators.mapper.operator``), so these are also the names a graph's ``params:`` uses."""

    width: int = 0                       # working resolution; 0: 160×120 on CPU, 320×240 on CUDA (as in the paper)
    height: int = 0
    iterations: int = 10
    lr_means: float = 1e-4               # SplaTAM mapping learning rates
    lr_colors: float = 2.5e-3
    lr_log_sigma: float = 1e-3
    lr_opacity: float = 5e-2
    lr_features: float = 2.5e-3
    w_color: float = 0.5                 # SplaTAM loss weights (im 0.5, depth 1.0)
    w_depth: float = 1.0
    w_features: float = 0.5
    sil_threshold: float = 0.5
    depth_error_factor: float = 50.0
    max_depth: float = 5.0
    prune_opacity: float = 0.005
    max_sigma: float = 0.5               # metres; larger Gaussians are pruned (smear the map)
    add_stride: int = 1                  # back-project every n-th pixel of the mask
    density_voxel: float = 0.05          # metres: world-fixed voxels of the density cap
    density_cap: int = 64                # densify fills a voxel up to this many Gaussians (0: no cap); 64 in 5 cm
                                         # is one per ~6 mm of surface, the pixel footprint at 0.65 m at 160×120
    init_opacity: float = 0.5            # SplaTAM: logit 0
    init_sigma_scale: float = 1.0        # σ = scale · depth / focal (SplaTAM: 1)
    feature_dim: int = 24
    keyframe_window: int = 2             # recent keyframes revisited during optimisation
    backend: str = "auto"                # rasteriser: auto = native (C, raster_native.py) on CPU, torch on CUDA; or
                                         # native | torch | dense | gsplat
    device: str = "cpu"
    tile: int = 8                        # rasteriser: tile size, chunk k, per-tile bound max_k
    k: int = 32
    max_k: int = 256
    t_min: float = 1e-3
    cutoff: float = 3.0                  # footprint half-width in σ
    raster_threads: int = 2              # threads of the native rasteriser (same bits for any count). 2: on an idle
                                         # 2-core machine an update takes 16 % less wall time (+16 % CPU); when no core
                                         # is free it gains nothing. torch's own threads stay at the operator's `threads`
    carve_margin: float = 0.0            # > 0: prune Gaussians this far (+3σ) in front of observed depth
    seed: int = 0

    def resolution(self) -> tuple[int, int]:
        """(width, height) of the working frames: the set size, or the device's default when 0."""
        if self.width > 0 and self.height > 0:
            return self.width, self.height
        return (320, 240) if self.device.startswith("cuda") else (160, 120)

    def core(self) -> MapperConfig:
        """Just the core's settings (of a struct that extends this one, e.g. the operator's Params),
        with the working resolution resolved."""
        width, height = self.resolution()
        fields = {f: getattr(self, f) for f in MapperConfig.__struct_fields__}
        return MapperConfig(**{**fields, "width": width, "height": height})

    def raster_backend(self) -> str:
        if self.backend != "auto":
            return self.backend
        return "torch" if self.device.startswith("cuda") else "native"

    def raster_kwargs(self) -> dict:
        return {"backend": self.raster_backend(), "tile": self.tile, "k": self.k, "max_k": self.max_k, "t_min": self.t_min,
                "cutoff": self.cutoff, "threads": self.raster_threads}


@dataclass
class UpdateResult:
    submap: int
    spawned: bool
    added: int
    pruned: int
    optimised: int
    losses: list[float]
    offloaded: list[int]
    loaded: list[int]
    seconds: float
    carved: int = 0


def render_gaussians(g: GaussianSet, T_cw: np.ndarray | Tensor, cam: PinholeCamera, *, features: bool = True,
                     median: bool = False, **raster_kwargs) -> dict[str, Tensor]:
    """Render world-frame Gaussians. Returns ``color`` H×W×3, ``depth`` (composited, H×W),
    ``depth_norm`` (composited / silhouette), ``silhouette`` H×W, ``features`` H×W×d (if asked),
    ``depth_median`` (if asked and the backend gives it: the depth where transmittance crosses
    0.5, which does not blend foreground and background at edges). Differentiable."""
    T = torch.as_tensor(T_cw, dtype=g.means.dtype, device=g.means.device)
    return _render_cam(g.means @ T[:3, :3].T + T[:3, 3], g, cam, features, raster_kwargs, median)


def _render_cam(means_cam: Tensor, g: GaussianSet, cam: PinholeCamera, features: bool, raster_kwargs: dict,
                median: bool = False) -> dict[str, Tensor]:
    parts = [g.colors, means_cam[:, 2:3]] + ([g.features] if features else [])
    extra = {"median_of": 3} if median and raster_kwargs.get("backend", "torch") in ("torch", "native") else {}
    r = rasterize(means_cam, g.sigma(), g.opacity(), torch.cat(parts, 1), cam, **raster_kwargs, **extra)
    img, sil = r.image, r.alpha
    depth = img[..., 3]
    out = {"color": img[..., :3], "depth": depth, "silhouette": sil,
           "depth_norm": torch.where(sil > 1e-4, depth / sil.clamp(min=1e-4), torch.zeros_like(depth)), "stats": r.stats}
    if r.median is not None:
        out["depth_median"] = r.median
    if features:
        out["features"] = img[..., 4:]
    return out


class Adam:
    """Plain Adam (Kingma & Ba) over a few parameter groups. torch.optim.Adam would do the same,
    but its first construction imports torch._dynamo (seconds of start-up per process)."""

    def __init__(self, groups: list[dict], betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
        self.groups = groups
        self.b1, self.b2 = betas
        self.eps = eps
        self.t = 0
        self.state = [(torch.zeros_like(g["params"][0]), torch.zeros_like(g["params"][0])) for g in groups]

    @torch.no_grad()
    def step(self) -> None:
        self.t += 1
        c1 = 1.0 - self.b1 ** self.t
        c2 = 1.0 - self.b2 ** self.t
        for g, (m, v) in zip(self.groups, self.state):
            p = g["params"][0]
            if p.grad is None or g["lr"] == 0:
                continue
            m.mul_(self.b1).add_(p.grad, alpha=1.0 - self.b1)
            v.mul_(self.b2).addcmul_(p.grad, p.grad, value=1.0 - self.b2)
            p.addcdiv_(m, v.div(c2).sqrt_().add_(self.eps), value=-g["lr"] / c1)


class GaussianMapper:
    """The mapping core: a :class:`SubmapStore` plus the densify / optimise / prune step."""

    def __init__(self, cfg: MapperConfig | None = None, store: SubmapStore | None = None) -> None:
        self.cfg = (cfg or MapperConfig()).core()
        self.store = store or SubmapStore(self.cfg.feature_dim, device=self.cfg.device)
        if self.store.feature_dim != self.cfg.feature_dim:
            raise ValueError(f"store feature_dim {self.store.feature_dim} != config {self.cfg.feature_dim}")
        self.window: deque[Keyframe] = deque(maxlen=max(0, self.cfg.keyframe_window))
        self.rng = np.random.default_rng(self.cfg.seed)
        self.updates = 0

    # ------------------------------------------------------------------ public
    def update(self, kf: Keyframe) -> UpdateResult:
        t0 = time.perf_counter()
        cfg, store = self.cfg, self.store
        offloaded, loaded = store.update_local(kf.position)
        sub, spawned = store.active(kf.T_wc, kf.stamp)
        carved = self._carve(kf) if cfg.carve_margin > 0 else 0
        added = self._densify(kf, sub.id)
        frames = [kf] + [w for w in self.window if w is not kf]
        losses, optimised, pruned = self._optimise(frames)
        store.add_keyframe(sub.id, kf.stamp, kf.T_wc)
        if cfg.keyframe_window > 0:
            self.window.append(kf)
        self.updates += 1
        return UpdateResult(sub.id, spawned, added, pruned, optimised, losses, offloaded, loaded,
                            time.perf_counter() - t0, carved)

    @torch.no_grad()
    def render(self, T_wc: np.ndarray, cam: PinholeCamera, sids: list[int] | None = None, features: bool = True,
               median: bool = True) -> dict[str, Tensor]:
        g, _ = self.store.world_gaussians(sids)
        return render_gaussians(g, invert(T_wc), cam, features=features, median=median, **self.cfg.raster_kwargs())

    def correct(self, since_stamp: int, delta: np.ndarray) -> list[int]:
        """Apply a loop-closure correction to anchors (and to the poses of window keyframes)."""
        for w in self.window:
            if w.stamp >= since_stamp:
                w.T_wc = delta @ w.T_wc
        return self.store.apply_correction(since_stamp, delta)

    # ------------------------------------------------------------------ steps
    def _local_cam(self, T_wc: np.ndarray, sids: list[int]) -> list[tuple[int, Tensor]]:
        """Per local submap, the 4×4 anchor-to-camera transform."""
        T_cw = invert(T_wc)
        dev = self.store.device
        return [(i, torch.as_tensor(T_cw @ self.store.submaps[i].anchor, dtype=torch.float32, device=dev)) for i in sids]

    def _densify(self, kf: Keyframe, sid: int) -> int:
        cfg, store = self.cfg, self.store
        valid = kf.depth > 0
        sids = [i for i in store.local_ids() if store.submaps[i].count > 0]
        means_cam: Tensor | None = None
        if sids:
            with torch.no_grad():
                g, means_cam = self._gather(sids, kf.T_wc)
                # the coverage render lists every Gaussian of a tile: a list cut at max_k (nearest
                # first) leaves holes behind dense foreground that read as missing geometry, and
                # filling them overflows the tiles further, so a revisit would add without end
                kw = cfg.raster_kwargs() | {"max_k": max(cfg.max_k, len(g))}
                r = _render_cam(means_cam, g, kf.cam, False, kw)
            sil, dn = r["silhouette"], r["depth_norm"]
            err = (dn - kf.depth).abs()
            med = err[valid & (sil > cfg.sil_threshold)].median() if bool((valid & (sil > cfg.sil_threshold)).any()) else err.new_tensor(0.0)
            behind = (dn > kf.depth) & (err > cfg.depth_error_factor * med)
            mask = valid & ((sil < cfg.sil_threshold) | behind)
        else:
            mask = valid
        if cfg.add_stride > 1:
            keep = torch.zeros_like(mask)
            keep[::cfg.add_stride, ::cfg.add_stride] = True
            mask &= keep
        if not bool(mask.any()):
            return 0
        pw, flat = backproject(kf, mask)
        if cfg.density_cap > 0:
            pw, flat = self._cap(pw, flat, kf, means_cam)
        n = int(flat.numel())
        if n == 0:
            return 0
        A_inv = torch.as_tensor(invert(store.submaps[sid].anchor), dtype=torch.float32, device=pw.device)
        z = kf.depth.reshape(-1)[flat]
        feats = (kf.features.reshape(-1, kf.features.shape[-1])[flat] if kf.features is not None
                 else torch.zeros(n, cfg.feature_dim, device=pw.device))
        if feats.shape[1] != cfg.feature_dim:
            raise ValueError(f"feature map has dim {feats.shape[1]}, mapper feature_dim is {cfg.feature_dim}")
        logit = float(np.log(cfg.init_opacity / (1.0 - cfg.init_opacity)))
        new = GaussianSet(pw @ A_inv[:3, :3].T + A_inv[:3, 3], torch.log(cfg.init_sigma_scale * z / focal(kf.cam)),
                          torch.full((n,), logit, device=pw.device),
                          kf.rgb.reshape(-1, 3)[flat].clone(), feats.clone())
        old = store.load(sid)
        store.set_gaussians(sid, GaussianSet.cat([old, new]) if len(old) else new)
        return n

    @torch.no_grad()
    def _cap(self, pw: Tensor, flat: Tensor, kf: Keyframe, means_cam: Tensor | None) -> tuple[Tensor, Tensor]:
        """The candidates (world points, pixel indices) that fit under the per-voxel cap, given
        the local map's Gaussians (camera frame of ``kf``). Only Gaussians near the candidates
        can share their voxels; within a voxel, candidates are taken in a hashed pixel order
        (spread over the voxel's pixels, no random draw)."""
        cfg = self.cfg
        old = pw.new_zeros(0, 3)
        if means_cam is not None and len(means_cam):
            T = torch.as_tensor(kf.T_wc, dtype=pw.dtype, device=pw.device)
            mw = means_cam @ T[:3, :3].T + T[:3, 3]
            lo, hi = pw.min(0).values - cfg.density_voxel, pw.max(0).values + cfg.density_voxel
            old = mw[((mw >= lo) & (mw <= hi)).all(1)]
        priority = (flat * 2654435761) % (1 << 32)
        keep = under_cap(pw, old, cfg.density_voxel, cfg.density_cap, priority)
        return pw[keep], flat[keep]

    @torch.no_grad()
    def _carve(self, kf: Keyframe) -> int:
        """Free-space carving: a Gaussian whose whole footprint (centre + 3σ) lies in front of the
        surface this keyframe observes around its pixel (3×3 minimum, so thin structures that
        the pixel grid misses survive) is in space seen to be empty; prune it."""
        store = self.store
        d = kf.depth
        big = torch.where(d > 0, d, torch.full_like(d, float("inf")))
        dmin = -torch.nn.functional.max_pool2d(-big[None, None], 3, stride=1, padding=1)[0, 0]
        dmin = torch.where(torch.isfinite(dmin), dmin, torch.zeros_like(dmin))
        cam, n_carved = kf.cam, 0
        for i, M in self._local_cam(kf.T_wc, store.local_ids()):
            g = store.submaps[i].gaussians
            if g is None or len(g) == 0:
                continue
            pc = g.means @ M[:3, :3].T + M[:3, 3]
            z = pc[:, 2]
            zc = z.clamp(min=0.05)
            u = torch.round(cam.fx * pc[:, 0] / zc + cam.cx).long()
            v = torch.round(cam.fy * pc[:, 1] / zc + cam.cy).long()
            inside = (z > 0.05) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
            obs = torch.zeros_like(z)
            obs[inside] = dmin[v[inside], u[inside]]
            bad = inside & (obs > 0) & (z + 3.0 * g.sigma() + self.cfg.carve_margin < obs)
            nb = int(bad.sum())
            if nb:
                store.set_gaussians(i, g.subset(~bad))
                n_carved += nb
        return n_carved

    def _gather(self, sids: list[int], T_wc: np.ndarray, index: dict[int, Tensor] | None = None
                ) -> tuple[GaussianSet, Tensor]:
        parts, cams = [], []
        for i, M in self._local_cam(T_wc, sids):
            g = self.store.submaps[i].gaussians
            if index is not None:
                g = g.subset(index[i])
            parts.append(g)
            cams.append(g.means @ M[:3, :3].T + M[:3, 3])
        return GaussianSet.cat(parts), torch.cat(cams)

    def _visible(self, g: GaussianSet, means_cam: Tensor, cam: PinholeCamera) -> Tensor:
        z = means_cam[:, 2]
        zc = z.clamp(min=0.05)
        r = 3.0 * focal(cam) * g.sigma() / zc
        u = cam.fx * means_cam[:, 0] / zc + cam.cx
        v = cam.fy * means_cam[:, 1] / zc + cam.cy
        return (z > 0.05) & (u + r >= 0) & (u - r <= cam.width - 1) & (v + r >= 0) & (v - r <= cam.height - 1)

    def _optimise(self, frames: list[Keyframe]) -> tuple[list[float], int, int]:
        cfg, store = self.cfg, self.store
        sids = [i for i in store.local_ids() if store.submaps[i].count > 0]
        if not sids or cfg.iterations <= 0:
            return [], 0, 0
        # which Gaussians any of this update's frames can see: only those are optimised
        sel: dict[int, Tensor] = {}
        with torch.no_grad():
            for i, _ in self._local_cam(frames[0].T_wc, sids):
                g = store.submaps[i].gaussians
                vis = torch.zeros(len(g), dtype=torch.bool, device=g.device)
                for f in frames:
                    M = torch.as_tensor(invert(f.T_wc) @ store.submaps[i].anchor, dtype=torch.float32, device=g.device)
                    vis |= self._visible(g, g.means @ M[:3, :3].T + M[:3, 3], f.cam)
                sel[i] = torch.nonzero(vis).squeeze(1)
        sids = [i for i in sids if sel[i].numel()]
        if not sids:
            return [], 0, 0
        base = GaussianSet.cat([store.submaps[i].gaussians.subset(sel[i]) for i in sids])
        sizes = [int(sel[i].numel()) for i in sids]
        leaves = {k: v.detach().clone().requires_grad_(True) for k, v in base.tensors().items()}
        use_feat = any(f.features is not None for f in frames) and cfg.w_features > 0
        groups = [{"params": [leaves["means"]], "lr": cfg.lr_means},
                  {"params": [leaves["colors"]], "lr": cfg.lr_colors},
                  {"params": [leaves["log_sigma"]], "lr": cfg.lr_log_sigma},
                  {"params": [leaves["logit_opacity"]], "lr": cfg.lr_opacity}]
        if use_feat:
            groups.append({"params": [leaves["features"]], "lr": cfg.lr_features})
        opt = Adam(groups, eps=1e-15)
        anchors = [store.submaps[i].anchor for i in sids]
        losses = []
        for it in range(cfg.iterations):
            f = frames[0] if (it % 2 == 0 or len(frames) == 1) else frames[1 + int(self.rng.integers(len(frames) - 1))]
            T_cw = invert(f.T_wc)
            g = GaussianSet(**leaves)
            chunks, a = [], 0
            for A, n in zip(anchors, sizes):
                M = torch.as_tensor(T_cw @ A, dtype=torch.float32, device=g.means.device)
                chunks.append(g.means[a:a + n] @ M[:3, :3].T + M[:3, 3])
                a += n
            r = _render_cam(torch.cat(chunks), g, f.cam, use_feat and f.features is not None, cfg.raster_kwargs())
            loss = self._loss(r, f)
            for grp in groups:
                grp["params"][0].grad = None
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        with torch.no_grad():
            fitted = GaussianSet(**{k: v.detach() for k, v in leaves.items()})
            keep = (fitted.opacity() >= cfg.prune_opacity) & (fitted.sigma() <= cfg.max_sigma)
            pruned = int((~keep).sum())
            a = 0
            for i, n in zip(sids, sizes):
                s = store.submaps[i]
                part, kp = fitted.subset(torch.arange(a, a + n, device=keep.device)), keep[a:a + n]
                a += n
                full = s.gaussians
                for name, t in full.tensors().items():
                    t[sel[i]] = getattr(part, name)
                drop = sel[i][~kp]
                if drop.numel():
                    mask = torch.ones(len(full), dtype=torch.bool, device=keep.device)
                    mask[drop] = False
                    full = full.subset(mask)
                store.set_gaussians(i, full)
        return losses, int(base.means.shape[0]), pruned

    def _loss(self, r: dict[str, Tensor], f: Keyframe) -> Tensor:
        cfg = self.cfg
        valid = f.depth > 0
        nv = valid.sum().clamp(min=1)
        l_c = ((r["color"] - f.rgb).abs().mean(-1) * valid).sum() / nv
        l_d = ((r["depth"] - f.depth).abs() * valid).sum() / nv
        loss = cfg.w_color * l_c + cfg.w_depth * l_d
        if "features" in r and f.features is not None:
            l_f = ((r["features"] - f.features).abs().mean(-1) * valid).sum() / nv
            loss = loss + cfg.w_features * l_f
        return loss

    def config_dict(self) -> dict:
        return msgspec.structs.asdict(self.cfg)
