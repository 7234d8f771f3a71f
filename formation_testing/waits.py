"""Waiting with a deadline, never for a fixed time.

A test that sleeps "long enough" is slow on a quiet machine and flaky on a busy one; these
wait for the condition itself and fail with what was awaited once the deadline passes.
"""
from __future__ import annotations

import time
from typing import Any, Callable, TypeVar

T = TypeVar("T")


def wait_for(cond: Callable[[], T], timeout_s: float, what: str, interval_s: float = 0.01) -> T:
    """Poll ``cond()`` until it returns something truthy, and return that; AssertionError
    naming ``what`` if the deadline passes first."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"{what}: not within {timeout_s:g} s")
        time.sleep(interval_s)


def wait_message(conn: Any, mtype: str | list[str], timeout_s: float = 5.0,
                 cond: Callable[[Any], bool] | None = None) -> Any:
    """The first message of type ``mtype`` on a pymavlink connection for which ``cond``
    holds (any, if None); AssertionError if none comes before the deadline."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        msg = conn.recv_match(type=mtype, blocking=True, timeout=left)
        if msg is not None and (cond is None or cond(msg)):
            return msg
    raise AssertionError(f"no {mtype}{' meeting the condition' if cond else ''} "
                         f"within {timeout_s:g} s")
