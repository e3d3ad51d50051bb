"""Where the shared data sets are: ``$ATLAS_FLOW_DATA`` if set, else ``../shared/data`` beside
the checkout (as on our machines and in CI). Never an absolute machine path."""
from __future__ import annotations

import os
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parents[2]


def shared_data(*parts: str) -> Path:
    """A path under the shared data folder (it may not exist: callers check and skip or say so)."""
    root = os.environ.get("ATLAS_FLOW_DATA")
    base = Path(root) if root else CHECKOUT.parent / "shared" / "data"
    return base.joinpath(*parts)
