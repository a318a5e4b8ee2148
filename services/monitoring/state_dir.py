"""The monitor's state directory: per gearbox, its saved state and its learned baseline.

    <dir>/<gearbox>.state.json      the schemas.messages.MonitorState (schemas/json/monitor_state.schema.json)
    <dir>/<gearbox>.baseline.json   the baseline phase I learned (schemas/json/baseline.schema.json)

Every file is written whole or not at all (through a temporary file). A restarted monitor takes
each gearbox up where its saved state stands; files only, no Zenoh.

The files are written by one thread of their own. Replacing a file by renaming a new one over it
waits, on ext4, for the new file's data to reach the disk (``auto_da_alloc``): 3-4 ms a save on the
machine of docs/benchmarks.md, against ~0.2 ms to build the text. The state is saved at every alarm
transition, so a hundred gearboxes raising in the same turn stalled the node's loop for 0.4 s. Now
the loop only hands the text over (the newest text of a file wins), the writer thread does the
file system calls (which release the GIL), and the loop collects each write's outcome with
:meth:`StateDir.outcomes` to report it.
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path

from schemas import keys
from schemas.messages import MonitorState

# A gearbox's saved state is <gearbox> + this (beside <gearbox>.baseline.json).
STATE_SUFFIX = ".state.json"
BASELINE_SUFFIX = ".baseline.json"


def check_state_dir(path: Path | None) -> None:
    """A state directory the monitor can write, created if missing; else UsageError, before any
    connection is made."""
    from services.errors import UsageError, make_directory

    if path is None:
        return
    make_directory(path, "--state-dir")
    probe = path / f".probe-{os.getpid()}{STATE_SUFFIX}.tmp"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"--state-dir {path} is not writable: {exc.strerror or exc}") from None


def write_whole(path: Path, text: str) -> None:
    """Write ``path`` whole or not at all: through a temporary file, removed if the write fails."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


class StateDir:
    """The files of one state directory (created if missing), written by one thread."""

    def __init__(self, path: Path):
        self.path = path
        path.mkdir(parents=True, exist_ok=True)
        self._queued: dict[Path, str] = {}  # path -> newest text not yet written
        self._outcomes: list[tuple[Path, OSError | None]] = []
        self._busy = False
        self._closed = False
        self._lock = threading.Condition()
        self._thread: threading.Thread | None = None
        self.error: str | None = None  # why the last write failed, until one succeeds
        self.failures = 0  # writes that failed

    def state_path(self, gearbox: str) -> Path:
        return self.path / f"{gearbox}{STATE_SUFFIX}"

    def baseline_path(self, gearbox: str) -> Path:
        return self.path / f"{gearbox}{BASELINE_SUFFIX}"

    def load(self, gearbox: str) -> MonitorState | None:
        """The saved state of ``gearbox``, None when there is none; pydantic's ValidationError (a
        ValueError) for a file that is no state, OSError for one that cannot be read."""
        text = self.read(self.state_path(gearbox))
        return None if text is None else MonitorState.model_validate_json(text)

    def saved_gearboxes(self) -> list[str]:
        """The gearboxes with a saved state, the most recently saved first (file names that are no
        gearbox id are left out)."""

        def modified(path: Path) -> float:
            try:
                return path.stat().st_mtime
            except OSError:
                return 0.0

        gearboxes = []
        for path in sorted(self.path.glob(f"*{STATE_SUFFIX}"), key=modified, reverse=True):
            gearbox = path.name[: -len(STATE_SUFFIX)]
            if keys.is_gearbox_id(gearbox):
                gearboxes.append(gearbox)
        return gearboxes

    # -- writing, off the caller's thread --------------------------------------------------------

    def write(self, path: Path, text: str) -> None:
        """Queue ``text`` to become the whole content of ``path``; an older text of the same file
        still queued is dropped (only the newest state matters)."""
        with self._lock:
            if self._closed:
                raise RuntimeError(f"state dir {self.path} already closed")
            self._queued[path] = text
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="state-dir", daemon=True)
                self._thread.start()
            self._lock.notify_all()

    def read(self, path: Path) -> str | None:
        """The content ``path`` has, or is about to have (a text still queued wins over the file);
        None when there is neither."""
        with self._lock:
            text = self._queued.get(path)
        if text is not None:
            return text
        try:
            return path.read_text()
        except FileNotFoundError:
            return None

    def outcomes(self) -> list[tuple[Path, OSError | None]]:
        """The writes done since the last call, in order: (path, None) or (path, the error)."""
        with self._lock:
            done, self._outcomes = self._outcomes, []
        return done

    def settle(self) -> list[str]:
        """Account for the writes done since the last call: ``failures`` counts the failed ones and
        ``error`` says why the last one failed, until a write succeeds again. Returns the lines to
        say: a failure once until a write succeeds, then that it succeeded."""
        lines = []
        for path, exc in self.outcomes():
            if exc is not None:
                self.failures += 1
                error = f"state not saved: cannot write {path}: {exc.strerror or exc}"
                if self.error is None:
                    lines.append(f"{error} (monitoring goes on; said once until a save succeeds)")
                    self.error = error
            elif self.error is not None:
                lines.append(f"state saved again ({path}) after {self.failures} failed writes")
                self.error = None
        return lines

    def flush(self, timeout: float | None = None) -> bool:
        """Wait until every queued text is written (or failed); False if ``timeout`` ran out."""
        with self._lock:
            return self._lock.wait_for(lambda: not self._queued and not self._busy, timeout)

    def close(self, timeout: float | None = None) -> bool:
        """Write what is queued, then stop the writer thread; False if ``timeout`` ran out (the
        thread, a daemon, is then left to the process's exit: ``timeout`` bounds the whole wait)."""
        done = self.flush(timeout)
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        if done and self._thread is not None:
            self._thread.join()  # nothing queued and not busy: it returns at once
        return done

    def _run(self) -> None:
        while True:
            with self._lock:
                self._lock.wait_for(lambda: self._queued or self._closed)
                if not self._queued:
                    return
                path = next(iter(self._queued))
                text = self._queued.pop(path)
                self._busy = True
            error = None
            try:
                write_whole(path, text)
            except OSError as exc:
                error = exc
            with self._lock:
                self._outcomes.append((path, error))
                self._busy = False
                self._lock.notify_all()
