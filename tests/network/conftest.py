"""Fixtures of the network tests: two namespaces joined by a veth pair, removed afterwards
even when the test fails."""
from __future__ import annotations

import os
import sys

import pytest

_REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if _REPO not in sys.path:  # the helpers are imported as tests.network.*
    sys.path.insert(0, _REPO)

from tests.network import netns  # noqa: E402


@pytest.fixture
def two_hosts():
    why = netns.skip_reason()
    if why:
        pytest.skip(why)
    net = netns.TwoHosts.create()
    try:
        yield net
    finally:
        net.close()
