"""The sim CLI subcommands, called the way the atlas-flow entry point calls them."""
from __future__ import annotations

import argparse

import mujoco

from operators.sim import cli


def _parse(*argv):
    ap = argparse.ArgumentParser()
    cli.register(ap.add_subparsers())
    return ap.parse_args(argv)


def test_sim_world_exports_a_loadable_model(tmp_path, capsys):
    args = _parse("sim-world", "indoor", "--scale", "0.4", "--export", str(tmp_path / "w"))
    assert args.func(args) == 0
    assert '"kind": "indoor"' in capsys.readouterr().out
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "w" / "world.xml"))
    assert m.ngeom > 100


def test_sim_tasks_lists_finite_paths(capsys):
    args = _parse("sim-tasks", "--kind", "indoor", "--scale", "0.4")
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "find cushions" in out and "inf" not in out.split("find cushions")[1].splitlines()[0]
