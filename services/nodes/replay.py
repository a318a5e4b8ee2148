"""Republish a recorded MCAP file onto Zenoh, with the original keys and payloads.

Messages go out in the order they were recorded, each when its recorded (receive) time has come
again relative to the first one: --speed 1 reproduces the original timing, --speed N runs N times
faster, --speed max publishes as fast as the subscribers take them. Publishers use blocking
congestion control, so nothing is dropped when a subscriber is slower than the replay. A monitor
fed by a replay of the acceleration (and tach) raises exactly the alarms it raised live:

  gearmon replay run.mcap --keys 'gearmon/*/accel' --keys 'gearmon/*/tach' --speed max

--keys selects what is replayed (key expressions, repeatable; default every channel). Replaying
the recorded alarms, features and chart points too is useful for a viewer, but confuses a monitor
that publishes its own on the same keys. A truncated recording replays as far as it is readable.
"""

from __future__ import annotations

import sys
import threading
import time

import zenoh

from schemas import keys
from services.settings import ReplayConfig, load
from services.settings.node import add_replay_arguments
from schemas.recording import ACCEL_ENCODING, ACCEL_PROTOBUF
from services.recording.errors import RecordingError, UnreadableRecording
from services.recording.reader import RecordingReader
from services.nodes.session import node_id, session_or_open, stop_event_on_signals
from services.settings.zenoh import key_expression
from services.nodes.sensor import Pacer

# The Zenoh encoding of a recorded channel's messages (the reader gives them in their wire form:
# an acceleration chunk recorded as protobuf goes out as the binary chunk it came as).
ZENOH_ENCODING = {
    "json": zenoh.Encoding.APPLICATION_JSON,
    ACCEL_ENCODING: zenoh.Encoding.APPLICATION_OCTET_STREAM,
    ACCEL_PROTOBUF[0]: zenoh.Encoding.APPLICATION_OCTET_STREAM,
}


class KeyFilter:
    """Which recorded topics to replay: those a given key expression includes (all if none)."""

    def __init__(self, patterns: list[str]):
        self._patterns = [key_expression(p, "--keys") for p in patterns]
        self._cache: dict[str, bool] = {}

    def __call__(self, topic: str) -> bool:
        hit = self._cache.get(topic)
        if hit is None:
            try:
                key = zenoh.KeyExpr(topic)
            except zenoh.ZError:
                hit = False
            else:
                hit = not self._patterns or any(p.includes(key) for p in self._patterns)
            self._cache[topic] = hit
        return hit


def main(config: ReplayConfig, stop: threading.Event | None = None, session=None) -> dict[str, int]:
    """Replay ``config.file``; returns counters (messages published, passes, skipped)."""
    stop = stop or threading.Event()
    wanted = KeyFilter(config.keys)
    RecordingReader(config.file)  # fail fast on an unreadable file, before connecting

    with session_or_open(session, config.zenoh()) as session:
        publishers: dict[str, zenoh.Publisher] = {}
        counters = {"published": 0, "passes": 0, "skipped": 0, "late": 0}
        # A producer like the simulator: liveliness subscribers notice when it dies.
        token = session.liveliness().declare_token(keys.node_token("replay", node_id("replay")))
        try:
            while not stop.is_set():
                reader = RecordingReader(config.file)
                pacer, first = Pacer(config.speed), None
                for message in reader.messages():
                    if stop.is_set():
                        break
                    if not wanted(message.topic):
                        counters["skipped"] += 1
                        continue
                    first = message.log_time if first is None else first
                    pacer.wait_until((message.log_time - first) / 1e9, stop)
                    publisher = publishers.get(message.topic)
                    if publisher is None:
                        publisher = publishers[message.topic] = session.declare_publisher(
                            message.topic,
                            encoding=ZENOH_ENCODING.get(
                                message.channel.message_encoding, zenoh.Encoding(message.channel.message_encoding)
                            ),
                            congestion_control=zenoh.CongestionControl.BLOCK,
                            reliability=zenoh.Reliability.RELIABLE,
                        )
                    publisher.put(message.data)
                    counters["published"] += 1
                counters["passes"] += 1
                counters["late"] += pacer.late
                if reader.truncated:
                    print(f"gearmon replay: {config.file} is truncated ({reader.stop_reason}); replayed what is readable",
                          file=sys.stderr, flush=True)
                if not config.loop or first is None:
                    break
            stop.wait(config.linger)  # let the last messages leave before the session closes
        finally:
            for publisher in publishers.values():
                publisher.undeclare()
            token.undeclare()
        return counters


def configure(parser) -> None:
    add_replay_arguments(parser)


def run(args) -> int:
    from services.errors import UsageError

    config = load(ReplayConfig, args, "replay")
    stop = stop_event_on_signals()
    started = time.monotonic()
    try:
        counters = main(config, stop)
    except RecordingError as exc:
        sys.stderr.write(f"gearmon replay: error: {exc}\n")
        return 2 if isinstance(exc, UnreadableRecording) else 1
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(f"gearmon replay: published {counters['published']} messages in {counters['passes']} pass(es), "
          f"{time.monotonic() - started:.2f} s", file=sys.stderr)
    return 0
