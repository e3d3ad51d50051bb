"""Clusterer operator: submap summaries -> metric-semantic trees -> task-scored region graph;
local map -> task relevance on a 2-D grid.

Inputs: ``submap_summary`` (SubmapSummary, fifo), ``task`` (TaskEmbedding, latched),
``local_map`` (LocalMap). Outputs: ``region_graph`` (RegionGraph, re-published whenever a
submap is (re)clustered or the task changes; before any task all scores are 0) and
``local_relevance`` (LocalRelevance, stamped with its local map's stamp, only once a task is
known; a new task re-scores the last local map at once).
"""
from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from atlas_flow.messages import NDArray
from atlas_flow.operator import Operator
from operators.common.relevance import MODES, ClassCap, TaskSpace
from operators.msgs import LocalMap, LocalRelevance, RegionGraph, SubmapSummary, TaskEmbedding

from . import summaries
from .grid import GridFeatures, bin_features, score_grid
from .regiongraph import ID_STRIDE, NodeCache, build_region_graph
from .scoring import Forest, compact_task_space
from .tree import METHODS, TreeParams, build_tree


class Clusterer(Operator):
    class Params(TreeParams, frozen=True, forbid_unknown_fields=True):
        """The tree's settings (:class:`~operators.clusterer.tree.TreeParams`) and the operator's own."""

        adjacency_distance: float = 5.0  # submaps adjacent when anchors are closer (m)
        grid_resolution: float = 0.1     # local relevance grid cell (m)
        z_min: float = 0.05              # height band of the local grid (world z up, floor 0)
        z_max: float = 2.0
        grid_radius: float = 15.0        # ignore local-map Gaussians farther (xy) from the robot; 0 = off
        mode: str = "calibrated"         # relevance mode (operators.common.relevance): on the calibrated
                                         # scale (1 = the task itself) targets and associations separate
                                         # (cushions 0.82 / couch 0.75 / chair 0.6 / floor 0.2); pairwise
                                         # saturates (couch 0.95 vs cushion 0.97) and lifts floors to 0.66
                                         # for "find a bed" — the planner's thresholds are on this scale
        class_cap: float | None = None   # with a task vocabulary: a leaf or grid cell nearest a class the task
                                         # does not name (own relevance below this) scores at most that class's
                                         # own relevance (common/relevance.py ClassCap); None: off. The outdoor
                                         # graphs: 0.76, the planner's target tier (a street read as a parking lot)
        publish_features: bool = True    # mean compressed feature per region node
        threads: int = 1                 # BLAS threads of this process (0 = library default);
                                         # more threads on a busy CPU made re-scoring 10x slower
        store: str = "auto"              # auto: keep every submap's newest summary under <run dir>/
                                         # clusterer-summaries (a restarted clusterer rebuilds from it); "": off

    inputs = {"submap_summary": SubmapSummary, "task": TaskEmbedding, "local_map": LocalMap}
    outputs = {"region_graph": RegionGraph, "local_relevance": LocalRelevance}
    latched = {"region_graph"}        # a late or restarted planner gets the current graph

    def setup(self) -> None:
        p = self.params
        self.tree_params: TreeParams = p
        self.tree_params.validate()
        if p.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {p.mode!r}")
        if p.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {p.method!r}")
        if 1 + (p.max_depth - 1) * p.max_leaves > ID_STRIDE:
            raise ValueError(f"a tree of depth {p.max_depth} with {p.max_leaves} leaves may exceed "
                             f"{ID_STRIDE} nodes, the per-submap id range")
        if p.grid_resolution <= 0 or p.z_min >= p.z_max:
            raise ValueError("grid_resolution must be > 0 and z_min < z_max")
        self.forest = Forest(p.mode)
        self.caches: dict[int, NodeCache] = {}
        self.anchors: dict[int, np.ndarray] = {}
        self.task_text = ""
        self.task_full: TaskSpace | None = None     # uncompacted, for dimension checks
        self.task_compact: TaskSpace | None = None
        self.cap: ClassCap | None = None
        self.grid: GridFeatures | None = None
        self.grid_stamp = 0
        self._limits = threadpool_limits(p.threads) if p.threads > 0 else None
        self.store = summaries.store_dir(p.store)
        self._restore()

    def _restore(self) -> None:
        """A restarted process: rebuild the trees of every submap the previous one had seen."""
        if self.store is None:
            return
        stored, bad = summaries.load(self.store)
        for line in bad:
            self.log.warning("clusterer: stored summary %s; skipped (moved aside)", line)
        for msg in stored:
            self._on_submap(msg, keep=False, publish=False)
        if stored:
            self.log.info("clusterer: restored %d submap summaries from %s (%d region trees)", len(stored),
                          self.store, len(self.caches))

    def teardown(self) -> None:
        if getattr(self, "_limits", None) is not None:
            self._limits.restore_original_limits()
            self._limits = None

    # ------------------------------------------------------------------ inputs
    def on_input(self, name: str, msg) -> None:
        if name == "submap_summary":
            self._on_submap(msg)
        elif name == "task":
            self._on_task(msg)
        elif name == "local_map":
            self._on_local_map(msg)

    def _on_submap(self, msg: SubmapSummary, keep: bool = True, publish: bool = True) -> None:
        pos = msg.positions.array()
        feat = msg.features.array()
        if self.task_full is not None and feat.ndim == 2 and feat.shape[1] != self.task_full.components.shape[0]:
            self.log.error("submap %d: feature dim %d does not match the task's PCA dim %d; dropped",
                           msg.submap_id, feat.shape[1], self.task_full.components.shape[0])
            return
        t0 = time.perf_counter()
        try:
            tree = build_tree(pos, feat, self.tree_params, submap_id=msg.submap_id)
            self.forest.put(tree)
        except ValueError as e:
            self.log.error("submap %d: cannot cluster: %s", msg.submap_id, e)
            return
        self.caches[msg.submap_id] = NodeCache(tree, self.params.publish_features)
        self.anchors[msg.submap_id] = np.asarray(msg.anchor.t, np.float64)
        self.log.debug("submap %d: %d samples -> %d nodes in %.3f s", msg.submap_id,
                       tree.sample_index.size, tree.size, time.perf_counter() - t0)
        if keep and self.store is not None:
            try:
                summaries.save(self.store, msg)
            except OSError as e:
                self.log.warning("clusterer: cannot store the summary of submap %d: %s", msg.submap_id, e)
        if publish:
            self._publish_graph()

    def _on_task(self, msg: TaskEmbedding) -> None:
        try:
            full = TaskSpace.from_msg(msg)
            if full.components.ndim != 2 or full.components.shape[1] != full.embedding.shape[0]:
                raise ValueError(f"pca_components {full.components.shape} do not match embedding "
                                 f"dim {full.embedding.shape[0]}")
            dims = {t.feature.shape[1] for t in self.forest.trees.values()}
            if dims and dims != {full.components.shape[0]}:
                raise ValueError(f"task PCA dim {full.components.shape[0]} differs from the map's {sorted(dims)}")
            compact = compact_task_space(full)
        except ValueError as e:
            self.log.error("task %r ignored: %s", msg.text, e)
            return
        self.task_full, self.task_compact, self.task_text = full, compact, msg.text
        cap = self.params.class_cap
        self.cap = ClassCap.of(full, cap) if cap is not None and full.vocabulary is not None else None
        self.forest.set_task(compact, compact=False, cap=self.cap)
        self._publish_graph()
        if self.grid is not None:
            self._publish_relevance()

    def _on_local_map(self, msg: LocalMap) -> None:
        robot = msg.robot[:2] if len(msg.robot) >= 2 else None
        try:
            self.grid = bin_features(msg.positions.array(), msg.features.array(), msg.opacity.array(),
                                     resolution=self.params.grid_resolution,
                                     z_band=(self.params.z_min, self.params.z_max),
                                     center=robot, radius=self.params.grid_radius)
        except ValueError as e:
            self.log.error("local map ignored: %s", e)
            return
        self.grid_stamp = msg.header.stamp
        if self.task_compact is not None:
            self._publish_relevance()

    # ------------------------------------------------------------------ outputs
    def _publish_graph(self) -> None:
        msg = build_region_graph(self.forest, self.caches, self.anchors, self.params.adjacency_distance,
                                 self.task_text, self.ctx.header(frame_id="world"))
        self.send("region_graph", msg)

    def _publish_relevance(self) -> None:
        assert self.grid is not None and self.task_compact is not None
        if self.grid.features.shape[1] not in (0, self.task_compact.components.shape[0]):
            self.log.error("local map feature dim %d does not match the task's PCA dim %d",
                           self.grid.features.shape[1], self.task_compact.components.shape[0])
            return
        score = score_grid(self.grid, self.task_compact, self.params.mode, self.cap)
        self.send("local_relevance", LocalRelevance(
            header=self.ctx.header(frame_id="world", stamp=self.grid_stamp),
            origin=list(self.grid.origin), resolution=self.grid.resolution,
            score=NDArray.of(score), task=self.task_text))
