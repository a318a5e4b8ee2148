"""Record gearmon traffic from Zenoh to an MCAP file.

Subscribes to PATTERN (default gearmon/**) and writes every message it receives: one MCAP channel
per key with the schema of its message kind from schemas/, log time = the time the message was
received, publish time = its sensor time. Chunks are closed at --chunk-size and at least every
--flush-interval seconds, so a recorder killed outright (SIGKILL, power loss of the process) loses
at most about that long; `gearmon recover` makes such a file indexed again. SIGINT and SIGTERM
finish the file properly (summary and index).

The recorder checks, as they arrive, that the acceleration chunks of every gearbox follow each
other by sample index. Samples lost on the way to it (a recorder stalled longer than its router
waits for it: zenoh then drops what it queued, see docs/reliability.md) are reported the moment
the next chunk shows the hole: one stderr line naming the gearbox, the index range, the number of
samples and the seconds of signal, and the recorder's status (gearmon/<gearbox>/status, role
"record") counts them (gaps, missed_samples) and lists the last
losses. The status goes out every --status-period seconds for each gearbox recorded.

At most --inbox messages wait between Zenoh and the writer: when the writer falls behind, the
subscriber callback blocks, and blocking congestion control paces the publishers instead of the
recorder's memory growing. On the way out the callback stops blocking and what is still in flight
is kept, so a full inbox never holds up the shutdown.

The recorder asks the monitors for their state (gearmon/<gearbox>/state) at start, whenever a
monitor's status shows a new phase (started, baseline learned) and at the end, and stores it,
with the baseline, in metadata records, beside one describing the recording itself; the sources
(gearmon/<gearbox>/source: a simulator's whole configuration) are asked at start and at the end.

examples:
  gearmon record --out run.mcap
  gearmon record --keys 'gearmon/gb-1/**' --out gb1.mcap --rotate-size 500
"""

from __future__ import annotations

import math
import queue
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from schemas import keys
from schemas.recording import QUERIED_METADATA, QUERY_ERROR_PREFIX, RECORDING_METADATA
from services.errors import UsageError
from services.nodes.session import node_id, session_or_open, stop_event_on_signals
from services.settings import add_session_arguments
from services.recording.errors import RecordingError
from services.recording.losses import LossWatch
from services.recording.recorder import PhaseWatch, Recorder, recording_metadata
from services.recording.writer import COMPRESSIONS, Received
from services.settings import add_config_argument, default_help, load
from services.settings.record import RecordConfig

BATCH = 512  # messages written in one go at most (the inbox holds --inbox)


def queried_metadata(session, timeout: float) -> dict[str, dict[str, str]]:
    """The state of every monitor and the configuration of every source that answer
    gearmon/*/state and gearmon/*/source within ``timeout`` seconds, one metadata record per
    gearbox each."""
    if timeout <= 0:
        return {}
    out: dict[str, dict[str, str]] = {}
    for selector, record_of in QUERIED_METADATA:
        try:
            for reply in session.get(selector, timeout=timeout):
                if reply.ok is not None:
                    record = record_of(str(reply.ok.key_expr), reply.ok.payload.to_bytes().decode("utf-8", "replace"))
                    if record is not None:
                        out[record[0]] = record[1]
        except Exception as exc:  # a failed query must not stop a recording
            out[QUERY_ERROR_PREFIX + keys.topic_of(selector)] = {"error": f"{type(exc).__name__}: {exc}"}
    return out


@dataclass
class StateReply:
    """A metadata record that arrived for the recording (an answer of a state or source query)."""

    name: str
    data: dict[str, str]


class RecordNode:
    """The recorder on Zenoh: a subscriber whose callback only enqueues what it receives into a
    bounded inbox, and one loop (:meth:`record`) that writes it, asks the nodes for the metadata
    that goes with it and publishes the recorder's status of each gearbox."""

    def __init__(self, config: RecordConfig, stop: threading.Event):
        self.config, self.stop = config, stop
        self.inbox: queue.Queue[Received | StateReply] = queue.Queue(maxsize=config.inbox)
        self.closing = threading.Event()
        self.tail: list[Received | StateReply] = []  # what came in while closing with the inbox full
        self.metadata: dict[str, dict[str, str]] = {}  # the latest state and source records
        self.phases = PhaseWatch()
        self.me = node_id("record")
        self.losses = LossWatch(self.me, say=lambda line: sys.stderr.write(f"gearmon record: {line}\n"))
        self.next_status: dict[str, float] = {}  # gearbox -> monotonic time of its next status
        self.sweep = 0.0  # when the gearboxes' status times are looked at next
        self.record_of = {keys.topic_of(selector): record for selector, record in QUERIED_METADATA}
        # The file is opened before connecting, so an unwritable --out fails at once.
        self.recorder = Recorder(config, metadata=lambda: {RECORDING_METADATA: recording_metadata(config), **self.metadata},
                                 losses=self.losses)
        self.recorder.writer(time.monotonic())

    def deliver(self, item: Received | StateReply) -> None:
        # Blocking here holds up zenoh's delivery to this session, which is what paces the
        # publishers; the short timeout lets a closing recorder stop blocking at once.
        while not self.closing.is_set():
            try:
                self.inbox.put(item, timeout=0.1)
                return
            except queue.Full:
                continue
        try:
            self.inbox.put_nowait(item)
        except queue.Full:
            self.tail.append(item)

    def drain(self, batch: list[Received | StateReply], most: int) -> list[Received | StateReply]:
        while len(batch) < most:
            try:
                batch.append(self.inbox.get_nowait())
            except queue.Empty:
                break
        return batch

    def on_sample(self, sample) -> None:
        self.deliver(Received(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), time.time_ns()))

    def on_state(self, reply) -> None:
        if reply.ok is not None:
            key = str(reply.ok.key_expr)
            record = self.record_of[keys.topic_of(key)](key, reply.ok.payload.to_bytes().decode("utf-8", "replace"))
            if record is not None:
                self.deliver(StateReply(*record))

    def statuses(self, session, state: str = "running", every: bool = False) -> None:
        """The status of each gearbox whose time has come (or that just lost samples, or all with
        ``every``), published to the other nodes."""
        losses, now = self.losses, time.monotonic()
        losses.flush(math.inf if every else now)
        if session is None or not (every or losses.changed or now >= self.sweep):
            return
        self.sweep = now + min(0.1, self.config.status_period)
        due = [g for g in losses.streams if every or g in losses.changed or now >= self.next_status.get(g, 0.0)]
        losses.changed.clear()
        for gearbox in due:
            self.next_status[gearbox] = now + self.config.status_period
            try:
                payload = losses.status(gearbox, state).model_dump_json().encode()
            except ValueError:  # an id the status schema refuses: its stream is checked, not reported
                continue
            try:  # not to itself: its own subscriber would block on its own full inbox
                session.put(keys.status(gearbox), payload, encoding=zenoh.Encoding.APPLICATION_JSON,
                            allowed_destination=zenoh.Locality.REMOTE)
            except Exception:  # noqa: BLE001 - a status that cannot go out must not stop a recording
                pass

    def handle(self, items: list[Received | StateReply], session) -> None:
        """Write items in order; with a session, ask a monitor whose phase changed for its state and
        a new source for its configuration."""
        now = time.monotonic()
        start = 0
        for end, item in enumerate(items + [None]):  # runs of messages between metadata records
            if isinstance(item, Received):
                continue
            received = items[start:end]
            start = end + 1
            if received:
                self.recorder.write_many(received, now)  # type: ignore[arg-type]
                self.losses.check(received, now)  # type: ignore[arg-type]
                self.recorder.tick(now)
                for message in received:
                    if message.key.endswith("/status"):  # only a status starts a query (PhaseWatch)
                        self.ask(self.phases.queries(message), session)  # type: ignore[arg-type]
            if item is not None:
                self.metadata[item.name] = item.data  # rotated files start with the latest state
                self.recorder.add_metadata({item.name: item.data})

    def ask(self, selectors: list[str], session) -> None:
        for key in selectors:
            if session is None or self.config.state_timeout <= 0:
                break
            try:  # asynchronous: the answer comes back through the inbox
                session.get(key, self.on_state, timeout=max(self.config.state_timeout, 0.1))
            except Exception:  # noqa: BLE001 - a failed query must not stop a recording
                pass

    def record(self, session) -> Recorder:
        """Record on ``session`` until stopped or the duration has passed; the file is finished."""
        config, inbox, recorder = self.config, self.inbox, self.recorder
        self.metadata.update(queried_metadata(session, config.state_timeout))
        recorder.add_metadata(self.metadata)
        subscriber = session.declare_subscriber(config.keys, self.on_sample)
        # Declared once subscribed: a node that sees the token knows the recorder is listening.
        token = session.liveliness().declare_token(keys.node_token("record", self.me))
        deadline = None if config.duration is None else time.monotonic() + config.duration
        try:
            while not self.stop.is_set() and (deadline is None or time.monotonic() < deadline):
                try:
                    batch = [inbox.get(timeout=0.1)]
                except queue.Empty:
                    recorder.tick(time.monotonic())
                    self.statuses(session)
                    continue
                # What else is waiting goes in the same batch: one write loop over many messages
                # costs much less per message than one call each.
                self.handle(self.drain(batch, BATCH), session)
                self.statuses(session)
        finally:
            token.undeclare()
            self.closing.set()  # a callback blocked on the full inbox returns, so undeclaring cannot hang
            subscriber.undeclare()
            # what arrived before the subscriber went away is kept, in order
            self.handle(self.drain([], config.inbox + 1), session=None)
            self.handle(list(self.tail), session=None)
            self.statuses(session, "stopped", every=True)
            recorder.close(final_metadata=queried_metadata(session, config.state_timeout))
        return recorder


def main(config: RecordConfig, session=None, stop: threading.Event | None = None) -> Recorder:
    """Record until ``stop`` is set (SIGINT/SIGTERM set it when run from the CLI) or
    ``config.duration`` has passed. ``session``: an open Zenoh session to use instead of one
    opened from ``config``."""
    node = RecordNode(config, stop or threading.Event())
    with session_or_open(session, config.zenoh()) as session:
        return node.record(session)


def configure(parser) -> None:
    def help_(field: str, text: str) -> str:
        return default_help(RecordConfig, field, text)

    parser.add_argument("--out", type=Path, default=None, metavar="FILE.mcap", help="the MCAP file to write (required)")
    parser.add_argument("--keys", default=None, metavar="PATTERN", help=help_("keys", "key expression to record"))
    rotate = parser.add_mutually_exclusive_group()
    rotate.add_argument(
        "--rotate-size", type=float, default=None, metavar="MB",
        help="start a new file when one reaches MB megabytes; files are then named OUT-0000.mcap, OUT-0001.mcap, ...",
    )
    rotate.add_argument(
        "--rotate-time", type=float, default=None, metavar="S",
        help="start a new file every S seconds (named as with --rotate-size)",
    )
    parser.add_argument(
        "--compression", choices=sorted(COMPRESSIONS), default=None,
        help=help_("compression", "chunk compression; float32 vibration barely compresses, see docs/recording.md"),
    )
    parser.add_argument(
        "--flush-interval", type=float, default=None, metavar="S",
        help=help_("flush_interval", "close the open chunk at least every S seconds: the most a kill loses"),
    )
    parser.add_argument(
        "--chunk-size", type=int, default=None, metavar="BYTES", help=help_("chunk_size", "close a chunk at BYTES")
    )
    parser.add_argument(
        "--state-timeout", type=float, default=None, metavar="S",
        help=help_("state_timeout", "how long to wait for the monitors' state at start and end"),
    )
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S", help="stop by itself after S seconds (default: until stopped)"
    )
    parser.add_argument(
        "--status-period", type=float, default=None, metavar="S",
        help=help_("status_period", "seconds between the recorder's status messages of each gearbox (samples "
                   "received, gaps, missed samples); a loss is reported at once"),
    )
    parser.add_argument(
        "--inbox", type=int, default=None, metavar="N",
        help=help_("inbox", "messages waiting for the writer at most; when full, the publishers are paced (blocking "
                   "congestion control) instead of memory growing"),
    )
    add_session_arguments(parser)
    add_config_argument(parser)


def run(args) -> int:
    config = load(RecordConfig, args, "record")
    stop = stop_event_on_signals()
    try:
        recorder = main(config, stop=stop)
    except RecordingError as exc:
        sys.stderr.write(f"gearmon record: error: {exc}\n")
        return 1
    except OSError as exc:  # the disk filled up or went away while recording
        sys.stderr.write(f"gearmon record: error: cannot write {exc.filename or config.out}: {exc.strerror or exc}\n")
        return 1
    except ValueError as exc:  # a bad --zenoh-config
        raise UsageError(str(exc)) from None

    names = ", ".join(str(p) for p in recorder.paths)
    lost = ""
    if recorder.losses is not None and any(s.gaps for s in recorder.losses.streams.values()):
        holed = [(g, s) for g, s in sorted(recorder.losses.streams.items()) if s.gaps]
        lost = "; samples lost: " + ", ".join(f"{g} {s.missing_samples} in {s.gaps} gaps" for g, s in holed[:5]) + (
            f" and in {len(holed) - 5} more gearboxes" if len(holed) > 5 else "")
    sys.stderr.write(f"gearmon record: {recorder.message_count} messages, {recorder.bytes_received} bytes -> {names}{lost}\n")
    return 0
