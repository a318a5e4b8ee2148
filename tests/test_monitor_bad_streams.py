"""Streams that used to blind or bog down a live monitor, sent on the real keys through a real router
to `gearmon monitor` processes:

- one tach message with 1 000 000 far-future pulses (18 MB), accepted whole, cost the monitor CPU
  for good (every later push scanned them);
- one chunk at first_index 2**62 made every later good chunk "stale", across restarts, and
  overflowed missed_samples past int64;
- 3 000 new gearbox ids, one chunk each, grew memory for good, lagged the good stream into a false
  "stale", left 3 000 state files and a 20 s restart;
- a dead sensor (stuck at 0 or 9.81, saturated at +/-3e38, sparse 1e6 spikes) raised machine alarms
  and never a sensor fault.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from schemas import accel_chunk, keys
from schemas.messages import Alarm, ChartPoint, NodeStatus
from test_reliability_harness import Node, client_config, free_port, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

FS, CHUNK, WINDOW, LEARN = 30800.0, 308, 2800, 10
BLOCK = dict(congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)


class Gearbox:
    """The test's sensor of one gearbox and what the monitor publishes about it."""

    def __init__(self, session: zenoh.Session, gearbox: str = "g1", seed: int = 0):
        self.gearbox = gearbox
        self.accel = session.declare_publisher(keys.accel(gearbox), **BLOCK)
        self.tach = session.declare_publisher(keys.tach(gearbox), **BLOCK)
        self.rng = np.random.default_rng(seed)
        self.next = 0
        self.statuses: list[NodeStatus] = []
        self.alarms: list[Alarm] = []
        self.charts: list[ChartPoint] = []
        self._subs = [
            session.declare_subscriber(keys.status(gearbox), lambda s: self.statuses.append(
                NodeStatus.model_validate_json(s.payload.to_bytes()))),
            session.declare_subscriber(keys.alarm(gearbox), lambda s: self.alarms.append(
                Alarm.model_validate_json(s.payload.to_bytes()))),
            session.declare_subscriber(keys.chart(gearbox, "shewhart"), lambda s: self.charts.append(
                ChartPoint.model_validate_json(s.payload.to_bytes()))),
        ]

    def put(self, first: int, samples: np.ndarray) -> None:
        self.accel.put(accel_chunk.encode(first, FS, first / FS, np.asarray(samples, dtype="<f4")))

    def good(self, windows: float) -> None:
        end = self.next + int(windows * WINDOW)
        while self.next < end:
            self.put(self.next, self.rng.normal(0.0, 0.08, CHUNK))
            self.next += CHUNK

    def align(self) -> None:
        """Good samples up to the next window boundary (windows start at multiples of WINDOW)."""
        end = -(-self.next // WINDOW) * WINDOW
        while self.next < end:
            n = min(CHUNK, end - self.next)
            self.put(self.next, self.rng.normal(0.0, 0.08, n))
            self.next += n

    def samples(self, make, windows: int) -> None:
        """``make(n, rng)`` samples, chunked, from the next index on."""
        x = make(windows * WINDOW, self.rng)
        for i in range(0, len(x), CHUNK):
            self.put(self.next, x[i:i + CHUNK])
            self.next += len(x[i:i + CHUNK])

    def status(self) -> NodeStatus | None:
        mine = [s for s in self.statuses if s.role == "monitor"]
        return mine[-1] if mine else None

    def counter(self, name: str) -> int:
        s = self.status()
        return -1 if s is None else s.counters.get(name, 0)


def start_monitor(port: int, tmp_path: Path, *extra: str, name: str = "monitor") -> Node:
    return Node(["monitor", "--gearbox", "*", "--learn", str(LEARN), "--state-dir", str(tmp_path / "state"),
                 "--connect", f"tcp/127.0.0.1:{port}", *extra], tmp_path, name=name).start()


def monitor_up(session: zenoh.Session, monitor: Node, before: set[str] = frozenset()) -> None:
    """Until a monitor (another than those in ``before``) holds its liveliness token."""
    def tokens():
        return {str(r.ok.key_expr) for r in session.liveliness().get("gearmon/node/monitor/*", timeout=1.0) if r.ok}
    assert wait_for(lambda: bool(tokens() - set(before)) or not monitor.alive(), 60), monitor.stderr()
    assert monitor.alive(), monitor.stderr()


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def router(port: int, tmp_path: Path) -> Node:
    node = Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path).start()
    assert wait_for(lambda: "listening" in node.stderr(), 10), node.stderr()
    return node


@contextlib.contextmanager
def charting(tmp_path: Path, *extra: str):
    """A router, a monitor (``extra`` flags) and the test's gearbox g1, its baseline learned and 5
    windows charted: (port, session, gearbox, monitor)."""
    port = free_port()
    with router(port, tmp_path):
        monitor = start_monitor(port, tmp_path, *extra, name="monitor-1")
        with zenoh.open(client_config(port)) as session:
            monitor_up(session, monitor)
            g = Gearbox(session)
            assert wait_for(lambda: g.accel.matching_status.matching and g.tach.matching_status.matching, 30)
            g.good(LEARN + 5)
            assert wait_for(lambda: len(g.charts) >= 5, 30), monitor.stderr()
            yield port, session, g, monitor


def test_a_flood_of_far_future_tach_pulses_is_refused_or_dropped_not_kept(tmp_path):
    with charting(tmp_path) as (_, session, g, monitor):
        far = 10**15  # 18 bytes a pulse in JSON

        def tach(start: int, end: int, pulses) -> bytes:
            return json.dumps({"schema_version": 1, "gearbox": "g1", "sample_rate": FS, "block_start_index": start,
                               "block_end_index": end, "pulse_indices": list(pulses)}).encode()

        # The message of the report: 1 000 000 pulses far in the future, 18 MB, in one valid message.
        flood = tach(0, 2**62, range(far, far + 10**6))
        assert len(flood) > 17_000_000
        g.tach.put(flood)
        # The largest a message may be: as many far pulses as may wait, in a block of its own.
        g.tach.put(tach(far, far + 10**6, range(far, far + 10**6, 100)))  # 10 000 pulses
        g.tach.put(tach(far, far + 10**6, range(far, far + 10**6, 100)))  # the cap is full: refused
        # Pulses outside their own block, and past int64.
        g.tach.put(tach(0, 100, [500]))
        g.tach.put(tach(2**63 - 10, 2**63 + 10, [2**63]))
        g.good(5)
        assert wait_for(lambda: g.counter("far_pulses") == 10_000, 30), (g.status(), monitor.stderr())
        assert g.counter("rejected_tach") == 4
        cpu0, t0 = cpu_seconds(monitor.pid), time.monotonic()
        g.good(30)
        last = g.next - 1
        assert wait_for(lambda: g.status().last_index == last, 30)
        cores = (cpu_seconds(monitor.pid) - cpu0) / (time.monotonic() - t0)
        faults = [f for s in g.statuses for f in s.faults if "tach" in f]
        assert monitor.stop() == 0, monitor.stderr()
    assert "Traceback" not in monitor.stderr(), monitor.stderr()
    assert any("oversize tach message" in f for f in faults) and any("outside their block" in f for f in faults)
    assert any("more than 10000" in f for f in faults), faults
    print(f"tach flood: 4 messages refused, 10 000 far pulses dropped; the monitor then used {cores:.2f} cores "
          f"for 30 windows sent back to back")


def test_a_jump_of_the_sample_index_resynchronises_with_the_same_baseline_across_a_restart(tmp_path):
    with charting(tmp_path) as (port, session, g, first):
        baseline = json.loads((tmp_path / "state" / "g1.baseline.json").read_text())
        # One chunk far ahead, then the good stream goes on where it was.
        g.put(2**62, g.rng.normal(0.0, 0.08, CHUNK))
        charted = len(g.charts)
        g.good(10)
        assert wait_for(lambda: len(g.charts) >= charted + 8, 30), (g.status(), first.stderr())
        s = g.status()
        assert wait_for(lambda: g.counter("jumps") == 2, 10), g.status()
        s = g.status()
        assert s.counters["rejected_stale"] == 0 and s.counters["missed_samples"] == 0, s.counters
        after_jump = g.charts[charted:]
        # The same charts go on: the centre line is the baseline's, window numbers keep rising.
        assert {p.cl for p in after_jump} == {baseline["features"]["std"]["mu0"]}
        indices = [p.window_index for p in g.charts]
        assert indices == sorted(indices) and len(set(indices)) == len(indices)
        assert max(indices) < 10**6  # numbered on, not by the index 2**62

        # Now the monitor goes down right after such a chunk: its saved state expects 2**62 + 308.
        g.put(2**62, g.rng.normal(0.0, 0.08, CHUNK))
        assert wait_for(lambda: g.counter("jumps") == 3 and g.status().last_index == 2**62 + CHUNK - 1, 30)
        before = {str(r.ok.key_expr) for r in session.liveliness().get("gearmon/node/monitor/*", timeout=1.0) if r.ok}
        assert first.stop() == 0, first.stderr()
        saved = json.loads((tmp_path / "state" / "g1.state.json").read_text())
        assert saved["monitor"]["windower"]["start"] >= 2**62
        second = start_monitor(port, tmp_path, name="monitor-2")
        monitor_up(session, second, before)
        charted = len(g.charts)
        g.good(10)
        assert wait_for(lambda: len(g.charts) >= charted + 8, 30), (g.status(), second.stderr())
        assert g.counter("jumps") == 4 and g.counter("rejected_stale") == 0, g.status()
        assert {p.cl for p in g.charts[charted:]} == {baseline["features"]["std"]["mu0"]}
        assert g.status().counters["missed_samples"] < 2**32
        assert second.stop() == 0, second.stderr()
    assert "resumed from" in second.stderr() and "baseline learned" not in second.stderr()
    for node in (first, second):
        assert "Traceback" not in node.stderr(), node.stderr()
    print(f"index jumps: {g.counter('jumps')} resynchronised, {len(g.charts)} chart points, "
          f"missed_samples {g.counter('missed_samples')}")


@pytest.mark.parametrize(("cap", "evict_after"), [(50, 2.0), pytest.param(256, 60.0, marks=pytest.mark.slow)],
                         ids=["small cap", "defaults"])
def test_thousands_of_new_gearbox_ids_are_capped_counted_and_evicted_and_leave_no_state(tmp_path, cap, evict_after):
    junk = 3000
    flags = ["--max-gearboxes", str(cap), "--evict-after", str(evict_after)]
    with charting(tmp_path, *flags) as (port, session, g, first):
        rss_before = rss_mb(first.pid)
        chunk = accel_chunk.encode(0, FS, 0.0, np.zeros(CHUNK, "<f4") + 0.01)
        started = time.monotonic()
        for i in range(junk):
            session.put(f"gearmon/junk-{i}/accel", chunk, congestion_control=zenoh.CongestionControl.BLOCK)
            if i % 100 == 99:
                g.good(0.11)  # the good stream goes on between them: one chunk each time
        g.good(5)
        last = g.next - 1
        assert wait_for(lambda: g.status().last_index == last, 30), g.status()
        lag = time.monotonic() - started
        assert not any("stale" in f for s in g.statuses for f in s.faults)  # it never lagged so far behind
        # Every junk id was either refused at once or made a stream that is dropped once idle.
        assert wait_for(lambda: g.counter("gearboxes_refused") + g.counter("gearboxes_evicted") == junk,
                        evict_after + 30), \
            {k: v for k, v in g.status().counters.items() if "gearbox" in k}
        rss_after = rss_mb(first.pid)
        refused, evicted = g.counter("gearboxes_refused"), g.counter("gearboxes_evicted")
        assert refused >= junk - 2 * cap
        g.good(5)
        assert wait_for(lambda: g.status().last_index == g.next - 1, 30)
        before = {str(r.ok.key_expr) for r in session.liveliness().get("gearmon/node/monitor/*", timeout=1.0) if r.ok}
        assert first.stop() == 0, first.stderr()
        files = sorted(p.name for p in (tmp_path / "state").iterdir())
        assert files == ["g1.baseline.json", "g1.state.json"], files[:10]
        # A restart reads one gearbox and picks up the good stream again.
        t0 = time.monotonic()
        second = start_monitor(port, tmp_path, *flags, name="monitor-2")
        monitor_up(session, second, before)
        restart_s = time.monotonic() - t0
        charted = len(g.charts)
        g.good(5)
        assert wait_for(lambda: len(g.charts) >= charted + 4, 30), second.stderr()
        assert second.stop() == 0, second.stderr()
    refusing = [line for line in first.stderr().splitlines() if "refusing" in line]
    assert 1 <= len(refusing) <= 3, refusing  # said once in 10 s, not per message
    assert "Traceback" not in first.stderr() + second.stderr()
    print(f"{junk} junk ids at max-gearboxes {cap}: {refused} refused, {evicted} evicted once idle; good stream caught up {lag:.1f} s after the "
          f"flood began, never stale; RSS {rss_before:.0f} -> {rss_after:.0f} MB; restart up in {restart_s:.1f} s "
          f"with {len(files)} files")


def stuck(value):
    return lambda n, rng: np.full(n, value)


def saturated(n, rng):
    return np.where(rng.random(n) < 0.5, -3e38, 3e38)


def spikes(n, rng):
    """A 1e6 spike every 500 samples or so: sparse, and in every window."""
    x = rng.normal(0.0, 0.08, n)
    x[np.arange(0, n, 500) + rng.integers(0, 500, len(range(0, n, 500)))] = 1e6
    return x


def test_a_dead_sensor_is_a_sensor_fault_and_raises_no_machine_alarm(tmp_path):
    dead = {"flat line at 0": stuck(0.0), "flat line at 9.81": stuck(9.81), "clipping": saturated, "spikes": spikes}
    seen: dict[str, list[str]] = {}
    dead_ranges: list[tuple[int, int]] = []
    with charting(tmp_path) as (_, session, g, monitor):
        for kind, make in dead.items():
            # The sensor dies at a window boundary (a window half good, half dead is left out: it
            # may or may not look dead, see docs/reliability.md).
            g.align()
            last = g.next - 1
            assert wait_for(lambda: g.status().last_index == last, 30)
            charted = len(g.charts)
            dead_from = g.next
            g.samples(make, 10)
            dead_ranges.append((dead_from, g.next))
            assert wait_for(lambda: g.status().sensor_fault and any(kind in f for f in g.status().faults), 30), \
                (kind, g.status())
            seen[kind] = [f for f in g.status().faults if kind in f]
            assert len(g.charts) == charted  # not one window of it charted
            g.good(3)  # the sensor comes back: the fault clears after a full good window
            last = g.next - 1
            assert wait_for(lambda: g.status().last_index == last and not g.status().sensor_fault, 30), \
                (kind, g.status())
        counters = g.status().counters
        assert monitor.stop() == 0, monitor.stderr()
    # No machine alarm from a dead window (the healthy ones are charted as ever, false alarms of a
    # 10-window baseline included).
    starts = [round(a.window_start_s * FS) for a in g.alarms]
    assert not [i for i in starts if any(a <= i < b for a, b in dead_ranges)], (starts, dead_ranges)
    assert counters["sensor_fault_windows"] == 40 and counters["rejected"] == 0, counters
    print("dead sensors, each a sensor fault and no alarm: " + "; ".join(f"{k}: {v[0]}" for k, v in seen.items()))
