"""Where the project keeps what it can rebuild but should not have to: ``$ATLAS_FLOW_CACHE``
(default ``~/.cache/atlas-flow``), one sub-folder per kind of thing."""
from __future__ import annotations

import os
from pathlib import Path


def cache_dir(kind: str) -> Path:
    root = os.environ.get("ATLAS_FLOW_CACHE") or str(Path.home() / ".cache" / "atlas-flow")
    return Path(root) / kind
