"""COMMAND_LONG with acknowledgement and retries, one command in flight at a time.

MAVLink's COMMAND_ACK names only the command id, not its parameters, so two
SET_MESSAGE_INTERVAL requests in flight can't be told apart: like MAVSDK, we keep one
command outstanding, wait ACK_TIMEOUT_S for its ACK and resend it (confirmation + 1) up to
RETRIES times. Clock-free: the caller passes the wall time.
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

ACK_TIMEOUT_S = 0.5    # MAVSDK's
RETRIES = 3


@dataclass
class _Pending:
    command: int
    params: tuple[float, ...]
    sent: int = 0
    sent_at_s: float = -1e9


class CommandQueue:
    """``send(command, params, confirmation) -> bool`` is the link's ``send_command``."""

    def __init__(self, send):
        self._send = send
        self._queue: deque[_Pending] = deque()
        self.counters: Counter = Counter()
        self.last_result: dict[int, int] = {}

    def submit(self, command: int, params: tuple[float, ...]) -> None:
        """Queue a command unless the same one (same id and parameters) is queued."""
        if any(p.command == command and p.params == params for p in self._queue):
            return
        self._queue.append(_Pending(command, tuple(float(x) for x in params)))

    def pending(self, command: int) -> bool:
        return any(p.command == command for p in self._queue)

    def clear(self) -> None:
        """The link went away: what was in flight is meaningless now."""
        self._queue.clear()

    def on_ack(self, command: int, result: int) -> None:
        head = self._queue[0] if self._queue else None
        if head is None or head.command != command or head.sent == 0:
            return
        if result == mav.MAV_RESULT_IN_PROGRESS:
            return
        self._queue.popleft()
        self.last_result[command] = result
        self.counters["cmd_ok" if result == mav.MAV_RESULT_ACCEPTED else "cmd_refused"] += 1

    def tick(self, now_s: float) -> None:
        while self._queue:
            head = self._queue[0]
            if head.sent and now_s - head.sent_at_s < ACK_TIMEOUT_S:
                return
            if head.sent > RETRIES:
                self._queue.popleft()
                self.counters["cmd_no_ack"] += 1
                continue
            if self._send(head.command, head.params, head.sent):
                head.sent += 1
                head.sent_at_s = now_s
            return
