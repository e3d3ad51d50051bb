"""``atlas-flow collision-radius``: the paper's r* for given map statistics (bisection)."""
from __future__ import annotations

import argparse

from atlas_flow.cli_common import plugin_main

from .collision import collision_radius, union_bound


def _count(s: str) -> int:
    v = float(s)                       # accepts 1e6
    if v != int(v):
        raise argparse.ArgumentTypeError(f"must be a whole number, got {s}")
    return int(v)


def _positive(kind):
    def conv(s: str):
        try:
            v = kind(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {s}") from None
        if not v > 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {s}")
        return v
    return conv


def cmd_collision_radius(args: argparse.Namespace) -> int:
    from .local_operator import LocalPlanner

    d = LocalPlanner.Params()              # the collision model the graphs run, unless given
    args.rho = d.rho if args.rho is None else args.rho
    args.c = d.c if args.c is None else args.c
    args.delta = d.delta if args.delta is None else args.delta
    try:
        r = collision_radius(args.n, args.rho, args.r0, args.c, args.sigma_avg, args.delta)
    except ValueError as e:
        print(f"collision-radius: {e}")
        return 2
    bound = union_bound(r, args.n, args.rho, args.r0, args.c, args.sigma_avg)
    if args.verbose:
        print(f"n={args.n} rho={args.rho}/m^3 r0={args.r0} m c={args.c} sigma_avg={args.sigma_avg} m "
              f"delta={args.delta}: union bound at r* = {bound:.3g}")
    print(f"{r:.4f}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("collision-radius",
                       help="smallest r* whose union bound over farther Gaussians is <= delta",
                       description="Bisection on (n - 4/3 pi r^3 rho) P(|Z - r/s| <= c r0/s) <= delta, "
                                   "s^2 = sigma_avg^2 + r0^2 (ATLAS paper). Prints r* in metres on the last line.")
    p.add_argument("--n", type=_positive(_count), required=True, help="number of Gaussians in the map")
    p.add_argument("--rho", type=_positive(float), default=None, help="Gaussian density per m^3 (the local planner's rho)")
    p.add_argument("--r0", type=_positive(float), default=0.7, help="robot radius in metres (0.7)")
    p.add_argument("--c", type=_positive(float), default=None, help="inflation factor (the local planner's c)")
    p.add_argument("--sigma-avg", type=float, default=0.05, help="mean Gaussian std in metres (0.05)")
    p.add_argument("--delta", type=float, default=None, help="collision probability tolerance (the local planner's delta)")
    p.add_argument("-v", "--verbose", action="store_true", help="also print the inputs and the bound")
    p.set_defaults(func=cmd_collision_radius)


def main(argv: list[str] | None = None) -> int:
    return plugin_main(register, argv)


if __name__ == "__main__":
    raise SystemExit(main())
