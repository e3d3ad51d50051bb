"""CLI: ``atlas-flow map info|load|save|export`` and ``atlas-flow query``.

    atlas-flow map info DIR [--json]           index summary of a saved map
    atlas-flow map load DIR                    load every submap, check it, print statistics
    atlas-flow map save SRC DST                write SRC (a saved map or a mapper's disk_dir)
                                               as a self-contained map directory DST
    atlas-flow map export DIR OUT.ply          world-frame points with colour (for viewers)
    atlas-flow query "PROMPT" --map DIR [--render OUT.png] [--embedding E.npy] [--pca P.npz]
"""
from __future__ import annotations

import json
import sys

import numpy as np

from atlas_flow.cli_common import plugin_main


def _info(args) -> int:
    from .store import MapFormatError, read_index
    try:
        idx = read_index(args.dir)
    except MapFormatError as e:
        print(f"map info: {e}", file=sys.stderr)
        return 2
    subs = idx["submaps"]
    info = {"dir": args.dir, "submaps": len(subs), "gaussians": int(sum(s["count"] for s in subs)),
            "feature_dim": idx["feature_dim"], "submap_radius": idx.get("submap_radius"),
            "task": (idx.get("meta") or {}).get("task"),
            "anchors": [[round(v, 3) for v in np.array(s["anchor"]).reshape(4, 4)[:3, 3]] for s in subs]}
    if args.json:
        print(json.dumps(info, indent=1))
    else:
        print(f"{args.dir}: {info['submaps']} submaps, {info['gaussians']} Gaussians, feature dim {info['feature_dim']}")
        for s in subs:
            t = np.array(s["anchor"]).reshape(4, 4)[:3, 3]
            print(f"  submap {s['id']:4d}  {s['count']:8d} Gaussians  anchor ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f})"
                  f"  {len(s.get('keyframes', []))} views")
        if info["task"]:
            print(f"  task: {info['task'].get('text')!r} ({info['task'].get('backend')})")
    return 0


def _load(args) -> int:
    import torch
    from .store import MapFormatError, SubmapStore
    try:
        store = SubmapStore.open(args.dir)
        bad = 0
        for sid in sorted(store.submaps):
            g = store.load(sid)
            if not all(bool(torch.isfinite(t).all()) for t in g.tensors().values()):
                print(f"  submap {sid}: non-finite parameters", file=sys.stderr)
                bad += 1
        st = store.stats()
    except MapFormatError as e:
        print(f"map load: {e}", file=sys.stderr)
        return 2
    print(f"{args.dir}: loaded {st['submaps_total']} submaps, {st['num_gaussians']} Gaussians, "
          f"{st['device_bytes'] / 2**20:.1f} MiB")
    return 1 if bad else 0


def _save(args) -> int:
    from .store import MapFormatError, SubmapStore, read_extras
    try:
        store = SubmapStore.open(args.src)
        store.save(args.dst, store.meta, read_extras(args.src) or None)
    except MapFormatError as e:
        print(f"map save: {e}", file=sys.stderr)
        return 2
    print(f"saved {len(store.submaps)} submaps to {args.dst}")
    return 0


def _export(args) -> int:
    from .store import MapFormatError, SubmapStore
    try:
        store = SubmapStore.open(args.dir)
        g, _ = store.world_gaussians(sorted(store.submaps))
    except MapFormatError as e:
        print(f"map export: {e}", file=sys.stderr)
        return 2
    keep = g.opacity() >= args.min_opacity
    pos = g.means[keep].numpy().astype(np.float32)
    col = (g.colors[keep].clamp(0, 1) * 255).round().numpy().astype(np.uint8)
    with open(args.out, "wb") as f:
        f.write((f"ply\nformat binary_little_endian 1.0\nelement vertex {len(pos)}\n"
                 "property float x\nproperty float y\nproperty float z\n"
                 "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n").encode())
        rec = np.zeros(len(pos), dtype=[("p", "<f4", 3), ("c", "u1", 3)])
        rec["p"], rec["c"] = pos, col
        f.write(rec.tobytes())
    print(f"wrote {len(pos)} points to {args.out}")
    return 0


def _query(args) -> int:
    from .query import QueryError, query_map
    from .store import MapFormatError
    emb = np.load(args.embedding) if args.embedding else None
    try:
        res = query_map(args.map, args.prompt, args.render, embedding=emb, pca=args.pca, mode=args.mode,
                        width=args.width, height=args.height)
    except (QueryError, MapFormatError) as e:
        print(f"query: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        c = res["centroid"]
        print(f"{res['prompt']!r}: submap {res['submap_id']} (score {res['score']:.3f}), "
              f"region centre ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f})" + (f", view -> {res['render']}" if res.get("render") else ""))
    return 0


def register(sub) -> None:
    """Add ``map`` and ``query`` to an argparse sub-parsers action."""
    mp = sub.add_parser("map", help="inspect, check, copy or export a saved Gaussian map")
    ms = mp.add_subparsers(dest="map_command", required=True)
    p = ms.add_parser("info", help="summary of a map directory")
    p.add_argument("dir")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_info)
    p = ms.add_parser("load", help="load every submap and check it")
    p.add_argument("dir")
    p.set_defaults(func=_load)
    p = ms.add_parser("save", help="write a map (or a mapper's disk cache) as a self-contained map directory")
    p.add_argument("src")
    p.add_argument("dst")
    p.set_defaults(func=_save)
    p = ms.add_parser("export", help="world-frame coloured points as PLY")
    p.add_argument("dir")
    p.add_argument("out")
    p.add_argument("--min-opacity", type=float, default=0.1)
    p.set_defaults(func=_export)
    q = sub.add_parser("query", help="find the region of a map most relevant to a prompt and render it")
    q.add_argument("prompt")
    q.add_argument("--map", required=True, help="map directory")
    q.add_argument("--render", help="write the view (colour | relevance overlay) to this PNG")
    q.add_argument("--embedding", help="D-dim prompt embedding (.npy) instead of the bundled text encoder")
    q.add_argument("--pca", help=".npz with mean, components[, negatives] if the map has no task space")
    q.add_argument("--mode", default="pairwise", choices=("pairwise", "cosine"))
    q.add_argument("--width", type=int, default=640)
    q.add_argument("--height", type=int, default=480)
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=_query)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m operators.mapper.cli ...``); ``atlas-flow map`` is the same."""
    return plugin_main(register, argv)


if __name__ == "__main__":
    sys.exit(main())
