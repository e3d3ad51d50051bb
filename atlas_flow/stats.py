"""What a runner measures about itself for ``atlas-flow top``: per input the hook time, the
age of each message when its hook starts (graph clock minus ``header.stamp``: for a camera
frame and what is stamped with its stamp downstream, the end-to-end latency to that use),
and per process CPU and resident memory. Plain code, no zenoh: the runner publishes
:meth:`HookMeter.report` as a :class:`~atlas_flow.messages.NodeStats` once a second."""

from __future__ import annotations

import os
import threading
import time
from collections import deque

from .messages import InputStats, NodeStats

_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def rss_bytes() -> int:
    """Resident memory of this process (Linux /proc; 0 where unknown)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * _PAGE
    except (OSError, ValueError, IndexError):
        return 0


def thread_count() -> int:
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return threading.active_count()


class _Acc:
    __slots__ = ("handled", "inline", "total_s", "max_s", "ages")

    def __init__(self) -> None:
        self.handled = 0
        self.inline = 0
        self.total_s = 0.0
        self.max_s = 0.0
        self.ages: deque[int] = deque(maxlen=512)


class HookMeter:
    """Accumulates hook timings per input between two reports (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._acc: dict[str, _Acc] = {}
        self._t0 = time.monotonic()
        self._cpu0 = time.process_time()
        self._received0: dict[str, int] = {}

    def record(self, name: str, dur_s: float, age_ns: int | None, inline: bool = False) -> None:
        with self._lock:
            a = self._acc.get(name)
            if a is None:
                a = self._acc[name] = _Acc()
            a.handled += 1
            a.inline += inline
            a.total_s += dur_s
            if dur_s > a.max_s:
                a.max_s = dur_s
            if age_ns is not None:
                a.ages.append(age_ns)

    def report(self, node: str, received: dict[str, int], dropped: dict[str, int], sent: dict[str, int]) -> NodeStats:
        """Stats since the last report; starts the next period."""
        now, cpu = time.monotonic(), time.process_time()
        with self._lock:
            acc, self._acc = self._acc, {}
            period = max(now - self._t0, 1e-9)
            cpu_pct = 100.0 * (cpu - self._cpu0) / period
            self._t0, self._cpu0 = now, cpu
            rx0, self._received0 = self._received0, dict(received)
        inputs: dict[str, InputStats] = {}
        for name in sorted(set(received) | set(acc)):
            a = acc.get(name) or _Acc()
            st = InputStats(
                received=received.get(name, 0),
                dropped=dropped.get(name, 0),
                rate_hz=(received.get(name, 0) - rx0.get(name, 0)) / period,
                handled=a.handled,
                inline=a.inline,
                hook_ms_mean=1e3 * a.total_s / a.handled if a.handled else 0.0,
                hook_ms_max=1e3 * a.max_s,
                busy=a.total_s / period,
            )
            if a.ages:
                ages = sorted(a.ages)
                st.age_ms_p50 = ages[len(ages) // 2] / 1e6
                st.age_ms_max = ages[-1] / 1e6
            inputs[name] = st
        return NodeStats(
            node=node,
            pid=os.getpid(),
            period_s=period,
            cpu_percent=cpu_pct,
            rss_bytes=rss_bytes(),
            threads=thread_count(),
            inputs=inputs,
            sent=dict(sent),
        )


def startup_mark(label: str) -> None:
    """With ``ATLAS_FLOW_STARTUP_TRACE=FILE``: append ``<wall ns> <pid> <label>`` to FILE (where a
    graph's start-up time goes; ``tools/bench_transport.py --startup-trace`` reads it)."""
    path = os.environ.get("ATLAS_FLOW_STARTUP_TRACE")
    if not path:
        return
    try:
        with open(path, "a") as f:
            f.write(f"{time.time_ns()} {os.getpid()} {label}\n")
    except OSError:
        pass
