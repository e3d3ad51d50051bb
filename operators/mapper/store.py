"""Submaps and the three-tier submap cache (compute device → host memory → disk).

Each submap has an SE(3) anchor pose ``T_wa`` fixed at spawn (the camera pose then) and keeps
its Gaussians in the anchor frame, so a loop closure moves a submap by changing its anchor
only. A new submap spawns when no anchor lies within ``submap_radius`` of the camera. The
submaps whose anchors lie within ``local_radius`` (R_map) of the camera form the local map,
kept on the compute device; the others go to host memory, and past ``host_budget_bytes`` the
least recently used host submaps go to disk.

Map directory (the disk tier, ``save`` and ``SubmapStore.open`` all use it)::

    DIR/index.json                 {"format": "atlas-flow-map", "version": 1, "feature_dim": d,
                                    "next_id": n, "submap_radius": r, "meta": {...},
                                    "submaps": [{"id", "anchor": 16 floats (row-major T_wa),
                                                 "spawn_stamp", "count", "file",
                                                 "keyframes": [[stamp, 16 floats T_wc], ...],
                                                 "fixed": true (only if so)}]}
    DIR/submaps/000123.npz         float32 arrays means (N×3, anchor frame), log_sigma (N),
                                    logit_opacity (N), colors (N×3), features (N×d)
    DIR/extras.npz                 optional arrays of the owner (e.g. the coverage grid, the
                                    task's PCA basis); described in index.json "meta"

Anchors live in the index only, never in the submap files, so a pose correction rewrites no
Gaussians, wherever the submap is.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from .gaussians import FIELDS, GaussianSet

FORMAT = "atlas-flow-map"
VERSION = 1
TIERS = ("device", "host", "disk")


class MapFormatError(ValueError):
    """A map directory that cannot be read."""


@dataclass
class Submap:
    id: int
    anchor: np.ndarray                 # T_wa, 4×4 float64
    spawn_stamp: int
    count: int = 0
    tier: str = "device"
    gaussians: GaussianSet | None = None
    file: Path | None = None           # on-disk copy, up to date unless ``dirty``
    dirty: bool = True
    keyframes: list[tuple[int, np.ndarray]] = field(default_factory=list)
    last_used: int = 0
    changed: bool = True               # since the last summary was sent
    fixed: bool = False                # of a loaded map: its frame is the one corrections align to

    @property
    def position(self) -> np.ndarray:
        return self.anchor[:3, 3]


def _write_npz(path: Path, g: GaussianSet) -> None:
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **g.to_numpy())
    os.replace(tmp, path)


def _read_npz(path: Path, device: str | torch.device) -> GaussianSet:
    try:
        with np.load(path) as z:
            return GaussianSet.from_numpy({k: z[k] for k in FIELDS}, device)
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise MapFormatError(f"cannot read submap file {path}: {e}") from None


class SubmapStore:
    def __init__(self, feature_dim: int = 24, *, device: str | torch.device = "cpu", submap_radius: float = 2.0,
                 local_radius: float = 10.0, host_budget_bytes: int = 512 << 20, disk_dir: str | Path | None = None) -> None:
        if submap_radius <= 0 or local_radius <= 0:
            raise ValueError("submap_radius and local_radius must be positive")
        self.feature_dim = int(feature_dim)
        self.device = torch.device(device)
        self.submap_radius = float(submap_radius)
        self.local_radius = float(local_radius)
        self.host_budget_bytes = int(host_budget_bytes)
        self._disk_dir = Path(disk_dir) if disk_dir else None
        self._tmp_dir: str | None = None
        self.submaps: dict[int, Submap] = {}
        self.next_id = 0
        self._clock = 0
        self.meta: dict = {}

    # ------------------------------------------------------------------ lookup and spawn
    def anchors(self) -> tuple[np.ndarray, np.ndarray]:
        ids = np.fromiter(self.submaps.keys(), dtype=np.int64, count=len(self.submaps))
        pos = np.array([s.position for s in self.submaps.values()]).reshape(-1, 3)
        return ids, pos

    def nearest(self, position: np.ndarray) -> tuple[Submap | None, float]:
        ids, pos = self.anchors()
        if ids.size == 0:
            return None, float("inf")
        d = np.linalg.norm(pos - np.asarray(position, np.float64)[None], axis=1)
        j = int(np.argmin(d))
        return self.submaps[int(ids[j])], float(d[j])

    def spawn(self, T_wa: np.ndarray, stamp: int) -> Submap:
        s = Submap(self.next_id, np.array(T_wa, np.float64), int(stamp), 0, "device",
                   GaussianSet.empty(self.feature_dim, self.device))
        self.submaps[s.id] = s
        self.next_id += 1
        return s

    def active(self, T_wc: np.ndarray, stamp: int) -> tuple[Submap, bool]:
        """The submap new Gaussians of a frame at ``T_wc`` go into (spawned if no anchor is
        within the submap radius). Returns (submap, spawned)."""
        s, d = self.nearest(T_wc[:3, 3])
        if s is not None and d <= self.submap_radius:
            self.load(s.id)
            return s, False
        return self.spawn(T_wc, stamp), True

    # ------------------------------------------------------------------ tiers
    def local_ids(self) -> list[int]:
        return sorted(i for i, s in self.submaps.items() if s.tier == "device")

    def update_local(self, position: np.ndarray) -> tuple[list[int], list[int]]:
        """Make the device tier hold exactly the submaps within R_map of ``position``.
        Returns (offloaded ids, loaded ids)."""
        ids, pos = self.anchors()
        off, on = [], []
        if ids.size:
            d = np.linalg.norm(pos - np.asarray(position, np.float64)[None], axis=1)
            for i, di in zip(ids.tolist(), d.tolist()):
                s = self.submaps[i]
                if di <= self.local_radius and s.tier != "device":
                    self.load(i)
                    on.append(i)
                elif di > self.local_radius and s.tier == "device":
                    self.offload(i)
                    off.append(i)
        self.enforce_budget()
        return off, on

    def load(self, sid: int) -> GaussianSet:
        """Bring a submap to the compute device (from host or disk)."""
        s = self.submaps[sid]
        self._clock += 1
        s.last_used = self._clock
        if s.tier == "device":
            return s.gaussians
        if s.tier == "host":
            s.gaussians = s.gaussians.to(self.device)
        else:
            if s.file is None:
                raise MapFormatError(f"submap {sid} is on disk without a file")
            s.gaussians = _read_npz(s.file, self.device)
            s.dirty = False
            if len(s.gaussians) != s.count:
                raise MapFormatError(f"submap file {s.file} has {len(s.gaussians)} Gaussians, index says {s.count}")
        s.tier = "device"
        return s.gaussians

    def offload(self, sid: int) -> None:
        """Device → host (pinned memory when the device is a GPU, for fast reloads)."""
        s = self.submaps[sid]
        if s.tier != "device":
            return
        g = s.gaussians.to("cpu")
        if self.device.type == "cuda":
            g = GaussianSet(**{k: v.pin_memory() for k, v in g.tensors().items()})
        s.gaussians, s.tier = g, "host"

    def release(self, sid: int, tier: str) -> None:
        """Send a submap back to ``tier`` after a temporary load (e.g. a query scan)."""
        if tier not in TIERS:
            raise ValueError(f"unknown tier {tier!r}")
        if tier != "device":
            self.offload(sid)
        if tier == "disk":
            self.to_disk(sid)

    def to_disk(self, sid: int) -> None:
        s = self.submaps[sid]
        if s.tier == "disk":
            return
        if s.dirty or s.file is None:
            s.file = self._submap_path(sid)
            _write_npz(s.file, s.gaussians)
            s.dirty = False
        s.gaussians, s.tier = None, "disk"

    def enforce_budget(self) -> list[int]:
        """Move least recently used host submaps to disk until host memory fits the budget."""
        moved = []
        host = sorted((s for s in self.submaps.values() if s.tier == "host"), key=lambda s: s.last_used)
        used = sum(s.gaussians.nbytes() for s in host)
        for s in host:
            if used <= self.host_budget_bytes:
                break
            used -= s.gaussians.nbytes()
            self.to_disk(s.id)
            moved.append(s.id)
        if moved and self._disk_dir is not None:
            self.write_index(self._disk_dir)
        return moved

    def disk_dir(self) -> Path:
        if self._disk_dir is None:
            self._tmp_dir = self._tmp_dir or tempfile.mkdtemp(prefix="atlas-submaps-")
            d = Path(self._tmp_dir)
        else:
            d = self._disk_dir
        (d / "submaps").mkdir(parents=True, exist_ok=True)
        return d

    def _submap_path(self, sid: int) -> Path:
        return self.disk_dir() / "submaps" / f"{sid:06d}.npz"

    # ------------------------------------------------------------------ content
    def set_gaussians(self, sid: int, g: GaussianSet) -> None:
        s = self.submaps[sid]
        if s.tier != "device":
            raise RuntimeError(f"submap {sid} is not loaded (tier {s.tier})")
        s.gaussians = g.detach()
        s.count = len(g)
        s.dirty = s.changed = True

    def add_keyframe(self, sid: int, stamp: int, T_wc: np.ndarray, keep: int = 16) -> None:
        kfs = self.submaps[sid].keyframes
        kfs.append((int(stamp), np.array(T_wc, np.float64)))
        if len(kfs) > keep:                  # keep the first views and the latest ones
            del kfs[keep // 2]

    def apply_correction(self, since_stamp: int, delta: np.ndarray) -> list[int]:
        """Loop closure: left-multiply ``delta`` onto the anchors (and stored views) of submaps
        spawned at or after ``since_stamp``. Gaussians are not touched. Fixed submaps (a loaded
        map's, their stamps from another run's clock) never move: corrections align to them."""
        moved = []
        for s in self.submaps.values():
            if s.fixed:
                continue
            if s.spawn_stamp >= since_stamp:
                s.anchor = delta @ s.anchor
                s.changed = True
                moved.append(s.id)
            s.keyframes = [(t, delta @ T if t >= since_stamp else T) for t, T in s.keyframes]
        if moved and self._disk_dir is not None and any(self.submaps[i].tier == "disk" for i in moved):
            self.write_index(self._disk_dir)
        return moved

    def world_gaussians(self, sids: list[int] | None = None) -> tuple[GaussianSet, torch.Tensor]:
        """Gaussians of loaded submaps with means in the world frame, and their submap ids."""
        sids = self.local_ids() if sids is None else sids
        parts, owner = [], []
        for i in sids:
            s = self.submaps[i]
            g = self.load(i) if s.tier != "device" else s.gaussians
            if len(g) == 0:
                continue
            A = torch.as_tensor(s.anchor, dtype=torch.float32, device=g.device)
            parts.append(GaussianSet(g.means @ A[:3, :3].T + A[:3, 3], g.log_sigma, g.logit_opacity, g.colors, g.features))
            owner.append(torch.full((len(g),), i, dtype=torch.long, device=g.device))
        if not parts:
            return GaussianSet.empty(self.feature_dim, self.device), torch.zeros(0, dtype=torch.long, device=self.device)
        return GaussianSet.cat(parts), torch.cat(owner)

    def summary(self, sid: int, max_samples: int = 5000, seed: int = 0) -> dict:
        """A random sample of a submap's Gaussians, world frame (for clustering)."""
        s = self.submaps[sid]
        g = s.gaussians if s.gaussians is not None else _read_npz(s.file, "cpu")
        n = len(g)
        idx = torch.arange(n) if n <= max_samples else torch.from_numpy(
            np.sort(np.random.default_rng(seed + sid).choice(n, max_samples, replace=False)))
        g = g.subset(idx.to(g.device)).to("cpu")
        A = s.anchor
        pos = g.means.numpy().astype(np.float64) @ A[:3, :3].T + A[:3, 3]
        s.changed = False
        return {"positions": pos.astype(np.float32), "features": g.features.numpy(),
                "sigma": g.sigma().numpy(), "opacity": g.opacity().numpy(), "count": n}

    # ------------------------------------------------------------------ stats
    def stats(self) -> dict:
        t = {k: 0 for k in TIERS}
        b = {k: 0 for k in TIERS}
        for s in self.submaps.values():
            t[s.tier] += 1
            if s.gaussians is not None:
                b[s.tier] += s.gaussians.nbytes()
        return {"num_gaussians": sum(s.count for s in self.submaps.values()),
                "local_gaussians": sum(s.count for s in self.submaps.values() if s.tier == "device"),
                "submaps_total": len(self.submaps), "submaps_local": t["device"], "submaps_host": t["host"],
                "submaps_disk": t["disk"], "device_bytes": b["device"], "host_bytes": b["host"]}

    # ------------------------------------------------------------------ persistence
    def index_dict(self, files: dict[int, str] | None = None, meta: dict | None = None) -> dict:
        subs = []
        for s in sorted(self.submaps.values(), key=lambda s: s.id):
            subs.append({"id": s.id, "anchor": s.anchor.reshape(-1).tolist(), "spawn_stamp": s.spawn_stamp,
                         "count": s.count, "file": (files or {}).get(s.id, f"submaps/{s.id:06d}.npz"),
                         "keyframes": [[t, T.reshape(-1).tolist()] for t, T in s.keyframes]} | ({"fixed": True} if s.fixed else {}))
        return {"format": FORMAT, "version": VERSION, "feature_dim": self.feature_dim, "next_id": self.next_id,
                "submap_radius": self.submap_radius, "meta": meta if meta is not None else self.meta,
                "submaps": subs}

    def write_index(self, directory: Path, meta: dict | None = None) -> None:
        """Index of the disk tier: only submaps whose current copy is a file in ``directory``."""
        files = {}
        for s in self.submaps.values():
            if s.file is not None and Path(s.file).parent.parent == Path(directory) and not s.dirty:
                files[s.id] = str(Path(s.file).relative_to(directory))
        d = self.index_dict(files, meta)
        d["submaps"] = [e for e in d["submaps"] if e["id"] in files]
        _write_json(Path(directory) / "index.json", d)

    def save(self, directory: str | Path, meta: dict | None = None, extras: dict[str, np.ndarray] | None = None) -> Path:
        """Write the whole map (all tiers) to ``directory``; memory tiers are left as they are."""
        out = Path(directory)
        (out / "submaps").mkdir(parents=True, exist_ok=True)
        files = {}
        for s in self.submaps.values():
            rel = f"submaps/{s.id:06d}.npz"
            dst = out / rel
            if s.gaussians is not None and (s.dirty or s.file is None or Path(s.file).resolve() != dst.resolve()):
                _write_npz(dst, s.gaussians.to("cpu"))
                if s.file is None or s.dirty:
                    s.file, s.dirty = dst, False
            elif s.gaussians is None and Path(s.file).resolve() != dst.resolve():
                shutil.copyfile(s.file, dst)
            files[s.id] = rel
        if extras:
            tmp = out / "extras.tmp.npz"
            np.savez(tmp, **extras)
            os.replace(tmp, out / "extras.npz")
        _write_json(out / "index.json", self.index_dict(files, meta))
        return out

    @classmethod
    def open(cls, directory: str | Path, **kwargs) -> "SubmapStore":
        """A store over a saved map: every submap starts on the disk tier (loaded on demand)."""
        src = Path(directory)
        idx = read_index(src)
        kwargs.setdefault("feature_dim", idx["feature_dim"])
        if kwargs["feature_dim"] != idx["feature_dim"]:
            raise MapFormatError(f"{src}: map has feature_dim {idx['feature_dim']}, expected {kwargs['feature_dim']}")
        store = cls(**kwargs)
        for e in idx["submaps"]:
            f = src / e["file"]
            if not f.is_file():
                raise MapFormatError(f"{src}: missing submap file {e['file']}")
            kfs = [(int(t), np.array(T, np.float64).reshape(4, 4)) for t, T in e.get("keyframes", [])]
            s = Submap(int(e["id"]), np.array(e["anchor"], np.float64).reshape(4, 4), int(e["spawn_stamp"]),
                       int(e["count"]), "disk", None, f, False, kfs, fixed=bool(e.get("fixed", False)))
            s.changed = True
            store.submaps[s.id] = s
        store.next_id = max([idx["next_id"]] + [i + 1 for i in store.submaps])
        store.meta = idx.get("meta", {})
        return store

    def verify_files(self) -> None:
        """Check that every on-disk submap file opens and holds all fields (reads zip directories
        only, not the arrays); raises MapFormatError naming the first bad one."""
        for s in self.submaps.values():
            if s.gaussians is not None or s.file is None:
                continue
            try:
                with np.load(s.file) as z:
                    missing = set(FIELDS) - set(z.files)
            except (OSError, ValueError, zipfile.BadZipFile) as e:
                raise MapFormatError(f"cannot read submap file {s.file}: {e}") from None
            if missing:
                raise MapFormatError(f"submap file {s.file} lacks {', '.join(sorted(missing))}")

    def close(self) -> None:
        if self._tmp_dir:
            shutil.rmtree(self._tmp_dir, ignore_errors=True)
            self._tmp_dir = None


def read_index(directory: str | Path) -> dict:
    p = Path(directory) / "index.json"
    if not p.is_file():
        raise MapFormatError(f"{directory} is not a map directory (no index.json)")
    try:
        idx = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise MapFormatError(f"{p}: invalid JSON: {e}") from None
    if idx.get("format") != FORMAT or idx.get("version") != VERSION:
        raise MapFormatError(f"{p}: not an {FORMAT} v{VERSION} index (format={idx.get('format')!r}, version={idx.get('version')!r})")
    for key in ("feature_dim", "next_id", "submaps"):
        if key not in idx:
            raise MapFormatError(f"{p}: missing key {key!r}")
    return idx


def read_extras(directory: str | Path) -> dict[str, np.ndarray]:
    p = Path(directory) / "extras.npz"
    if not p.is_file():
        return {}
    with np.load(p, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _write_json(path: Path, obj: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)
