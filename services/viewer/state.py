"""What the viewer keeps per gearbox between messages: time base, trace, spectrum window, tach, condition.

Pure: plain values and numpy; the Rerun calls are services.viewer.rerun_view's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from diagnostics.tach import TachSpeed
from schemas.messages import Alarm
from services.viewer.entities import GearboxPaths
from services.viewer.envelope import Envelope, EnvelopeDecimator


@dataclass
class GearboxState:
    """One gearbox as the viewer knows it."""

    paths: GearboxPaths
    envelope: EnvelopeDecimator
    charts: set[str] = field(default_factory=set)
    trace: list = field(default_factory=list)  # envelope points not yet sent: (times, low, high)
    recent: np.ndarray | None = None  # last spectrum_window contiguous samples
    recent_next: int | None = None  # index after recent[-1]
    sample_rate: float | None = None
    time_offset: float = 0.0  # sensor time minus index / sample_rate
    tach: TachSpeed = field(default_factory=TachSpeed)  # the shaft speed measured from the tach pulses
    next_spectrum_t: float = 0.0
    last_t: float = 0.0
    baseline_logged: bool = False
    next_state_query: float = 0.0  # monotonic time of the next state query allowed
    status_seen: dict[str, tuple] = field(default_factory=dict)
    phase: str | None = None  # 'learning' or 'monitoring', from the features
    alarms: dict[str, Alarm | None] = field(default_factory=dict)  # chart -> its last transition
    faults: dict[str, list[str]] = field(default_factory=dict)  # node -> its sensor faults, while it reports any

    @property
    def gearbox(self) -> str:
        return self.paths.gearbox

    @property
    def shaft_hz(self) -> float | None:
        """The shaft speed the tach gives, None without a tach."""
        return self.tach.shaft_hz

    def time_of(self, index):
        """Sensor time of sample index (or indices) ``index``, from the latest chunk's (index, time) pair."""
        return self.time_offset + index / self.sample_rate

    def add_trace(self, envelope: Envelope) -> None:
        """Keep envelope points until they are sent (in one column)."""
        if len(envelope):
            self.trace.append((self.time_of(envelope.start_index), envelope.low, envelope.high))

    @property
    def trace_span(self) -> float:
        """Sensor seconds between the first and the last envelope point not yet sent."""
        return self.trace[-1][0][-1] - self.trace[0][0][0] if self.trace else 0.0

    def take_trace(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(times, low, high) of the envelope points not yet sent, and forget them; None if there are none."""
        if not self.trace:
            return None
        times = np.concatenate([t for t, _, _ in self.trace])
        low = np.concatenate([lo for _, lo, _ in self.trace])
        high = np.concatenate([hi for _, _, hi in self.trace])
        self.trace.clear()
        return times, low, high

    def keep_recent(self, first_index: int, samples: np.ndarray, n: int) -> None:
        """The last ``n`` contiguous samples, for the spectrum; a gap starts them afresh."""
        x = np.asarray(samples, dtype=np.float64)
        if self.recent is None or self.recent_next != first_index:
            self.recent = x[-n:].copy()
        else:
            self.recent = np.concatenate([self.recent, x])[-n:]
        self.recent_next = first_index + x.size

    def note_time(self, t: float) -> None:
        self.last_t = max(self.last_t, t)

    def sensor_faults(self) -> list[str]:
        """The sensor faults its nodes report now, node by node."""
        return [f for faults in self.faults.values() for f in faults]
