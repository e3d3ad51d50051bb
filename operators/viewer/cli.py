"""``atlas-flow view FILE.mcap -o FILE.rrd``: convert a recording for the Rerun viewer;
``atlas-flow view FILE.{mcap,rrd} --screenshot OUT.png``: a picture of its last frame."""
from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from atlas_flow.cli_common import plugin_main


def cmd_view(args: argparse.Namespace) -> int:
    from atlas_flow.mcapio import McapFormatError

    from .convert import convert_mcap

    if not os.path.exists(args.file):
        print(f"view: no such file {args.file}", file=sys.stderr)
        return 2
    if args.file.endswith(".rrd"):
        return _show_rrd(args.file, args.screenshot)
    out = args.output or os.path.splitext(args.file)[0] + ".rrd"
    notes: list[str] = []
    try:
        counts = convert_mcap(args.file, out, topics=args.topics, max_points=args.max_points,
                              image_every=args.image_every, spawn=args.spawn, notes=notes)
    except (OSError, McapFormatError) as e:
        print(f"view: {e}", file=sys.stderr)
        return 2
    drawn = {k: v for k, v in counts.items() if k != "skipped"}
    print(f"wrote {out}: " + (", ".join(f"{k} {v}" for k, v in sorted(drawn.items())) or "nothing drawable")
          + f"; {counts['skipped']} messages not drawn")
    for n in notes:
        print(n)
    if drawn and args.screenshot:
        return _show_rrd(out, args.screenshot)
    return 0 if drawn else 1


def _show_rrd(path: str, png: str | None) -> int:
    """An .rrd: check that this Rerun can read it, then screenshot it (or say how to open it)."""
    import rerun as rr

    from .screenshot import rrd_version, screenshot

    wrote = rrd_version(path)
    ours = ".".join(rr.__version__.split(".")[:2])
    if wrote is None:
        print(f"view: {path} is not a Rerun recording (.rrd header missing)", file=sys.stderr)
        return 2
    if ".".join(wrote.split(".")[:2]) != ours:
        print(f"view: {path} was written by Rerun {wrote}, this environment has Rerun {rr.__version__}, which may not "
              f"read it: convert the run's MCAP again (atlas-flow view RUN/mission.mcap -o {path})", file=sys.stderr)
        return 2
    if not png:
        print(f"open it with: rerun {path}")
        return 0
    try:
        screenshot(path, png)
    except Exception as e:   # the viewer is an outside program: say what failed, in one line
        print(f"view: screenshot failed: {type(e).__name__}: {e} (no display? run under xvfb-run -a)", file=sys.stderr)
        return 1
    print(f"wrote {png} (the last frame of {path})")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("view", help="convert an MCAP recording to a Rerun .rrd; screenshot a recording's last frame")
    p.add_argument("file")
    p.add_argument("-o", "--output", help="output .rrd (default: next to the input)")
    p.add_argument("--topics", nargs="+", metavar="PATTERN", help="node/output globs to draw (default all)")
    p.add_argument("--max-points", type=int, default=20000, help="Gaussians drawn per map update")
    p.add_argument("--image-every", type=int, default=1, help="log every n-th camera frame")
    p.add_argument("--spawn", action="store_true", help="also stream to a newly spawned viewer")
    p.add_argument("--screenshot", metavar="PNG", help="save a picture of the last frame (headless: under xvfb-run -a)")
    p.set_defaults(func=cmd_view)


def main(argv: list[str] | None = None) -> int:
    return plugin_main(register, argv)


if __name__ == "__main__":
    sys.exit(main())
