"""Bad input to the monitor node, published by this test on the real keys of a real router.

10 000 malformed payloads — garbage bytes, wrong length, wrong dtype, an unknown schema version, a
bad header, NaN and Inf samples, a changed sample rate, stale and reordered chunks, bad tach
messages — plus oversize chunks, duplicated, swapped and missing chunks, interleaved with good data.
The monitor must keep running, count each rejection by reason, raise a sensor-fault status (never a
machine alarm), keep every bad sample out of its charts, and clear the fault once good data resumes.

"Out of the charts" is checked exactly: an in-process ConditionMonitor fed only the chunks the node
should accept produces the reference chart points, and the node's must equal them one for one.
Every decodable bad chunk carries samples of amplitude 1000 (the good ones ~0.08), so one bad sample
in a window would show.
"""

from __future__ import annotations

import json
import time

import numpy as np
import zenoh

from diagnostics.monitor import AlarmEvent, ChartEvent, ConditionMonitor
from schemas import accel_chunk
from schemas.messages import ChartPoint, NodeStatus
from services.settings import MonitorNodeConfig
from test_reliability_harness import Node, Traffic, client_config, free_port, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

FS = 30800.0
CHUNK = 308
LEARN = 30
WINDOW = 2800
MALFORMED = 10_000
OVERSIZE = 10
GOOD_EVERY = 20  # one good chunk after every 20 malformed payloads
BAD = 1000.0  # amplitude of the samples of every decodable bad chunk


def encode_raw(first_index: int, samples: np.ndarray, *, version: int = 1, rate: float = FS,
               n_header: int | None = None) -> bytes:
    """A chunk with any header values (the codec refuses to make malformed ones)."""
    header = np.zeros(1, accel_chunk.HEADER_DTYPE)
    n = samples.size if n_header is None else n_header
    header[0] = (accel_chunk.MAGIC, version, accel_chunk.HEADER_SIZE, first_index, rate, first_index / FS, n, b"m/s^2")
    return header.tobytes() + samples.tobytes()


class Feed:
    """The test's publisher on gearmon/g1/accel and /tach, and the oracle of what the node must do."""

    def __init__(self, session: zenoh.Session, seed: int = 7):
        block = dict(congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
        self.accel = session.declare_publisher("gearmon/g1/accel", **block)
        self.tach = session.declare_publisher("gearmon/g1/tach", **block)
        self.rng = np.random.default_rng(seed)
        self.next = 0
        self.accepted: list[tuple[int, np.ndarray]] = []  # what the node must take, in order
        self.expected = {"rejected_undecodable": 0, "rejected_non_finite": 0, "rejected_sample_rate": 0,
                         "rejected_oversize": 0, "rejected_stale": 0, "rejected_tach": 0, "gaps": 0,
                         "missed_samples": 0}
        self.malformed = 0
        self._kinds = [self.garbage, self.wrong_length, self.wrong_dtype, self.unknown_version, self.bad_header,
                       self.nan, self.inf, self.wrong_rate, self.stale, self.bad_tach]

    def _samples(self, amplitude: float = 0.08) -> np.ndarray:
        return (amplitude * self.rng.standard_normal(CHUNK)).astype("<f4")

    def _count(self, counter: str) -> None:
        self.expected[counter] += 1
        self.malformed += 1

    # -- good data ------------------------------------------------------------------------------

    def make_good(self, first_index: int) -> bytes:
        samples = self._samples()
        return accel_chunk.encode(first_index, FS, first_index / FS, samples)

    def good(self) -> bytes:
        payload = self.make_good(self.next)
        self.accel.put(payload)
        self.accepted.append((self.next, accel_chunk.decode(payload).samples.copy()))
        self.next += CHUNK
        return payload

    # -- structural faults of good chunks ------------------------------------------------------

    def duplicate(self) -> None:
        self.accel.put(self.good())
        self._count("rejected_stale")

    def missing(self) -> None:
        self.next += CHUNK  # this chunk is never sent
        self.expected["gaps"] += 1
        self.expected["missed_samples"] += CHUNK
        self.good()

    def swapped(self) -> None:
        """Chunks k+1 then k: k+1 arrives after a gap, k is then stale."""
        first, second = self.make_good(self.next), self.make_good(self.next + CHUNK)
        self.accel.put(second)
        self.accel.put(first)
        self.accepted.append((self.next + CHUNK, accel_chunk.decode(second).samples.copy()))
        self.next += 2 * CHUNK
        self.expected["gaps"] += 1
        self.expected["missed_samples"] += CHUNK
        self._count("rejected_stale")

    # -- malformed payloads ---------------------------------------------------------------------

    def garbage(self) -> None:
        self.accel.put(self.rng.bytes(int(self.rng.integers(0, 2000))))
        self._count("rejected_undecodable")

    def wrong_length(self) -> None:
        payload = encode_raw(self.next, self._samples(BAD))
        self.accel.put(payload[: -int(self.rng.integers(1, 4 * CHUNK))])
        self._count("rejected_undecodable")

    def wrong_dtype(self) -> None:
        self.accel.put(encode_raw(self.next, self._samples(BAD).astype("<f8")))  # float64, n as float32 count
        self._count("rejected_undecodable")

    def unknown_version(self) -> None:
        self.accel.put(encode_raw(self.next, self._samples(BAD), version=2))
        self._count("rejected_undecodable")

    def bad_header(self) -> None:
        rate = [float("nan"), 0.0, -FS, float("inf")][self.malformed % 4]
        self.accel.put(encode_raw(self.next, self._samples(BAD), rate=rate))
        self._count("rejected_undecodable")

    def nan(self) -> None:
        samples = self._samples(BAD)
        samples[int(self.rng.integers(0, CHUNK))] = np.nan
        self.accel.put(encode_raw(self.next, samples))
        self._count("rejected_non_finite")

    def inf(self) -> None:
        samples = self._samples(BAD)
        samples[int(self.rng.integers(0, CHUNK))] = -np.inf if self.malformed % 2 else np.inf
        self.accel.put(encode_raw(self.next, samples))
        self._count("rejected_non_finite")

    def wrong_rate(self) -> None:
        rate = [25600.0, 30800.5, 61600.0][self.malformed % 3]
        self.accel.put(encode_raw(self.next, self._samples(BAD), rate=rate))
        self._count("rejected_sample_rate")

    def stale(self) -> None:
        self.accel.put(encode_raw(max(0, self.next - 3 * CHUNK), self._samples(BAD)))
        self._count("rejected_stale")

    def bad_tach(self) -> None:
        self.tach.put([b"{", b'{"gearbox": "g1"}', self.rng.bytes(64), b"null"][self.malformed % 4])
        self._count("rejected_tach")

    def oversize(self) -> None:
        n = 1_000_001
        self.accel.put(encode_raw(self.next, np.full(n, BAD, "<f4")))
        self._count("rejected_oversize")

    def malformed_payload(self, i: int) -> None:
        self._kinds[i % len(self._kinds)]()


class Watch:
    """What the node publishes: chart points, alarms, statuses."""

    def __init__(self, session: zenoh.Session):
        self.charts: list[ChartPoint] = []
        self.alarms: list[bytes] = []
        self.statuses: list[NodeStatus] = []
        self._subs = [
            session.declare_subscriber("gearmon/g1/chart/*", lambda s: self.charts.append(
                ChartPoint.model_validate_json(s.payload.to_bytes()))),
            session.declare_subscriber("gearmon/g1/alarm", lambda s: self.alarms.append(s.payload.to_bytes())),
            session.declare_subscriber("gearmon/g1/status", lambda s: self.statuses.append(
                NodeStatus.model_validate_json(s.payload.to_bytes()))),
        ]


def reference(accepted, config: MonitorNodeConfig):
    """Chart points and alarms of the same ConditionMonitor fed only the chunks the node must accept."""
    monitor = ConditionMonitor(config.monitor_config())
    charts, alarms = [], []
    for first, samples in accepted:
        for event in monitor.push(first, samples):
            if isinstance(event, ChartEvent):
                charts.append((event.chart, event.window_index, event.point.x, event.point.statistic))
            elif isinstance(event, AlarmEvent):
                alarms.append((event.chart, event.window_index, event.transition))
    return charts, alarms


def test_ten_thousand_malformed_payloads(tmp_path):
    port = free_port()
    config = MonitorNodeConfig(gearbox="g1", learn=LEARN, state_dir=tmp_path / "state")
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10)
        monitor = Node(["monitor", "--gearbox", "g1", "--learn", str(LEARN), "--state-dir", str(tmp_path / "state"),
                        "--connect", f"tcp/127.0.0.1:{port}"], tmp_path).start()
        with zenoh.open(client_config(port)) as session:
            watch = Watch(session)
            feed = Feed(session)
            assert wait_for(lambda: feed.accel.matching_status.matching, 20), monitor.stderr()

            # Phase 1: good data, the baseline is learned and charting has begun.
            while feed.next < (LEARN + 10) * WINDOW:
                feed.good()
            assert wait_for(lambda: len(watch.charts) > 0, 30), monitor.stderr()
            assert not any(s.sensor_fault for s in watch.statuses)

            # Phase 2: the malformed payloads, good chunks in between (some duplicated, swapped, missing).
            started = time.monotonic()
            # Far enough apart that whole windows fit between two gaps and are charted in this phase too.
            structural = [*[feed.good] * 8, feed.duplicate, *[feed.good] * 8, feed.missing, *[feed.good] * 8,
                          feed.swapped]
            for i in range(MALFORMED):
                feed.malformed_payload(i)
                if i % GOOD_EVERY == GOOD_EVERY - 1:
                    structural[(i // GOOD_EVERY) % len(structural)]()
                if i % (MALFORMED // OVERSIZE) == 0:
                    feed.oversize()
            published_s = time.monotonic() - started
            assert monitor.alive(), monitor.stderr()
            assert wait_for(lambda: any(s.sensor_fault for s in watch.statuses), 10)

            # Phase 3: good data resumes; the fault clears after one full good window.
            end = feed.next + 10 * WINDOW
            while feed.next < end:
                feed.good()
            last = feed.next - 1
            assert wait_for(lambda: watch.statuses and watch.statuses[-1].last_index == last
                            and not watch.statuses[-1].sensor_fault, 60), (watch.statuses[-1:], monitor.stderr())
            processed_s = time.monotonic() - started
            assert monitor.alive(), monitor.stderr()
        assert monitor.stop() == 0, monitor.stderr()

    final = watch.statuses[-1]
    counters = final.counters
    for name, value in feed.expected.items():
        assert counters.get(name) == value, (name, counters.get(name), value)
    rejected = sum(v for k, v in feed.expected.items() if k.startswith("rejected_"))
    assert counters["rejected"] == rejected == feed.malformed
    assert counters["chunks"] == len(feed.accepted)
    assert counters["samples"] == sum(s.size for _, s in feed.accepted)

    # A sensor fault was raised, with reasons, while the bad data came in ...
    faulted = [s for s in watch.statuses if s.sensor_fault]
    assert faulted and all(s.faults for s in faulted)
    # ... and no machine alarm, and not one bad sample in a chart: the node's chart points are the
    # reference's, one for one.
    ref_charts, ref_alarms = reference(feed.accepted, config)
    got = [(p.chart, p.window_index, p.x, p.statistic) for p in watch.charts]
    assert len(got) == len(ref_charts)
    for (chart, window, x, stat), (rchart, rwindow, rx, rstat) in zip(got, ref_charts):
        assert (chart, window) == (rchart, rwindow)
        assert abs(x - rx) <= 1e-12 * abs(rx) and abs(stat - rstat) <= 1e-9 * (abs(rstat) + 1e-12)
    assert max(p.x for p in watch.charts) < 1.0  # the good std is ~0.08; one bad sample would give > 10
    assert len(watch.alarms) == len(ref_alarms)
    print(f"{feed.malformed} malformed payloads published in {published_s:.1f} s, all processed in "
          f"{processed_s:.1f} s; counters {json.dumps({k: counters[k] for k in sorted(counters)})}; "
          f"{len(got)} chart points equal to the reference; {len(faulted)} sensor-fault statuses")


def test_every_node_survives_garbage_on_every_key(tmp_path):
    """Garbage, truncated JSON and wrong-schema messages on every gearmon key, at every subscriber:
    monitor, recorder, alarm printer, viewer. All keep running and stop cleanly."""
    port = free_port()
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    topics = ["accel", "tach", "feature", "chart/ewma", "alarm", "status"]
    rng = np.random.default_rng(3)
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10)
        nodes = [
            Node(["monitor", "--gearbox", "*", "--state-dir", str(tmp_path / "state"), *connect], tmp_path),
            Node(["record", "--out", str(tmp_path / "run.mcap"), "--state-timeout", "0.1", *connect], tmp_path),
            Node(["alarms", *connect], tmp_path),
            Node(["view", "--headless", "--save", str(tmp_path / "view.rrd"), *connect], tmp_path),
        ]
        for node in nodes:
            node.start()
        try:
            with zenoh.open(client_config(port)) as session:
                publishers = {t: session.declare_publisher(f"gearmon/g1/{t}", congestion_control=zenoh.CongestionControl.BLOCK)
                              for t in topics}
                # Every node subscribed: each declares its liveliness token once it is.
                for role in ("monitor", "record", "alarms", "view"):
                    assert wait_for(lambda: any(True for _ in session.liveliness().get(f"gearmon/node/{role}/*", timeout=1.0))
                                    or not all(n.alive() for n in nodes), 60), {n.name: n.stderr()[-800:] for n in nodes}
                assert wait_for(lambda: all(p.matching_status.matching for p in publishers.values()), 30)
                traffic = Traffic(session)
                bad = [b"", b"{", b"null", b"[]", b'{"schema_version": 99}', b'{"gearbox": 5}', b"\xff\xfe" * 40,
                       json.dumps({"gearbox": "g1", "window_index": -1}).encode()]
                for i in range(3000):
                    payload = bad[i % len(bad)] if i % 3 else rng.bytes(int(rng.integers(1, 3000)))
                    publishers[topics[i % len(topics)]].put(payload)
                # Until the recorder and the viewer have received all of it (their statuses say so).
                assert traffic.recorder_has_all("g1") and traffic.viewer_has_all("g1"), (
                    traffic.last("record"), traffic.last("view"), {n.name: n.stderr()[-800:] for n in nodes})
                dead = [n.name for n in nodes if not n.alive()]
                assert not dead, {n.name: n.stderr()[-800:] for n in nodes if not n.alive()}
        finally:
            codes = {n.name: n.stop() for n in nodes}
    assert set(codes.values()) == {0}, (codes, {n.name: n.stderr()[-800:] for n in nodes})
    for node in nodes:
        assert "Traceback" not in node.stderr(), (node.name, node.stderr()[-1500:])
    # The alarm printer got 500 bad payloads (every sixth on the alarm key): it names the first,
    # then counts instead of writing a line for each.
    printer = [line for line in nodes[2].stderr().splitlines() if "not an alarm" in line or "not alarms" in line]
    assert 2 <= len(printer) <= 5 and printer[-1].endswith("skipped 500 payloads that are not alarms in all"), printer
