"""The recorder's own account of the samples it received, per gearbox: losses on the way to it
reported the moment the next chunk shows them, and counted in its status."""

from __future__ import annotations

import math
import time
from typing import Callable, Sequence

from schemas import accel_chunk, keys
from schemas.messages import NodeStatus
from services.recording.continuity import IndexContinuity
from services.recording.writer import Received


class LossWatch:
    """The recorder's own account of what it received, per gearbox: every message counted, and
    the acceleration chunks, in the order they arrive, checked to follow each other by sample
    index (services.recording.continuity). A hole is reported at once (``say``, one line) and
    counted in the recorder's status of that gearbox.

    At most ``max_streams`` gearboxes are followed (beyond them messages are counted as
    ``untracked``); keys that hold no gearbox id, and chunks that do not decode, are counted
    in ``messages_received`` only."""

    RECENT = 5  # losses listed in a status
    SAY_EVERY_S = 1.0  # one stderr line per gearbox at most this often (the rest summed up)
    _KEYS_CACHED = 4096

    def __init__(self, node: str, say: Callable[[str], None], max_streams: int = 4096):
        self.node, self.say, self.max_streams = node, say, max_streams
        self.streams: dict[str, IndexContinuity] = {}
        self.messages: dict[str, int] = {}  # gearbox -> messages received on its keys
        self.recent: dict[str, list[str]] = {}
        self.untracked = 0
        self.received = 0  # messages of every key received from Zenoh
        self.changed: set[str] = set()  # gearboxes with a loss not yet in a status
        self._gearbox_of: dict[str, str | None] = {}
        self._said_at: dict[str, float] = {}  # gearbox -> when its last line was written
        self._unsaid: dict[str, tuple[int, int, float]] = {}  # gearbox -> gaps, samples, seconds not told yet

    def _gearbox(self, key: str) -> str | None:
        gearbox = self._gearbox_of.get(key, "")
        if gearbox == "":
            try:
                gearbox = keys.check_gearbox_id(keys.gearbox_of(key))
            except ValueError:
                gearbox = None
            if len(self._gearbox_of) >= self._KEYS_CACHED:  # odd keys by the thousand: no growing cache
                self._gearbox_of.clear()
            self._gearbox_of[key] = gearbox
        return gearbox

    def check(self, items: Sequence[Received], now: float) -> None:
        self.received += len(items)
        for key, payload, _, _ in items:
            gearbox = self._gearbox(key)
            if gearbox is None:
                continue
            stream = self.streams.get(gearbox)
            if stream is None:
                if len(self.streams) >= self.max_streams:
                    self.untracked += 1
                    continue
                stream = self.streams[gearbox] = IndexContinuity()
                self.messages[gearbox] = 0
            self.messages[gearbox] += 1
            if not key.endswith("/accel"):
                continue
            try:
                chunk = accel_chunk.decode(payload)
            except ValueError:  # ChunkDecodeError: the monitor rejects and counts those
                continue
            hole = stream.push(chunk.first_index, chunk.samples.size)
            if hole is not None:
                seconds = hole.missing / chunk.sample_rate
                what = (f"lost {hole.missing} samples of {gearbox} ({seconds:.3f} s of signal): "
                        f"indices {hole.expected}..{hole.got - 1} never reached the recorder")
                recent = self.recent.setdefault(gearbox, [])
                recent.append(what)
                del recent[:-self.RECENT]
                self.changed.add(gearbox)
                self._tell(gearbox, what, hole.missing, seconds, now)

    def _tell(self, gearbox: str, what: str, missing: int, seconds: float, now: float) -> None:
        """The line at once, unless this gearbox had one less than SAY_EVERY_S ago: then it is
        summed up in the next (:meth:`flush`), so that a stream of holes is a line a second, not
        a line a chunk."""
        if now >= self._said_at.get(gearbox, -math.inf) + self.SAY_EVERY_S and gearbox not in self._unsaid:
            self._said_at[gearbox] = now
            self.say(what)
            return
        gaps, samples, total_s = self._unsaid.get(gearbox, (0, 0, 0.0))
        self._unsaid[gearbox] = (gaps + 1, samples + missing, total_s + seconds)

    def flush(self, now: float) -> None:
        """The summed-up line of each gearbox whose holes came too fast to be told one by one."""
        for gearbox, (gaps, samples, seconds) in list(self._unsaid.items()):
            if now >= self._said_at.get(gearbox, -math.inf) + self.SAY_EVERY_S:
                self.say(f"lost {samples} more samples of {gearbox} ({seconds:.3f} s of signal) in {gaps} more "
                         f"gaps; the status of {gearbox} counts them all")
                self._said_at[gearbox] = now
                del self._unsaid[gearbox]

    def status(self, gearbox: str, state: str) -> NodeStatus:
        stream = self.streams[gearbox]
        counters = {"chunks": stream.chunks, "samples": stream.samples, "gaps": stream.gaps,
                    "missed_samples": stream.missing_samples, "overlaps": stream.overlaps,
                    "messages": self.messages[gearbox], "messages_received": self.received}
        if self.untracked:
            counters["untracked_messages"] = self.untracked
        return NodeStatus(
            gearbox=gearbox, node=self.node, role="record", state=state, faults=list(self.recent.get(gearbox, ())),
            counters=counters, last_index=None if stream.end is None else stream.end - 1, wall_time_s=time.time(),
        )
