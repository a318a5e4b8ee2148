"""The one exception of the reader layer: a measurement file that cannot be read as asked.

Its message is one line that names the file and, where it applies, the line or the channel
(``data.csv: line 1203: 3 fields, the header has 4``). The CLI prints it as it is and exits 2.
"""

from __future__ import annotations


class MeasurementError(ValueError):
    """A measurement file that is unreadable, malformed, or contradicts the options given."""

    def __init__(self, path, problem: str, line: int | None = None, channel: str | None = None):
        self.path, self.problem, self.line, self.channel = str(path), problem, line, channel
        where = "".join([f": line {line}" if line is not None else "", f": channel {channel!r}" if channel is not None else ""])
        super().__init__(f"{self.path}{where}: {problem}")
