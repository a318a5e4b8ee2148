"""The errors a command reports to its user as one line (exit code 2), raised by library code and
caught by the CLI (services/cli.py)."""

from __future__ import annotations


class UsageError(Exception):
    """A bad argument found after parsing (a value out of range, an unwritable path)."""


def make_directory(path, what: str) -> None:
    """Create the directory ``path`` (and its parents) if it is missing; UsageError naming ``what``
    (the flag, e.g. "--out") when it is a file or cannot be created."""
    if path.exists() and not path.is_dir():
        raise UsageError(f"{what} {path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{what} {path}: cannot create the directory ({exc.strerror or exc})") from None
