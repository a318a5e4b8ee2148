"""Zenoh sessions for gearmon nodes: one config builder, one context manager that always closes.

Nodes connect as clients of a router (``--connect``, default tcp/127.0.0.1:7447). A node that also
listens (``--listen``) is opened as a peer, so others can reach it directly. Multicast scouting is
off unless a ``--zenoh-config`` file turns it on: discovery is explicit, and tests on one machine
never find each other by accident. The session is closed explicitly on the way out (an unclosed
session can keep the interpreter from exiting).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import sys
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path

import zenoh

from services.errors import UsageError
from services.nodes.logs import start_zenoh_log
from services.settings.fields import DEFAULT_CONNECT

_RUST_LOCATION = re.compile(r"\s+at /\S+\.rs:\d+\.?")
_JSON5_MESSAGE = re.compile(r'msg: "(.*?)"')


def zenoh_reason(exc: Exception) -> str:
    """A zenoh error as one line, without the Rust source locations zenoh appends."""
    text = _RUST_LOCATION.sub("", " ".join(str(exc).split()))
    message = _JSON5_MESSAGE.search(text)
    return message.group(1) if message else text


def _insert(config: zenoh.Config, key: str, value, flag: str) -> None:
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ValueError(f"{flag} {' '.join(value)}: {zenoh_reason(exc)}") from None


# The link protocols zenoh 1.10 knows; those with a HOST:PORT address are checked further.
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "serial", "vsock")
_HOST_PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_TLS_FILES = ("root_ca_certificate", "listen_certificate", "listen_private_key", "connect_certificate",
              "connect_private_key")


def check_endpoint(endpoint: str, flag: str, listen: bool = False) -> str:
    """``endpoint`` if it is one zenoh can use (PROTO/ADDRESS, a known protocol, a port 0-65535 for
    the IP protocols; 0 only to listen on); else ValueError naming it. zenoh itself accepts any
    such string and then retries it for ever, silently."""
    address = str(endpoint).split("?", 1)[0].split("#", 1)[0]
    proto, sep, where = address.partition("/")
    if not sep or not where:
        raise ValueError(f"{flag} {endpoint}: not an endpoint (PROTO/ADDRESS, e.g. tcp/127.0.0.1:7447)")
    if proto not in PROTOCOLS:
        raise ValueError(f"{flag} {endpoint}: unknown protocol {proto!r} (one of {', '.join(PROTOCOLS)})")
    if proto in _HOST_PORT_PROTOCOLS:
        host, colon, port = where.rpartition(":")
        if not colon or not host or not port.isdigit() or not (0 if listen else 1) <= int(port) <= 65535:
            raise ValueError(f"{flag} {endpoint}: the address must be HOST:PORT with a port {0 if listen else 1}-65535")
    return endpoint


def key_expression(text: str, flag: str | None = None) -> zenoh.KeyExpr:
    """``text`` as a zenoh key expression; ValueError with zenoh's reason (and ``flag``) if it is none."""
    try:
        return zenoh.KeyExpr(text)
    except zenoh.ZError as exc:
        what = f"{flag} {text!r}" if flag else repr(text)
        raise ValueError(f"{what} is not a key expression: {zenoh_reason(exc)}") from None


def _endpoints(config: zenoh.Config, which: str, mode: str) -> list[str]:
    """The endpoints a config lists under ``which`` ('connect' or 'listen') for ``mode``."""
    value = json.loads(config.get_json(f"{which}/endpoints"))
    if isinstance(value, dict):
        value = value.get(mode) or []
    return [str(v) for v in value or []]


def _check_tls_files(config: zenoh.Config, mode: str, where: str) -> None:
    """Every certificate and key file a TLS (or QUIC) config names must exist: zenoh would retry a
    link it cannot set up for ever, without a word."""
    endpoints = _endpoints(config, "connect", mode) + _endpoints(config, "listen", mode)
    if not any(e.startswith(("tls/", "quic/")) for e in endpoints):
        return
    for name in _TLS_FILES:
        path = json.loads(config.get_json(f"transport/link/tls/{name}"))
        if isinstance(path, str) and not Path(path).is_file():
            raise ValueError(f"{where}: transport/link/tls/{name} {path}: no such file")


def zenoh_config(
    *,
    mode: str = "client",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    zenoh_config_file: str | os.PathLike | None = None,
) -> zenoh.Config:
    """A zenoh.Config: the file (if given) first, then mode, endpoints and scouting from the flags.

    Endpoints from the flags replace those of the file only when given; multicast scouting is turned
    off unless the file sets it explicitly; a client or peer waits for its router (connect timeout
    -1) unless the file says otherwise.
    """
    if mode not in ("client", "peer", "router"):
        raise ValueError(f"mode must be 'client', 'peer' or 'router', got {mode!r}")
    file_scouting = None
    if zenoh_config_file is not None:
        path = Path(zenoh_config_file)
        if not path.is_file():
            raise ValueError(f"--zenoh-config {path}: no such file")
        try:
            config = zenoh.Config.from_file(str(path))
        except zenoh.ZError as exc:
            raise ValueError(f"--zenoh-config {path}: {zenoh_reason(exc)}") from None
        file_scouting = json.loads(config.get_json("scouting/multicast/enabled"))
    else:
        config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    if connect:
        _insert(config, "connect/endpoints", [check_endpoint(e, "--connect") for e in connect], "--connect")
    if listen:
        _insert(config, "listen/endpoints", [check_endpoint(e, "--listen", listen=True) for e in listen], "--listen")
    where = f"--zenoh-config {zenoh_config_file}" if zenoh_config_file is not None else "--connect/--listen"
    for which in ("connect", "listen"):
        for endpoint in _endpoints(config, which, mode):
            check_endpoint(endpoint, f"--{which}" if zenoh_config_file is None else f"{where}: {which} endpoint",
                           listen=which == "listen")
    _check_tls_files(config, mode, where)
    if mode != "router" and json.loads(config.get_json("connect/timeout_ms")) is None:
        # Wait for the router instead of failing: nodes may start before it (compose, systemd), and
        # zenoh clients then also reconnect by themselves when it restarts.
        config.insert_json5("connect/timeout_ms", "-1")
    if file_scouting is None:
        config.insert_json5("scouting/multicast/enabled", "false")
    return config


# Queried only as a barrier: nothing answers it, the router replies "no more replies" at once.
BARRIER_KEY = "gearmon/node/barrier"


def drain(session: zenoh.Session, timeout: float = 5.0) -> bool:
    """Wait until everything this session has put has reached its router.

    Closing a session drops what still waits in its transmission queue (measured: 2 800 of 20 000
    chunks lost behind a slow subscriber). A query travels behind those puts on the same link and
    the router answers it only once it has read them, so its final reply is a delivery barrier.
    False if the router did not answer within ``timeout`` seconds.
    """
    t_end = time.monotonic() + timeout
    for _ in session.get(BARRIER_KEY, timeout=timeout):
        pass
    return time.monotonic() < t_end


# A node still waiting for its router says so after this many seconds, then again every WAITING_EVERY_S.
WAITING_FIRST_S = 2.0
WAITING_EVERY_S = 10.0


def _say_waiting(config: zenoh.Config, waited: float) -> None:
    from services import cli

    mode = json.loads(config.get_json("mode"))
    where = ", ".join(_endpoints(config, "connect", mode)) or "(no connect endpoint: scouting)"
    sys.stderr.write(f"{cli.program}: waiting for the router at {where}: not connected after {waited:.0f} s "
                     f"(still trying; check that it runs and the address, certificates and access rules)\n")
    sys.stderr.flush()
    start_zenoh_log()  # from now on, Zenoh says why (a refused certificate, an access rule)


def _open(config: zenoh.Config) -> zenoh.Session:
    """zenoh.open, but a SIGINT or SIGTERM while it waits for the router stops the node.

    A client waits for its router without limit (connect timeout -1) inside zenoh.open, where
    Python signal handlers cannot run: Ctrl-C or `docker stop` would go unheard until the router
    appeared. So in the main thread the open runs on a helper thread while the main thread waits,
    with a handler that turns either signal into KeyboardInterrupt (the CLI exits 130); and while
    it waits, the node says so on stderr (after WAITING_FIRST_S, then every WAITING_EVERY_S), so
    that a wrong address or a refused certificate is not a silent hang.
    """
    if threading.current_thread() is not threading.main_thread():
        return zenoh.open(config)
    outcome: dict[str, object] = {}

    def opening() -> None:
        try:
            outcome["session"] = zenoh.open(config)
        except BaseException as exc:  # noqa: BLE001 - handed over to the main thread
            outcome["error"] = exc

    opener = threading.Thread(target=opening, name="zenoh-open", daemon=True)
    signals: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: signals.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    started = time.monotonic()
    next_word = started + WAITING_FIRST_S
    try:
        opener.start()
        while opener.is_alive() and not signals:
            opener.join(0.1)
            if opener.is_alive() and time.monotonic() >= next_word:
                next_word += WAITING_EVERY_S
                _say_waiting(config, time.monotonic() - started)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if signals:
        raise KeyboardInterrupt(f"signal {signals[0]} while waiting for the router")
    if "error" in outcome:
        raise outcome["error"]
    return outcome["session"]


@contextlib.contextmanager
def open_session(config: zenoh.Config, drain_timeout: float = 5.0) -> Iterator[zenoh.Session]:
    """Open a session; on exit, let what it published reach the router (see :func:`drain`), then
    close it, whatever happens inside.

    A session that cannot open (a listen port in use, a certificate file missing) is a configuration
    error: UsageError, reported as one line.
    """
    try:
        session = _open(config)
    except zenoh.ZError as exc:
        raise UsageError(f"cannot open the Zenoh session: {zenoh_reason(exc)}") from None
    start_zenoh_log()  # a node's Zenoh log: TLS, access control and connection warnings
    try:
        yield session
    finally:
        try:
            if json.loads(config.get_json("mode")) != "router" and drain_timeout > 0:
                drain(session, drain_timeout)
        finally:
            session.close()


@contextlib.contextmanager
def session_or_open(session: zenoh.Session | None, config: zenoh.Config) -> Iterator[zenoh.Session]:
    """``session`` if one is given (a caller's, left open), else one opened with ``config`` for the
    ``with`` block and closed after it (:func:`open_session`): a node's ``main`` runs in a test's
    session or in its own."""
    if session is not None:
        yield session
        return
    with open_session(config) as own:
        yield own


def node_id(role: str) -> str:
    """A unique, readable node id: role plus a short random suffix."""
    return f"{role}-{uuid.uuid4().hex[:8]}"


def add_session_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh flags every node takes. Defaults are None so a --config file can supply them."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--connect", action="append", metavar="ENDPOINT", default=None,
        help=f"endpoint of a router to connect to (repeatable; default {DEFAULT_CONNECT})",
    )
    group.add_argument(
        "--listen", action="append", metavar="ENDPOINT", default=None,
        help="also listen on ENDPOINT (repeatable); the node then runs as a peer that others can reach",
    )
    group.add_argument(
        "--zenoh-config", metavar="FILE.json5", default=None,
        help="zenoh configuration file passed through to zenoh (TLS, access control, endpoints); "
        "--connect/--listen override its endpoints",
    )


# A node asked to stop that has not stopped within this many seconds exits at once: a stop that
# stalls (a session closing towards a router that died with `up`, a loaded machine) must not leave
# it running. `up` and `docker stop` give a node 10 s before SIGKILL; this bound holds without them.
STOP_GRACE_S = 15.0


def stop_event_on_signals(grace: float | None = STOP_GRACE_S) -> "threading.Event":
    """An Event set by SIGINT or SIGTERM, so a node's loop ends and its session closes cleanly.

    Call from the main thread (the CLI shell); node ``main`` functions take the event as ``stop``.
    A second signal, or ``grace`` seconds after the first with the node still running, ends the
    process at once (exit 128 + the signal), saying so on stderr; ``grace=None`` waits for ever
    (`up`, which stops its nodes itself).
    """
    stop = threading.Event()

    def _exit_now(signum: int, why: str) -> None:
        try:
            sys.stderr.write(f"{why}: exiting now\n")
            sys.stderr.flush()
        except (OSError, ValueError):  # a closed or broken stderr must not keep it alive
            pass
        os._exit(128 + signum)

    def _handler(signum, frame):  # noqa: ARG001 - signal API
        if stop.is_set():
            _exit_now(signum, f"signal {signum} again while stopping")
        stop.set()
        if grace is not None:
            timer = threading.Timer(grace, _exit_now, (signum, f"not stopped {grace:g} s after signal {signum}"))
            timer.daemon = True
            timer.start()

    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)
    return stop
