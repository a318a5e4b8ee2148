"""Print what an MCAP recording holds: channels, message counts, time span, sample gaps, schemas,
and what made it: the source of each gearbox (a simulator's configuration: crack, onset, noise,
seed, speed, chunk, sample rate, model parameters, gearmon version).

Reads the file front to back with the streaming reader, so a truncated recording (a killed
recorder) is inspected as far as it is readable, and says so. For every acceleration channel the
chunks' sample indices are checked: a gap is a chunk that starts after the previous one ended
(samples missing), an overlap one that starts before (samples repeated).

examples:
  gearmon inspect run.mcap
  gearmon inspect run.mcap --json
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path

from services.recording.errors import RecordingError
from services.recording.inspect import render, summarize


def configure(parser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE.mcap", help="the recording to inspect")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def run(args) -> int:
    try:
        summary = summarize(args.file)
    except RecordingError as exc:
        sys.stderr.write(f"gearmon inspect: error: {exc}\n")
        return 2
    if args.json:
        print(json.dumps(asdict(summary), sort_keys=True))
    else:
        sys.stdout.write(render(summary))
    if summary.truncated:  # summarised as far as readable, and the exit code says the file is damaged
        sys.stderr.write(f"gearmon inspect: error: {args.file} is truncated ({summary.stop_reason}); the summary "
                         f"covers what is readable, `gearmon recover` keeps every intact chunk\n")
        return 2
    return 0
