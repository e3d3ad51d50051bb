"""Mapper operator: the thin shell around :class:`operators.mapper.mapping.GaussianMapper`.

Inputs: ``rgbd`` (RGBD, pose = T_wc at capture), ``features`` (FeatureMap with the stamp of its
RGBD frame; optional in a graph), ``task`` (TaskEmbedding, latched, optional: kept and saved
with the map so ``atlas-flow query`` can decode features), ``pose_correction``
(PoseCorrection: updates submap anchors only — and the poses of frames still waiting in the
buffer; frames received later are taken to carry corrected poses), ``tick`` (1 Hz: map the latest synced frame).
Outputs per update: ``local_map``, ``coverage``, ``map_stats``; ``submap_summary`` for every
submap offloaded from the local map, and every ``summary_every`` updates for local submaps that
changed (so a clusterer sees submaps of a small world that is never offloaded).
"""
from __future__ import annotations

import time
from collections import OrderedDict, deque
from pathlib import Path

import numpy as np
import torch

from atlas_flow.messages import NDArray, Tick
from atlas_flow.operator import Operator, state_path
from operators.common.camera import PinholeCamera, backproject, opencv_convention
from operators.common.memory import release_free_memory
from operators.msgs import (RGBD, Coverage, FeatureMap, LocalMap, MapStats, Pose, PoseCorrection, SubmapSummary,
                            TaskEmbedding)

from .coverage import CoverageGrid
from .geometry import make_keyframe, matrix_to_tq, pose_to_matrix
from .mapping import GaussianMapper, MapperConfig
from .store import MapFormatError, SubmapStore, read_extras

FEATURE_MODES = ("auto", "required", "none")


class MapperParams(MapperConfig, frozen=True, forbid_unknown_fields=True):
    """The mapping core's settings (:class:`~operators.mapper.mapping.MapperConfig`) and the operator's own."""

    submap_radius: float = 2.0
    local_radius: float = 10.0
    host_budget_mb: float = 512.0
    disk_dir: str = ""
    load_map: str = ""
    save_map_on_exit: str = ""
    local_map_max: int = 200_000
    summary_samples: int = 5000
    summary_every: int = 5               # updates; 0: summaries only on offload
    features: str = "auto"               # auto: use features once any arrive | required | none
    sync_tolerance_ms: float = 0.5
    buffer: int = 8
    coverage_resolution: float = 0.25
    coverage_z_min: float = 0.1
    coverage_z_max: float = 1.5
    coverage_z_drop: float = -0.15       # points this far below the floor are a drop (water, a ditch): occupied
    coverage_stride: int = 2
    threads: int = 1                     # torch CPU threads (0: torch's default); operators share the cores
    checkpoint_dir: str = "auto"         # auto: <run dir>/mapper-checkpoint when the launcher gives one; "": off
    checkpoint_every_s: float = 5.0      # graph seconds between checkpoints (only changed submaps are written)


def checkpoint_path(setting: str) -> Path | None:
    """Where this node checkpoints its map (:func:`atlas_flow.operator.state_path`)."""
    return state_path(setting, "mapper-checkpoint")


def _pose(T: np.ndarray) -> Pose:
    t, q = matrix_to_tq(T)
    return Pose(t=t, q=q)


def _opencv(intr, T_wc: np.ndarray) -> tuple[PinholeCamera, np.ndarray]:
    """Standard pinhole camera; negative focals are flipped as the dataset source does."""
    return opencv_convention(PinholeCamera.of(intr), T_wc)


class Mapper(Operator):
    Params = MapperParams
    inputs = {"rgbd": RGBD, "features": FeatureMap, "task": TaskEmbedding, "pose_correction": PoseCorrection,
              "tick": Tick}
    outputs = {"local_map": LocalMap, "submap_summary": SubmapSummary, "coverage": Coverage, "map_stats": MapStats}

    def setup(self) -> None:
        p: MapperParams = self.params
        if p.features not in FEATURE_MODES:
            raise ValueError(f"mapper: features must be one of {', '.join(FEATURE_MODES)}, got {p.features!r}")
        if p.device.startswith("cuda") and not torch.cuda.is_available():
            raise RuntimeError("mapper: device 'cuda' requested but CUDA is not available")
        if p.threads > 0:
            torch.set_num_threads(p.threads)
        self.cfg = p.core()             # the working resolution resolved for the device
        kw = dict(device=p.device, submap_radius=p.submap_radius, local_radius=p.local_radius,
                  host_budget_bytes=int(p.host_budget_mb * (1 << 20)), disk_dir=p.disk_dir or None)
        self.coverage = CoverageGrid(p.coverage_resolution, p.coverage_z_min, p.coverage_z_max,
                                     z_drop=p.coverage_z_drop)
        self.task: TaskEmbedding | None = None
        self.checkpoint = checkpoint_path(p.checkpoint_dir)
        store = self._restore(kw)        # a restart: the checkpoint holds a loaded map too
        restored = store is not None
        if store is None and p.load_map:
            store = SubmapStore.open(p.load_map, feature_dim=p.feature_dim, **kw)
            for sub in store.submaps.values():
                sub.fixed = True          # the map's frame: loop closures and relocalisation align to it
            self.coverage.restore(read_extras(p.load_map))
            self.log.info("mapper: loaded map %s (%d submaps, %d Gaussians)", p.load_map, len(store.submaps),
                          store.stats()["num_gaussians"])
        elif store is None:
            store = SubmapStore(p.feature_dim, **kw)
        self._last_checkpoint_ns: int | None = None
        self.mapper = GaussianMapper(self.cfg, store)
        self.frames: deque[RGBD] = deque(maxlen=max(1, p.buffer))
        self.feats: OrderedDict[int, FeatureMap] = OrderedDict()
        self.seen_features = False
        self.last_stamp: int | None = None
        self.last_cam: PinholeCamera | None = None
        self.updates = 0
        # a tick found nothing new: update as soon as a frame pairs up. A new process starts owing
        # one: restarted mid-run, it must not wait for a tick of a sim clock that waits for it
        self._owed = True
        # a loaded map's submaps reach the clusterer at the first tick: without their summaries the
        # region graph stays empty and the planner explores a map it already has
        self._unsent = sorted(store.submaps) if p.load_map or restored else []

    # ------------------------------------------------------------------ inputs
    def on_input(self, name: str, msg) -> None:
        if name == "rgbd":
            self.frames.append(msg)
            if self._owed:
                self._tick()
        elif name == "features":
            self.seen_features = True
            self.feats[msg.header.stamp] = msg
            while len(self.feats) > max(1, self.params.buffer):
                self.feats.popitem(last=False)
            if self._owed:
                self._tick()
        elif name == "task":
            self.task = msg
        elif name == "pose_correction":
            delta = pose_to_matrix(msg.delta)
            moved = self.mapper.correct(int(msg.since_stamp), delta)
            # frames already buffered carry the old estimate; later frames come corrected
            for f in self.frames:
                if f.header.stamp >= msg.since_stamp:
                    f.pose = _pose(delta @ pose_to_matrix(f.pose))
            self.log.info("mapper: pose correction since %d moved %d submap anchors", msg.since_stamp, len(moved))
        elif name == "tick":
            for sid in self._unsent:
                self._send_summary(sid)
            self._unsent = []
            self._tick()

    def _match(self, frame: RGBD) -> FeatureMap | None:
        tol = int(self.params.sync_tolerance_ms * 1e6)
        best = None
        for stamp, fm in self.feats.items():
            d = abs(stamp - frame.header.stamp)
            if d <= tol and (best is None or d < best[0]):
                best = (d, fm)
        return best[1] if best else None

    def _pick(self) -> tuple[RGBD, FeatureMap | None] | None:
        mode = self.params.features
        for frame in reversed(self.frames):
            if self.last_stamp is not None and frame.header.stamp <= self.last_stamp:
                return None
            if mode == "none":
                return frame, None
            fm = self._match(frame)
            if fm is not None:
                return frame, fm
            if mode == "auto" and not self.seen_features:
                return frame, None
        return None

    # ------------------------------------------------------------------ one mapping update
    def _tick(self) -> None:
        # A tick with nothing new to map is owed, not lost: the first frame that pairs up with its
        # features is mapped on arrival. A sim paced on map_stats (Sim.pace_lead_s) waits for
        # this update, so without it a slow encoder could leave both waiting for a tick.
        picked = self._pick()
        self._owed = picked is None
        if picked is None:
            return
        frame, fm = picked
        p = self.params
        cam, T_wc = _opencv(frame.intrinsics, pose_to_matrix(frame.pose))
        feats = None
        if fm is not None:
            feats = fm.features.array()
            if feats.ndim != 3 or feats.shape[2] != p.feature_dim:
                self.log.warning("mapper: feature map of shape %s does not match feature_dim %d; ignored",
                                 tuple(feats.shape), p.feature_dim)
                feats = None
        kf = make_keyframe(frame.rgb.array(), frame.depth.array(), cam, T_wc, stamp=frame.header.stamp,
                           features=feats, width=self.cfg.width, height=self.cfg.height, max_depth=p.max_depth,
                           device=p.device)
        res = self.mapper.update(kf)
        release_free_memory()   # the update's temporaries, or resident memory creeps up for hours
        self.last_stamp = frame.header.stamp
        self.last_cam = kf.cam
        self.updates += 1
        self._integrate_coverage(kf)
        store = self.mapper.store
        for sid in res.offloaded:
            self._send_summary(sid)
        if p.summary_every > 0 and self.updates % p.summary_every == 0:
            for sid in store.local_ids():
                if store.submaps[sid].changed and store.submaps[sid].count > 0:
                    self._send_summary(sid)
        self._send_local_map(kf)
        self._send_coverage(kf.stamp)
        self._maybe_checkpoint(kf.stamp)
        st = store.stats()
        self.send("map_stats", MapStats(header=self.ctx.header("world", kf.stamp), num_gaussians=st["num_gaussians"],
                                        submaps_total=st["submaps_total"], submaps_local=st["submaps_local"],
                                        submaps_host=st["submaps_host"], submaps_disk=st["submaps_disk"],
                                        device_bytes=st["device_bytes"], host_bytes=st["host_bytes"],
                                        update_s=float(res.seconds)))

    # ------------------------------------------------------------------ checkpoints (restart keeps the map)
    def _restore(self, kw: dict) -> SubmapStore | None:
        """The map of the last checkpoint of this run, if a previous process of this node left one
        (a restart after a crash). A checkpoint that cannot be read is put aside, never overwritten."""
        ck = self.checkpoint
        if ck is None or not (ck / "index.json").exists():
            return None
        try:
            store = SubmapStore.open(ck, feature_dim=self.params.feature_dim, **kw)
            store.verify_files()         # a file cut short would fail later, mid-mission, on every restart
            extras = read_extras(ck)
        except (MapFormatError, OSError, ValueError) as e:
            aside = ck.with_name(f"{ck.name}.bad-{int(time.time())}")
            ck.rename(aside)
            self.log.warning("mapper: checkpoint %s unreadable (%s); kept aside as %s, starting empty", ck, e, aside)
            return None
        self.coverage.restore(extras)
        st = store.stats()
        self.log.info("mapper: restored from checkpoint %s: %d submaps, %d Gaussians, coverage %s (stamp %s)",
                      ck, st["submaps_total"], st["num_gaussians"], "yes" if extras else "no",
                      store.meta.get("checkpoint_stamp", "?"))
        return store

    def _maybe_checkpoint(self, stamp: int) -> None:
        p = self.params
        if self.checkpoint is None or (self._last_checkpoint_ns is not None and
                                       stamp - self._last_checkpoint_ns < p.checkpoint_every_s * 1e9):
            return
        self._last_checkpoint_ns = stamp
        self.save(self.checkpoint, {"checkpoint_stamp": int(stamp)})

    def _integrate_coverage(self, kf) -> None:
        s = max(1, self.params.coverage_stride)
        cam = kf.cam
        pw = backproject(kf.depth.cpu().numpy(), cam.fx, cam.fy, cam.cx, cam.cy, kf.T_wc[:3, :3], kf.T_wc[:3, 3], s)
        self.coverage.integrate(pw, kf.T_wc[:3, 3])

    def _send_summary(self, sid: int) -> None:
        store = self.mapper.store
        s = store.submaps[sid]
        sm = store.summary(sid, self.params.summary_samples, self.params.seed)
        self.send("submap_summary", SubmapSummary(
            header=self.ctx.header("world"), submap_id=sid, anchor=_pose(s.anchor),
            positions=NDArray.of(sm["positions"]), features=NDArray.of(sm["features"].astype(np.float16)),
            sigma=NDArray.of(sm["sigma"].astype(np.float32)), opacity=NDArray.of(sm["opacity"].astype(np.float32)),
            num_gaussians=int(sm["count"])))

    def _send_local_map(self, kf) -> None:
        store = self.mapper.store
        g, _ = store.world_gaussians()
        n = len(g)
        if n > self.params.local_map_max:
            rng = np.random.default_rng(self.params.seed + self.updates)
            idx = torch.from_numpy(np.sort(rng.choice(n, self.params.local_map_max, replace=False))).to(g.device)
            g = g.subset(idx)
        g = g.to("cpu")
        colors = (g.colors.clamp(0, 1) * 255).round().to(torch.uint8)
        self.send("local_map", LocalMap(
            header=self.ctx.header("world", kf.stamp), positions=NDArray.of(g.means.numpy().astype(np.float32)),
            sigma=NDArray.of(g.sigma().numpy().astype(np.float32)), opacity=NDArray.of(g.opacity().numpy().astype(np.float32)),
            features=NDArray.of(g.features.numpy().astype(np.float16)), colors=NDArray.of(colors.numpy()),
            submap_ids=store.local_ids(), robot=[float(c) for c in kf.position]))

    def _send_coverage(self, stamp: int) -> None:
        c = self.coverage
        self.send("coverage", Coverage(header=self.ctx.header("world", stamp), origin=[float(c.origin[0]), float(c.origin[1])],
                                       resolution=c.res, grid=NDArray.of(c.grid())))

    # ------------------------------------------------------------------ persistence
    def save(self, directory: str | Path, more: dict | None = None) -> Path:
        """Save the whole map (with the coverage grid and, if known, the task's PCA basis); into a
        directory it saved before, only the submaps changed since are written again."""
        meta = {"mapper": self.mapper.config_dict(), **(more or {})}
        extras = self.coverage.state()
        c = self.last_cam
        if c is not None:
            meta["camera"] = {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "width": c.width, "height": c.height}
        if self.task is not None:
            t = self.task
            meta["task"] = {"text": t.text, "backend": t.backend, "privileged": t.privileged}
            extras |= {"task_embedding": np.array(t.embedding.array()), "task_negatives": np.array(t.negatives.array()),
                       "pca_mean": np.array(t.pca_mean.array()), "pca_components": np.array(t.pca_components.array())}
        return self.mapper.store.save(directory, meta, extras)

    def teardown(self) -> None:
        if getattr(self, "mapper", None) is None:
            return
        if self.params.save_map_on_exit:
            out = self.save(self.params.save_map_on_exit)
            self.log.info("mapper: saved map to %s", out)
        self.mapper.store.close()
