"""``atlas-flow relevance``: how relevant every sim class is to a task prompt.

    atlas-flow relevance "find cushions" --backend sim-labels --json
    atlas-flow relevance --catalogue            # the measurement behind the default mode
"""
from __future__ import annotations

import argparse
import json
import sys

from atlas_flow.cli_common import plugin_main


def register(sub) -> None:
    p = sub.add_parser("relevance", help="relevance of each sim class to a task prompt",
                       description="Score every simulator class against a task prompt through the "
                                   "encoder pipeline (description -> embedding -> PCA -> relevance).")
    p.add_argument("prompt", nargs="?", default="", help='task prompt, e.g. "find cushions"')
    p.add_argument("--backend", default="sim-labels", help="feature backend (sim-labels)")
    p.add_argument("--classes", default="", help="comma-separated class names (default: all sim classes)")
    p.add_argument("--world", choices=["all", "indoor", "outdoor"], default="all",
                   help="restrict to one world's classes")
    p.add_argument("--mode", choices=["cosine", "pairwise"], default=None, help="relevance mode (default: the shared default)")
    p.add_argument("--temperature", type=float, default=None, help="pairwise temperature")
    p.add_argument("--pca", default="", help="PCA basis .npz (default: the shipped one)")
    p.add_argument("--dim", type=int, default=None, help="compressed dimension (default: the encoder's pca.dim)")
    p.add_argument("--json", action="store_true", help="print a JSON object {class: score}")
    p.add_argument("--catalogue", action="store_true",
                   help="rank the task catalogue and held-out prompts under each mode and print the table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.backend != "sim-labels":
        print(f"relevance: class scores need the sim-labels backend (got {args.backend!r}): the "
              "CLIP backends score images, not class names", file=sys.stderr)
        return 2
    from operators.common.relevance import DEFAULT_MODE, DEFAULT_TEMPERATURE

    from . import vocabulary as V
    from .tasks import class_relevance
    from .operator import PCAParams
    mode = args.mode or DEFAULT_MODE
    if args.dim is None:
        args.dim = PCAParams().dim
    temperature = DEFAULT_TEMPERATURE if args.temperature is None else args.temperature
    if args.catalogue:
        return _catalogue(args.json)
    if not args.prompt.strip():
        print("relevance: give a prompt (or --catalogue)", file=sys.stderr)
        return 2
    if args.classes:
        classes = tuple(c.strip() for c in args.classes.split(",") if c.strip())
    else:
        classes = {"all": V.SIM_CLASSES, "indoor": V.INDOOR_CLASSES, "outdoor": V.OUTDOOR_CLASSES}[args.world]
    try:
        scores = class_relevance(args.prompt, classes, mode, temperature, args.pca, args.dim)
    except (FileNotFoundError, ValueError) as e:
        print(f"relevance: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({c: round(s, 6) for c, s in scores.items()}))
    else:
        print(f"{args.prompt!r}  ({args.backend}, {mode}{f', τ={temperature:g}' if mode == 'pairwise' else ''}, "
              f"{args.dim}-d)")
        for c in sorted(scores, key=scores.get, reverse=True):
            print(f"  {scores[c]:7.4f}  {c}")
    return 0


def _catalogue(as_json: bool) -> int:
    from . import evaluate as E
    from operators.common.relevance import DEFAULT_MODE, DEFAULT_TEMPERATURE
    out = {}
    for name, prompts in (("catalogue", E.CATALOGUE), ("held-out", E.HELD_OUT)):
        for scope in (False, True):
            key = f"{name} / {'all classes' if scope else 'world classes'}"
            out[key] = E.compare(prompts=prompts, all_classes=scope)
    rankings = {r.prompt: {"world": r.world, "targets": list(r.targets), "correct": r.correct,
                           "top3": [[c, round(r.scores[c], 4)] for c in r.order[:3]]}
                for r in E.rank({**E.CATALOGUE, **E.HELD_OUT}, DEFAULT_MODE, DEFAULT_TEMPERATURE)}
    if as_json:
        print(json.dumps({"summary": out, "rankings": rankings}, indent=1))
        return 0
    for key, rows in out.items():
        print(key)
        print(f"  {'mode':<9}{'τ':>6}{'top1':>7}{'AUC':>7}{'gap':>8}{'thresh':>8}{'bal.acc':>8}")
        for r in rows:
            t = "" if r["temperature"] is None else f"{r['temperature']:g}"
            print(f"  {r['mode']:<9}{t:>6}{r['top1']:7.3f}{r['pooled_auc']:7.3f}{r['mean_gap']:8.3f}"
                  f"{r['threshold']:8.3f}{r['balanced_accuracy']:8.3f}")
    print(f"rankings ({DEFAULT_MODE}, in each prompt's world)")
    for prompt, r in rankings.items():
        top = ", ".join(f"{c} {s:.3f}" for c, s in r["top3"])
        print(f"  {'ok ' if r['correct'] else 'MISS'} {prompt:<40} {top}")
    return 0


def main(argv: list[str] | None = None) -> int:
    return plugin_main(register, argv)


if __name__ == "__main__":
    sys.exit(main())
