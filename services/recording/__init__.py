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
- ``recorder``: rotation and metadata of the files a recorder writes, and what it watches in the
  traffic (monitor phases, samples lost on the way), all with no Zenoh: the node shell around it
  is services/nodes/record.py;
- ``errors``: :class:`~services.recording.errors.RecordingError`.

The rule of this layer: it reads and writes MCAP and builds what goes into it; it imports no zenoh
and no rerun, prints nothing and parses no arguments (the commands do: services/nodes/record.py,
services/tools/recover.py, services/tools/inspect.py).
"""
