"""``atlas-flow sim-world`` (describe or export a generated world) and ``atlas-flow sim-tasks``
(the task catalogue with ground-truth shortest paths from the world's start)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def cmd_world(args: argparse.Namespace) -> int:
    from .world import generate

    try:
        world = generate(args.kind, args.seed, args.scale)
    except ValueError as e:
        print(f"sim-world: {e}")
        return 2
    print(json.dumps(world.summary(), indent=2, default=str))
    if args.export:
        out = Path(args.export)
        out.mkdir(parents=True, exist_ok=True)
        (out / "world.xml").write_text(world.xml)
        for name, data in world.assets.items():
            (out / name).write_bytes(data)
        print(f"wrote {out / 'world.xml'} and {len(world.assets)} textures (open with: python -m mujoco.viewer "
              f"--mjcf={out / 'world.xml'})")
    return 0


def cmd_tasks(args: argparse.Namespace) -> int:
    from . import groundtruth as gt
    from .core import SimConfig
    from .world import generate

    if args.robot_radius is None:
        args.robot_radius = SimConfig().robot_radius
    worlds = {}
    rows = []
    for task in gt.TASKS:
        for kind in task.worlds:
            if args.kind and kind != args.kind:
                continue
            w = worlds.get(kind) or worlds.setdefault(kind, generate(kind, args.seed, args.scale))
            try:   # SP into the task's target region (its radius, line of sight), as missions score it
                sp = gt.region_shortest_path(w, w.start[:2], gt.target_region(w, task.prompt, args.robot_radius)).length
            except ValueError:
                sp = float("inf")
            rows.append((kind, task.prompt, ", ".join(task.targets), sp))
    for kind, prompt, targets, sp in rows:
        print(f"{kind:8} {prompt:40} -> {targets:28} shortest path {sp:7.1f} m")
    return 0


def register(sub) -> None:
    p = sub.add_parser("sim-world", help="describe (and optionally export) a generated sim world")
    p.add_argument("kind", choices=["indoor", "outdoor"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--export", metavar="DIR", help="write world.xml and its textures to DIR")
    p.set_defaults(func=cmd_world)
    p = sub.add_parser("sim-tasks", help="the task catalogue with shortest paths from the world's start")
    p.add_argument("--kind", choices=["indoor", "outdoor"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--robot-radius", type=float, default=None, help="default: the sim's robot_radius")
    p.set_defaults(func=cmd_tasks)
