"""MCAP recordings of gearmon traffic, in layers like the mcap package's own (the format itself,
channels, metadata names and publish times, is schemas/recording.py):

- ``writer``: :class:`~services.recording.writer.RecordingWriter`, one file being written (channels
  on first use, chunks closed on size and on a time bound, so a SIGKILL loses at most
  ``flush_interval`` seconds) and :class:`~services.recording.writer.Received`;
- ``chunk_buffer``: the recorder's fast path into the open chunk, the only module that reaches
  into the mcap writer's private parts;
- ``reader``: :class:`~services.recording.reader.RecordingReader`, front to back with the
  streaming reader, so a truncated file reads up to its cut;
- ``recover``: a truncated or damaged file rewritten into an indexed one;
- ``inspect``: what a file holds (channels, counts, spans, sample gaps, sources);
- ``continuity``: sample-index continuity of an acceleration stream (gaps, overlaps);
- ``recorder``: rotation and metadata of the files a recorder writes, and the monitor phases and
  new sources it watches for in the traffic (``PhaseWatch``); ``losses``: the samples lost on the
  way to it, per gearbox (``LossWatch``). All with no Zenoh: the node shell around them is
  services/nodes/record.py, their settings services/settings/record.py;
- ``errors``: :class:`~services.recording.errors.RecordingError`.

The rule of this layer (tests/test_recording_layers.py): it reads and writes MCAP and builds what
goes into it; it imports no zenoh, rerun or gearmodel, prints nothing and parses no arguments (the
commands do: services/nodes/record.py, services/tools/recover.py, services/tools/inspect.py).
"""
