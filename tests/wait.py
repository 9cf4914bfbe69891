"""Waiting for an event in tests: poll a condition until it holds or a deadline passes.

A fixed ``time.sleep`` before an assertion is either too short on a loaded machine (the test
fails at random) or longer than needed everywhere. :func:`wait_until` returns as soon as the
condition holds and fails with a clear message only when it still does not at the deadline.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_until(condition: Callable[[], T], timeout: float, what: str = "the condition",
               interval: float = 0.02) -> T:
    """Call ``condition`` every ``interval`` s until it returns something truthy; return that.

    Raises AssertionError naming ``what`` when it is still falsy after ``timeout`` seconds
    (it is always tried once more at the deadline). Exceptions from ``condition`` propagate.
    """
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(min(interval, max(0.0, deadline - time.monotonic())))
