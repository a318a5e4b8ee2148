"""Live view of gearmon in Rerun: from Zenoh, or offline from a recorded MCAP file.

Shows, per gearbox: the raw acceleration as a min/max envelope (the trace's range stays true), the
feature of each window, every control chart with its centre line, limits and out-of-control points,
the alarms as a text log, the latest spectrum with mesh harmonics and sidebands marked, the
baseline, node status, and how many messages the viewer itself dropped.

The viewer never slows the pipeline: the Zenoh callback only puts messages on a bounded queue and
drops (and counts) what does not fit; all decoding and logging happens on the viewer's own loop.

Where the data goes (pick one live sink; --save may be added to any of them):
  --spawn              start a native Rerun viewer (on 127.0.0.1) and stream to it (the default)
  --serve-web          serve the web viewer and a gRPC server, both bound to 127.0.0.1
  --connect URL        stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy
                       (a --connect value without '://' is a Zenoh endpoint, as for every node)
  --save FILE.rrd      write a Rerun recording file (headless)

examples:
  gearmon view --gearbox 'gb-*'
  gearmon view --save live.rrd
  gearmon view --serve-web --web-port 9090
  gearmon view run.mcap --save run.rrd
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import zenoh

from schemas import keys
from schemas.messages import MonitorState, NodeStatus
from services.errors import UsageError
from services.nodes.session import node_id, session_or_open, stop_event_on_signals
from services.settings import ViewConfig
from services.viewer.inbox import LANES, Inbox, lane_of
from services.viewer.offline import view_recording
from services.viewer.rerun_view import RerunView, ViewResult
from services.viewer.sinks import RERUN_SCHEMES, SinkError, Sinks, new_recording


def main(config: ViewConfig, session=None, stop: threading.Event | None = None, recording=None) -> ViewResult:
    """View live traffic until ``stop`` is set (SIGINT/SIGTERM set it from the CLI)."""
    stop = stop or threading.Event()
    # The sinks first: a viewer that cannot start is reported at once, not after Zenoh connects.
    rec = recording if recording is not None else new_recording(config=config)
    sinks = Sinks(rec, config)
    sys.stderr.write(f"gearmon view: {config.gearbox} -> {'; '.join(sinks.description)}\n")
    sys.stderr.flush()
    try:
        with session_or_open(session, config.zenoh()) as session:
            return LiveView(session, rec, config).watch(stop, sinks.description)
    finally:
        sinks.close()


class LiveView:
    """A RerunView fed from Zenoh: the subscriber's callback only offers messages to the inbox,
    the view's own loop takes them, logs them, and publishes the view's status."""

    def __init__(self, session, recording, config: ViewConfig):
        self.session = session
        self.config = config
        sizes = {"events": config.queue_events, "raw": config.queue_raw}
        self.inbox = Inbox({lane: sizes[lane] for lane in LANES})
        self.me = node_id("view")
        self.view = RerunView(recording, config, query_state=_query_state(session, config.state_timeout),
                              own_node=self.me)

    def on_sample(self, sample) -> None:
        # Zenoh's thread: no decoding, no logging, never a wait.
        key = str(sample.key_expr)
        try:
            topic = keys.topic_of(key)
        except ValueError:
            topic = "events"
        self.inbox.offer(lane_of(topic), (key, sample.payload.to_bytes()))

    def watch(self, stop: threading.Event, sinks: list[str]) -> ViewResult:
        """Subscribe and show what comes until ``stop`` (or max_seconds); then what is still queued."""
        config, inbox, view = self.config, self.inbox, self.view
        selector = f"{keys.ROOT}/{config.gearbox}/**"
        subscriber = self.session.declare_subscriber(selector, self.on_sample)
        # Alive only once subscribed: whoever waits for the token misses nothing after it.
        token = self.session.liveliness().declare_token(keys.node_token("view", self.me))
        deadline = None if config.max_seconds is None else time.monotonic() + config.max_seconds
        next_counts = next_status = time.monotonic()
        try:
            while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
                item = inbox.take(timeout=0.1)
                if item is not None:
                    view.handle(*item)
                now = time.monotonic()
                if now >= next_counts:
                    view.log_counts(dict(inbox.dropped))
                    next_counts = now + config.drops_period
                if now >= next_status:
                    self.publish_status("running")
                    next_status = now + config.status_period
        finally:
            subscriber.undeclare()
            token.undeclare()
            while (item := inbox.take(timeout=0)) is not None:
                view.handle(*item)
            view.finish()
            view.log_counts(dict(inbox.dropped))
            self.publish_status("stopped")
        return view.result(sinks, inbox.accepted, inbox.dropped)

    def publish_status(self, state: str) -> None:
        """The view's own health per gearbox it shows, so its drops are visible outside Rerun too."""
        inbox = self.inbox
        counters = {
            "accepted": sum(inbox.accepted.values()),
            "dropped_raw": inbox.dropped["raw"],
            "dropped_events": inbox.dropped["events"],
            "rejected": sum(self.view.rejected.values()),
        }
        for gearbox in self.view.layout():
            status = NodeStatus(gearbox=gearbox, node=self.me, role="view", state=state, counters=counters,
                                wall_time_s=time.time())
            try:
                self.session.put(keys.status(gearbox), status.model_dump_json(),
                                 encoding=zenoh.Encoding.APPLICATION_JSON)
            except zenoh.ZError:  # a router gone away: the view goes on, the file still gets it all
                pass


def _query_state(session, timeout: float):
    def query(gearbox: str) -> MonitorState | None:
        try:
            for reply in session.get(keys.state(gearbox), timeout=timeout):
                if reply.ok is not None:
                    return MonitorState.model_validate_json(reply.ok.payload.to_bytes())
        except Exception:  # no monitor, a bad answer: the view goes on without a baseline
            return None
        return None

    return query


# --------------------------------------------------------------------- CLI


def configure(parser: argparse.ArgumentParser) -> None:
    from schemas.geometry import add_geometry_arguments
    from services.settings import STREAM_RATE_HELP, add_config_argument, default_help
    from services.settings import add_session_arguments

    parser.add_argument(
        "mcap", nargs="?", type=Path, default=None, metavar="FILE.mcap",
        help="view a recorded MCAP file instead of live Zenoh traffic",
    )
    parser.add_argument("--gearbox", default=None, metavar="PATTERN",
                        help=default_help(ViewConfig, "gearbox", "gearbox id or pattern to show (gb-*, *)"))
    sink = parser.add_mutually_exclusive_group()
    sink.add_argument("--spawn", action="store_true", help="start a native Rerun viewer and stream to it (the default)")
    sink.add_argument("--serve-web", action="store_true",
                      help="serve the web viewer and its gRPC proxy, bound to 127.0.0.1 only")
    sink.add_argument("--headless", action="store_true", help="no viewer at all (use with --save)")
    parser.add_argument("--save", type=Path, default=None, metavar="FILE.rrd",
                        help="also write everything to a Rerun .rrd file (alone: headless)")
    parser.add_argument("--no-footer", dest="footer", action="store_false", default=None,
                        help="no chunk manifest at the end of the .rrd: for runs of many hours, whose manifest "
                        "would grow in memory (`rerun rrd optimize` adds it afterwards)")
    parser.add_argument("--web-port", type=int, default=None,
                        help=default_help(ViewConfig, "web_port", "HTTP port of --serve-web"))
    parser.add_argument("--grpc-port", type=int, default=None,
                        help=default_help(ViewConfig, "grpc_port", "gRPC port of the viewer (--spawn, --serve-web)"))
    parser.add_argument("--envelope", type=int, default=None, metavar="N",
                        help=default_help(ViewConfig, "envelope", "samples per min/max point of the raw trace"))
    parser.add_argument("--spectrum-window", type=int, default=None, metavar="N",
                        help=default_help(ViewConfig, "spectrum_window", "samples in each spectrum"))
    add_geometry_arguments(parser, sample_rate=True, sample_rate_help=STREAM_RATE_HELP)
    parser.add_argument("--spectrum-period", type=float, default=None, metavar="S",
                        help=default_help(ViewConfig, "spectrum_period", "sensor seconds between spectra"))
    parser.add_argument("--queue-raw", type=int, default=None, metavar="N",
                        help=default_help(ViewConfig, "queue_raw", "acceleration and tach messages queued before the viewer drops"))
    parser.add_argument("--queue-events", type=int, default=None, metavar="N",
                        help=default_help(ViewConfig, "queue_events", "other messages queued before the viewer drops"))
    parser.add_argument("--duration", dest="max_seconds", type=float, default=None, metavar="S",
                        help="stop by itself after S wall seconds (default: until Ctrl-C)")
    add_config_argument(parser)
    add_session_arguments(parser)
    parser.epilog = (
        "--connect takes both kinds of endpoint: a Rerun URL (rerun+http://HOST:PORT/proxy) streams to\n"
        "that viewer; anything else (tcp/HOST:PORT) is a Zenoh router, as for every node."
    )


def config_from_args(args: argparse.Namespace) -> ViewConfig:
    from services.settings import load

    rerun_urls = [c for c in (args.connect or []) if "://" in c]
    zenoh_endpoints = [c for c in (args.connect or []) if "://" not in c]
    for url in rerun_urls:
        if not url.startswith(RERUN_SCHEMES):
            raise UsageError(f"--connect {url}: a Rerun URL starts with one of {', '.join(RERUN_SCHEMES)}")
    if len(rerun_urls) > 1:
        raise UsageError("--connect: give at most one Rerun URL")
    chosen = [name for name, on in (("--spawn", args.spawn), ("--serve-web", args.serve_web),
                                    ("--headless", args.headless), ("--connect URL", bool(rerun_urls))) if on]
    if len(chosen) > 1:
        raise UsageError(f"choose one viewer sink, got {' and '.join(chosen)}")
    if args.serve_web:
        sink = "serve-web"
    elif rerun_urls:
        sink = "connect"
    elif args.headless or (args.save is not None and not args.spawn):
        sink = "none"
    else:
        sink = "spawn"
    if sink == "none" and args.save is None:
        raise UsageError("--headless needs --save FILE.rrd (otherwise nothing is shown or kept)")
    if args.mcap is not None and args.max_seconds is not None:
        raise UsageError("--duration applies to live viewing, not to an MCAP file")
    ns = argparse.Namespace(**{**vars(args), "connect": zenoh_endpoints or None, "sink": sink, "url": (rerun_urls or [None])[0]})
    return load(ViewConfig, ns, "view")


def run(args: argparse.Namespace) -> int:
    config = config_from_args(args)
    if args.mcap is not None and not args.mcap.is_file():
        raise UsageError(f"FILE.mcap {args.mcap}: no such file")
    if config.save is not None and not config.save.parent.exists():
        raise UsageError(f"--save {config.save}: directory {config.save.parent} does not exist")
    stop = stop_event_on_signals()
    try:
        if args.mcap is not None:
            from services.recording.errors import RecordingError

            try:
                result = view_recording(args.mcap, config)
            except RecordingError as exc:
                raise UsageError(str(exc)) from None
        else:
            result = main(config, stop=stop)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except SinkError as exc:
        sys.stderr.write(f"gearmon view: error: {exc}\n")
        return 1
    counts = ", ".join(f"{k} {v}" for k, v in sorted(result.logged.items())) or "nothing"
    for topic, reason in sorted(result.last_rejection.items()):
        sys.stderr.write(f"gearmon view: rejected {result.rejected[topic]} {topic} payload(s), the last: {reason}\n")
    dropped = sum(result.dropped.values())
    rejected = sum(result.rejected.values())
    sys.stderr.write(
        f"gearmon view: logged {counts}; dropped {dropped}, rejected {rejected}; "
        f"gearboxes {', '.join(result.gearboxes) or 'none'} -> {'; '.join(result.sinks)}\n"
    )
    return 0
