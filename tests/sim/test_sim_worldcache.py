"""The world cache serves exactly what the generator builds, keyed by the generator's source,
and rebuilds a file that cannot be read."""
from __future__ import annotations

import numpy as np

from operators.sim import worldcache
from operators.sim.world import generate


def same(a, b) -> bool:
    return (a.xml == b.xml and a.assets == b.assets and np.array_equal(a.occupancy, b.occupancy)
            and a.start == b.start and a.regions == b.regions and a.summary() == b.summary())


def test_cached_world_is_the_generated_one_and_a_bad_file_is_rebuilt(tmp_path, monkeypatch):
    monkeypatch.setenv("ATLAS_FLOW_CACHE", str(tmp_path))
    first = generate("indoor", 4, 0.3)   # built and stored
    path = worldcache.path_for("indoor", 4, 0.3, None)
    assert path.parent == tmp_path / "worlds" and path.exists()
    assert worldcache.generator_hash() in path.name
    again = generate("indoor", 4, 0.3)   # read back
    assert again is not first and same(first, again)
    monkeypatch.setenv("ATLAS_FLOW_WORLD_CACHE", "0")
    assert same(generate("indoor", 4, 0.3), again)
    monkeypatch.delenv("ATLAS_FLOW_WORLD_CACHE")
    path.write_bytes(b"\x80\x05 cut short")
    rebuilt = generate("indoor", 4, 0.3)
    assert same(rebuilt, first) and path.stat().st_size > 1000
    assert not list(path.parent.glob("*.tmp-*"))
