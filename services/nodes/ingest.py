"""Publish a measurement file as live sensors: each channel its own gearbox, as `gearmon sim` does.

FILE is any file `gearmon analyze` reads (CSV, .csv.gz, WAV, .npy, .npz, .mat, an MCAP recording;
docs/measurements.md), with the same options: --sample-rate where the file does not carry it,
--channel NAME|INDEX (repeatable), --gearbox ID (default: the file's stem; <ID>.<channel> for
several channels), --tach-channel, --start/--end. Each channel goes out on gearmon/<gearbox>/accel
in the binary layout of schemas/accel_chunk.md (--chunk samples a chunk, 10 ms by default), its
tach pulses on gearmon/<gearbox>/tach when the file has a --tach-channel, a status every second on
gearmon/<gearbox>/status, and gearmon/<gearbox>/source answers with the file, the channel and the
rate, through services.nodes.sensor.SensorPublisher like the simulator. Monitor, recorder, viewer and
alarms run on it unchanged, and `gearmon monitor` finds the same alarms as `gearmon analyze` on the
same file, to the window.

At --speed 1 each chunk is published when the file time of its last sample has elapsed on the
wall clock (absolute deadlines, no drift); --speed N runs N times faster, --speed max as fast as
the subscribers take it (nothing is dropped: publishing blocks instead). A bad file is one line
naming the file and the line or channel, and exit code 2 (what was published before stays
published; the stream ends with a "stopped" status).

examples:
  gearmon ingest rig.csv --sample-rate 20000 --channel acc_x --gearbox rig1
  gearmon ingest run.wav --speed max --connect tcp/10.0.0.5:7447
"""

from __future__ import annotations

import contextlib
import math
import sys
import threading

from services.settings import IngestConfig, load
from services.settings.source import add_ingest_arguments
from services.measurements import MeasurementError
from services.nodes.sensor import Pacer
from services.nodes.session import node_id, open_session, stop_event_on_signals


def configure(parser) -> None:
    add_ingest_arguments(parser)


def main(config: IngestConfig, stop: threading.Event | None = None) -> int:
    """Publish the file; raises MeasurementError for a file that cannot be read as asked."""
    from schemas.messages import Source
    from services import gearmon_version
    from services.measurements.source import open_source
    from services.nodes.sensor import SensorPublisher

    import time

    stop = stop or threading.Event()
    opened = open_source(config)
    rate = opened.sample_rate
    chunk = config.chunk or max(1, round(rate / 100))
    speed = None if math.isinf(config.speed) else config.speed
    m = opened.measurement
    duration = None
    if opened.end_index is not None or m.length is not None:
        stop_index = opened.end_index if opened.end_index is not None else m.length
        if m.length is not None:
            stop_index = min(stop_index, m.length)
        duration = max(stop_index - opened.start_index, 0) / rate
    with opened, open_session(config.zenoh(), drain_timeout=60.0) as session, contextlib.ExitStack() as stack:
        sensors = {}
        for gearbox, channel in opened.gearboxes.items():
            node = node_id("ingest")
            source = Source(
                gearbox=gearbox, node=node, role="ingest", gearmon_version=gearmon_version(), sample_rate=rate,
                chunk=chunk, units=opened.units, speed=speed, duration_s=duration, file=str(opened.path.resolve()),
                channel=channel.name, first_index=opened.start_index, started_wall_time_s=time.time(),
                description={"format": m.format, "scale": config.scale,
                             **({"tach_channel": opened.tach.name} if opened.tach is not None else {}),
                             **{k: getattr(config, k) for k in ("teeth", "shaft_hz") if getattr(config, k) is not None}},
            )
            sensors[gearbox] = stack.enter_context(SensorPublisher(
                session, gearbox, rate, units=opened.units, chunk=chunk, first_index=opened.start_index,
                role="ingest", source=source, status_period=config.status_period, node=node))
        names = ", ".join(f"{g} <- {c.name}" for g, c in opened.gearboxes.items())
        pace = "max" if speed is None else f"{speed:g}x real time"
        print(f"gearmon ingest: {opened.path} at {rate:g} Hz, speed {pace}: {names}", file=sys.stderr, flush=True)
        pacer = Pacer(config.speed)
        start = opened.start_index
        for gearbox, first, samples, pulses in opened.blocks(size=chunk):
            if stop.is_set():
                break
            pacer.wait_until((first + len(samples) - start) / rate, stop)
            sensor = sensors[gearbox]
            sensor.counters["late_chunks"] = pacer.late
            sensor.write(samples, pulses)
        total = sum(s.counters["samples"] for s in sensors.values())
    print(f"gearmon ingest: published {total} samples of {len(sensors)} channel(s)", file=sys.stderr, flush=True)
    return 0


def run(args) -> int:
    from services.errors import UsageError

    if args.file is None and not args.config:
        raise UsageError("FILE is required (or a --config file that names one)")
    config = load(IngestConfig, args, "ingest")
    try:
        return main(config, stop_event_on_signals())
    except MeasurementError as exc:
        raise UsageError(str(exc)) from None
