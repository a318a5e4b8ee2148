"""The exceptions of the recording layer; each message is one clear line that names the file."""

from __future__ import annotations


class RecordingError(Exception):
    """A recording that cannot be opened, read or written; the message is one clear line."""


class UnreadableRecording(RecordingError):
    """An input recording that is missing or is no MCAP file: bad input (exit code 2), where a
    recording that cannot be written is a failure of the output (exit code 1)."""
