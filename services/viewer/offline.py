"""The view of a recorded MCAP file: the same RerunView as live, fed by the recording's reader.

No queue (nothing to keep up with) and no Zenoh: the baseline comes from the monitor states the
recorder stored in the file's metadata. A truncated recording is shown as far as it is readable.
"""

from __future__ import annotations

import sys
from pathlib import Path

from pydantic import ValidationError

from schemas import keys
from schemas.messages import MonitorState
from schemas.recording import MONITOR_METADATA_PREFIX
from services.recording.reader import RecordingReader
from services.settings import ViewConfig
from services.viewer.rerun_view import RerunView, ViewResult
from services.viewer.sinks import Sinks, new_recording


def view_recording(path: str | Path, config: ViewConfig, recording=None) -> ViewResult:
    """Log a recorded MCAP file through the same RerunView (no queue: nothing to keep up with)."""
    rec = recording if recording is not None else new_recording(config=config)
    sinks = Sinks(rec, config)
    view = RerunView(rec, config)
    pattern = config.gearbox
    reader = RecordingReader(str(path))
    try:
        for message in reader.messages():
            try:
                gearbox = keys.gearbox_of(message.topic)
            except ValueError:
                continue
            if keys.gearbox_matches(pattern, gearbox):
                view.handle(message.topic, message.data)
        # The recorder stores each monitor's state (with its baseline) in metadata records.
        for name, record in reader.metadata.items():
            if name.startswith(MONITOR_METADATA_PREFIX) and "monitor_state" in record:
                try:
                    state = MonitorState.model_validate_json(record["monitor_state"])
                except ValidationError:
                    view.reject("state")
                    continue
                if keys.gearbox_matches(pattern, state.gearbox):
                    view.log_state(state.gearbox, state)
        view.finish()
        view.log_counts({})
    finally:
        sinks.close()
    if reader.truncated:
        sys.stderr.write(f"gearmon view: {path} is truncated ({reader.stop_reason}); showed what was readable\n")
    return view.result(sinks.description)

