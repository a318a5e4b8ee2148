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

import json
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass
from operator import itemgetter
from pathlib import Path
from typing import Callable, Literal, Sequence

import zenoh
from pydantic import Field, field_validator, model_validator

from schemas import accel_chunk, keys
from schemas.messages import SOURCE_ROLES, NodeStatus
from services import gearmon_version
from services.continuity import IndexContinuity
from services.config import NodeConfig, add_config_argument, default_help, load
from services.recording import (
    COMPRESSIONS,
    DEFAULT_CHUNK_SIZE,
    DEFAULT_COMPRESSION,
    DEFAULT_FLUSH_INTERVAL,
    RECORDING_METADATA,
    RecordingError,
    Received,
    RecordingWriter,
    kind_of,
)
from services.nodes.session import add_session_arguments, key_expression, node_id, open_session, stop_event_on_signals

MONITOR_METADATA_PREFIX = "gearmon.monitor_state/"
BATCH = 512  # messages written in one go at most (the inbox holds --inbox)
SOURCE_METADATA_PREFIX = "gearmon.source/"


class RecordConfig(NodeConfig):
    out: Path
    keys: str = Field(f"{keys.ROOT}/**", description="key expression to record")
    rotate_size: float | None = Field(None, gt=0, description="MB per file before the next one starts")
    rotate_time: float | None = Field(None, gt=0, description="seconds per file before the next one starts")
    compression: Literal["none", "lz4", "zstd"] = Field(DEFAULT_COMPRESSION, description="chunk compression")
    chunk_size: int = Field(DEFAULT_CHUNK_SIZE, gt=0, description="bytes at which a chunk is closed")
    flush_interval: float = Field(DEFAULT_FLUSH_INTERVAL, gt=0, description="seconds at most between flushes")
    state_timeout: float = Field(1.0, ge=0, description="seconds to wait for the monitors' state")
    inbox: int = Field(1024, ge=1, description="messages waiting for the writer at most; a full inbox paces the publishers")
    duration: float | None = Field(None, gt=0, description="stop by itself after this many seconds")
    status_period: float = Field(1.0, gt=0, description="wall seconds between the status messages of each gearbox")

    @field_validator("keys")
    @classmethod
    def _key_expression(cls, v: str) -> str:
        key_expression(v)
        return v

    @model_validator(mode="after")
    def _one_rotation(self) -> "RecordConfig":
        if self.rotate_size is not None and self.rotate_time is not None:
            raise ValueError("give at most one of rotate_size and rotate_time")
        return self


class Recorder:
    """Writes received messages to a (possibly rotating) recording. Single-threaded: the caller
    feeds it with :meth:`write` and :meth:`tick` from one loop; clocks are passed in."""

    def __init__(self, config: RecordConfig, metadata: Callable[[], dict[str, dict[str, str]]] = dict):
        self.config = config
        self._metadata = metadata
        self._index = 0
        self.paths: list[Path] = []
        self.message_count = 0
        self.bytes_received = 0
        self._writer: RecordingWriter | None = None
        # The rotation thresholds, infinite when not rotating on that quantity.
        self._rotate_bytes = float("inf") if config.rotate_size is None else config.rotate_size * 1e6
        self._rotate_due = float("inf")  # monotonic time of the next rotation by time
        self.losses: LossWatch | None = None  # what main() found missing in the accel streams

    def _path(self) -> Path:
        out = self.config.out
        if self.config.rotate_size is None and self.config.rotate_time is None:
            return out
        return out.with_name(f"{out.stem}-{self._index:04d}{out.suffix or '.mcap'}")

    def _open(self, now: float) -> RecordingWriter:
        path = self._path()
        self._index += 1
        writer = RecordingWriter(
            path,
            compression=self.config.compression,
            chunk_size=self.config.chunk_size,
            flush_interval=self.config.flush_interval,
            library=f"gearmon {gearmon_version()}",
        )
        self.paths.append(path)
        for name, data in self._metadata().items():
            writer.add_metadata(name, data)
        writer.flush()  # the header and metadata survive even an immediate kill
        self._writer = writer
        if self.config.rotate_time is not None:
            self._rotate_due = now + self.config.rotate_time
        return writer

    def writer(self, now: float) -> RecordingWriter:
        """The open file, a new one when a rotation is due."""
        writer = self._writer or self._open(now)
        if self._rotation_due(writer, now):
            writer.close()
            writer = self._open(now)
        return writer

    def _rotation_due(self, writer: RecordingWriter, now: float) -> bool:
        if now < self._rotate_due and writer.bytes_written < self._rotate_bytes:
            return False
        return writer.message_count > 0  # a file is never left without messages

    def write(self, item: Received, now: float) -> None:
        self.write_many((item,), now)

    def write_many(self, items: Sequence[Received], now: float) -> None:
        """Write received messages in order (RecordingWriter.write_received), rotating first when
        a rotation is due (checked again after every chunk closed on size)."""
        done = 0
        while done < len(items):
            done += self.writer(now).write_received(items, done)
        self.message_count += len(items)
        self.bytes_received += sum(map(len, map(itemgetter(1), items)))  # the payloads

    def add_metadata(self, records: dict[str, dict[str, str]]) -> None:
        if self._writer is not None:
            for name, data in records.items():
                self._writer.add_metadata(name, data)
            self._writer.flush()

    def tick(self, now: float) -> None:
        if self._writer is not None:
            self._writer.tick(now)

    def close(self, final_metadata: dict[str, dict[str, str]] | None = None) -> None:
        if self._writer is None:
            self._open(time.monotonic())
        assert self._writer is not None
        for name, data in (final_metadata or {}).items():
            self._writer.add_metadata(name, data)
        self._writer.close()


def recording_metadata(config: RecordConfig) -> dict[str, str]:
    return {
        "gearmon_version": gearmon_version(),
        "keys": config.keys,
        "compression": config.compression,
        "chunk_size": str(config.chunk_size),
        "flush_interval_s": str(config.flush_interval),
        "started_unix_s": f"{time.time():.6f}",
        "log_time": "receive time, ns since the Unix epoch",
        "publish_time": "sensor time, ns since the stream start (status: receive time)",
    }


def monitor_state_record(key: str, text: str) -> tuple[str, dict[str, str]] | None:
    """The metadata record of one answer of gearmon/<gearbox>/state: its phase, baseline and the
    whole MonitorState as JSON; None for an answer that is not a state."""
    try:
        state = json.loads(text)
        gearbox = keys.gearbox_of(key)
        phase, baseline = state.get("phase", ""), state.get("baseline")
    except (ValueError, AttributeError):
        return None
    return MONITOR_METADATA_PREFIX + gearbox, {
        "gearbox": gearbox, "phase": str(phase), "baseline": json.dumps(baseline), "monitor_state": text,
    }


def source_record(key: str, text: str) -> tuple[str, dict[str, str]] | None:
    """The metadata record of one answer of gearmon/<gearbox>/source: the source's role and the
    whole Source (schemas/json/source.schema.json) as JSON; None for an answer that is not one."""
    try:
        source = json.loads(text)
        gearbox = keys.gearbox_of(key)
        role = source.get("role", "")
    except (ValueError, AttributeError):
        return None
    return SOURCE_METADATA_PREFIX + gearbox, {"gearbox": gearbox, "role": str(role), "source": text}


# Asked of the nodes when a file starts and ends: the query, and the record made of each answer.
QUERIED_METADATA = ((keys.state("*"), monitor_state_record), (keys.source("*"), source_record))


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
            out[f"gearmon.query_error/{keys.topic_of(selector)}"] = {"error": f"{type(exc).__name__}: {exc}"}
    return out


class PhaseWatch:
    """Notices, from the recorded status messages, when a monitor's phase changes (it starts, or
    its baseline is learned) and when a source (a simulator) starts, so that the monitor's state or
    the source's configuration is asked for and stored at that moment too."""

    # At most this many queries a second: forged statuses that flip their state at every message
    # (seen in fuzzing) had the recorder query the monitors thousands of times a minute, which held
    # up the whole chain. What is skipped is asked when the file ends anyway.
    QUERIES_PER_S = 20

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._phases: dict[str, str] = {}
        self._sources: dict[str, str] = {}  # gearbox -> node id of its source
        self._clock = clock
        self._recent: list[float] = []  # when the queries of the last second were asked
        self.skipped = 0

    def queries(self, item: Received) -> list[str]:
        """The keys to ask because of ``item``: gearmon/<gearbox>/state of a monitor that just
        changed phase, gearmon/<gearbox>/source of a simulator not heard from before."""
        if not item.key.endswith("/status") or kind_of(item.key) != "status":
            return []
        try:
            status = json.loads(item.payload)
            gearbox, role, state = keys.gearbox_of(item.key), status.get("role"), str(status.get("state"))
            node = str(status.get("node"))
        except (ValueError, AttributeError):
            return []
        if role == "monitor" and self._phases.get(gearbox) != state:
            self._phases[gearbox] = state
            return self._allowed(keys.state(gearbox))
        if role in SOURCE_ROLES and self._sources.get(gearbox) != node:
            self._sources[gearbox] = node
            return self._allowed(keys.source(gearbox))
        return []

    def _allowed(self, key: str) -> list[str]:
        now = self._clock()
        self._recent = [t for t in self._recent if now - t < 1.0]
        if len(self._recent) >= self.QUERIES_PER_S:
            self.skipped += 1
            return []
        self._recent.append(now)
        return [key]


class LossWatch:
    """The recorder's own account of what it received, per gearbox: every message counted, and
    the acceleration chunks, in the order they arrive, checked to follow each other by sample
    index (services.continuity). A hole is reported at once (``say``, one line) and counted in
    the recorder's status of that gearbox.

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


@dataclass
class StateReply:
    """A metadata record that arrived for the recording (an answer of a state or source query)."""

    name: str
    data: dict[str, str]


def main(config: RecordConfig, session=None, stop: threading.Event | None = None) -> Recorder:
    """Record until ``stop`` is set (SIGINT/SIGTERM set it when run from the CLI) or
    ``config.duration`` has passed. ``session``: an open Zenoh session to use instead of one
    opened from ``config``."""

    stop = stop or threading.Event()
    inbox: queue.Queue[Received | StateReply] = queue.Queue(maxsize=config.inbox)
    closing = threading.Event()
    tail: list[Received | StateReply] = []  # what came in while closing with the inbox full

    def deliver(item: Received | StateReply) -> None:
        # Blocking here holds up zenoh's delivery to this session, which is what paces the
        # publishers; the short timeout lets a closing recorder stop blocking at once.
        while not closing.is_set():
            try:
                inbox.put(item, timeout=0.1)
                return
            except queue.Full:
                continue
        try:
            inbox.put_nowait(item)
        except queue.Full:
            tail.append(item)

    def drain(batch: list[Received | StateReply], most: int) -> list[Received | StateReply]:
        while len(batch) < most:
            try:
                batch.append(inbox.get_nowait())
            except queue.Empty:
                break
        return batch

    def on_sample(sample) -> None:
        deliver(Received(str(sample.key_expr), sample.payload.to_bytes(), str(sample.encoding), time.time_ns()))

    record_of = {keys.topic_of(selector): record for selector, record in QUERIED_METADATA}

    def on_state(reply) -> None:
        if reply.ok is not None:
            key = str(reply.ok.key_expr)
            record = record_of[keys.topic_of(key)](key, reply.ok.payload.to_bytes().decode("utf-8", "replace"))
            if record is not None:
                deliver(StateReply(*record))

    # The file is opened before connecting, so an unwritable --out fails at once.
    monitors: dict[str, dict[str, str]] = {}
    recorder = Recorder(config, metadata=lambda: {RECORDING_METADATA: recording_metadata(config), **monitors})
    recorder.writer(time.monotonic())
    phases = PhaseWatch()
    me = node_id("record")
    losses = LossWatch(me, say=lambda line: sys.stderr.write(f"gearmon record: {line}\n"))
    next_status: dict[str, float] = {}  # gearbox -> monotonic time of its next status
    sweep = [0.0]  # when the gearboxes' status times are looked at next
    recorder.losses = losses

    def statuses(session, state: str = "running", every: bool = False) -> None:
        """The status of each gearbox whose time has come (or that just lost samples, or all with
        ``every``), published to the other nodes."""
        now = time.monotonic()
        losses.flush(math.inf if every else now)
        if session is None or not (every or losses.changed or now >= sweep[0]):
            return
        sweep[0] = now + min(0.1, config.status_period)
        due = [g for g in losses.streams if every or g in losses.changed or now >= next_status.get(g, 0.0)]
        losses.changed.clear()
        for gearbox in due:
            next_status[gearbox] = now + config.status_period
            try:
                payload = losses.status(gearbox, state).model_dump_json().encode()
            except ValueError:  # an id the status schema refuses: its stream is checked, not reported
                continue
            try:  # not to itself: its own subscriber would block on its own full inbox
                session.put(keys.status(gearbox), payload, encoding=zenoh.Encoding.APPLICATION_JSON,
                            allowed_destination=zenoh.Locality.REMOTE)
            except Exception:  # noqa: BLE001 - a status that cannot go out must not stop a recording
                pass

    def handle(items: list[Received | StateReply], session) -> None:
        """Write items in order; with a session, ask a monitor whose phase changed for its state and
        a new source for its configuration."""
        now = time.monotonic()
        start = 0
        for end, item in enumerate(items + [None]):  # runs of messages between metadata records
            if isinstance(item, Received):
                continue
            run = items[start:end]
            start = end + 1
            if run:
                recorder.write_many(run, now)  # type: ignore[arg-type]
                losses.check(run, now)  # type: ignore[arg-type]
                recorder.tick(now)
                for received in run:
                    if received.key.endswith("/status"):  # only a status starts a query (PhaseWatch)
                        ask(phases.queries(received), session)  # type: ignore[arg-type]
            if item is not None:
                monitors[item.name] = item.data  # rotated files start with the latest state
                recorder.add_metadata({item.name: item.data})

    def ask(selectors: list[str], session) -> None:
        for key in selectors:
            if session is None or config.state_timeout <= 0:
                break
            try:  # asynchronous: the answer comes back through the inbox
                session.get(key, on_state, timeout=max(config.state_timeout, 0.1))
            except Exception:  # noqa: BLE001 - a failed query must not stop a recording
                pass

    def run(session) -> Recorder:
        monitors.update(queried_metadata(session, config.state_timeout))
        recorder.add_metadata(monitors)
        subscriber = session.declare_subscriber(config.keys, on_sample)
        # Declared once subscribed: a node that sees the token knows the recorder is listening.
        token = session.liveliness().declare_token(keys.node_token("record", me))
        deadline = None if config.duration is None else time.monotonic() + config.duration
        try:
            while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
                try:
                    batch = [inbox.get(timeout=0.1)]
                except queue.Empty:
                    recorder.tick(time.monotonic())
                    statuses(session)
                    continue
                # What else is waiting goes in the same batch: one write loop over many messages
                # costs much less per message than one call each.
                handle(drain(batch, BATCH), session)
                statuses(session)
        finally:
            token.undeclare()
            closing.set()  # a callback blocked on the full inbox returns, so undeclaring cannot hang
            subscriber.undeclare()
            # what arrived before the subscriber went away is kept, in order
            handle(drain([], config.inbox + 1), session=None)
            handle(list(tail), session=None)
            statuses(session, "stopped", every=True)
            recorder.close(final_metadata=queried_metadata(session, config.state_timeout))
        return recorder

    if session is not None:
        return run(session)
    with open_session(config.zenoh()) as own:
        return run(own)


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

    from services.errors import UsageError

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
