"""Gear geometry as configuration: one settings model, the same flags and TOML keys on every command,
the paper's rig only as the default, and rates that are no integer multiple of the shaft speed."""

from __future__ import annotations

import numpy as np
import pytest

from schemas import accel_chunk, keys
from schemas.geometry import (
    PAPER_SAMPLE_RATE,
    PAPER_SHAFT_HZ,
    PAPER_TEETH,
    PAPER_WINDOW,
    Geometry,
    GeometrySettings,
    window_samples,
)
from services.cli import build_parser


def test_the_default_is_the_papers_rig():
    g = Geometry()
    assert (g.sample_rate, g.teeth, g.shaft_hz, g.window) == (30_800.0, 14, 22.0, 2800)
    assert (g.samples_per_revolution, g.window_revolutions, g.mesh_hz) == (1400.0, 2.0, 308.0)
    assert GeometrySettings().geometry() == g


def test_a_window_in_revolutions_is_rounded_to_whole_samples():
    assert window_samples(2, PAPER_SAMPLE_RATE, PAPER_SHAFT_HZ) == PAPER_WINDOW
    assert window_samples(2, 25_000.0, 23.7) == 2110  # 2109.70 samples
    assert window_samples(1, 10_000.0, 3.0) == 3333  # 3333.33
    with pytest.raises(ValueError, match="at least 2"):
        window_samples(0.01, 1000.0, 22.0)


def test_settings_resolve_flags_then_the_streams_rate_then_the_base():
    base = Geometry(sample_rate=25_000.0, teeth=20, shaft_hz=30.0, window=2500)  # 3 revolutions
    assert GeometrySettings().geometry(base) == base
    # Another rate (the stream's): the base window keeps its length in revolutions.
    assert GeometrySettings().geometry(base, sample_rate=50_000.0).window == 5000
    assert GeometrySettings(sample_rate=10_000.0).geometry(base, sample_rate=50_000.0).sample_rate == 10_000.0
    assert GeometrySettings(teeth=17, window_revs=1.5).geometry(base).model_dump() == {
        "sample_rate": 25_000.0, "teeth": 17, "shaft_hz": 30.0, "window": 1250}
    assert GeometrySettings(window=999).geometry(base, sample_rate=50_000.0).window == 999
    # The paper's rig at another speed: two revolutions of that speed.
    assert GeometrySettings(shaft_hz=25.0).geometry().window == 2464
    with pytest.raises(ValueError, match="not both"):
        GeometrySettings(window=100, window_revs=2)


def test_mismatch_names_each_field_that_differs():
    assert Geometry().mismatch(Geometry()) is None
    other = Geometry(teeth=20, window=1000)
    assert Geometry().mismatch(other) == "teeth 20 (not 14), window 1000 (not 2800)"


FLAGS = ["--teeth", "20", "--shaft-hz", "30", "--window-revs", "3", "--sample-rate", "25000"]


@pytest.mark.parametrize("command", ["monitor", "analyze", "view"])
def test_every_command_takes_the_same_geometry_flags(command):
    parser, _ = build_parser(command)
    positional = ["run.mcap"] if command == "analyze" else []
    args = parser.parse_args(positional + FLAGS)
    assert (args.teeth, args.shaft_hz, args.window_revs, args.sample_rate, args.window) == (20, 30.0, 3.0, 25_000.0, None)
    helptext = parser.format_help()
    for flag in ("--teeth N", "--shaft-hz F", "--window-revs R", "--window SAMPLES", "--sample-rate HZ"):
        assert flag in helptext
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(positional + ["--window", "100", "--window-revs", "2"])
    assert exit_.value.code == 2


def test_monitor_flags_and_toml_keys_make_the_monitors_geometry(tmp_path):
    from services.settings import MonitorNodeConfig, load

    parser, _ = build_parser("monitor")
    config = load(MonitorNodeConfig, parser.parse_args(FLAGS), "monitor")
    mc = config.monitor_config()
    assert mc.geometry == Geometry(sample_rate=25_000.0, teeth=20, shaft_hz=30.0, window=2500)
    assert mc.points_per_revolution == 840  # the multiple of 20 nearest 833.3 samples per revolution

    toml = tmp_path / "gearmon.toml"
    toml.write_text("[monitor]\nteeth = 20\nshaft_hz = 30.0\nwindow_revs = 2\n")
    config = load(MonitorNodeConfig, parser.parse_args(["--config", str(toml), "--teeth", "21"]), "monitor")
    # The flag wins over the file; without --sample-rate the window is resolved at the stream's rate.
    assert config.monitor_config(sample_rate=30_000.0).geometry == Geometry(
        sample_rate=30_000.0, teeth=21, shaft_hz=30.0, window=2000)


def test_view_takes_the_geometry_for_its_spectrum(tmp_path):
    from services.nodes.view import config_from_args

    parser, _ = build_parser("view")
    config = config_from_args(parser.parse_args(["--save", str(tmp_path / "v.rrd"), "--teeth", "20",
                                                 "--shaft-hz", "30", "--window-revs", "3"]))
    assert config.geometry(sample_rate=25_000.0).teeth == 20
    assert config.spectrum_samples(25_000.0) == 2500
    assert config.spectrum_samples(None) == 3080  # 3 revolutions at the paper's 30.8 kHz


def test_a_detector_preset_carries_its_geometry_and_flags_override_it(tmp_path):
    from schemas.detector import DetectorPreset
    from services.settings import MonitorNodeConfig

    preset = DetectorPreset(name="g", features=["std"], charts=[{"chart": "ewma"}], learn_windows=10, arl0=370,
                            teeth=20, shaft_hz=30.0, sample_rate=25_000.0, window=2500)
    path = tmp_path / "g.json"
    path.write_text(preset.dumps())
    assert MonitorNodeConfig(detector=path).monitor_config().geometry == Geometry(
        sample_rate=25_000.0, teeth=20, shaft_hz=30.0, window=2500)
    # A stream at twice the rate keeps the preset's three revolutions; a flag wins over the preset.
    assert MonitorNodeConfig(detector=path).monitor_config(sample_rate=50_000.0).window == 5000
    assert MonitorNodeConfig(detector=path, teeth=19).monitor_config().teeth == 19
    # An old preset (no speed, no rate) is the paper's rig.
    old = DetectorPreset(name="o", features=["std"], charts=[{"chart": "ewma"}], learn_windows=10, arl0=370)
    path.write_text(old.dumps())
    assert MonitorNodeConfig(detector=path).monitor_config().geometry == Geometry()


def _chunks(fs: float, n: int, chunk: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 0.07, n).astype(np.float32)
    for start in range(0, n, chunk):
        yield accel_chunk.encode(start, fs, start / fs, x[start : start + chunk])


def test_a_stream_at_a_rate_that_is_no_multiple_of_the_speed_gets_whole_sample_windows():
    """25 kHz at 23.7 Hz: 1 054.85 samples per revolution; the monitor resolves its window at the
    stream's own rate (two revolutions, 2 110 samples) and windows it as any other stream."""
    from services.settings import MonitorNodeConfig
    from services.monitoring.stream import GearboxStream
    from diagnostics.monitor import ConditionMonitor

    node = MonitorNodeConfig(shaft_hz=23.7, learn=5)
    stream = GearboxStream("gb1", ConditionMonitor(node.monitor_config()), "test",
                           config_for_rate=lambda rate: node.monitor_config(sample_rate=rate))
    for payload in _chunks(25_000.0, 25_000, 250):
        stream.accept_accel(payload)
        if stream.due():
            stream.flush()
    stream.flush()
    assert stream.monitor.config.geometry == Geometry(sample_rate=25_000.0, teeth=PAPER_TEETH, shaft_hz=23.7, window=2110)
    assert stream.counters["windows"] == 25_000 // 2110
    assert stream.counters["rejected"] == 0


def test_a_stream_whose_rate_contradicts_the_set_rate_is_refused_as_a_sensor_fault():
    from services.settings import MonitorNodeConfig
    from services.monitoring.stream import GearboxStream
    from diagnostics.monitor import ConditionMonitor

    node = MonitorNodeConfig(sample_rate=30_800.0)
    stream = GearboxStream("gb1", ConditionMonitor(node.monitor_config()), "test",
                           config_for_rate=lambda rate: node.monitor_config(sample_rate=rate))
    for payload in _chunks(25_000.0, 1000, 250):
        stream.accept_accel(payload)
    assert stream.counters["rejected_sample_rate"] == 4 and stream.sensor_fault
    assert "25000 Hz, but the monitor is set for 30800 Hz" in stream.faults[-1]


# -- a baseline records its geometry -------------------------------------------------------------


def _learned_baseline(geometry: Geometry):
    from diagnostics.monitor import ConditionMonitor, MonitorConfig

    monitor = ConditionMonitor(MonitorConfig(learn_windows=5, **geometry.model_dump()))
    x = np.random.default_rng(1).normal(0.0, 0.07, 6 * geometry.window)
    events = monitor.push(0, x)
    return next(e.baseline for e in events if type(e).__name__ == "BaselineEvent")


def test_a_learned_baseline_records_its_geometry_and_a_baseline_without_one_is_the_papers_rig():
    import json

    from diagnostics.baseline import Baseline

    odd = Geometry(sample_rate=25_000.0, teeth=20, shaft_hz=23.7, window=2110)
    baseline = _learned_baseline(odd)
    assert baseline.geometry == odd
    assert Baseline.model_validate_json(baseline.model_dump_json()) == baseline
    old = json.loads(_learned_baseline(Geometry()).model_dump_json())
    del old["geometry"]  # a file saved before baselines recorded their geometry
    assert Baseline.model_validate(old).geometry == Geometry()


def test_a_monitor_refuses_a_baseline_of_another_geometry():
    from diagnostics.errors import GeometryError
    from diagnostics.monitor import ConditionMonitor, MonitorConfig

    baseline = _learned_baseline(Geometry())
    ConditionMonitor(MonitorConfig(), baseline=baseline)  # the same geometry: taken
    with pytest.raises(GeometryError, match=r"learned with teeth 14 \(not 20\)"):
        ConditionMonitor(MonitorConfig(teeth=20), baseline=baseline)
    with pytest.raises(GeometryError, match=r"sample_rate 30800 \(not 25000\).*window 2800 \(not 2273\)"):
        ConditionMonitor(MonitorConfig(sample_rate=25_000.0, revolutions=2), baseline=baseline)


def _recording(path, fs: float, seconds: float, gearbox: str = "gb1"):
    from schemas.recording import channel_spec_for, sensor_time_ns
    from services.recording.writer import RecordingWriter

    writer = RecordingWriter(path)
    key = keys.accel(gearbox)
    for k, payload in enumerate(_chunks(fs, int(seconds * fs), 500)):
        writer.write(channel_spec_for(key), payload, log_time=1_000_000_000 + k * 1_000_000,
                     publish_time=sensor_time_ns("accel", payload))
    writer.close()
    return path


def test_analyze_and_monitor_refuse_a_baseline_of_another_geometry_in_one_line(tmp_path, capsys):
    from services.cli import main

    paper = tmp_path / "paper.baseline.json"
    paper.write_text(_learned_baseline(Geometry()).model_dump_json())
    odd_geometry = Geometry(sample_rate=25_000.0, shaft_hz=23.7, window=2110)
    odd = tmp_path / "odd.baseline.json"
    odd.write_text(_learned_baseline(odd_geometry).model_dump_json())
    recording = _recording(tmp_path / "odd.mcap", 25_000.0, 2.0)
    for argv in (
        ["analyze", str(recording), "--baseline", str(paper)],  # the recording's rate is not the baseline's
        ["analyze", str(recording), "--baseline", str(odd), "--teeth", "20"],
        ["analyze", str(recording), "--baseline", str(odd), "--window-revs", "3"],
        ["monitor", "--baseline", str(paper), "--teeth", "20", "--connect", "tcp/127.0.0.1:1"],
        ["monitor", "--baseline", str(odd), "--sample-rate", "30800", "--connect", "tcp/127.0.0.1:1"],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "geometry" in err, (argv, err)
    # The baseline of the recording's geometry needs no flags: it brings its geometry along.
    assert main(["analyze", str(recording), "--baseline", str(odd)]) == 0
    out = capsys.readouterr().out
    assert f"{2 * 25_000 // 2110} windows" in out and "rejected 0" in out


def test_the_simulated_gearbox_at_a_rate_that_is_no_multiple_of_its_speed():
    """25 kHz at 22 Hz is 1 136.36 samples per revolution: the channel tach's pulses fall on whole
    samples only roughly, the windows are 2 revolutions rounded (2 273 samples), and the synchronous
    features from the tach and from the derived tach agree."""
    from diagnostics.monitor import ConditionMonitor, FeatureEvent, MonitorConfig
    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters

    block = Gearbox(GearParameters(fs=25_000.0), noise_var=0.001, seed=0).generate(int(4 * 25_000))
    assert np.all(np.isin(np.diff(block.tach_indices), [1136, 1137]))
    results = {}
    for tach in ("channel", "derived"):
        config = MonitorConfig(sample_rate=25_000.0, revolutions=2, features=["std", "fm0"], learn_windows=10, tach=tach)
        assert config.window == 2273 and config.points_per_revolution == 1134
        monitor = ConditionMonitor(config)
        events = []
        for start in range(0, block.signal.size, 250):
            pulses = block.tach_indices[(block.tach_indices >= start) & (block.tach_indices < start + 250)]
            events += monitor.push(start, block.signal[start : start + 250], pulses)
        values = [e.values["fm0"] for e in events if isinstance(e, FeatureEvent) and e.start_sample > 25_000]
        assert values and np.all(np.isfinite(values))
        results[tach] = np.mean(values)
    assert results["derived"] == pytest.approx(results["channel"], rel=0.01)
