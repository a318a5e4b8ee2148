"""What an .rrd file holds, read back with Rerun's own reader: what the viewer's tests assert on.

The viewer itself never reads files back; this lives with the tests that do.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from services.viewer.entities import SENSOR_TIME


def recorded_rows(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """What an .rrd file holds, read with Rerun's own reader: entity path -> rows in time order.

    Each row maps a timeline to its value (``sensor_time`` in float seconds, ``window`` as int;
    absent on static rows) and each component (``Scalars:scalars``, ``TextLog:text``, ...) to its
    first value (tensors such as ``BarChart:values`` as a float array). For tests, checks and
    summaries.
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rows: dict[str, list[dict[str, Any]]] = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        columns = {}
        for name in batch.schema.names:
            if name.startswith("rerun.controls"):
                continue
            col = batch.column(name)
            if pa.types.is_duration(col.type):
                columns[name] = [None if v is None else v / 1e9 for v in col.cast(pa.int64()).to_pylist()]
            else:
                columns[name] = [_first(v) for v in col.to_pylist()]
        out = rows.setdefault(chunk.entity_path, [])
        for i in range(chunk.num_rows):
            out.append({name: values[i] for name, values in columns.items()})
    for entity_rows in rows.values():
        entity_rows.sort(key=lambda r: (r.get(SENSOR_TIME) is not None, r.get(SENSOR_TIME) or 0.0))
    return rows


def _first(value):
    """A component batch's first element; tensors become float arrays."""
    if isinstance(value, list):
        if not value:
            return None
        value = value[0]
    if isinstance(value, dict) and "buffer" in value and "shape" in value:
        return np.asarray(value["buffer"], dtype=np.float64)
    return value
