"""Benchmark of the clusterer: clustering time and quality, re-scoring time, local grid time.

    .venv/bin/python tools/bench_clusterer.py [--json OUT] [--sklearn] [--quick]

- cluster: one submap of ``--samples`` Gaussians (synthetic room patch: floor, walls, boxes,
  2 % floaters), the default micro-cluster method against the dense point-level average
  linkage (scipy ``pdist`` + ``linkage``) and, with ``--sklearn``, scikit-learn's
  ``AgglomerativeClustering`` on the precomputed matrix.
- quality of the micro tree against the dense tree on the same samples: adjusted Rand index of
  the leaf cut and of the region cut, cophenetic correlation of both trees with the true
  metric-semantic distances (200 k sampled pairs), purity of the leaves against the scene's
  ground-truth instances (floaters excluded) and the number of tiny leaves (< 3 samples). As a
  noise floor, the dense tree is compared with itself on a *different* random sample of the
  same scene (on the shared Gaussians): cut agreement cannot be expected above that.
- rescore: a forest of ``--submaps`` trees (a few clustered submaps, replicated with shifted
  ids) re-scored for a new task; plus the time to build the RegionGraph message and its size.
- grid: local-map relevance of ``--local`` Gaussians on a 0.1 m grid.

``--json OUT`` writes ``cluster_s`` (median micro clustering time, s) and ``rescore_ms``
(median re-scoring time, ms) with the other numbers.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import replace

import msgspec
import numpy as np
from scipy.cluster.hierarchy import cophenet
from scipy.spatial.distance import squareform
from sklearn.metrics import adjusted_rand_score
from threadpoolctl import threadpool_limits

from atlas_flow.messages import Header, encode
from operators.clusterer.grid import bin_features, score_grid
from operators.clusterer.micro import unit_rows
from operators.clusterer.regiongraph import NodeCache, build_region_graph
from operators.clusterer.scoring import Forest, compact_task_space
from operators.testing.submaps import SynthWorld, synthetic_submap
from operators.clusterer.tree import Tree, TreeParams, build_tree, dendrogram, sample_indices


def timed(fn, repeat: int) -> tuple[float, object]:
    ts, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def level_labels(tree: Tree, level: int) -> np.ndarray:
    """Node at ``level`` of each sample."""
    node = tree.sample_leaf.astype(np.int64)
    while np.any(tree.level[node] > level):
        node = np.where(tree.level[node] > level, tree.parent[node], node)
    return node


def purity(labels: np.ndarray, truth: np.ndarray) -> float:
    keep = truth >= 0
    lab, tr = labels[keep], truth[keep]
    total = 0
    for v in np.unique(lab):
        total += np.bincount(tr[lab == v]).max()
    return total / max(lab.size, 1)


def cophenetic_quality(pos: np.ndarray, feat: np.ndarray, lam: float, z_exact: np.ndarray,
                       z_micro: np.ndarray, unit_of: np.ndarray, pairs: int, seed: int) -> dict:
    n = pos.shape[0]
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, pairs)
    j = rng.integers(0, n, pairs)
    keep = i != j
    i, j = np.minimum(i[keep], j[keep]), np.maximum(i[keep], j[keep])
    u = unit_rows(feat)
    d = np.linalg.norm(pos[i] - pos[j], axis=1) + lam * (1.0 - np.einsum("ij,ij->i", u[i], u[j]))
    cidx = n * i - i * (i + 1) // 2 + (j - i - 1)
    c_exact = cophenet(z_exact)[cidx]
    cm = squareform(cophenet(z_micro)) if z_micro.shape[0] else np.zeros((1, 1))
    c_micro = cm[unit_of[i], unit_of[j]]
    return {
        "cpcc_exact": float(np.corrcoef(d, c_exact)[0, 1]),
        "cpcc_micro": float(np.corrcoef(d, c_micro)[0, 1]),
        "coph_corr_micro_vs_exact": float(np.corrcoef(c_exact, c_micro)[0, 1]),
    }


def bench_cluster(args, world: SynthWorld) -> dict:
    params = TreeParams(samples=args.samples, lambda_sem=args.lam)
    exact = msgspec.structs.replace(params, method="exact")
    subs = [synthetic_submap(world, n=int(args.samples * 1.4), seed=s) for s in range(args.seeds)]
    micro_t = [timed(lambda s=s: build_tree(s.positions, s.features, params), args.repeat)[0] for s in subs]
    exact_t = [timed(lambda s=s: build_tree(s.positions, s.features, exact), 1)[0] for s in subs]
    out = {"cluster_s": statistics.median(micro_t), "exact_s": statistics.median(exact_t)}
    if args.sklearn:
        from scipy.spatial.distance import pdist
        from sklearn.cluster import AgglomerativeClustering
        s = subs[0]
        idx = sample_indices(len(s.positions), args.samples, 0)
        p, u = s.positions[idx].astype(np.float64), unit_rows(s.features[idx])

        def sk():
            d = squareform(pdist(p) + args.lam * 0.5 * pdist(u, "sqeuclidean"))
            return AgglomerativeClustering(n_clusters=params.max_leaves, metric="precomputed",
                                           linkage="average").fit(d)
        out["sklearn_s"] = timed(sk, 1)[0]
    q: dict[str, list[float]] = {}
    # the absorption of tiny groups changes the tree on purpose (no floater leaves); the
    # variant without it isolates the approximation error of the micro-cluster formulation
    raw = msgspec.structs.replace(params, min_unit_samples=1)
    for k, s in enumerate(subs):
        tm = build_tree(s.positions, s.features, params)
        tr = build_tree(s.positions, s.features, raw)
        te = build_tree(s.positions, s.features, exact)
        te2 = build_tree(s.positions, s.features, msgspec.structs.replace(exact, seed=params.seed + 1000))
        truth = s.instance[te.sample_index]
        _, ia, ib = np.intersect1d(te.sample_index, te2.sample_index, return_indices=True)
        pos = s.positions[te.sample_index].astype(np.float64)
        feat = s.features[te.sample_index].astype(np.float32)
        centred = pos - pos.mean(axis=0)
        z_e, _ = dendrogram(centred, unit_rows(feat), exact)
        row = {
            "floor_ari_leaves": adjusted_rand_score(level_labels(te, 2)[ia], level_labels(te2, 2)[ib]),
            "floor_ari_regions": adjusted_rand_score(level_labels(te, 1)[ia], level_labels(te2, 1)[ib]),
            "purity_exact": purity(level_labels(te, 2), truth),
            "tiny_leaves_exact": float(np.sum(te.count[te.leaves()] < 3)),
        }
        for name, tree, prm in (("micro", tm, params), ("raw", tr, raw)):
            z_m, unit_of = dendrogram(centred, unit_rows(feat), prm)
            cq = cophenetic_quality(centred, feat, args.lam, z_e, z_m, unit_of, args.pairs, k)
            row.update({
                f"ari_leaves_{name}": adjusted_rand_score(level_labels(te, 2), level_labels(tree, 2)),
                f"ari_regions_{name}": adjusted_rand_score(level_labels(te, 1), level_labels(tree, 1)),
                f"purity_{name}": purity(level_labels(tree, 2), truth),
                f"tiny_leaves_{name}": float(np.sum(tree.count[tree.leaves()] < 3)),
                f"cpcc_{name}": cq["cpcc_micro"],
                f"coph_corr_{name}_vs_exact": cq["coph_corr_micro_vs_exact"],
                "cpcc_exact": cq["cpcc_exact"],
            })
        for key, v in row.items():
            q.setdefault(key, []).append(float(v))
    out["quality"] = {k: statistics.mean(v) for k, v in q.items()}
    return out


def bench_rescore(args, world: SynthWorld) -> dict:
    params = TreeParams(samples=args.samples, lambda_sem=args.lam)
    base = [build_tree(s.positions, s.features, params)
            for s in (synthetic_submap(world, n=args.samples, seed=100 + k) for k in range(4))]
    forest = Forest("pairwise")
    caches, anchors = {}, {}
    for sid in range(args.submaps):
        t = base[sid % len(base)]
        shift = np.array([4.0 * (sid % 20), 4.0 * (sid // 20), 0.0], np.float32)
        t = replace(t, submap_id=sid, position=t.position + shift)
        forest.put(t)
        caches[sid] = NodeCache(t, True)
        anchors[sid] = shift.astype(np.float64)
    forest.set_task(world.task(2))                  # builds the stacked arrays once
    tasks = [compact_task_space(world.task(k)) for k in range(2, world.codes.shape[0])]
    ts = []
    for k in range(args.repeat * 4):
        t0 = time.perf_counter()
        forest.set_task(tasks[k % len(tasks)], compact=False)
        ts.append(time.perf_counter() - t0)
    tc = []
    for k in range(args.repeat):
        t0 = time.perf_counter()
        forest.set_task(world.task(2 + k % 3))
        tc.append(time.perf_counter() - t0)
    gt, msg = timed(lambda: build_region_graph(forest, caches, anchors, 5.0, "task", Header()), 3)
    et, data = timed(lambda: encode(msg), 3)
    return {"rescore_ms": 1e3 * statistics.median(ts), "rescore_with_compact_ms": 1e3 * statistics.median(tc),
            "leaves": int(sum(t.leaves().size for t in forest.trees.values())),
            "nodes": int(sum(t.size for t in forest.trees.values())),
            "graph_build_ms": 1e3 * gt, "graph_encode_ms": 1e3 * et, "graph_bytes": len(data)}


def bench_grid(args, world: SynthWorld) -> dict:
    rng = np.random.default_rng(7)
    n = args.local
    pos = np.c_[rng.uniform(-10, 10, (n, 2)), rng.uniform(0, 2.5, n)].astype(np.float32)
    feat = world.features(rng, rng.integers(0, world.codes.shape[0], n))
    op = rng.uniform(0.1, 1, n).astype(np.float32)
    task = compact_task_space(world.task(3))
    bt, grid = timed(lambda: bin_features(pos, feat, op, resolution=0.1, center=(0.0, 0.0), radius=15.0), args.repeat)
    st, _ = timed(lambda: score_grid(grid, task), args.repeat)
    return {"grid_bin_ms": 1e3 * bt, "grid_score_ms": 1e3 * st, "grid_cells": int(grid.cells.size),
            "grid_gaussians": n}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=5000)
    ap.add_argument("--lam", type=float, default=1.0)
    ap.add_argument("--submaps", type=int, default=379)
    ap.add_argument("--local", type=int, default=200_000)
    ap.add_argument("--seeds", type=int, default=3, help="synthetic submaps for timing and quality")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--pairs", type=int, default=200_000)
    ap.add_argument("--threads", type=int, default=1, help="BLAS threads (the operator's default)")
    ap.add_argument("--sklearn", action="store_true", help="also time sklearn on a precomputed matrix")
    ap.add_argument("--quick", action="store_true", help="1 seed, 2 repeats (a smoke run)")
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.repeat = 1, 2
    world = SynthWorld.make()
    with threadpool_limits(args.threads):
        res = {**bench_cluster(args, world), **bench_rescore(args, world), **bench_grid(args, world)}
    res["threads"] = args.threads
    qual = res.pop("quality")
    print(f"clustering one submap of {args.samples} samples (λ = {args.lam}), median over {args.seeds} scenes")
    print(f"  micro-cluster + weighted average linkage  {res['cluster_s']:8.3f} s")
    print(f"  dense average linkage (scipy)              {res['exact_s']:8.3f} s   "
          f"ratio {res['exact_s'] / res['cluster_s']:5.1f}x")
    if "sklearn_s" in res:
        print(f"  sklearn precomputed average                {res['sklearn_s']:8.3f} s   "
              f"ratio {res['sklearn_s'] / res['cluster_s']:5.1f}x")
    print("quality vs the dense tree (mean over scenes); 'raw' = micro without absorbing tiny groups")
    print(f"  {'':34s}{'micro':>8s}{'raw':>8s}{'dense':>8s}")
    print(f"  {'ARI leaf cut vs dense':34s}{qual['ari_leaves_micro']:8.3f}{qual['ari_leaves_raw']:8.3f}"
          f"{qual['floor_ari_leaves']:8.3f}  (dense: vs itself on another sample)")
    print(f"  {'ARI region cut vs dense':34s}{qual['ari_regions_micro']:8.3f}{qual['ari_regions_raw']:8.3f}"
          f"{qual['floor_ari_regions']:8.3f}")
    print(f"  {'cophenetic corr. with d':34s}{qual['cpcc_micro']:8.3f}{qual['cpcc_raw']:8.3f}{qual['cpcc_exact']:8.3f}")
    print(f"  {'cophenetic corr. with dense tree':34s}{qual['coph_corr_micro_vs_exact']:8.3f}"
          f"{qual['coph_corr_raw_vs_exact']:8.3f}{1.0:8.3f}")
    print(f"  {'leaf purity vs ground truth':34s}{qual['purity_micro']:8.3f}{qual['purity_raw']:8.3f}{qual['purity_exact']:8.3f}")
    print(f"  {'tiny leaves (<3 samples)':34s}{qual['tiny_leaves_micro']:8.1f}{qual['tiny_leaves_raw']:8.1f}"
          f"{qual['tiny_leaves_exact']:8.1f}")
    print(f"re-scoring {args.submaps} submaps ({res['nodes']} nodes, {res['leaves']} leaves) for a new task")
    print(f"  rescore {res['rescore_ms']:.2f} ms (with task compaction {res['rescore_with_compact_ms']:.2f} ms);"
          f" RegionGraph build {res['graph_build_ms']:.1f} ms, encode {res['graph_encode_ms']:.1f} ms,"
          f" {res['graph_bytes'] / 1e6:.1f} MB")
    print(f"local relevance grid, {res['grid_gaussians']} Gaussians -> {res['grid_cells']} cells:"
          f" bin {res['grid_bin_ms']:.1f} ms, score {res['grid_score_ms']:.1f} ms")
    res.update({f"quality_{k}": v for k, v in qual.items()})
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
