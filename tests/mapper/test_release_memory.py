"""Freed heap memory goes back to the OS after ``release_free_memory`` (what keeps the mapper's
resident memory flat over a long run)."""
from __future__ import annotations

import sys

import psutil
import pytest

from operators.common.memory import release_free_memory


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim")
def test_freed_heap_pages_are_returned():
    proc = psutil.Process()
    blocks = [bytearray(4000) for _ in range(50_000)]    # 200 MB of small heap blocks
    blocks = blocks[::50]       # 98 % freed, but every 50th kept: the heap cannot shrink from its top
    before = proc.memory_info().rss
    assert release_free_memory()
    after = proc.memory_info().rss
    assert before - after > 50 << 20, (before >> 20, after >> 20)
    assert len(blocks) > 0
