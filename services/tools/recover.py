"""Rewrite a truncated or damaged MCAP recording into a valid, indexed one.

A recorder that was killed (SIGKILL, a crash, a full disk) leaves a file without summary and index:
the indexed reader refuses it. A file can also be damaged in the middle (a bad block, a broken
copy): a chunk whose CRC fails, garbage over a record, a chunk's bytes gone. `recover` reads BROKEN
record by record and checks each one whole (a chunk's CRC and every record inside it; a record must
encode back to exactly the bytes it was read from). What does not check out is skipped: its byte
range is reported with the messages it held (counted from the chunk's message index when that
survived, else estimated from the mean size of the intact messages), and reading resumes at the
next record that checks out (a chunk, a metadata, schema or channel record), so every later intact
chunk is kept. Every message of every intact chunk is written, with the same channels, schemas,
times and metadata, to FIXED, which then has a summary and index; a complete file is simply copied
message by message.

Channel definitions are taken from wherever they survive (inside the chunks, or the summary of a
finished file). A message whose channel was defined only in a lost chunk has no topic to go on: it
is counted, not written.

examples:
  gearmon recover killed.mcap fixed.mcap
"""

from __future__ import annotations

import sys
from pathlib import Path

from services.recording.errors import RecordingError, UnreadableRecording
from services.recording.recover import recover
from services.recording.writer import COMPRESSIONS, DEFAULT_COMPRESSION


def configure(parser) -> None:
    parser.add_argument("broken", type=Path, metavar="BROKEN.mcap", help="the truncated or damaged recording to read")
    parser.add_argument("fixed", type=Path, metavar="FIXED.mcap", help="the indexed recording to write")
    parser.add_argument(
        "--compression", choices=sorted(COMPRESSIONS), default=DEFAULT_COMPRESSION,
        help="chunk compression of FIXED (default %(default)s)",
    )


def run(args) -> int:
    try:
        result = recover(args.broken, args.fixed, args.compression)
    except RecordingError as exc:
        sys.stderr.write(f"gearmon recover: error: {exc}\n")
        return 2 if isinstance(exc, UnreadableRecording) else 1
    except OSError as exc:  # writing FIXED: the disk filled up or went away
        sys.stderr.write(f"gearmon recover: error: cannot write {exc.filename or args.fixed}: {exc.strerror or exc}\n")
        return 1
    if result.truncated:
        how = f"input truncated: {result.stop_reason}"
    elif result.damaged:
        how = f"input finished, damaged in {len(result.damaged)} place{'s' if len(result.damaged) > 1 else ''}"
    elif result.stop_reason:
        how = f"input data complete; {result.stop_reason}"
    else:
        how = "input was complete"
    print(f"recovered {result.messages} messages on {result.channels} channels into {args.fixed} ({how})")
    for d in result.damaged:
        lost = f"{d.lost_messages} messages lost" if d.counted else f"about {d.lost_messages} messages lost (estimated from its size)"
        print(f"skipped bytes {d.start}..{d.end} ({d.bytes} bytes): {lost}; {d.reason}")
    if result.unplaced_messages:
        print(f"dropped {result.unplaced_messages} intact messages whose channel was defined only in a skipped chunk")
    return 0
