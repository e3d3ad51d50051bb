"""A picture of a recording at its last frame, taken by a real Rerun viewer (headless under
``xvfb-run`` on a machine without a display): ``atlas-flow view FILE --screenshot OUT.png``."""
from __future__ import annotations

import os
import shutil
import sys
import time

from atlas_flow.graph_network import free_port


def rrd_version(path: str) -> str | None:
    """The Rerun version that wrote an .rrd (from its file header), or None if unreadable."""
    with open(path, "rb") as f:
        head = f.read(12)
    if len(head) < 8 or head[:4] not in (b"RRF2", b"RRF1", b"RRF0"):
        return None
    major, minor, patch = head[4], head[5], head[6]
    return f"{major}.{minor}.{patch}"


def screenshot(rrd_path: str, png_path: str, *, size: str = "1600x1000", settle_s: float = 4.0,
               timeline: str = "graph_time") -> None:
    """Open ``rrd_path`` in a spawned viewer, move the time cursor to the newest data, save a PNG."""
    import rerun as rr

    env_path = os.path.dirname(sys.executable)     # the environment's own viewer, beside its python
    if shutil.which("rerun") is None and not os.path.exists(os.path.join(env_path, "rerun")):
        raise RuntimeError("the `rerun` viewer executable is not on PATH")
    if env_path not in os.environ.get("PATH", "").split(os.pathsep):
        os.environ["PATH"] = env_path + os.pathsep + os.environ.get("PATH", "")
    viewer = rr.Viewer.spawn(headless=True, port=free_port(), hide_welcome_screen=True,
                             extra_args=["--window-size", size])
    try:
        viewer.open(os.path.abspath(rrd_path))
        time.sleep(settle_s)                        # let it load and lay the views out
        viewer.set_time(timeline, play_state="following")
        time.sleep(settle_s / 2)                    # views draw the last frame
        os.makedirs(os.path.dirname(os.path.abspath(png_path)), exist_ok=True)
        viewer.save_screenshot(os.path.abspath(png_path))
    finally:
        viewer.quit()
