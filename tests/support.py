"""Helpers the tests share (fixtures built on them live in tests/conftest.py).

Waiting is on conditions: `wait_until` polls until the condition holds and fails with what
it waited for; the timeout only bounds a test that would otherwise hang."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_until(condition: Callable[[], T], timeout_s: float, what: str,
               poll_s: float = 0.005) -> T:
    """The first truthy value of `condition()`; AssertionError naming `what` after
    `timeout_s` seconds."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)
