"""Zenoh sessions for gearmon nodes: one context manager that always closes (the config it opens
with is built by services/settings/zenoh.py).

Nodes connect as clients of a router (``--connect``, default tcp/127.0.0.1:7447). A node that also
listens (``--listen``) is opened as a peer, so others can reach it directly. Multicast scouting is
off unless a ``--zenoh-config`` file turns it on: discovery is explicit, and tests on one machine
never find each other by accident. The session is closed explicitly on the way out (an unclosed
session can keep the interpreter from exiting).
"""

from __future__ import annotations

import contextlib
import faulthandler
import json
import os
import signal
import sys
import threading
import time
import uuid
from collections.abc import Iterator

import zenoh

from services.errors import UsageError
from services import logs
from services.logs import start_zenoh_log
from services.settings.zenoh import endpoints_of, zenoh_reason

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
    mode = json.loads(config.get_json("mode"))
    where = ", ".join(endpoints_of(config, "connect", mode)) or "(no connect endpoint: scouting)"
    sys.stderr.write(f"{logs.program}: waiting for the router at {where}: not connected after {waited:.0f} s "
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

    def _exit_now(signum: int, why: str, stacks: bool = False) -> None:
        try:
            sys.stderr.write(f"{why}: exiting now\n")
            sys.stderr.flush()
            if stacks:  # where a stop stalled: every thread's stack, on the process's own stderr
                faulthandler.dump_traceback(file=sys.__stderr__, all_threads=True)
        except (OSError, ValueError, AttributeError):  # a closed or broken stderr must not keep it alive
            pass
        os._exit(128 + signum)

    def _handler(signum, frame):  # noqa: ARG001 - signal API
        if stop.is_set():
            _exit_now(signum, f"signal {signum} again while stopping")
        stop.set()
        if grace is not None:
            timer = threading.Timer(grace, _exit_now, (signum, f"not stopped {grace:g} s after signal {signum}", True))
            timer.daemon = True
            timer.start()

    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)
    return stop
