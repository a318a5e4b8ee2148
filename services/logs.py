"""What a node writes to stderr: every line time-stamped, filtered by --log-level, and Zenoh's own
log (TLS, access control, connection warnings) switched on.

    gearmon monitor --log-level debug       # gearmon's lines, Zenoh's info and debug too
    RUST_LOG=zenoh_transport=trace gearmon record ...   # Zenoh's log as RUST_LOG says instead

Levels, from the quietest: ``error`` (only errors), ``warn`` (and warnings), ``info`` (the
default: also what a node tells as it runs: listening, baseline learned, stopped), ``debug`` and
``trace`` (Zenoh's own info and debug lines, and Python's debug logging). A gearmon line is an
error when it says ``error:``, a warning when it says ``warning:``, else info.

Each line a node writes to stderr starts with the UTC time to the millisecond, as Zenoh's own lines
do: ``2026-12-18T10:57:36.123Z gearmon monitor monitor-3f2a: gb1: learning the baseline``.
"""

from __future__ import annotations

import io
import logging
import os
import re
import sys
import threading
import time

LEVELS = ("error", "warn", "info", "debug", "trace")
DEFAULT_LEVEL = "info"
_RANK = {name: i for i, name in enumerate(LEVELS)}
# Zenoh's info lines are its start-up chatter (its id, every locator): shown from debug on.
_ZENOH_LEVEL = {"error": "error", "warn": "warn", "info": "warn", "debug": "debug", "trace": "trace"}
_PYTHON_LEVEL = {"error": logging.ERROR, "warn": logging.WARNING, "info": logging.INFO,
                 "debug": logging.DEBUG, "trace": logging.DEBUG}

_configured: str | None = None
_zenoh_started = False
_command_line = False  # set by the gearmon CLI: only then does configure() take over stderr
program = "gearmon"
"""``gearmon <command>`` of the command being run: how a node names itself in the lines it prints."""


def for_command_line(command: str = "gearmon") -> None:
    """The process is the `gearmon` command ``command`` (e.g. "gearmon monitor"): configure() may
    take over its stderr and stdout, and :data:`program` names it."""
    global _command_line, program
    _command_line = True
    program = command


def utc_stamp(now: float | None = None) -> str:
    now = time.time() if now is None else now
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(now)) + f".{int(now % 1 * 1000):03d}Z"


_STAMP = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d+Z\s+")


def unstamped(line: str) -> str:
    """A line without the time stamp in front (a node's line quoted in another's)."""
    return _STAMP.sub("", line, count=1)


def level_of(line: str) -> str:
    """The level of one gearmon line: error, warn or info (by what it says)."""
    if "error:" in line or "Traceback" in line:
        return "error"
    if "warning:" in line:
        return "warn"
    return "info"


class StampedStream(io.TextIOBase):
    """A text stream that writes whole lines to ``target``, each with the UTC time in front, and
    drops the lines below ``level``. Partial lines wait for their end; flush() passes through.
    Safe from several threads."""

    def __init__(self, target, level: str = DEFAULT_LEVEL):
        self.target = target
        self.level = level
        self._pending = ""
        self._lock = threading.Lock()

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        with self._lock:
            text = self._pending + text
            *lines, self._pending = text.split("\n")
            out = [f"{utc_stamp()} {line}\n" for line in lines if _RANK[level_of(line)] <= _RANK[self.level]]
            if out:
                self.target.write("".join(out))
        return len(text)

    def flush(self) -> None:
        with self._lock:
            self.target.flush()

    def fileno(self) -> int:
        return self.target.fileno()

    def isatty(self) -> bool:
        return self.target.isatty()

    @property
    def encoding(self):  # type: ignore[override]
        return getattr(self.target, "encoding", "utf-8")


def configure(level: str = DEFAULT_LEVEL) -> None:
    """Time-stamp and filter this process's stderr at ``level``, set Python's logging to it and
    Zenoh's log to start at the matching level (start_zenoh_log). Called once a node's settings
    are known (services.settings.load); again with another level, it changes the level. Only in the
`gearmon` command itself (for_command_line)."""
    global _configured
    if level not in _RANK:
        raise ValueError(f"log level must be one of {', '.join(LEVELS)}, got {level!r}")
    if not _command_line or not (sys.stderr is sys.__stderr__ or isinstance(sys.stderr, StampedStream)):
        return  # a library call, or someone else's stderr (a test harness capturing it): left alone
    if isinstance(sys.stderr, StampedStream):
        sys.stderr.level = level
    else:
        if not progress_enabled(sys.stderr):  # a log file or a pipe: no colour codes in Zenoh's lines
            os.environ.setdefault("NO_COLOR", "1")
        sys.stderr = StampedStream(sys.stderr, level)
        # Now, before the node takes hold of sys.stdout: Zenoh's log, started later, goes to
        # descriptor 1, which then is stderr's.
        _stdout_apart_from_fd_1()
    root = logging.getLogger()
    if _configured is None:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(name)s: %(levelname)s: %(message)s"))
        root.addHandler(handler)
    root.setLevel(_PYTHON_LEVEL[level])
    _configured = level


def start_zenoh_log() -> None:
    """Start Zenoh's own log at the configured level (RUST_LOG, when set, instead); once per
    process, and only in a node configured by configure(). services.nodes.session calls it once the
    session is open, or as soon as the node says it is still waiting for its router: a session that
    cannot open at all (a port in use, a missing certificate) is one gearmon line that gives
    Zenoh's reason, not that line and Zenoh's error besides; everything after is Zenoh's to say."""
    global _zenoh_started
    if _configured is None or _zenoh_started:
        return
    import zenoh

    # Zenoh's log is written from Rust to file descriptor 1 (configure() gave Python's stdout a
    # descriptor of its own), with its own time stamps.
    zenoh.init_log_from_env_or(_ZENOH_LEVEL[_configured])
    _zenoh_started = True


def _stdout_apart_from_fd_1() -> None:
    """Zenoh writes its log to file descriptor 1, where a node's output goes (`gearmon alarms`
    prints JSON lines there): give Python's stdout a descriptor of its own on the same file, and
    point descriptor 1 at stderr, so that the log goes with the other log lines and stdout stays
    clean."""
    try:
        sys.stdout.flush()
        fd = sys.stdout.fileno()
    except (AttributeError, ValueError, OSError):
        return  # stdout replaced (a test harness) or closed: nothing shares descriptor 1 with it
    if fd != 1:
        return
    line_buffering = getattr(sys.stdout, "line_buffering", False)
    own = os.dup(1)
    os.dup2(sys.__stderr__.fileno() if sys.__stderr__ is not None else 2, 1)
    sys.stdout = open(own, "w", buffering=1 if line_buffering else -1, encoding=sys.stdout.encoding,  # noqa: SIM115
                      errors=getattr(sys.stdout, "errors", None))


class CurrentStdout(io.TextIOBase):
    """``sys.stdout`` as it is at each write. Starting Zenoh's log gives Python's stdout a new
    descriptor and points descriptor 1 at stderr (:func:`_stdout_apart_from_fd_1`): a reference to
    ``sys.stdout`` taken before the session opened would write to stderr from then on."""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        return sys.stdout.write(text)

    def flush(self) -> None:
        sys.stdout.flush()


def progress_enabled(stream=None) -> bool:
    """Progress bars only on a terminal: a log file or a pipe gets no carriage-return noise."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
