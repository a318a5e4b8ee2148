"""What a standby keeps of a gearbox, and how it takes the gearbox over. Pure: bytes in, a plan out.

The owner of a gearbox publishes its MonitorState (a *replica*) every replica period and at once
after each alarm transition; the standby (the next-ranked member, services.group.rendezvous) keeps
the latest one as it came (parsed only at takeover), and beside it every accel and tach message of
the gearbox since that replica's next sample index, the alarms published on the gearbox's key and
the last feature message. A member that is the owner but still waits for its predecessor's state
(a member that has just joined) keeps the same.

At takeover, :meth:`StandbyCopy.takeover` makes a :class:`Takeover`: the state to restore, the
messages to replay from its next sample index on, what could not be carried over (samples between
the state's next index and the first message kept), and what is already out (the last window whose
features were published, the last transition of every chart), so that replayed windows publish
nothing twice and an alarm transition is published exactly once across the handover.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from pydantic import ValidationError

from diagnostics.windows import discontinuity
from schemas import accel_chunk
from schemas.messages import Alarm, FeatureSample, MonitorState

# Wall seconds of messages a standby keeps at most (bounds its memory when the owner's replicas stop
# coming, e.g. an owner that cannot keep up): many replica periods, and more than a takeover takes.
HOLD_S = 10.0
# Messages kept at most per gearbox (10 s of 10 ms chunks and their tach is 2 000).
MAX_HELD = 8192
# Alarm messages kept per gearbox: the last transition of every chart is among them.
ALARMS_KEPT = 256


@dataclass(frozen=True)
class Held:
    """One message kept: its topic, its sample range [first, end) (None for a tach message or an
    accel payload whose header is unreadable: they go with the accel after them), when it came."""

    topic: str
    payload: bytes
    first: int | None
    end: int | None
    at: float


def chunk_range(payload: bytes) -> tuple[int, int] | None:
    """[first, end) sample indices of an accel chunk, from its header alone; None if unreadable."""
    try:
        magic, _, _, first, _, _, n, _ = accel_chunk.HEADER_STRUCT.unpack_from(payload)
    except Exception:  # noqa: BLE001 - any junk: the owner's checks reject it when replayed
        return None
    if magic != accel_chunk.MAGIC or first < 0:
        return None
    return first, first + n


@dataclass
class Takeover:
    """How a gearbox is taken over: see the module docstring."""

    gearbox: str
    state: MonitorState | None
    replay: list[tuple[str, bytes]]
    missed_samples: int
    published_window: int | None
    alarms: dict[tuple[str, str], tuple[int, str]] = field(default_factory=dict)
    term: int = 1
    problem: str | None = None  # why a replica that came could not be used

    @property
    def had_owner(self) -> bool:
        """Whether another member published for the gearbox before (its features or alarms were seen)."""
        return self.published_window is not None or bool(self.alarms)

    def missed_windows(self, window: int) -> int:
        """Windows the samples not carried over would have made (rounded up: a gap also drops the
        partial window it cuts)."""
        return math.ceil(self.missed_samples / window) if self.missed_samples > 0 else 0

    def already_out(self, topic: str, window_index: int | None, alarm: Alarm | None = None) -> bool:
        """Whether a message the replay makes was published already by the previous owner: a feature
        or chart point of a window up to the last one published, an alarm transition of a chart at
        or before its last published transition, or one that repeats it (transitions alternate)."""
        if topic == "alarm" and alarm is not None:
            last = self.alarms.get((alarm.feature, alarm.chart))
            return last is not None and (alarm.window_index <= last[0] or alarm.transition == last[1])
        if topic in ("feature", "chart") and window_index is not None:
            return self.published_window is not None and window_index <= self.published_window
        return False

    def published(self, alarm: Alarm) -> None:
        """An alarm transition this member has published (from the replay on): the new last one."""
        self.alarms[(alarm.feature, alarm.chart)] = (alarm.window_index, alarm.transition)

    def alarm_states(self) -> dict[tuple[str, str], bool]:
        """(feature, chart) -> whether the chart's alarm is out (raised) as last published."""
        return {key: transition == "raised" for key, (_, transition) in self.alarms.items()}


class StandbyCopy:
    """What this member keeps of one gearbox it stands by for (or owns and still waits for)."""

    def __init__(self, gearbox: str, hold_s: float = HOLD_S):
        self.gearbox = gearbox
        self.hold_s = hold_s
        self.replica: bytes | None = None
        self.replica_next: int | None = None  # the replica's next sample index (None: not known)
        self.replica_final = False  # the owner's last replica before it let the gearbox go
        self.replicas = 0
        self._held: deque[Held] = deque()
        self._alarms: deque[bytes] = deque(maxlen=ALARMS_KEPT)
        self._feature: bytes | None = None
        self.dropped = 0  # messages dropped for age or count before any replica covered them

    def __len__(self) -> int:
        return len(self._held)

    def keep_replica(self, payload: bytes, next_index: int | None, final: bool = False) -> None:
        """The owner's latest state; messages it already covers are let go."""
        self.replica, self.replica_next, self.replica_final = payload, next_index, final
        self.replicas += 1
        if next_index is not None:
            self._trim(next_index)

    def _trim(self, next_index: int) -> None:
        held = self._held
        while held:
            head = held[0]
            if head.end is None:
                # A tach (or unreadable) message goes with the accel after it.
                if len(held) > 1 and held[1].end is not None and held[1].end <= next_index:
                    held.popleft()
                    continue
                break
            if head.end <= next_index:
                held.popleft()
                continue
            break

    def keep(self, topic: str, payload: bytes, now: float) -> None:
        """A message on the gearbox's key: accel and tach are kept for replay, the alarms and the
        last feature to know what is already out."""
        if topic == "alarm":
            self._alarms.append(payload)
            return
        if topic == "feature":
            self._feature = payload
            return
        span = chunk_range(payload) if topic == "accel" else None
        held = self._held
        held.append(Held(topic, payload, *(span or (None, None)), now))
        while held and (len(held) > MAX_HELD or now - held[0].at > self.hold_s):
            held.popleft()
            self.dropped += 1

    def takeover(self) -> Takeover:
        """The plan to take the gearbox over now, from what is kept."""
        state, problem = None, None
        if self.replica is not None:
            try:
                state = MonitorState.model_validate_json(self.replica)
            except ValidationError as exc:
                problem = f"unreadable replica: {exc.errors()[0]['msg']}"
        alarms: dict[tuple[str, str], tuple[int, str]] = {}
        terms = [state.term or 0] if state is not None else []
        for payload in self._alarms:
            try:
                alarm = Alarm.model_validate_json(payload)
            except ValidationError:
                continue
            if alarm.gearbox != self.gearbox:
                continue
            alarms[(alarm.feature, alarm.chart)] = (alarm.window_index, alarm.transition)
            if alarm.term is not None:
                terms.append(alarm.term)
        published = None
        if self._feature is not None:
            try:
                published = FeatureSample.model_validate_json(self._feature).window_index
            except ValidationError:
                pass
        next_index = self.replica_next if state is not None else None
        replay, missed, first_accel = [], 0, True
        for entry in self._held:
            if next_index is not None and entry.end is not None and entry.end <= next_index:
                continue  # already in the state
            if first_accel and entry.first is not None:
                first_accel = False
                if next_index is not None and discontinuity(next_index, entry.first) == "gap":
                    missed = entry.first - next_index  # came before the oldest message kept
            replay.append((entry.topic, entry.payload))
        return Takeover(self.gearbox, state, replay, missed, published, alarms,
                        term=max(terms, default=0) + 1, problem=problem)
