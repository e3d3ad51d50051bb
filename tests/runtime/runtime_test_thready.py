"""An operator module that starts a thread when imported: not fork-safe, so the launcher's
zygote must leave it out and start its nodes as fresh processes."""
from __future__ import annotations

import threading
import time

from runtime_test_ops import EnvProbe

threading.Thread(target=lambda: time.sleep(3600), name="import-time-worker", daemon=True).start()


class ThreadyProbe(EnvProbe):
    pass
