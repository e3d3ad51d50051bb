"""Progress of long work (replay, PCA fitting, training, evaluation runs) on stderr, without a dependency.

On a terminal: one bar rewritten in place (at most 10 times a second)::

    fit PCA (clip-dinoiser)  [############------------]   50%  120/240 frames  3.12/s  0:38, eta 0:39

Otherwise (logs, CI, a pipe): a plain line every ``every_s`` seconds and one at the end, so a
log file gets a handful of lines instead of thousands of carriage returns::

    [fit PCA (clip-dinoiser)] 120/240 frames (50%), 0:38 elapsed, 3.12/s, eta 0:39

Use it around a loop, ``for x in progress(items, "label"):``, or as a callback for code that
reports its own position (``bar.set(done, note)``). Plain code: no zenoh, no operators.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Iterable, Iterator, TypeVar

T = TypeVar("T")


def _clock(s: float) -> str:
    s = max(0, int(round(s)))
    h, rest = divmod(s, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


class Progress:
    """``total`` may be None (unknown: a counter, no bar or eta). ``tty`` None: ask the stream."""

    def __init__(
        self,
        total: int | None,
        label: str,
        *,
        unit: str = "",
        stream: IO[str] | None = None,
        every_s: float = 10.0,
        width: int = 24,
        tty: bool | None = None,
    ) -> None:
        self.total = total if total is None or total >= 0 else None
        self.label = label
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.every_s = every_s
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) if tty is None else tty
        self.done = 0
        self.note = ""
        self.t0 = time.monotonic()
        self._last = -1e9  # when the last line/bar went out
        self._closed = False
        self._said: tuple[int, str] | None = None  # (done, note) of the last line out

    # ---- feeding it
    def update(self, n: int = 1, note: str | None = None) -> None:
        self.set(self.done + n, note)

    def set(self, done: int, note: str | None = None) -> None:
        self.done = int(done)
        if note is not None:
            self.note = note
        now = time.monotonic()
        if now - self._last >= (0.1 if self.tty else self.every_s):
            self._emit(now)

    def close(self, note: str | None = None) -> None:
        if self._closed:
            return
        self._closed = True
        if note is not None:
            self.note = note
        if self._said == (self.done, self.note):  # the last line already says it
            if self.tty:
                self._write("\n")
            return
        self._emit(time.monotonic(), final=True)

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- what it says
    def text(self, now: float | None = None) -> str:
        el = max((time.monotonic() if now is None else now) - self.t0, 1e-9)
        rate = self.done / el
        unit = f" {self.unit}" if self.unit else ""
        speed = f"{rate:.2f}/s" if rate < 10 else f"{rate:.0f}/s"
        frac = min(1.0, self.done / self.total) if self.total else None
        eta = ""
        if self.total and 0 < self.done < self.total and rate > 0:
            eta = f", eta {_clock((self.total - self.done) / rate)}"
        note = f"  {self.note}" if self.note else ""
        count = f"{self.done}/{self.total}{unit}" if self.total else f"{self.done}{unit}"
        if self.tty:
            bar = ""
            if frac is not None:
                k = int(round(frac * self.width))
                bar = "[" + "#" * k + "-" * (self.width - k) + f"]  {100 * frac:3.0f}%  "
            return f"{self.label}  {bar}{count}  {speed}  {_clock(el)}{eta}{note}"
        pct = f" ({100 * frac:.0f}%)" if frac is not None else ""
        return f"[{self.label}] {count}{pct}, {_clock(el)} elapsed, {speed}{eta}{note}"

    def _emit(self, now: float, final: bool = False) -> None:
        self._last = now
        self._said = (self.done, self.note)
        line = self.text(now)
        self._write("\r\x1b[2K" + line + ("\n" if final else "") if self.tty else line + "\n")

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed stream must not stop the work
            pass


def progress(items: Iterable[T], label: str, total: int | None = None, **kw) -> Iterator[T]:
    """Iterate ``items`` with a :class:`Progress` (``total`` defaults to ``len(items)``)."""
    if total is None:
        try:
            total = len(items)  # type: ignore[arg-type]
        except TypeError:
            total = None
    bar = Progress(total, label, **kw)
    try:
        for x in items:
            yield x
            bar.update()
    finally:
        bar.close()
