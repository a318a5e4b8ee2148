"""Window the acceleration stream, update the control charts, publish features, chart points, alarms.

Subscribes to gearmon/<PATTERN>/accel and /tach (one or many gearboxes; wildcards) and keeps one
diagnostics.monitor.ConditionMonitor per gearbox, fed by sample index: windows are the same whatever
the chunking or the arrival times. Phase I learns the baseline on the first --learn windows (or
--baseline FILE skips it), then phase II charts every window. Publishes per gearbox:

    gearmon/<gearbox>/feature        every window's features
    gearmon/<gearbox>/chart/<chart>  every chart point (phase II)
    gearmon/<gearbox>/alarm          transitions only: raised / cleared
    gearmon/<gearbox>/status         once a second, and at once when a sensor fault starts or ends

and answers the query gearmon/<gearbox>/state (baseline, chart states, counters). The learned
baseline and the chart state are saved under --state-dir and restored on restart.

Bad data never stops the node: an undecodable, oversize, non-finite, duplicated or out-of-order
chunk, or one whose sample rate changed, is rejected and counted; gaps are counted in samples;
either raises a sensor-fault status (a fault of the data, distinct from a machine alarm) that clears
once a full window of good data has passed. No rejected sample reaches a chart. A gearbox already
seen, or restored from --state-dir at start, that sends no accel for --stale-after wall seconds
(a dead sensor) gets the sensor fault "stale", published at once and cleared the same way when its
data resumes; a simulator that publishes its "stopped" status ended its stream on purpose and is
not reported. A window that is a flat line, clipped or spiky (diagnostics.sensor) is a sensor fault
too and is never charted. A jump of the sample index too large for a gap is a new stream, taken with
the same baseline and charts. At most --max-gearboxes gearboxes are watched (idle ones make room);
keys with an invalid gearbox id and refused gearboxes are counted in every status. A state dir that
cannot be written is reported in every status (node_faults) and the node goes on monitoring.
"""

from __future__ import annotations

import contextlib
import gc
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh
from pydantic import ValidationError

from schemas import keys
from schemas.messages import MonitorState
from services.settings import MonitorNodeConfig, load
from services.monitoring.state_dir import StateDir, check_state_dir
from services.monitoring.stream import GearboxStream
from services.nodes.session import node_id, open_session, stop_event_on_signals
from services.settings.monitor import add_monitor_arguments

# Samples buffered between zenoh and the loop.
INBOX = 4096
# The most samples taken from the inbox per loop turn before they are handled. Taking them in one
# run wakes zenoh's receive thread once per batch when the inbox is full, not once per sample; the
# features and chart points of a turn are built and put together at its end (alarms at once), so a
# turn bounds their delay: 256 chunks are about 5 ms of work at full load (docs/benchmarks.md, stream).
BATCH = 256
# Keys whose route is remembered: the keys of every watched gearbox fit many times over, and keys
# of no interest (other nodes' output) are remembered only up to this bound, so random keys cannot
# grow it without limit.
MAX_ROUTES = 100_000


def configure(parser) -> None:
    add_monitor_arguments(parser)


# How long a stopping monitor waits for its state files to be written (well within the node's
# stop grace, services.nodes.session.STOP_GRACE_S).
STATE_WRITE_WAIT_S = 5.0


@dataclass(eq=False)
class Watched:
    """The node's bookkeeping of a gearbox it watches: its input keys, declared to zenoh (an
    incoming sample whose key is declared skips matching against the session's hundreds of
    publishers: the receive thread's cost per chunk falls from ~24 to ~9 us with 1 200 publishers),
    and when its status and its state are next due (the node's monotonic clock)."""

    declared: list
    next_status: float
    next_save: float


class MonitorNode:
    """The streams of every gearbox this node watches, their files and their publishers."""

    def __init__(self, config: MonitorNodeConfig, session, node: str):
        self.config = config
        self.session = session
        self.node = node
        self.streams: dict[str, GearboxStream] = {}
        self.watched: dict[str, Watched] = {}
        self._publishers: dict[str, object] = {}
        # What each key is, decided once: (topic, stream), or None for a key of no interest.
        self._routes: dict[str, tuple[str, GearboxStream] | None] = {}
        # Features and chart points waiting for the end of the loop turn: (stream, publisher, build).
        self._outbox: list[tuple[GearboxStream, object, object]] = []
        # Gearboxes whose alarms changed in the turn: their state is saved once all the turn's alarms are out.
        self._transitions: list[GearboxStream] = []
        # When the long-lived objects grew (a gearbox, a baseline): frozen a second later, see freeze().
        self._grown_at: float | None = None
        self.ignored_keys = 0
        # The node's own counters, in every gearbox's status: data on keys whose gearbox id is not
        # valid, data of new gearboxes refused because max_gearboxes are watched, gearboxes
        # dropped after evict_after without data, state or baseline files that could not be written.
        self.node_counters = {"invalid_ids": 0, "gearboxes_refused": 0, "gearboxes_evicted": 0, "save_errors": 0}
        self._refusals_said = 0.0  # the node's clock when refusals were last reported on stderr
        self._evictable_at = 0.0  # no stream can be evicted before this time (a lower bound)
        self._order: list[str] = []  # gearboxes in the order first seen, for housekeeping
        self._cursor = -1
        self._baseline = None
        self.group = None  # the services.nodes.monitor_group.MonitorGroup of a --group member
        if config.baseline is not None:
            self._baseline = config.load_baseline()
        self.state_dir = None if config.state_dir is None else StateDir(config.state_dir)

    def config_for_rate(self, sample_rate: float):
        """The MonitorConfig of a new gearbox whose stream has this sample rate."""
        return self.config.monitor_config(sample_rate=sample_rate)

    def _say(self, text: str) -> None:
        print(f"gearmon monitor {self.node}: {text}", file=sys.stderr, flush=True)

    def stream(self, gearbox: str, saved: MonitorState | None = None) -> GearboxStream | None:
        """The stream of ``gearbox``, created (restored from ``saved``, else from the state dir) on
        first sight; None for a key whose gearbox id is not valid (counted in ``ignored_keys``)."""
        stream = self.streams.get(gearbox)
        if stream is not None:
            return stream
        try:
            keys.check_gearbox_id(gearbox)
        except ValueError as exc:
            self.ignored_keys += 1
            self.node_counters["invalid_ids"] += 1
            if self.ignored_keys == 1:
                self._say(f"ignoring data on keys with an invalid gearbox id: {exc}")
            return None
        if len(self.streams) >= self.config.max_gearboxes and not self._make_room(time.monotonic()):
            self.node_counters["gearboxes_refused"] += 1
            self._say_refusals(gearbox)
            return None
        from diagnostics.errors import DiagnosticsError
        from diagnostics.monitor import ConditionMonitor

        stream = None
        if saved is not None:
            try:
                stream = GearboxStream.restored(saved, self.node, config_for_rate=self.config_for_rate)
            except (DiagnosticsError, ValueError) as exc:
                self._say(f"{gearbox}: ignoring an unusable state of {saved.node}: {exc}")
        elif self.state_dir is not None:
            path = self.state_dir.state_path(gearbox)
            try:
                saved = self.state_dir.load(gearbox)
                if saved is not None:
                    stream = GearboxStream.restored(saved, self.node, config_for_rate=self.config_for_rate)
                    self._say(f"{gearbox}: resumed from {path} ({stream.monitor.phase}, "
                              f"{stream.monitor.counters.get('windows', 0)} windows so far)")
            except (ValidationError, DiagnosticsError, ValueError, OSError) as exc:
                self._say(f"{gearbox}: ignoring unreadable saved state {path}: {exc}")
                stream = None
        if stream is None:
            monitor = ConditionMonitor(self.config.monitor_config(), baseline=self._baseline)
            self._say(f"{gearbox}: {'monitoring with the given baseline' if self._baseline else 'learning the baseline'}")
            stream = GearboxStream(gearbox, monitor, self.node, config_for_rate=self.config_for_rate)
        self.streams[gearbox] = stream
        # Spread the gearboxes' status and save times over their periods.
        now, phase = time.monotonic(), (len(self._order) % 64) / 64
        stream.seen_at = now
        self._grown_at = now
        self._order.append(gearbox)
        # Declare every publisher of the gearbox now, before its data flows.
        g = gearbox
        self.watched[gearbox] = Watched(
            declared=[self.session.declare_keyexpr(keys.accel(g)), self.session.declare_keyexpr(keys.tach(g))],
            next_status=now + phase * self.config.status_period,
            next_save=now + (1 + phase) * self.config.save_period,
        )
        for key in [keys.feature(g), *(keys.chart(g, c) for c in stream.monitor.config.chart_labels)]:
            self.publisher(key)
        for key in (keys.alarm(g), keys.status(g)):
            self.publisher(key, express=True)
        return stream

    def _idle_since(self, stream: GearboxStream) -> float:
        return stream.seen_at if stream.seen_at is not None else 0.0

    def _make_room(self, now: float) -> bool:
        """At max_gearboxes: evict the gearbox idle longest if it has been idle evict_after; whether
        there is now room for one more."""
        if now < self._evictable_at:
            return False  # cheap under a flood of new ids: nothing can have become evictable yet
        oldest = min(self.streams.values(), key=self._idle_since)
        idle_since = self._idle_since(oldest)
        if now - idle_since < self.config.evict_after:
            self._evictable_at = idle_since + self.config.evict_after
            return False
        self.evict(oldest, f"no accel for {now - idle_since:.0f} s, its place taken by a new gearbox")
        return True

    def _say_refusals(self, gearbox: str) -> None:
        now = time.monotonic()
        if now - self._refusals_said >= 10.0:
            self._refusals_said = now
            self._say(f"refusing {gearbox!r} and any other new gearbox: {len(self.streams)} watched "
                      f"(max_gearboxes {self.config.max_gearboxes}); "
                      f"{self.node_counters['gearboxes_refused']} messages refused so far")

    def evict(self, stream: GearboxStream, why: str) -> None:
        """Stop watching a gearbox: its state saved (if it made a window), its keys and publishers
        released. Data that comes again makes it anew (restored from the saved state)."""
        self.drop(stream)
        self.node_counters["gearboxes_evicted"] += 1
        self._say(f"{stream.gearbox}: dropped ({why})")

    def forget_routes(self, gearbox: str) -> None:
        """Decide the routes of a gearbox's keys again at their next message."""
        prefix = f"{keys.ROOT}/{gearbox}/"
        for key in [k for k in self._routes if k.startswith(prefix)]:
            del self._routes[key]

    def drop(self, stream: GearboxStream) -> None:
        """Stop watching a gearbox (see evict): saved, then its stream, routes and publishers gone."""
        g = stream.gearbox
        if stream.due():
            self.process(stream)
        self.save(stream)
        del self.streams[g]
        watched = self.watched.pop(g)
        index = self._order.index(g)
        self._order.pop(index)
        if index <= self._cursor:
            self._cursor -= 1
        self._outbox = [item for item in self._outbox if item[0] is not stream]
        self.forget_routes(g)
        prefix = f"{keys.ROOT}/{g}/"
        for key in [k for k in self._publishers if k.startswith(prefix)]:
            with contextlib.suppress(Exception):
                self._publishers.pop(key).undeclare()
        for key_expr in watched.declared:
            with contextlib.suppress(Exception):
                self.session.undeclare(key_expr)

    def evict_idle(self, now: float) -> None:
        """Drop the gearboxes that never made a window and have sent nothing for evict_after (one
        chunk of a junk id, say): they hold memory and publishers and will not come back."""
        if now < self._evictable_at:
            return
        for stream in list(self.streams.values()):
            if stream.counters["windows"] == 0 and now - self._idle_since(stream) >= self.config.evict_after:
                self.evict(stream, f"no accel for {now - self._idle_since(stream):.0f} s and no window ever")
        if self.streams:
            self._evictable_at = min(map(self._idle_since, self.streams.values())) + self.config.evict_after

    def restore_saved(self, now: float) -> list[str]:
        """At start: the stream of every gearbox this node watches that has a saved state, as if its
        sensor had been heard at ``now``, so that one whose sensor never comes back is reported
        stale by the watchdog like any other. Returns the gearboxes restored."""
        if self.state_dir is None:
            return []
        restored = []
        # The most recently saved first, and no more than the node watches at once.
        for gearbox in self.state_dir.saved_gearboxes():
            if len(self.streams) >= self.config.max_gearboxes:
                break
            if not keys.gearbox_matches(self.config.gearbox, gearbox):
                continue
            stream = self.stream(gearbox)
            # A source that said it stopped before this node went down ended its stream on purpose.
            if stream is not None and stream.heard_at is None and not stream.source_stopped:
                stream.heard_at = now
                restored.append(gearbox)
        return restored

    def publisher(self, key: str, express: bool = False):
        pub = self._publishers.get(key)
        if pub is None:
            # Block rather than drop: every consumer (recorder, alarm tools) sees every message, and
            # the slowest one paces the chain instead of losing data; express skips batching delays.
            pub = self._publishers[key] = self.session.declare_publisher(
                key, encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE, express=express,
            )
        return pub

    def route(self, key: str) -> tuple[str, GearboxStream] | None:
        """What a key is: ("accel" | "tach" | "status", its gearbox's stream), or None to ignore it.
        A gearbox seen first by its accel or tach gets its stream here; a status alone does not."""
        route = self._routes.get(key)
        if route is not None or key in self._routes:
            return route
        topic_start = key.rfind("/")
        topic, gearbox = key[topic_start + 1:], key[len(keys.ROOT) + 1:topic_start]
        if self.group is not None and topic != "status":
            route = self.group.route(topic, gearbox)
            if route != "own":  # another member's gearbox (kept if this one stands by), or output
                if len(self._routes) < MAX_ROUTES:
                    self._routes[key] = route
                return route
            # this member owns the gearbox: its stream, as without a group
        if topic == "status":
            stream = self.streams.get(gearbox)
        elif topic in ("accel", "tach"):
            stream = self.stream(gearbox)
        else:
            stream = route = None  # another node's output on a watched key
        if stream is not None:
            route = (topic, stream)
        elif topic in ("status", "accel", "tach"):
            return None  # not remembered: the gearbox may appear later, or its id is invalid
        if len(self._routes) < MAX_ROUTES:
            self._routes[key] = route
        return route

    def remembers(self, key: str) -> bool:
        """Whether the route of ``key`` is remembered (keys of gearboxes not watched are not)."""
        return key in self._routes

    def take(self, batch: list[tuple[str, bytes]], now: float) -> None:
        """Handle a batch of (key, payload) samples in arrival order, ``now`` the node's monotonic
        clock when it was taken; a gearbox whose window completes is processed at once."""
        for key, payload in batch:
            route = self.route(key)
            if route is None:
                continue
            topic, stream = route
            if topic == "accel":
                stream.heard(now)
                try:
                    stream.accept_accel(payload)
                except Exception as exc:  # noqa: BLE001 - a node never dies on one gearbox's data
                    self.failed(stream, exc)
                if stream.due():
                    self.process(stream)
            elif topic == "tach":
                stream.accept_tach(payload)
            elif topic == "hold":
                stream(payload, now)  # a monitor group's copy of a gearbox another member owns
            elif stream.accept_status(payload):
                # The stream ended on purpose: what the monitor still holds (a derived tach's
                # delay) is windowed now, as analyze does at the end of its input.
                self.process(stream, final=True)
                self.save(stream)  # a restart must know the silence that follows is no fault

    def publish(self, stream: GearboxStream, messages) -> None:
        """Alarms (and a changed sensor-fault status) at once; features and chart points into the
        outbox, which :meth:`send` empties at the end of the loop turn."""
        g = stream.gearbox
        outbox = self._outbox
        transitions = False
        for topic, chart, message in messages:
            if topic == "alarm":
                self.publisher(keys.alarm(g), express=True).put(message.model_dump_json())
                transitions = True
            elif topic == "feature":
                outbox.append((stream, self.publisher(keys.feature(g)), message))
            elif topic == "chart":
                outbox.append((stream, self.publisher(keys.chart(g, chart)), message))
            elif topic == "baseline":
                self.baseline_learned(stream, message)
        if transitions:
            # Saved with the charts that made them once the turn's alarms are out (save_transitions):
            # a monitor killed and restarted knows which alarms are out and does not raise them again.
            self._transitions.append(stream)
        if stream.fault_changed:
            self.publish_status(stream)

    def send(self) -> None:
        """Build and put the features and chart points of the turn, back to back: off the alarms'
        path, and one wake-up of zenoh's transmit thread for all of them instead of one per window."""
        outbox, self._outbox = self._outbox, []
        for stream, publisher, build in outbox:
            try:
                publisher.put(build().model_dump_json())
            except Exception as exc:  # noqa: BLE001 - a node never dies on one gearbox's data
                self.failed(stream, exc)

    def baseline_learned(self, stream: GearboxStream, event) -> None:
        if event.baseline is None:
            self._say(f"{stream.gearbox}: phase I failed ({event.missing}); learning again")
            return
        b = event.baseline
        self._grown_at = time.monotonic()  # the charts, and the modules the design imported
        self._say(f"{stream.gearbox}: baseline learned at window {event.window_index}: "
                  + ", ".join(f"{n} mu0 {f.mu0:.6g} sigma {f.sigma:.4g}" for n, f in b.features.items()))
        if self.state_dir is not None:
            self._write(self.state_dir.baseline_path(stream.gearbox), b.model_dump_json(indent=2))
            self.watched[stream.gearbox].next_save = 0.0  # the state too, at the next housekeeping turn

    def housekeeping(self, now: float, budget: int = 4) -> None:
        """Status and state saves, a few gearboxes per loop turn: each gearbox every status_period /
        save_period, spread over time, so that hundreds of gearboxes never stall the loop at once."""
        order = self._order
        for _ in range(min(budget, len(order))):
            self._cursor = (self._cursor + 1) % len(order)
            gearbox = order[self._cursor]
            stream, watched = self.streams[gearbox], self.watched[gearbox]
            try:
                if now >= watched.next_status:
                    watched.next_status = now + self.config.status_period
                    self.publish_status(stream)
                if now >= watched.next_save:
                    watched.next_save = now + self.config.save_period
                    self.save(stream)
            except Exception as exc:  # noqa: BLE001 - a node never dies on one gearbox's data
                self.failed(stream, exc)

    def freeze(self, now: float) -> None:
        """Move the long-lived objects out of the garbage collector's sight once they stop growing
        (a second after the last new gearbox or baseline): a full collection then scans only what
        the loop allocates, instead of pausing it for 25-55 ms over every module, gearbox and chart
        (measured on the 2-core machine of docs/benchmarks.md). Cheap, and only the cyclic garbage
        alive at that moment is never reclaimed."""
        if self._grown_at is not None and now - self._grown_at >= 1.0:
            gc.freeze()
            self._grown_at = None

    def process(self, stream: GearboxStream, final: bool = False) -> None:
        """Publish what a gearbox's stream made (``final``: and all it holds, the stream has ended)."""
        try:
            self.publish(stream, stream.flush(final))
        except Exception as exc:  # noqa: BLE001 - a node never dies on one gearbox's data
            self.failed(stream, exc)

    def flush_all(self) -> None:
        """Publish what every gearbox's stream made (before saving or answering the state)."""
        for stream in self.streams.values():
            if stream.due():
                self.process(stream)

    def failed(self, stream: GearboxStream, exc: Exception) -> None:
        """An unexpected error while processing one gearbox: reported as a fault, the node goes on."""
        import traceback

        traceback.print_exc(file=sys.stderr)
        stream.failed(exc)
        try:
            self.publish_status(stream)
        except Exception:  # noqa: BLE001 - the status itself may be what failed
            traceback.print_exc(file=sys.stderr)

    def watch(self, now: float) -> None:
        """The stale-data watchdog: a status at once for every gearbox whose sensor just went silent."""
        for stream in self.streams.values():
            if stream.check_silence(now, self.config.stale_after):
                self._say(f"{stream.gearbox}: no accel for {self.config.stale_after:g} s (stale)")
                self.publish_status(stream)

    def publish_status(self, stream: GearboxStream) -> None:
        error = None if self.state_dir is None else self.state_dir.error
        faults = [] if error is None else [error]
        group = None if self.group is None else self.group.membership(stream)
        status = stream.status(self.node_counters, faults, group)
        self.publisher(keys.status(stream.gearbox), express=True).put(status.model_dump_json())

    def save_transitions(self) -> None:
        """Save the state of every gearbox whose alarms changed in this turn: after all the turn's
        alarms are out, so that no alarm waits for another gearbox's save."""
        transitions, self._transitions = self._transitions, []
        for stream in transitions:
            if stream.gearbox in self.streams:
                self.save(stream)

    def save(self, stream: GearboxStream) -> None:
        """Save a gearbox's state, once it has made a window (a gearbox seen for one chunk leaves
        no file behind to slow every restart)."""
        text = None
        if self.state_dir is not None and stream.monitor.counters["windows"] > 0:
            text = stream.state().model_dump_json()
            self._write(self.state_dir.state_path(stream.gearbox), text)
        if self.group is not None:
            # The standby's copy too (at every save: transitions included), from the same text.
            self.group.replicate(stream, text)

    def _write(self, path: Path, text: str) -> None:
        """Queue a state or baseline file for the state dir's writer thread (its outcome is reported
        by :meth:`report_saves`)."""
        self.state_dir.write(path, text)

    def report_saves(self) -> None:
        """The outcome of the writes done since the last turn (StateDir.settle). A failure (a full,
        read-only or vanished state dir) is the node's fault, not the data's: said once on stderr
        and in every status (node_faults, counter save_errors) until a save succeeds again;
        monitoring and alarms go on."""
        if self.state_dir is None:
            return
        was = self.state_dir.error
        for line in self.state_dir.settle():
            self._say(line)
        self.node_counters["save_errors"] = self.state_dir.failures
        if self.state_dir.error != was:
            for watched in self.watched.values():
                watched.next_status = 0.0  # every gearbox's status says so at once

    def close_state_dir(self) -> None:
        """At stop: every queued file written (their failures reported), the writer thread gone."""
        if self.state_dir is not None:
            if not self.state_dir.close(timeout=STATE_WRITE_WAIT_S):
                self._say(f"state dir {self.state_dir.path}: files still unwritten after {STATE_WRITE_WAIT_S:g} s "
                          "(a stalled disk); stopping without them")
            self.report_saves()

    def answer(self, query) -> None:
        """Reply to a state query with every watched gearbox it names."""
        asked = query.key_expr
        for gearbox, stream in self.streams.items():
            key = keys.state(gearbox)
            if asked.intersects(zenoh.KeyExpr(key)):
                query.reply(key, stream.state().model_dump_json(), encoding=zenoh.Encoding.APPLICATION_JSON)


def main(config: MonitorNodeConfig, stop: threading.Event | None = None) -> int:
    stop = stop or threading.Event()
    node = node_id("monitor")
    pattern = config.gearbox
    with open_session(config.zenoh()) as session:
        monitor = MonitorNode(config, session, node)
        if config.group is None:
            # A saved gearbox that never returns goes stale too. A group member owns only what the
            # group gives it: its state dir is read when it comes to own a gearbox.
            monitor.restore_saved(time.monotonic())
        # One subscriber for accel and tach keeps their arrival order (a block's tach before its samples).
        inbox = session.declare_subscriber(
            f"{keys.ROOT}/{pattern}/*", zenoh.handlers.FifoChannel(INBOX), allowed_origin=zenoh.Locality.REMOTE
        )
        queries = session.declare_queryable(keys.state(pattern), zenoh.handlers.FifoChannel(64))
        group = None
        if config.group is not None:
            from services.nodes.monitor_group import MonitorGroup

            group = MonitorGroup(monitor, session, config.group, config.replica_period, config.handover_wait)
            group.start()
        # Declared last: whoever sees the token finds the subscriber and the queryable already there.
        token = session.liveliness().declare_token(keys.node_token("monitor", node))
        monitor._say(f"watching {keys.accel(pattern)}")
        gc.collect()
        gc.freeze()  # the modules and the session: see MonitorNode.freeze
        next_watch = 0.0
        while not stop.is_set():
            batch = []
            for _ in range(BATCH):
                sample = inbox.try_recv()
                if sample is None:
                    break
                batch.append((str(sample.key_expr), sample.payload.to_bytes()))
            now = time.monotonic()
            if batch:
                monitor.take(batch, now)
                monitor.save_transitions()
            while (query := queries.try_recv()) is not None:
                monitor.flush_all()
                monitor.answer(query)
            monitor.housekeeping(now)
            if group is not None:
                group.poll(now)
            monitor.save_transitions()
            monitor.report_saves()
            if now >= next_watch:
                monitor.watch(now)
                monitor.evict_idle(now)
                monitor.freeze(now)
                next_watch = now + min(0.25, config.stale_after / 4)
            monitor.send()
            if not batch:
                time.sleep(0.0005)
        monitor.flush_all()
        monitor.send()
        for stream in monitor.streams.values():
            monitor.save(stream)
        if group is not None:
            group.leave()  # the last replicas to the standbys, then the member's token goes
        monitor.close_state_dir()
        for stream in monitor.streams.values():
            monitor.publish_status(stream)
        refused = {k: v for k, v in monitor.node_counters.items() if v}
        monitor._say(
            "stopped; " + ", ".join(f"{g}: {s.counters['windows']} windows, {s.counters['alarms']} alarms"
                                    for g, s in monitor.streams.items())
            + (f"; node: {', '.join(f'{k} {v}' for k, v in refused.items())}" if refused else "")
        )
        queries.undeclare()
        inbox.undeclare()
        token.undeclare()
    return 0


def run(args) -> int:
    config = load(MonitorNodeConfig, args, "monitor")
    check_state_dir(config.state_dir)  # before any connection: a bad one is a usage error at once
    return main(config, stop_event_on_signals())
