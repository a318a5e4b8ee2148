"""Publish a live sensor's samples as gearmon expects them: the class a data-acquisition callback
hands its numpy blocks to.

    import numpy as np, zenoh
    from services.nodes.sensor import SensorPublisher
    from services.nodes.session import open_session
    from services.settings.zenoh import zenoh_config

    with open_session(zenoh_config(connect=["tcp/127.0.0.1:7447"])) as session, \\
            SensorPublisher(session, "press-7", sample_rate=25600.0, units="m/s^2",
                            description={"sensor": "PCB 352C33", "position": "bearing 2, radial"}) as sensor:
        def on_block(block: np.ndarray):          # called by the DAQ driver with each new block
            sensor.write(block * 9.80665 / 0.1)   # V -> g -> m/s^2 (100 mV/g)
        daq.start(on_block); daq.wait()

A :class:`SensorPublisher` numbers the samples (``first_index`` from 0 at the stream start),
splits each block into chunks of at most ``chunk`` samples in the binary layout of
schemas/accel_chunk.md on ``gearmon/<gearbox>/accel`` (reliable, blocking: nothing is dropped under
load), publishes the tach pulses given with a block on ``gearmon/<gearbox>/tach`` (before the
samples they fall in), a status on ``gearmon/<gearbox>/status`` at start, every ``status_period``
and at the end ("stopped": the stream ended on purpose, not a dead sensor), answers the query
``gearmon/<gearbox>/source`` with what the source is (so a recording says what made it), and
declares a liveliness token. ``gearmon sim`` and ``gearmon ingest`` publish through it too.

:class:`Pacer` paces a source that is faster than real time (a simulator, a file) by absolute
deadlines of sensor time, so the stream never drifts.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import zenoh

from schemas import accel_chunk, keys
from schemas.messages import NodeStatus, Source, Tach
from services import gearmon_version
from services.nodes.session import node_id


class Pacer:
    """Absolute-deadline pacing: chunk k is due at start + end_time_k / speed, never start + sum of sleeps."""

    def __init__(self, speed: float, clock=time.monotonic):
        self.speed = speed
        self.clock = clock
        self.start = clock()
        self.late = 0

    def wait_until(self, sensor_time_s: float, stop: threading.Event) -> None:
        if math.isinf(self.speed):
            return
        delay = self.start + sensor_time_s / self.speed - self.clock()
        if delay > 0:
            stop.wait(delay)
        elif delay < -0.05:
            self.late += 1


class SensorPublisher:
    """One gearbox's sensor on Zenoh (see the module docstring).

    ``session``: an open zenoh session; ``gearbox``: its id (letters, digits, ``_ . -``);
    ``sample_rate`` in Hz; ``units`` of the samples (at most 12 ASCII characters); ``chunk``: the
    most samples per published chunk (default: 10 ms of samples); ``first_index``: the index of the
    first sample (0 for a new stream); ``role``: "sensor" (a live acquisition), "ingest" or "sim";
    ``source``: the full Source document to answer with (default: one made from these arguments
    and ``description``, a free-form dict: sensor model, position, sensitivity...).

    Misuse fails at once (ValueError: a bad gearbox id, rate, unit, a block that is not a 1-D array
    of numbers); samples are published as they are, NaN included: the monitor rejects and reports
    a non-finite chunk as a sensor fault, which is the truth about such a sensor.
    """

    def __init__(self, session, gearbox: str, sample_rate: float, units: str = "m/s^2", chunk: int | None = None,
                 first_index: int = 0, role: str = "sensor", source: Source | None = None,
                 description: dict | None = None, status_period: float = 1.0, node: str | None = None):
        keys.check_gearbox_id(gearbox)
        if not (math.isfinite(sample_rate) and sample_rate > 0):
            raise ValueError(f"sample_rate must be a positive number of Hz, got {sample_rate!r}")
        if not units.isascii() or len(units.encode()) > 12:
            raise ValueError(f"units must be at most 12 ASCII characters, got {units!r}")
        chunk = max(1, round(sample_rate / 100)) if chunk is None else chunk
        if not 1 <= chunk <= 1_000_000:
            raise ValueError(f"chunk must be 1..1000000 samples, got {chunk!r}")
        if first_index < 0:
            raise ValueError(f"first_index must be >= 0, got {first_index}")
        self.gearbox, self.sample_rate, self.units, self.chunk = gearbox, float(sample_rate), units, chunk
        self.role = role
        self.node = node or node_id(role)
        self.status_period = status_period
        self.next_index = first_index
        self.counters = {"chunks": 0, "samples": 0, "tach_pulses": 0, "late_chunks": 0, "non_finite_chunks": 0}
        self.source = source or Source(
            gearbox=gearbox, node=self.node, role=role, gearmon_version=gearmon_version(), sample_rate=self.sample_rate,
            chunk=chunk, units=units, speed=None, duration_s=None, description=dict(description or {}),
            first_index=first_index if role == "ingest" else None, started_wall_time_s=time.time(),
        )
        self._session = session
        reliable = dict(congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
        self._accel = session.declare_publisher(
            keys.accel(gearbox), encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM, **reliable)
        self._tach = session.declare_publisher(keys.tach(gearbox), encoding=zenoh.Encoding.APPLICATION_JSON, **reliable)
        self._status = session.declare_publisher(keys.status(gearbox), encoding=zenoh.Encoding.APPLICATION_JSON, **reliable)
        source_key, source_json = keys.source(gearbox), self.source.model_dump_json()
        # Answered from zenoh's thread: the reply is fixed, and the caller may be blocked in a put.
        self._queryable = session.declare_queryable(
            source_key, lambda query: query.reply(source_key, source_json, encoding=zenoh.Encoding.APPLICATION_JSON))
        # Declared last: whoever sees the token finds the publishers and the source queryable there.
        self._token = session.liveliness().declare_token(keys.node_token(role, self.node))
        self._closed = False
        self.publish_status("starting")
        self._next_status = time.monotonic() + status_period

    def write(self, samples, tach: np.ndarray | list[int] | None = None, sensor_time_s: float | None = None) -> int:
        """Publish the next consecutive samples; returns the index of the first.

        ``tach``: absolute sample indices of the tach pulses (one per pinion revolution) among
        these samples, or None when the sensor has no tach (then no /tach message is sent; an
        empty list says "a tach, but no pulse in this block"). ``sensor_time_s``: the sensor time
        of the first sample (default ``index / sample_rate``).
        """
        if self._closed:
            raise ValueError("the publisher is closed")
        x = np.asarray(samples)
        if x.ndim != 1 or x.dtype.kind not in "fiu":
            raise ValueError(f"samples must be a 1-D array of numbers, got {x.dtype} with shape {x.shape}")
        first = self.next_index
        pulses = None if tach is None else np.asarray(tach, dtype=np.int64)
        if pulses is not None and pulses.size and (pulses.min() < first or pulses.max() >= first + len(x)):
            raise ValueError(f"tach pulses must lie among the block's samples {first}..{first + len(x) - 1}")
        t0 = first / self.sample_rate if sensor_time_s is None else float(sensor_time_s)
        for lo in range(0, len(x), self.chunk):
            part = x[lo:lo + self.chunk]
            start, end = first + lo, first + lo + len(part)
            if pulses is not None:
                mine = pulses[(pulses >= start) & (pulses < end)]
                self._tach.put(Tach(gearbox=self.gearbox, sample_rate=self.sample_rate, block_start_index=start,
                                    block_end_index=end, pulse_indices=mine.tolist()).model_dump_json().encode())
                self.counters["tach_pulses"] += len(mine)
            payload = accel_chunk.encode(start, self.sample_rate, t0 + lo / self.sample_rate, part, self.units)
            self._accel.put(payload)
            self.counters["chunks"] += 1
            self.counters["samples"] += len(part)
            if part.dtype.kind == "f" and not np.all(np.isfinite(part)):
                self.counters["non_finite_chunks"] += 1
        self.next_index = first + len(x)
        now = time.monotonic()
        if now >= self._next_status:
            self.publish_status("running")
            self._next_status = now + self.status_period
        return first

    def publish_status(self, state: str) -> None:
        self._status.put(NodeStatus(
            gearbox=self.gearbox, node=self.node, role=self.role, state=state, counters=dict(self.counters),
            last_index=self.next_index - 1 if self.counters["samples"] else None, wall_time_s=time.time(),
        ).model_dump_json().encode())

    def close(self) -> None:
        """The "stopped" status (the stream ended on purpose), then the token and the queryable."""
        if self._closed:
            return
        self._closed = True
        self.publish_status("stopped")
        self._token.undeclare()
        self._queryable.undeclare()
        for pub in (self._accel, self._tach, self._status):
            pub.undeclare()

    def __enter__(self) -> "SensorPublisher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
