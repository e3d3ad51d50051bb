"""Generated worlds kept on disk. Generating a world takes a second or more (indoor seed 0 at
scale 0.4: 1.1 s on the 2-core machine; full-size outdoor worlds longer), reading it back
0.07 s. A restarted sim or mission node, and every later run of the same world, read it back.

Keyed by ``(kind, seed, scale, resolution)`` and a hash of the generator's own source
(``operators/sim/*.py``), so a changed generator never serves an old world. The files live in
``$ATLAS_FLOW_CACHE/worlds`` (:func:`operators.common.cache.cache_dir`), are written atomically
(a temporary file, then ``os.replace``), and one that cannot be read is rebuilt and replaced.
``ATLAS_FLOW_WORLD_CACHE=0`` turns the cache off. The files are pickles this project wrote
itself; a cache folder shared with untrusted users should be turned off.
"""
from __future__ import annotations

import hashlib
import os
import pickle
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable

from operators.common.cache import cache_dir


@lru_cache(maxsize=1)
def generator_hash() -> str:
    h = hashlib.sha256()
    for p in sorted(Path(__file__).parent.glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def path_for(kind: str, seed: int, scale: float, resolution: float | None) -> Path:
    res = "auto" if resolution is None else f"{resolution:g}"
    return cache_dir("worlds") / f"{kind}-{seed}-{scale:g}-{res}-{generator_hash()}.pkl"


def load_or_build(kind: str, seed: int, scale: float, resolution: float | None, build: Callable[[], Any]) -> Any:
    if os.environ.get("ATLAS_FLOW_WORLD_CACHE", "1") == "0":
        return build()
    path = path_for(kind, seed, scale, resolution)
    try:
        with open(path, "rb") as f:
            return pickle.load(f)
    except Exception:  # not there yet, cut short, or from another Python: build it (again)
        pass
    world = build()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
        with open(tmp, "wb") as f:
            pickle.dump(world, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except OSError:  # a read-only or full disk: the world is still good
        pass
    return world
