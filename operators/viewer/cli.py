"""``atlas-flow view FILE.mcap -o FILE.rrd``: convert a recording for the Rerun viewer."""
from __future__ import annotations

import argparse
import os
import sys
from typing import Any


def cmd_view(args: argparse.Namespace) -> int:
    from atlas_flow.mcapio import McapFormatError

    from .convert import convert_mcap

    if not os.path.exists(args.file):
        print(f"view: no such file {args.file}", file=sys.stderr)
        return 2
    out = args.output or os.path.splitext(args.file)[0] + ".rrd"
    try:
        counts = convert_mcap(args.file, out, topics=args.topics, max_points=args.max_points,
                              image_every=args.image_every, spawn=args.spawn)
    except (OSError, McapFormatError) as e:
        print(f"view: {e}", file=sys.stderr)
        return 2
    drawn = {k: v for k, v in counts.items() if k != "skipped"}
    print(f"wrote {out}: " + (", ".join(f"{k} {v}" for k, v in sorted(drawn.items())) or "nothing drawable")
          + f"; {counts['skipped']} messages not drawn")
    return 0 if drawn else 1


def register(sub: Any) -> None:
    p = sub.add_parser("view", help="convert an MCAP recording to a Rerun .rrd (and optionally show it)")
    p.add_argument("file")
    p.add_argument("-o", "--output", help="output .rrd (default: next to the input)")
    p.add_argument("--topics", nargs="+", metavar="PATTERN", help="node/output globs to draw (default all)")
    p.add_argument("--max-points", type=int, default=20000, help="Gaussians drawn per map update")
    p.add_argument("--image-every", type=int, default=1, help="log every n-th camera frame")
    p.add_argument("--spawn", action="store_true", help="also stream to a newly spawned viewer")
    p.set_defaults(func=cmd_view)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="atlas-flow")
    sub = ap.add_subparsers(dest="command", required=True)
    register(sub)
    args = ap.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
