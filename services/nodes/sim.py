"""Publish simulated gearbox acceleration over Zenoh, as a sensor on that gearbox would.

The gearmodel stepping object generates the signal block by block (10 ms chunks of 308 samples by
default); the gearbox is healthy until --onset, then carries the --crack. Chunks go out on
gearmon/<gearbox>/accel in the binary layout of schemas/accel_chunk.md with blocking congestion
control (nothing is dropped under load), tach pulses on gearmon/<gearbox>/tach and a status every
second on gearmon/<gearbox>/status. The query gearmon/<gearbox>/source is answered, while it runs,
with its whole configuration (schemas/json/source.schema.json: crack, onset, noise, seed, speed,
chunk, sample rate, the model's parameters, the gearmon version), which the recorder stores in
every recording so that a log says what made it.

At --speed 1 each chunk is published when the sensor time of its last sample has elapsed on the
wall clock, scheduled by absolute deadlines so the stream never drifts; --speed N runs N times
faster, --speed max as fast as the simulator goes. It publishes through services.nodes.sensor.SensorPublisher,
as `gearmon ingest` and a live acquisition do.
"""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np

from schemas.messages import Source
from services import gearmon_version
from services.settings import Realism, SimConfig, load
from services.settings.source import add_sim_arguments
from services.nodes.sensor import Pacer, SensorPublisher
from services.nodes.session import node_id, open_session, stop_event_on_signals


def configure(parser) -> None:
    add_sim_arguments(parser)


# Samples the model generates per call, as a whole number of chunks: about 0.2 s of signal.
MODEL_BLOCK_S = 0.2


def model_block(chunk: int, fs: float) -> int:
    return chunk * max(1, round(MODEL_BLOCK_S * fs / chunk))


class ChunkFeed:
    """The model's samples for the published chunks, generated ``block`` samples at a time.

    One model call per 308-sample chunk spends more time in Python around the compiled Newmark
    loop than in it; a call for 20 chunks costs about 2.5 times less per sample (bench/sim.py) and,
    by Gearbox's contract (blocks of any sizes give the same samples to the bit), changes no
    sample. The crack is set at the onset sample whatever the block boundaries, as it always was:
    a block that spans the onset is generated in two calls, split there.
    """

    def __init__(self, gearbox, block: int, onset_index: int, crack: float, total: int | None = None):
        if block < 1:
            raise ValueError(f"block must be at least 1 sample, got {block}")
        self.gearbox, self.block, self.onset_index, self.crack, self.total = gearbox, block, onset_index, crack, total
        self._start = 0  # sample index of _signal[0]
        self._signal = np.empty(0)
        self._t = np.empty(0)
        self._pulses = np.empty(0, dtype=np.int64)

    def take(self, n: int) -> tuple[int, float, np.ndarray, np.ndarray]:
        """The next ``n`` samples: (index of the first, its sensor time, the signal, the tach pulse
        indices among them)."""
        if len(self._signal) < n:
            self._generate(max(n - len(self._signal), self.block))
        signal, t = self._signal[:n], self._t[:n]
        cut = int(np.searchsorted(self._pulses, self._start + n))
        pulses, first = self._pulses[:cut], self._start
        self._signal, self._t, self._pulses = self._signal[n:], self._t[n:], self._pulses[cut:]
        self._start += n
        return first, float(t[0]), signal, pulses

    def _generate(self, n: int) -> None:
        gearbox = self.gearbox
        produced = gearbox.next_index
        if self.total is not None:
            n = max(1, min(n, self.total - produced))
        blocks = []
        if produced < self.onset_index < produced + n:
            # The crack starts inside this block: healthy up to the onset, cracked from there.
            blocks.append(gearbox.generate(self.onset_index - produced))
            n -= self.onset_index - produced
        if gearbox.next_index >= self.onset_index and gearbox.crack != self.crack:
            gearbox.crack = self.crack
        blocks.append(gearbox.generate(n))
        self._signal = np.concatenate([self._signal, *(b.signal for b in blocks)])
        self._t = np.concatenate([self._t, *(b.t for b in blocks)])
        self._pulses = np.concatenate([self._pulses, *(b.tach_indices for b in blocks)])


def source(config: SimConfig, node: str, gearbox) -> Source:
    """The simulator's answer to gearmon/<gearbox>/source: everything that made its data."""
    return Source(
        gearbox=config.gearbox, node=node, role="sim", gearmon_version=gearmon_version(),
        sample_rate=float(gearbox.fs), chunk=config.chunk, speed=None if math.isinf(config.speed) else config.speed,
        duration_s=config.duration, dof=gearbox.dof, crack=config.crack, onset_s=config.onset,
        noise_var=config.noise_var, seed=config.seed, parameters=gearbox.params.model_dump(mode="json"),
        realism=Realism.model_validate(config.model_dump(include=set(Realism.model_fields))).changed(),
        started_wall_time_s=time.time(),
    )


def main(config: SimConfig, stop: threading.Event | None = None) -> int:
    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters

    stop = stop or threading.Event()
    gearbox = Gearbox(GearParameters(), crack=0.0, noise_var=config.noise_var, seed=config.seed, dof="y1",
                      **config.gearbox_options())
    fs = float(gearbox.fs)
    onset_index = round(config.onset * fs)
    total = None if config.duration is None else round(config.duration * fs)
    node = node_id("sim")
    # A long drain: at --speed max the router may still be taking the last chunks from a slow consumer.
    with open_session(config.zenoh(), drain_timeout=60.0) as session, SensorPublisher(
        session, config.gearbox, fs, chunk=config.chunk, role="sim", source=source(config, node, gearbox),
        status_period=config.status_period, node=node,
    ) as sensor:
        print(f"gearmon sim {node}: gearbox {config.gearbox}, crack {config.crack:g} from {config.onset:g} s, "
              f"speed {config.speed:g}", file=sys.stderr, flush=True)
        pacer = Pacer(config.speed)
        feed = ChunkFeed(gearbox, model_block(config.chunk, fs), onset_index, config.crack, total)
        produced = 0
        while not stop.is_set() and (total is None or produced < total):
            n = config.chunk if total is None else min(config.chunk, total - produced)
            first_index, first_t, signal, pulses = feed.take(n)
            pacer.wait_until((produced + len(signal)) / fs, stop)
            sensor.counters["late_chunks"] = pacer.late
            sensor.write(signal, pulses, sensor_time_s=first_t)
            produced += len(signal)
        counters = sensor.counters
    print(f"gearmon sim {node}: published {counters['samples']} samples in {counters['chunks']} chunks",
          file=sys.stderr, flush=True)
    return 0


def run(args) -> int:
    from services.errors import UsageError

    if args.gearbox is None and not args.config:
        raise UsageError("--gearbox ID is required")
    config = load(SimConfig, args, "sim")
    return main(config, stop_event_on_signals())
