"""The derived tach (diagnostics.tachless): shaft angle and revolutions from a mesh harmonic's phase.

Against known angles: synthetic mesh tones whose phase is the integral of a chosen speed, and the
simulated gearbox, whose speed schedule fixes its true angle. Streaming contract: chunking and a
saved state change nothing, to the bit; gaps, noise and a vanishing harmonic are handled, never
raised."""

from __future__ import annotations

import json

import numpy as np
import pytest

from diagnostics.errors import ParameterError
from diagnostics.tachless import TachlessTracker

FS, TEETH, SHAFT = 30_800.0, 14, 22.0


def mesh_signal(speed_hz: np.ndarray, fs: float, teeth: int, noise: float = 0.1, seed: int = 0):
    """A gear-like signal: the first three mesh harmonics and a once-per-revolution modulation (the
    sidebands a crack or an eccentricity makes) on the shaft angle that ``speed_hz`` integrates to,
    plus white noise. Returns (signal, true angle in revolutions)."""
    angle = np.cumsum(speed_hz) / fs
    mesh = 2 * np.pi * teeth * angle
    am = 1 + 0.3 * np.cos(2 * np.pi * angle)
    x = am * (np.cos(mesh) + 0.5 * np.cos(2 * mesh + 0.4) + 0.3 * np.cos(3 * mesh + 1.1))
    return x + noise * np.random.default_rng(seed).normal(size=x.size), angle


def run(tracker: TachlessTracker, x: np.ndarray, chunks, first: int = 0):
    """Push x in chunks of the given sizes; (segments, flat samples, pulses)."""
    segments, start = [], 0
    for size in chunks:
        segments += tracker.push(first + start, x[start : start + size])
        start += size
    return segments


def chunk_sizes(n: int, seed: int, top: int = 5000) -> list[int]:
    rng = np.random.default_rng(seed)
    sizes = []
    while sum(sizes) < n:
        sizes.append(int(rng.integers(1, top)))
    sizes[-1] -= sum(sizes) - n
    return sizes


def angle_error(segments, true_angle: np.ndarray, first: int = 0) -> np.ndarray:
    """Derived minus true angle (revolutions) over the locked samples, its constant removed (the
    derived angle's zero is arbitrary)."""
    idx = np.concatenate([np.arange(s.first_index, s.first_index + len(s.samples)) for s in segments if s.locked])
    derived = np.concatenate([s.angle for s in segments if s.locked])
    error = derived - true_angle[idx - first]
    return error - error.mean()


def flat(segments):
    return (np.concatenate([s.samples for s in segments]), np.concatenate([s.pulses for s in segments]),
            np.concatenate([s.angle if s.locked else np.full(len(s.samples), np.nan) for s in segments]))


def test_steady_speed_off_nominal_gives_the_true_revolutions():
    speed = np.full(int(4 * FS), 22.6)  # 2.7 % above the nominal 22 Hz
    x, angle = mesh_signal(speed, FS, TEETH)
    tracker = TachlessTracker(FS, TEETH, SHAFT)
    segments = run(tracker, x, [308] * (x.size // 308 + 1))
    samples, pulses, _ = flat(segments)
    assert np.array_equal(samples, x[: samples.size])  # every sample passes, in order, unchanged
    assert x.size - samples.size <= tracker.latency
    assert tracker.counters == {"locks": 1, "losses": 0, "failed_searches": 0, "pulses": len(pulses)}
    assert tracker.speed_hz == pytest.approx(22.6, rel=1e-4)
    assert np.all(np.abs(np.diff(pulses) - FS / 22.6) <= 1.0)  # whole samples around 1362.8
    error = angle_error(segments, angle)
    assert 360 * np.sqrt(np.mean(error**2)) < 0.5 and 360 * np.max(np.abs(error)) < 2.0  # degrees of shaft


def test_any_chunking_and_a_saved_state_give_the_same_output_to_the_bit():
    speed = 22.0 * (1 + 0.02 * np.sin(2 * np.pi * 1.5 * np.arange(int(3 * FS)) / FS))
    x, _ = mesh_signal(speed, FS, TEETH, seed=3)
    reference = flat(run(TachlessTracker(FS, TEETH, SHAFT), x, [x.size]))
    for seed in (1, 2):
        got = flat(run(TachlessTracker(FS, TEETH, SHAFT), x, chunk_sizes(x.size, seed)))
        for a, b in zip(reference, got):
            np.testing.assert_array_equal(a, b)
    # Stopped after 1.3 s, saved through JSON, restored, continued: the same.
    first = TachlessTracker(FS, TEETH, SHAFT)
    cut = int(1.3 * FS)
    head = run(first, x[:cut], chunk_sizes(cut, 5))
    restored = TachlessTracker.from_state(json.loads(json.dumps(first.state())))
    tail = run(restored, x[cut:], chunk_sizes(x.size - cut, 6), first=cut)
    for a, b in zip(reference, flat(head + tail)):
        np.testing.assert_array_equal(a, b)


def test_noise_alone_never_locks_and_passes_every_sample_on():
    x = np.random.default_rng(0).normal(size=int(2 * FS))
    tracker = TachlessTracker(FS, TEETH, SHAFT)
    segments = run(tracker, x, [1000] * (x.size // 1000))
    assert not any(s.locked for s in segments) and tracker.counters["locks"] == 0
    assert tracker.counters["failed_searches"] == x.size // tracker.acquire
    samples, pulses, _ = flat(segments)
    assert pulses.size == 0 and np.array_equal(samples, x[: samples.size])


def test_a_vanishing_harmonic_loses_the_lock_and_a_gap_starts_again():
    speed = np.full(int(3 * FS), 22.0)
    x, _ = mesh_signal(speed, FS, TEETH, noise=0.01)
    x[int(1.5 * FS):] = 0.01 * np.random.default_rng(1).normal(size=x.size - int(1.5 * FS))  # the gear stops
    tracker = TachlessTracker(FS, TEETH, SHAFT)
    segments = run(tracker, x, [500] * (x.size // 500 + 1))
    assert tracker.counters["losses"] == 1 and not tracker.locked
    last_pulse = flat(segments)[1][-1]
    assert last_pulse < 1.5 * FS + tracker.latency
    # A gap: what was held goes out (the samples continue to the end), the search starts again.
    y, _ = mesh_signal(np.full(int(2 * FS), 22.0), FS, TEETH, seed=2)
    after = tracker.push(10_000_000, y)
    before = [s for s in after if s.first_index < 10_000_000]
    assert sum(len(s.samples) for s in segments + before) == x.size
    assert tracker.locked and tracker.counters["locks"] == 2
    assert all(s.first_index >= 10_000_000 for s in after[len(before):])


@pytest.mark.parametrize("fs, shaft, teeth", [(25_000.0, 23.7, 23), (10_000.0, 3.0, 61)])
def test_a_rate_that_is_no_multiple_of_the_speed(fs, shaft, teeth):
    """25 kHz at 23.7 Hz is 1 054.85 samples per revolution; 10 kHz at 3 Hz 3 333.3."""
    speed = np.full(int(12 * fs / shaft * 3), shaft)
    x, angle = mesh_signal(speed, fs, teeth)
    tracker = TachlessTracker(fs, teeth, shaft)
    segments = run(tracker, x, [777] * (x.size // 777 + 1))
    pulses = flat(segments)[1]
    assert tracker.speed_hz == pytest.approx(shaft, rel=1e-3)
    assert np.mean(np.diff(pulses)) == pytest.approx(fs / shaft, abs=0.05)
    assert 360 * np.sqrt(np.mean(angle_error(segments, angle) ** 2)) < 0.5


def test_a_run_up_is_followed():
    """10 to 22 Hz in 8 s (the study's quick run-up, raised cosine), searched from a nominal 10 Hz."""
    t = np.arange(int(10 * FS)) / FS
    speed = 10.0 + 12.0 * 0.5 * (1 - np.cos(np.pi * np.clip(t / 8.0, 0, 1)))
    x, angle = mesh_signal(speed, FS, TEETH)
    tracker = TachlessTracker(FS, TEETH, 10.0)
    segments = run(tracker, x, [308] * (x.size // 308 + 1))
    assert tracker.counters["losses"] == 0 and tracker.speed_hz == pytest.approx(22.0, rel=1e-3)
    error = angle_error(segments, angle)
    assert 360 * np.sqrt(np.mean(error**2)) < 1.0


def test_misuse_is_refused_naming_the_parameter():
    for kwargs, match in [
        ({"teeth": 0}, "teeth"),
        ({"shaft_hz": -1.0}, "shaft_hz"),
        ({"harmonic": 2, "speed_range": 0.3}, "speed_range"),
        ({"bandwidth": 30.0}, "bandwidth"),
        ({"harmonic": 60}, "Nyquist"),
    ]:
        with pytest.raises(ParameterError, match=match):
            TachlessTracker(**{"sample_rate": FS, "teeth": TEETH, "shaft_hz": SHAFT, **kwargs})


def test_the_simulated_gearbox_steady():
    """The paper's gearbox at 22 Hz with its noise: the true angle is sample / 1400 revolutions."""
    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters

    gb = Gearbox(GearParameters(), noise_var=0.001, seed=0)
    block = gb.generate(int(3 * gb.fs))
    tracker = TachlessTracker(gb.fs, TEETH, SHAFT)
    segments = run(tracker, block.signal, [308] * (block.signal.size // 308))
    true = np.arange(block.signal.size) * SHAFT / gb.fs
    assert 360 * np.sqrt(np.mean(angle_error(segments, true) ** 2)) < 1.0
    pulses = flat(segments)[1]
    # The derived revolutions are the simulator's, shifted by a constant (the arbitrary zero).
    shift = (pulses[0] - block.tach_indices[0]) % 1400
    assert np.all(np.abs((pulses - block.tach_indices[0] - shift) % 1400 - 700) >= 690)


# -- in the ConditionMonitor ---------------------------------------------------------------------


def _values(events) -> np.ndarray:
    """(window index, feature values...) of every FeatureEvent: NaN compares equal in assert_array_equal."""
    from diagnostics.monitor import FeatureEvent

    return np.array([[e.window_index, *e.values.values()] for e in events if isinstance(e, FeatureEvent)])


def _monitor_run(config, x, chunks, pulses=None):
    from diagnostics.monitor import ConditionMonitor

    monitor = ConditionMonitor(config)
    events, start = [], 0
    for size in chunks:
        mine = None if pulses is None else pulses[(pulses >= start) & (pulses < start + size)]
        events += monitor.push(start, x[start : start + size], mine)
        start += size
    return monitor, events


def test_without_a_tach_the_monitor_derives_one_and_its_features_do_not_depend_on_chunking():
    from diagnostics.monitor import FeatureEvent, MonitorConfig

    speed = np.full(int(6 * FS), 22.0)
    x, _ = mesh_signal(speed, FS, TEETH, seed=4)
    config = MonitorConfig(features=["std", "fm4", "na4"], learn_windows=20)
    monitor, events = _monitor_run(config, x, [308] * (x.size // 308))
    assert monitor.tach_source == "derived" and monitor.tracker.locked
    features = [e for e in events if isinstance(e, FeatureEvent)]
    # Every window after the lock (about 0.6 s: the search, then the filters) has its TSA.
    late = [e for e in features if e.start_sample > 0.7 * FS]
    assert late and all(np.isfinite(e.values["fm4"]) for e in late)
    # The last windows wait for the tracker's latency.
    assert x.size // config.window - len(features) <= -(-monitor.tracker.latency // config.window)
    _, again = _monitor_run(config, x, chunk_sizes(x.size, 9))
    np.testing.assert_array_equal(_values(again), _values(features))


def test_auto_uses_the_tach_channel_when_the_stream_has_one_and_derived_matches_it():
    from diagnostics.monitor import FeatureEvent, MonitorConfig

    speed = np.full(int(6 * FS), 22.0)
    x, angle = mesh_signal(speed, FS, TEETH, noise=0.05, seed=5)
    true_pulses = np.flatnonzero(np.diff(np.floor(angle)) > 0) + 1
    config = MonitorConfig(features=["fm0", "fm4"], learn_windows=20)
    channel, ev_channel = _monitor_run(config, x, [1000] * (x.size // 1000), true_pulses)
    derived, ev_derived = _monitor_run(config, x, [1000] * (x.size // 1000))
    assert (channel.tach_source, derived.tach_source) == ("channel", "derived") and channel.tracker is None
    a = {e.window_index: e.values for e in ev_channel if isinstance(e, FeatureEvent)}
    b = {e.window_index: e.values for e in ev_derived if isinstance(e, FeatureEvent)}
    both = [i for i in b if i in a and np.isfinite(b[i]["fm0"])]
    assert len(both) >= 20
    # The TSA from the derived revolutions is the TSA from the true ones, shifted by the arbitrary zero
    # (so each window averages slightly different samples): FM0, a ratio of the mesh harmonics that
    # the shift does not change, has the same mean to 1 % and no more spread.
    fm0 = np.array([[a[i]["fm0"], b[i]["fm0"]] for i in both])
    assert abs(fm0[:, 1].mean() / fm0[:, 0].mean() - 1) < 0.01
    assert fm0[:, 1].std() < 1.2 * fm0[:, 0].std()


def test_a_monitor_with_a_derived_tach_continues_exactly_from_its_saved_state():
    from diagnostics.monitor import ConditionMonitor, FeatureEvent, MonitorConfig

    x, _ = mesh_signal(np.full(int(5 * FS), 22.0), FS, TEETH, seed=6)
    config = MonitorConfig(features=["std", "fm4"], learn_windows=10, tach="derived")
    _, whole = _monitor_run(config, x, [x.size])
    cut = int(2.2 * FS)
    first, head = _monitor_run(config, x[:cut], [cut])
    restored = ConditionMonitor.from_state(json.loads(json.dumps(first.state())))
    tail = restored.push(cut, x[cut:])
    np.testing.assert_array_equal(_values(head + tail), _values(whole))


def test_tach_none_with_synchronous_features_is_refused():
    from diagnostics.monitor import MonitorConfig

    with pytest.raises(ValueError, match="tach 'none'"):
        MonitorConfig(features=["fm4"], tach="none")
    with pytest.raises(ValueError, match="Nyquist"):  # a derived tach must be possible for the geometry
        MonitorConfig(features=["fm4"], sample_rate=1000.0, shaft_hz=60.0, window=100)


# -- at the command line ---------------------------------------------------------------------------


def test_analyze_of_a_recording_without_a_tach_derives_it_for_the_synchronous_features(tmp_path, capsys):
    """A recording of the simulated gearbox's acceleration alone (no tach channel): FM4 is learned
    from the derived tach by default, and not at all when told to use only a tach channel."""
    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters
    from schemas import accel_chunk, keys
    from services.cli import main
    from schemas.recording import channel_spec_for, sensor_time_ns
    from services.recording.writer import RecordingWriter

    def write(path, x):
        """A recording of x as gb1's acceleration alone, in 10 ms chunks."""
        writer = RecordingWriter(path)
        for k, start in enumerate(range(0, x.size, 308)):
            payload = accel_chunk.encode(start, FS, start / FS, x[start : start + 308].astype(np.float32))
            writer.write(channel_spec_for(keys.accel("gb1")), payload, log_time=1_000_000_000 + k * 10_000_000,
                         publish_time=sensor_time_ns("accel", payload))
        writer.close()
        return path

    x = Gearbox(GearParameters(), noise_var=0.001, seed=1).generate(int(3 * FS)).signal
    path = write(tmp_path / "notach.mcap", x)
    assert main(["analyze", str(path), "--features", "fm4", "na4", "--learn", "10"]) == 0
    out = capsys.readouterr().out
    assert "baseline learned at window" in out and "rejected 0" in out
    assert "gb1: derived tach: harmonic 5 of the mesh followed" in out and "0 lost" in out
    # The end of the input windows what the derived tach still held: every whole window is there.
    assert f"{x.size // 2800} windows" in out
    assert main(["analyze", str(path), "--features", "fm4", "--learn", "10", "--tach", "channel"]) == 0
    assert "baseline learned" not in capsys.readouterr().out  # no revolutions: nothing to learn from
    # A harmonic the search cannot find: said, with the features left uncharted.
    noise = write(tmp_path / "noise.mcap", np.random.default_rng(2).normal(0.0, 0.08, x.size))
    assert main(["analyze", str(noise), "--features", "std", "fm4", "--learn", "10"]) == 0
    out = capsys.readouterr().out
    assert "gb1: derived tach: no mesh harmonic found near 14 teeth x 22 Hz" in out
    assert "gb1: not charted: fm4" in out
    assert main(["analyze", str(path), "--features", "fm4", "--tach", "none"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "tach 'none'" in err


@pytest.mark.parametrize("command", ["monitor", "analyze"])
def test_monitor_and_analyze_take_the_tach_flags(command):
    from services.cli import build_parser
    from services.settings import MonitorNodeConfig, load

    parser, _ = build_parser(command)
    args = parser.parse_args((["run.mcap"] if command == "analyze" else [])
                             + ["--tach", "derived", "--tach-harmonic", "3", "--features", "fm4"])
    config = load(MonitorNodeConfig, args, "monitor").monitor_config()
    assert (config.tach, config.tach_harmonic) == ("derived", 3)
    assert config.tachless_tracker().harmonics == [3]
    with pytest.raises(SystemExit):
        parser.parse_args(["--tach", "sometimes"])


def test_the_monitor_node_derives_the_tach_of_a_stream_without_one(tmp_path):
    """Real Zenoh sessions on loopback: a stream with no tach messages gets its revolutions from the
    signal; its features carry FM4 and its status the derived tach's counters."""
    import time

    import zenoh

    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters
    from schemas import accel_chunk, keys
    from schemas.messages import NodeStatus
    from services.settings import MonitorNodeConfig
    from services.nodes.monitor import MonitorNode
    from services.nodes.session import open_session
    from services.settings.zenoh import zenoh_config
    from services.nodes.up import free_port
    from tests.test_monitor_node import wait_for

    x = Gearbox(GearParameters(), noise_var=0.001, seed=3).generate(int(3 * FS)).signal.astype(np.float32)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(zenoh_config(mode="router", listen=[endpoint])), \
            open_session(zenoh_config(connect=[endpoint])) as session, \
            open_session(zenoh_config(connect=[endpoint])) as observer:
        config = MonitorNodeConfig(connect=[endpoint], learn=5, state_dir=tmp_path / "state", features=["std", "fm4"])
        node = MonitorNode(config, session, "monitor-test")
        features = observer.declare_subscriber(keys.feature("gb1"), zenoh.handlers.FifoChannel(1024))
        node.stream("gb1")
        publisher = node.publisher(keys.feature("gb1"))
        deadline = time.monotonic() + 30
        while not publisher.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        node.take([(keys.accel("gb1"), accel_chunk.encode(i, FS, i / FS, x[i : i + 308]))
                   for i in range(0, x.size, 308)], time.monotonic())
        node.send()
        stream = node.streams["gb1"]
        held = x.size // 2800 - stream.counters["windows"]
        # The source says it stopped: what the derived tach still held is windowed, as analyze does
        # at the end of its input.
        stopped = NodeStatus(gearbox="gb1", node="sim-test", role="sim", state="stopped", wall_time_s=time.time())
        node.take([(keys.status("gb1"), stopped.model_dump_json().encode())], time.monotonic())
        node.send()
        expected = stream.counters["windows"]
        got = wait_for(features, expected, timeout=30.0)
    assert stream.monitor.tach_source == "derived" and held >= 1 and expected == x.size // 2800
    fm4 = [f["values"]["fm4"] for f in got if f["window_start_s"] > 0.7]
    assert len(got) == expected and fm4 and all(v is not None for v in fm4)
    counters = stream.status().counters
    assert counters["derived_locks"] == 1 and counters["derived_lost_locks"] == 0
    assert counters["derived_revolutions"] >= 3 * 22 - 10  # all but the search's and the latency's
