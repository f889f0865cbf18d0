"""Small helpers shared by the test suites."""

from __future__ import annotations

import time
from collections.abc import Callable


def wait_until(
    predicate: Callable[[], bool],
    timeout: float = 5.0,
    interval: float = 0.002,
    message: str = "",
) -> None:
    """Poll ``predicate`` every ``interval`` seconds until it is true; fail the test with an
    AssertionError if it is still false after ``timeout`` seconds (wall clock).

    Use it wherever a transport may deliver asynchronously instead of assuming that a publish
    has been delivered when it returns.
    """
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= deadline:
            detail = f": {message}" if message else ""
            raise AssertionError(f"condition not met within {timeout} s{detail}")
        time.sleep(interval)
