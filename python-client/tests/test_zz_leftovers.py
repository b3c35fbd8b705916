"""Runs last: no server process of this run is left (the session fixture also checks shared memory)."""

from __future__ import annotations

import gc
import time

from conftest import my_processes


def test_no_orphan_server_processes() -> None:
    gc.collect()
    deadline = time.monotonic() + 5
    while my_processes() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert my_processes() == []
