"""The priority inbox: the bounded, never-blocking hand-over from Zenoh's threads to the viewer's loop.

The viewer never slows the pipeline: the subscriber callback only offers each message here, and a
full lane drops (and counts) it; all decoding and logging happens on the viewer's own loop.
"""

from __future__ import annotations

import threading
from collections import deque

# Lanes of the inbox, in the order the viewer serves them: the rare messages that matter (alarms,
# chart points) are never starved by the raw stream (acceleration and tach), the first thing to drop.
LANES = ("events", "raw")


class Inbox:
    """Bounded, never-blocking hand-over from Zenoh's callback thread to the viewer's loop.

    ``offer`` returns at once: a full lane drops the new item and counts it. ``take`` serves the
    lanes in the order ``sizes`` names them (the view: LANES), so a flood of acceleration cannot
    delay an alarm.
    """

    def __init__(self, sizes: dict[str, int]):
        for lane, size in sizes.items():
            if size < 1:
                raise ValueError(f"queue size of lane {lane!r} must be >= 1, got {size}")
        self.sizes = dict(sizes)
        self._lanes: dict[str, deque] = {lane: deque() for lane in sizes}
        self._ready = threading.Condition()
        self.accepted = {lane: 0 for lane in sizes}
        self.dropped = {lane: 0 for lane in sizes}

    def offer(self, lane: str, item) -> bool:
        with self._ready:
            q = self._lanes[lane]
            if len(q) >= self.sizes[lane]:
                self.dropped[lane] += 1
                return False
            q.append(item)
            self.accepted[lane] += 1
            self._ready.notify()
            return True

    def take(self, timeout: float | None = None):
        """The next item (highest-priority lane first), or None after ``timeout`` seconds."""
        with self._ready:
            if not self._ready.wait_for(self._any, timeout):
                return None
            for q in self._lanes.values():
                if q:
                    return q.popleft()
        return None  # pragma: no cover - wait_for guarantees an item

    def _any(self) -> bool:
        return any(self._lanes.values())

    def __len__(self) -> int:
        with self._ready:
            return sum(len(q) for q in self._lanes.values())


def lane_of(topic: str) -> str:
    return "raw" if topic in ("accel", "tach") else "events"
