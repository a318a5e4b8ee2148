"""The short soak: bench/soak.py for 20 s (the full one is 10 minutes, figures in docs/reliability.md).

Too short to judge memory flat (the monitor's RSS takes minutes to reach its plateau), so this checks
what 20 s can show: nothing dies, everything stops cleanly, no sample is lost or rejected, the
monitor's lag stays within what its bounded inbox can hold, and no process balloons.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FS = 30800.0
INBOX_CHUNKS, CHUNK = 4096, 308  # services/nodes/monitor.py FifoChannel(4096), the simulator's default chunk
RSS_TRIPWIRE_MB = 512  # a leak of the kind a soak exists for would pass this in seconds


def test_short_soak(tmp_path):
    out = tmp_path / "soak.json"
    result = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "soak.py"), "--duration", "20", "--speed", "10", "--gearboxes", "2",
         "--period", "2", "--json", str(out), "--workdir", str(tmp_path / "work")],
        capture_output=True, text=True, timeout=180,
    )
    assert out.exists(), f"soak.py wrote no summary (exit {result.returncode}): {result.stderr[-3000:]}"
    summary = json.loads(out.read_text())
    assert summary["died"] == [], result.stdout[-2000:]
    assert set(summary["exit_codes"].values()) == {0}, summary["exit_codes"]
    for gearbox, counters in summary["monitor_counters"].items():
        assert counters["samples"] > 0, gearbox
        assert counters["gaps"] == 0 and counters["missed_samples"] == 0 and counters["rejected"] == 0, counters
    for gearbox, lag in summary["lag"].items():
        assert lag["max_s"] < INBOX_CHUNKS * CHUNK / FS, (gearbox, lag)
    for name, rss in summary["rss"].items():
        assert rss["max_overall"] < RSS_TRIPWIRE_MB, (name, rss)
    print(json.dumps({k: summary[k] for k in ("achieved_speed", "lag", "late_chunks")}))
