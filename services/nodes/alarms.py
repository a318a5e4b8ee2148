"""Print alarms as JSON lines, one per transition, flushed as they arrive: the reference subscriber.

Subscribes to gearmon/<PATTERN>/alarm. Each line is an Alarm message (schemas/json/alarm.schema.json)
exactly as published. A payload that is not a valid alarm is reported on stderr and skipped.
"""

from __future__ import annotations

import sys
import threading
import time

import zenoh
from pydantic import ValidationError

from schemas import keys
from schemas.messages import Alarm
from services.settings import AlarmsConfig, load
from services.settings.node import add_alarms_arguments
from services.logs import CurrentStdout
from services.nodes.session import node_id, open_session, stop_event_on_signals

INBOX = 1024  # alarms waiting to be printed; a full channel holds the publisher back (blocking)
POLL_S = 0.002  # an empty channel is polled this often: the printing latency it adds


class SkippedPayloads:
    """Payloads that are not alarms: the first is reported at once with its reason, later ones as a
    count at most every REPORT_EVERY_S seconds, so a flood of garbage cannot flood stderr."""

    REPORT_EVERY_S = 10.0

    def __init__(self) -> None:
        self.total = 0
        self._unreported = 0
        self._last_report = -float("inf")

    def add(self, reason: str) -> None:
        self.total += 1
        self._unreported += 1
        if self.total == 1:
            self._say(f"skipped a payload that is not an alarm: {reason}")
        else:
            self.report()

    def report(self, final: bool = False) -> None:
        now = time.monotonic()
        if self._unreported and (final or now - self._last_report >= self.REPORT_EVERY_S):
            self._say(f"skipped {self.total} payloads that are not alarms {'in all' if final else 'so far'}")

    def _say(self, text: str) -> None:
        print(f"gearmon alarms: {text}", file=sys.stderr, flush=True)
        self._unreported = 0
        self._last_report = time.monotonic()


def configure(parser) -> None:
    add_alarms_arguments(parser)


def main(config: AlarmsConfig, stop: threading.Event | None = None, out=None) -> int:
    stop = stop or threading.Event()
    out = out or CurrentStdout()  # stdout even once Zenoh's log has moved it
    deadline = None if config.duration is None else time.monotonic() + config.duration
    seen = 0
    skipped = SkippedPayloads()
    with open_session(config.zenoh()) as session:
        # A channel drained by this thread, not a Python callback: zenoh's receive thread never
        # waits for the GIL, and undeclaring never waits for a callback in flight.
        sub = session.declare_subscriber(keys.alarm(config.gearbox), zenoh.handlers.FifoChannel(INBOX))
        # Visible to liveliness subscribers like every node, so its death is noticed; declared once
        # subscribed, so that a node that sees the token knows it listens.
        token = session.liveliness().declare_token(keys.node_token("alarms", node_id("alarms")))
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            sample = sub.try_recv()
            if sample is None:
                time.sleep(POLL_S)
                continue
            try:
                alarm = Alarm.model_validate_json(sample.payload.to_bytes())
            except ValidationError as exc:
                skipped.add(exc.errors()[0]["msg"])
                continue
            out.write(alarm.model_dump_json() + "\n")
            out.flush()
            seen += 1
            if config.count is not None and seen >= config.count:
                break
        sub.undeclare()
        token.undeclare()
    skipped.report(final=True)
    return 0


def run(args) -> int:
    return main(load(AlarmsConfig, args, "alarms"), stop_event_on_signals())
