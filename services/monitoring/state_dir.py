"""The monitor's state directory: per gearbox, its saved state and its learned baseline.

    <dir>/<gearbox>.state.json      the schemas.messages.MonitorState (schemas/json/monitor_state.schema.json)
    <dir>/<gearbox>.baseline.json   the baseline phase I learned (schemas/json/baseline.schema.json)

Every file is written whole or not at all (through a temporary file). A restarted monitor takes
each gearbox up where its saved state stands; files only, no Zenoh.
"""

from __future__ import annotations

import contextlib
import os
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
    """The files of one state directory (created if missing)."""

    def __init__(self, path: Path):
        self.path = path
        path.mkdir(parents=True, exist_ok=True)

    def state_path(self, gearbox: str) -> Path:
        return self.path / f"{gearbox}{STATE_SUFFIX}"

    def baseline_path(self, gearbox: str) -> Path:
        return self.path / f"{gearbox}{BASELINE_SUFFIX}"

    def load(self, gearbox: str) -> MonitorState | None:
        """The saved state of ``gearbox``, None when there is none; pydantic's ValidationError (a
        ValueError) for a file that is no state, OSError for one that cannot be read."""
        path = self.state_path(gearbox)
        if not path.exists():
            return None
        return MonitorState.model_validate_json(path.read_text())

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
