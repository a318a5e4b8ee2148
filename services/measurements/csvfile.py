"""CSV (and .csv.gz) measurement files: one column per channel, one row per sample.

Read in blocks of lines, parsed by numpy's C parser, so a file of any length is never held whole.
Recognised on the way in:

- the delimiter: ``,`` ``;`` tab, or runs of spaces; a decimal comma with ``;`` or tab delimiters;
- a header row (any field that is not a number), and a units row right under it;
- a time column, by its header (``t``, ``time``, ``time_s``, ``Time [ms]``, ``timestamp``...), or
  in a file without a header a first column that rises by one even step: its rate is the file's own
  and is checked against ``--sample-rate``, and every row is checked to follow the previous one by
  one sample period (a missing row is an error naming its line);
- a sample-number column (``index``, ``sample``, or a headerless first column 0, 1, 2, ...): skipped;
- comment lines (``#``) and blank lines: skipped (line numbers in messages still count them).

A malformed row (a field that is not a number, a row with more or fewer fields than the header) is
a :class:`~services.measurements.errors.MeasurementError` naming its line; so is a gzip stream that
ends early.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import re
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import islice

import numpy as np

from services.measurements.base import Channel, MeasurementFile
from services.measurements.errors import MeasurementError

DELIMITERS = (",", ";", "\t")
# Lines looked at to tell the delimiter, the header and the time column apart.
SNIFF_LINES = 200
_TIME_NAME = re.compile(
    r"^\s*(t|time|times|timestamp|time_?stamp|seconds?|secs?|zeit|elapsed(_time)?)\s*"
    r"(?:[\[(]\s*(?P<unit>s|sec|ms|us|µs)\s*[\])]|_(?P<unit2>s|ms|us))?\s*$",
    re.IGNORECASE,
)
_INDEX_NAME = re.compile(r"^\s*(index|idx|sample|samples|sample_?(no|number|index)|n|no|#)\s*$", re.IGNORECASE)
# A blank (or whitespace-only) line can only follow one of these; lines that merely start with a
# space take the slower line-by-line look, which finds no blank line and parses them the same.
_MAYBE_BLANK = ("\n\n", "\n\r", "\n ", "\n\t")
_TIME_SCALE = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}


def _is_number(text: str) -> bool:
    try:
        float(text.strip('"'))
    except ValueError:
        return False
    return True


def _split(line: str, delimiter: str | None) -> list[str]:
    fields = line.split() if delimiter is None else [f.strip() for f in line.rstrip("\r\n").split(delimiter)]
    return [f[1:-1].strip() if len(f) >= 2 and f[0] == f[-1] and f[0] in "\"'" else f for f in fields]


def _content(line: str) -> bool:
    s = line.strip()
    return bool(s) and not s.startswith("#")


@dataclass
class CsvFile(MeasurementFile):
    format: str = "CSV file"
    delimiter: str | None = None
    decimal_comma: bool = False
    header_lines: int = 0  # lines before the first data row (header, units, comments, blanks)
    fields: int = 0
    trailing_delimiter: bool = False  # every row ends with the delimiter: an empty last field, not a column
    encoding: str = "utf-8-sig"
    time_column: int | None = None
    time_scale: float = 1.0
    skipped_columns: list[int] = field(default_factory=list)
    _raw: object = None
    _size: int = 0

    @classmethod
    def open(cls, path) -> "CsvFile":
        self = cls(path)
        self._size = self.path.stat().st_size
        lines = self._head()
        self._sniff(lines)
        return self

    def _text(self):
        """The file as text; ``self._raw`` is the file on disk under it (its position, in bytes of
        the file as stored, tells how far the reading is)."""
        try:
            raw = open(self.path, "rb")
        except OSError as exc:
            raise MeasurementError(self.path, f"cannot read: {exc.strerror or exc}") from None
        self._raw = raw
        binary = gzip.GzipFile(fileobj=raw, mode="rb") if self.path.name.lower().endswith(".gz") else raw
        return io.TextIOWrapper(binary, encoding=self.encoding, errors="strict", newline="")

    @contextlib.contextmanager
    def _opened(self):
        text = self._text()
        try:
            yield text
        finally:
            text.close()
            self._raw.close()  # a GzipFile given a file object leaves it open

    def progress(self) -> float | None:
        raw, size = self._raw, self._size
        if raw is None or raw.closed or not size:
            return None
        return min(raw.tell() / size, 1.0)

    def _head(self) -> list[tuple[int, str]]:
        """The first content lines with their line numbers (from 1). A file that is not UTF-8 is
        read as Latin-1 (Windows exports: 'm/s²' in a header); its numbers read the same."""
        try:
            return self._first_lines()
        except UnicodeDecodeError:
            self.encoding = "latin-1"
            return self._first_lines()

    def _first_lines(self) -> list[tuple[int, str]]:
        out = []
        with self._opened() as f:
            try:
                for number, line in enumerate(f, 1):
                    if _content(line):
                        out.append((number, line))
                        if len(out) >= SNIFF_LINES:
                            break
            except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
                self._broken(exc, len(out))
        if not out:
            raise MeasurementError(self.path, "empty: no rows")
        return out

    def _broken(self, exc: Exception, after: int | None):
        if isinstance(exc, UnicodeDecodeError):
            raise MeasurementError(self.path, "not a text file (not UTF-8)") from None
        where = "" if after is None else f" after line {after}"
        raise MeasurementError(self.path, f"the gzip stream is truncated or damaged{where} ({exc})") from None

    def _sniff(self, lines: list[tuple[int, str]]) -> None:
        texts = [text for _, text in lines]
        counts = {d: [t.count(d) for t in texts[1:] or texts] for d in DELIMITERS}
        steady = [d for d in DELIMITERS if counts[d][0] > 0 and len(set(counts[d])) == 1]
        self.delimiter = steady[0] if steady else max(DELIMITERS, key=lambda d: counts[d][0]) if any(
            counts[d][0] for d in DELIMITERS) else None
        rows = [_split(t, self.delimiter) for t in texts]
        if self.delimiter is not None and len(rows) > 1 and all(len(r) > 1 and r[-1] == "" for r in rows[1:]):
            # "1,2,3," on every data row (some loggers end each line with the delimiter)
            self.trailing_delimiter = True
            rows = [r[:-1] if r and r[-1] == "" else r for r in rows]
        # A decimal comma: ';' or tab delimited and numbers like 1,25 with no point.
        if self.delimiter != "," and any("," in f for r in rows[1:4] for f in r) and not any(
                "." in f for r in rows[1:4] for f in r):
            self.decimal_comma = True
            rows = [[f.replace(",", ".") for f in r] for r in rows]
        header = units = None
        data_at = 0
        if not all(_is_number(f) for f in rows[0]):
            header, data_at = rows[0], 1
            if len(rows) > 1 and not all(_is_number(f) for f in rows[1]) and len(rows[1]) == len(header):
                units, data_at = rows[1], 2
        if data_at >= len(rows):
            raise MeasurementError(self.path, "a header but no data rows")
        self.header_lines = lines[data_at][0] - 1
        first = rows[data_at]
        self.fields = len(first)
        if header is not None and len(header) != self.fields:
            raise MeasurementError(self.path, f"{self.fields} fields, the header has {len(header)}", line=lines[data_at][0])
        names = header if header is not None else [f"ch{i}" for i in range(self.fields)]
        names = [n or f"ch{i}" for i, n in enumerate(names)]
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise MeasurementError(self.path, f"the header names column {dup!r} twice", line=lines[0][0])
        sample = self._parse([t for _, t in lines[data_at:]], [n for n, _ in lines[data_at:]])
        # Which columns are time or a sample number.
        skipped = []
        if header is not None:
            for i, name in enumerate(names):
                m = _TIME_NAME.match(name)
                if m and self.time_column is None:
                    self.time_column = i
                    self.time_scale = _TIME_SCALE[(m.group("unit") or m.group("unit2") or "s").lower()]
                    if units is not None and units[i].strip("[]() ").lower() in _TIME_SCALE:
                        self.time_scale = _TIME_SCALE[units[i].strip("[]() ").lower()]
                elif _INDEX_NAME.match(name):
                    skipped.append(i)
        elif self.fields > 1 and len(sample) >= 3:
            step = np.diff(sample[:, 0])
            if np.all(step > 0) and np.allclose(step, step[0], rtol=1e-3, atol=0):
                if step[0] == 1 and float(sample[0, 0]).is_integer():
                    skipped.append(0)  # 0, 1, 2, ...: a sample number
                else:
                    self.time_column = 0
        self.skipped_columns = skipped
        self.channels = [Channel(n, i) for i, n in enumerate(names) if i != self.time_column and i not in skipped]
        # Channel.index is the column; units where a units row gives them.
        if units is not None:
            own = {units[c.index].strip("[]() ") for c in self.channels} - {""}
            if len(own) == 1:
                self.units = own.pop()[:12]
        if self.time_column is not None:
            t = sample[:, self.time_column] * self.time_scale
            if len(t) < 2:
                raise MeasurementError(self.path, "a time column needs at least two rows to give the rate")
            period = (t[-1] - t[0]) / (len(t) - 1)
            if not period > 0:
                raise MeasurementError(self.path, f"time column {names[self.time_column]!r} does not increase",
                                       line=lines[data_at][0])
            self.sample_rate = 1.0 / period
            self.rate_source = f"its time column {names[self.time_column]!r}"

    def _parse(self, texts: list[str], numbers) -> np.ndarray:
        """Rows of text as a (rows, fields) float64 array; a bad row is an error naming its line."""
        if self.decimal_comma:
            texts = [t.replace(",", ".") for t in texts]
        try:
            rows = np.loadtxt(texts, delimiter=self.delimiter, dtype=np.float64, ndmin=2, comments=None,
                              encoding=None, quotechar='"',
                              usecols=range(self.fields) if self.trailing_delimiter else None)
        except ValueError:
            rows = None
        if rows is not None and rows.shape[1] == self.fields:
            return rows
        for number, text in zip(numbers, texts):
            fields = _split(text, self.delimiter)
            if self.trailing_delimiter and fields and fields[-1] == "":
                fields = fields[:-1]
            if len(fields) != self.fields:
                raise MeasurementError(self.path, f"{len(fields)} fields where the file has {self.fields}", line=number)
            for i, f in enumerate(fields):
                if not _is_number(f):
                    what = "empty" if not f else f"{f!r}, not a number"
                    raise MeasurementError(self.path, f"field {i + 1} is {what}", line=number)
        raise MeasurementError(self.path, "unreadable rows", line=numbers[0])

    def _read(self, columns: list[int], size: int) -> Iterator[tuple[np.ndarray, object]]:
        time_col = self.time_column
        wanted = columns + ([time_col] if time_col is not None else [])
        number = self.header_lines
        period = None if self.sample_rate is None else 1.0 / self.sample_rate
        last_t = None
        with self._opened() as f:
            try:
                for _ in range(self.header_lines):
                    f.readline()
                while True:
                    chunk = list(islice(f, size))
                    if not chunk:
                        break
                    # Comment or blank lines are rare: looked for in the joined block (one pass in C)
                    # before line by line, which costs twice the parsing.
                    joined = "".join(chunk)
                    plain = "#" not in joined and not any(m in joined for m in _MAYBE_BLANK) and joined[:1] not in "\r\n \t"
                    keep = range(len(chunk)) if plain else [i for i, t in enumerate(chunk) if _content(t)]
                    if len(keep) == len(chunk):
                        texts, numbers = chunk, np.arange(number + 1, number + 1 + len(chunk))
                    else:
                        texts = [chunk[i] for i in keep]
                        numbers = number + 1 + np.asarray(keep, dtype=np.int64)
                    number += len(chunk)
                    if not texts:
                        continue
                    rows = self._parse(texts, numbers)[:, wanted]
                    if time_col is not None:
                        # Each row one period after the previous one (within half a period): the
                        # check is local, so a rate known to 1e-4 never accumulates into an error.
                        t = rows[:, -1] * self.time_scale
                        step = np.diff(t, prepend=t[0] - period if last_t is None else last_t)
                        off = np.abs(step - period) > 0.5 * period
                        if off.any():
                            i = int(np.argmax(off))
                            raise MeasurementError(
                                self.path, f"time {t[i] / self.time_scale:.9g} is {step[i]:.6g} s after the previous "
                                f"row, not one sample period ({period:.6g} s): a row is missing or the time is uneven",
                                line=int(numbers[i]))
                        last_t = t[-1]
                        rows = rows[:, :-1]
                    yield rows, (lambda row, numbers=numbers: f"line {int(numbers[row])}")
            except (EOFError, gzip.BadGzipFile, zlib.error, UnicodeDecodeError) as exc:
                self._broken(exc, number)

