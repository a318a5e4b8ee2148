"""The viewer's parts with real Rerun: the min/max envelope against its closed form, the dropping
inbox, and RerunView logging a synthetic stream to an .rrd read back with Rerun's own reader."""

import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from diagnostics.baseline import design_baseline
from diagnostics.spectrum import mesh_spectrum
from schemas import accel_chunk
from schemas.messages import Alarm, ChartPoint, FeatureSample, MonitorState, Tach
from rrd import recorded_rows
from services.settings import ViewConfig
from services.viewer.entities import GearboxPaths
from services.viewer.envelope import EnvelopeDecimator
from services.viewer.inbox import Inbox
from services.viewer.layout import blueprint
from services.viewer.offline import view_recording
from services.viewer.rerun_view import RerunView, mesh_line_bars
from services.viewer.sinks import Sinks, new_recording

FS = 30800.0
BASELINE = design_baseline(np.random.default_rng(0).normal(0.078, 0.003, 30))
GEARMON = str(Path(sys.executable).parent / "gearmon")


# ----------------------------------------------------------------- envelope


def _envelope_one_shot(x, bucket, first_index=0):
    d = EnvelopeDecimator(bucket)
    env = d.push(first_index, x)
    tail = d.flush()
    return (
        np.concatenate([env.start_index, tail.start_index]),
        np.concatenate([env.low, tail.low]),
        np.concatenate([env.high, tail.high]),
    )


def test_envelope_buckets_are_the_min_and_max_of_their_samples():
    rng = np.random.default_rng(1)
    x = rng.normal(size=1037)
    start, low, high = _envelope_one_shot(x, 50, first_index=20)
    # Aligned to absolute indices: the first bucket is samples 20..49, then 50..99, ...
    edges = [20, *range(50, 20 + x.size, 50), 20 + x.size]
    assert start.tolist() == edges[:-1]
    for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        assert low[k] == x[a - 20 : b - 20].min()
        assert high[k] == x[a - 20 : b - 20].max()
    assert low.min() == x.min() and high.max() == x.max()  # the trace's range stays true


@given(
    n=st.integers(1, 3000),
    bucket=st.integers(1, 400),
    cuts=st.lists(st.integers(0, 3000), max_size=12),
    first=st.integers(0, 10_000),
)
def test_envelope_does_not_depend_on_chunking(n, bucket, cuts, first):
    x = np.random.default_rng(n).normal(size=n)
    whole = _envelope_one_shot(x, bucket, first)
    d = EnvelopeDecimator(bucket)
    parts = []
    bounds = [0, *sorted(c for c in cuts if c < n), n]
    for a, b in zip(bounds[:-1], bounds[1:]):
        parts.append(d.push(first + a, x[a:b]))
    parts.append(d.flush())
    for i, name in enumerate(("start_index", "low", "high")):
        got = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_array_equal(got, whole[i])


def test_envelope_gap_emits_the_partial_bucket_and_ignores_non_finite():
    d = EnvelopeDecimator(10)
    first = d.push(0, [1.0, 5.0, np.nan, -2.0])  # bucket 0..9 pending
    assert len(first) == 0
    env = d.push(100, np.arange(10.0))  # a gap: the partial bucket goes out as it is
    assert env.start_index.tolist() == [0, 100]
    assert env.low.tolist() == [-2.0, 0.0] and env.high.tolist() == [5.0, 9.0]
    nan_bucket = d.push(110, [np.nan, np.inf] * 5)
    assert np.isnan(nan_bucket.low).all() and np.isnan(nan_bucket.high).all()


@pytest.mark.parametrize("bucket", [0, -3, 2.5])
def test_envelope_rejects_a_bad_bucket(bucket):
    with pytest.raises(ValueError, match="bucket"):
        EnvelopeDecimator(bucket)


# ----------------------------------------------------------------- inbox


def test_inbox_drops_and_counts_what_does_not_fit_without_waiting():
    inbox = Inbox({"events": 2, "raw": 3})
    t0 = time.perf_counter()
    results = [inbox.offer("raw", i) for i in range(10)]
    elapsed = time.perf_counter() - t0
    assert results == [True] * 3 + [False] * 7
    assert inbox.dropped == {"events": 0, "raw": 7} and inbox.accepted["raw"] == 3
    assert elapsed < 0.5  # never waits for room (a generous bound: this is not a benchmark)
    assert inbox.offer("events", "alarm")
    # Events are served before the raw trace, whatever the arrival order.
    assert [inbox.take(0) for _ in range(4)] == ["alarm", 0, 1, 2]
    assert inbox.take(timeout=0.01) is None


def test_inbox_hands_over_between_threads():
    inbox = Inbox({"events": 100, "raw": 100})
    threading.Thread(target=lambda: [inbox.offer("events", i) for i in range(50)]).start()
    got = [inbox.take(timeout=2.0) for _ in range(50)]
    assert got == list(range(50))


def test_inbox_rejects_a_zero_size():
    with pytest.raises(ValueError, match="lane 'raw'"):
        Inbox({"raw": 0})


# ----------------------------------------------------------------- RerunView -> .rrd


def _window_times(w, size=2800):
    return w * size / FS, (w + 1) * size / FS


def _chart(w, chart="ewma", statistic=0.078, ooc=False, lcl=0.075, extra=None):
    start, end = _window_times(w)
    return ChartPoint(
        gearbox="gb1", chart=chart, feature="std", window_index=w, window_start_s=start, window_end_s=end,
        x=statistic, statistic=statistic, cl=0.078, ucl=0.081 + 1e-4 / (w + 1), lcl=lcl,
        out_of_control=ooc, direction="above" if ooc else None, extra=extra or {},
    )


def _signal(n):
    t = np.arange(n) / FS
    # Mesh line 308 Hz, its third harmonic, and a sideband 22 Hz above the third harmonic.
    return (np.sin(2 * np.pi * 308 * t) + 0.5 * np.sin(2 * np.pi * 924 * t)
            + 0.05 * np.sin(2 * np.pi * 946 * t)).astype(np.float32)


def _feed_synthetic(view, n_samples=2 * 30800, chunk=308):
    x = _signal(n_samples)
    for i in range(0, n_samples, chunk):
        view.handle("gearmon/gb1/accel", accel_chunk.encode(i, FS, i / FS, x[i : i + chunk]))
        pulses = [k for k in range(i, i + chunk) if k % 1400 == 0]  # one per pinion revolution
        view.handle("gearmon/gb1/tach", Tach(
            gearbox="gb1", sample_rate=FS, block_start_index=i, block_end_index=i + chunk,
            pulse_indices=pulses).model_dump_json().encode())
    charts = []
    for w in range(20):
        start, end = _window_times(w)
        view.handle("gearmon/gb1/feature", FeatureSample(
            gearbox="gb1", window_index=w, window_start_index=w * 2800, window_start_s=start,
            window_end_s=end, phase="monitoring", values={"std": 0.078 + 0.0005 * w}).model_dump_json().encode())
        for c in (_chart(w, statistic=0.078 + 0.0005 * w, ooc=w >= 12),
                  _chart(w, chart="cusum", statistic=0.001 * w, lcl=None, extra={"c_plus": 0.001 * w, "c_minus": 0.0})):
            charts.append(c)
            view.handle(f"gearmon/gb1/chart/{c.chart}", c.model_dump_json().encode())
    alarm = Alarm(gearbox="gb1", chart="ewma", feature="std", window_index=12, window_start_s=_window_times(12)[0],
                  window_end_s=_window_times(12)[1], statistic=0.084, cl=0.078, ucl=0.0811, lcl=0.075,
                  direction="above", transition="raised", severity="alarm")
    view.handle("gearmon/gb1/alarm", alarm.model_dump_json().encode())
    return x, charts, alarm


@pytest.fixture(scope="module")
def synthetic_rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("view") / "synthetic.rrd"
    config = ViewConfig(sink="none", save=path)
    rec = new_recording()
    sinks = Sinks(rec, config)
    view = RerunView(rec, config)
    x, charts, alarm = _feed_synthetic(view)
    view.handle("gearmon/gb1/feature", b"{not json")
    view.handle("gearmon/gb1/accel", b"GMAC short")
    view.handle("elsewhere/gb1/accel", b"")
    view.handle("gearmon/gb1/state", MonitorState(
        gearbox="gb1", node="monitor-x", phase="monitoring",
        baseline=BASELINE.model_dump(mode="json"), monitor={}).model_dump_json().encode())
    view.finish()
    view.log_counts({"raw": 4, "events": 1})
    sinks.close()
    return path, recorded_rows(path), x, charts, alarm, view


def _values(rows, component="Scalars:scalars"):
    return [r[component] for r in rows if "sensor_time" in r]


def test_rrd_holds_one_subtree_per_gearbox_with_the_layout_entities(synthetic_rrd):
    _, rows, *_ = synthetic_rrd
    p = GearboxPaths("gb1")
    expected = {
        p.accel_max, p.accel_min, p.feature("std"), p.alarms, p.baseline,
        p.spectrum_magnitude, p.spectrum_harmonics, p.spectrum_sidebands,
        "/view/dropped/raw", "/view/dropped/events", "/view/dropped/rejected",
    } | {p.chart_line(c, line) for c in ("ewma", "cusum") for line in ("statistic", "cl", "ucl")}
    assert expected <= set(rows)
    assert p.chart_line("ewma", "lcl") in rows and _values(rows.get(p.chart_line("cusum", "lcl"), [])) == []
    assert all(e.startswith(("/gearbox/gb1/", "/view/", "/fleet/", "/__properties")) for e in rows)


def test_rrd_envelope_keeps_the_range_of_the_raw_trace(synthetic_rrd):
    _, rows, x, *_ = synthetic_rrd
    p = GearboxPaths("gb1")
    high, low = _values(rows[p.accel_max]), _values(rows[p.accel_min])
    assert len(high) == len(low) == math.ceil(x.size / 50)
    assert max(high) == float(x.max()) and min(low) == float(x.min())
    times = [r["sensor_time"] for r in rows[p.accel_max] if "sensor_time" in r]
    np.testing.assert_allclose(times, np.arange(0, x.size, 50) / FS, atol=1e-9)


def test_rrd_chart_lines_equal_the_chart_points(synthetic_rrd):
    _, rows, _, charts, *_ = synthetic_rrd
    p = GearboxPaths("gb1")
    ewma = [c for c in charts if c.chart == "ewma"]
    assert _values(rows[p.chart_line("ewma", "ucl")]) == [c.ucl for c in ewma]
    assert _values(rows[p.chart_line("ewma", "cl")]) == [c.cl for c in ewma]
    assert _values(rows[p.chart_line("ewma", "lcl")]) == [c.lcl for c in ewma]
    assert _values(rows[p.chart_line("ewma", "statistic")]) == [c.statistic for c in ewma]
    ooc = [r for r in rows[p.chart_line("ewma", "out_of_control")] if "window" in r]
    assert [r["window"] for r in ooc] == [c.window_index for c in ewma if c.out_of_control]
    cusum = [c for c in charts if c.chart == "cusum"]
    assert _values(rows[p.chart_line("cusum", "statistic")]) == [c.statistic for c in cusum]


def test_rrd_alarm_is_a_text_log_row_at_its_window(synthetic_rrd):
    _, rows, _, _, alarm, _ = synthetic_rrd
    (row,) = rows[GearboxPaths("gb1").alarms]
    assert row["window"] == 12 and row["sensor_time"] == pytest.approx(alarm.window_end_s, abs=1e-9)
    assert row["TextLog:level"] == "ERROR"
    assert row["TextLog:text"] == alarm.line()  # the alarm's one line, as `gearmon up` prints it


def test_rrd_spectrum_marks_the_lines_diagnostics_found(synthetic_rrd):
    _, rows, x, *_ = synthetic_rrd
    p = GearboxPaths("gb1")
    last = rows[p.spectrum_harmonics][-1]
    # The run has a tach (22 Hz): the x axis is in orders of the shaft speed, the mesh at order 14.
    orders, harm = last["BarChart:abscissa"], last["BarChart:values"]
    freqs = orders * 22.0
    side = rows[p.spectrum_sidebands][-1]["BarChart:values"]
    assert orders[-1] <= 4.5 * 14 + 1e-9
    marked = set(orders[harm > 0].round(6))
    assert marked == {14.0, 28.0, 42.0, 56.0}
    # The 946 Hz sideband (3 f_m + f, order 43) carries its amplitude: 0.05 on a bin, Hann-scaled.
    k946 = int(np.argmin(np.abs(freqs - 946.0)))
    assert side[k946] == pytest.approx(0.05, rel=1e-6)
    k924 = int(np.argmin(np.abs(freqs - 924.0)))
    assert harm[k924] == pytest.approx(0.5, rel=1e-6)


def test_mesh_line_bars_put_each_line_on_its_bin():
    x = _signal(2800).astype(np.float64)
    spec = mesh_spectrum(x, FS, 22.0, 14, harmonics=4, sidebands=3)
    harm, side = mesh_line_bars(spec, 200)
    for h in spec.harmonics:
        assert harm[int(round(h.frequency / spec.resolution_hz))] == h.amplitude
        for sb in h.sidebands:
            assert side[int(round(sb.frequency / spec.resolution_hz))] == sb.amplitude
    assert np.count_nonzero(harm) == 4


def test_rrd_counts_bad_payloads_and_drops(synthetic_rrd):
    _, rows, *_, view = synthetic_rrd
    assert view.rejected == {"feature": 1, "accel": 1, "key": 1}
    assert _values(rows["/view/dropped/raw"])[-1] == 4.0
    assert _values(rows["/view/dropped/rejected"])[-1] == 3.0


def test_rrd_baseline_and_blueprint(synthetic_rrd):
    path, rows, *_ = synthetic_rrd
    (doc,) = rows[GearboxPaths("gb1").baseline]
    assert f"| std | 30 | {BASELINE.mu0:.6g} | {BASELINE.sigma:.6g} | sd |" in doc["TextDocument:text"]
    from rerun.chunk import RrdReader

    assert RrdReader(str(path)).blueprints(), "the layout for a person watching is in the file"


def test_a_spectrum_that_cannot_be_made_is_counted_not_fatal(tmp_path):
    config = ViewConfig(sink="none", save=tmp_path / "low.rrd", spectrum_window=64)
    rec = new_recording()
    sinks = Sinks(rec, config)
    view = RerunView(rec, config)
    # 2 kHz sampling: the fourth mesh harmonic (1 232 Hz) is above Nyquist.
    view.handle("gearmon/gb1/accel", accel_chunk.encode(0, 2000.0, 0.0, np.zeros(200)))
    sinks.close()
    assert view.rejected == {"spectrum": 1} and "Nyquist" in view.last_rejection["spectrum"]
    assert view.logged == {"accel": 1}


def test_config_rejects_sidebands_reaching_the_next_harmonic():
    with pytest.raises(ValueError, match="sidebands must be below teeth / 2"):
        ViewConfig(teeth=6, sidebands=3)


def test_tach_gives_the_shaft_speed(synthetic_rrd):
    _, rows, *_ = synthetic_rrd
    # One pulse every 1400 samples: 22 Hz. The spectrum's bins (FS / 2800 = 11 Hz apart) are then
    # half an order apart on its x axis, which is in orders of the measured speed.
    orders = rows[GearboxPaths("gb1").spectrum_magnitude][-1]["BarChart:abscissa"]
    assert FS / 2800 / np.diff(orders) == pytest.approx(22.0)


def test_tach_speed_forgets_the_last_pulse_across_a_lost_block():
    from diagnostics.tach import TachSpeed

    speed = TachSpeed()
    assert speed.push(0, 1000, [100], FS) is None  # one pulse: no spacing yet
    assert speed.push(1000, 2000, [1500], FS) == FS / 1400
    # Block 2000..3000 lost: its pulse at 2900 is missing; 1500 -> 4300 is not one revolution.
    assert speed.push(3000, 5000, [4300], FS) == FS / 1400  # no new spacing, the speed as it was
    assert speed.push(5000, 6000, [5000], FS) == FS / 700


def test_blueprint_has_a_tab_per_gearbox():
    import rerun.blueprint as rrb

    one = blueprint({"gb1": ["ewma", "shewhart"]})
    assert isinstance(one, rrb.Blueprint)
    two = blueprint({"gb1": ["ewma"], "gb2": []})
    assert isinstance(two.root_container, rrb.Tabs)


# ----------------------------------------------------------------- offline MCAP


def test_offline_mcap_gives_the_same_charts_as_live(tmp_path):
    from schemas.recording import MONITOR_METADATA_PREFIX, channel_spec_for
    from services.recording.writer import RecordingWriter

    mcap = tmp_path / "run.mcap"
    writer = RecordingWriter(mcap)

    class Tee:
        """Writes what a RerunView would have been handed to the MCAP file instead."""

        def handle(self, key, payload):
            writer.write(channel_spec_for(key), payload, log_time=time.time_ns(), publish_time=0)

    x, charts, alarm = _feed_synthetic(Tee(), n_samples=30800)
    state = MonitorState(gearbox="gb1", node="monitor-x", phase="monitoring",
                         baseline={"mu0": 0.078, "sigma": 0.001}, monitor={})  # not a Baseline: shown as fields
    writer.add_metadata(MONITOR_METADATA_PREFIX + "gb1", {"monitor_state": state.model_dump_json()})
    writer.close()

    out = tmp_path / "offline.rrd"
    result = view_recording(mcap, ViewConfig(sink="none", save=out))
    assert result.gearboxes == ["gb1"] and result.rejected == {}
    rows = recorded_rows(out)
    p = GearboxPaths("gb1")
    assert _values(rows[p.chart_line("ewma", "ucl")]) == [c.ucl for c in charts if c.chart == "ewma"]
    assert len(rows[p.alarms]) == 1
    assert "| mu0 | 0.078 |" in rows[p.baseline][0]["TextDocument:text"]
    assert max(_values(rows[p.accel_max])) == float(x.max())


# ----------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--headless"], "--headless needs --save"),
        (["--spawn", "--connect", "rerun+http://127.0.0.1:9876/proxy"], "choose one viewer sink"),
        (["--connect", "http://x:1/proxy"], "a Rerun URL starts with"),
        (["--gearbox", "a/b", "--save", "x.rrd"], "gearbox"),
        (["missing.mcap", "--save", "x.rrd"], "no such file"),
    ],
)
def test_cli_rejects_bad_arguments_in_one_line(argv, message, tmp_path, monkeypatch, capsys):
    from services.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["view", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_cli_view_of_an_mcap_file_runs_as_a_command(tmp_path):
    """The installed `gearmon` entry point, end to end on a tiny recording."""
    from schemas.recording import channel_spec_for
    from services.recording.writer import RecordingWriter

    mcap = tmp_path / "tiny.mcap"
    writer = RecordingWriter(mcap)
    key = "gearmon/gb1/chart/ewma"
    writer.write(channel_spec_for(key), _chart(0).model_dump_json().encode(), log_time=1, publish_time=1)
    writer.close()
    proc = subprocess.run([GEARMON, "view", str(mcap), "--save", str(tmp_path / "tiny.rrd")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "logged chart 1" in proc.stderr
    assert _values(recorded_rows(tmp_path / "tiny.rrd")[GearboxPaths("gb1").chart_line("ewma", "ucl")]) == [_chart(0).ucl]


def test_one_subtree_per_gearbox_and_a_tab_each(tmp_path):
    import rerun.blueprint as rrb

    config = ViewConfig(sink="none", save=tmp_path / "two.rrd")
    rec = new_recording()
    sinks = Sinks(rec, config)
    view = RerunView(rec, config)
    for gearbox in ("gb1", "gb-2"):
        point = _chart(0).model_copy(update={"gearbox": gearbox})
        view.handle(f"gearmon/{gearbox}/chart/ewma", point.model_dump_json().encode())
    sinks.close()
    assert view.layout() == {"gb1": ["ewma"], "gb-2": ["ewma"]}
    assert isinstance(blueprint(view.layout()).root_container, rrb.Tabs)
    rows = recorded_rows(tmp_path / "two.rrd")
    for gearbox in ("gb1", "gb-2"):
        assert _values(rows[GearboxPaths(gearbox).chart_line("ewma", "ucl")]) == [_chart(0).ucl]


def test_offline_gearbox_pattern_keeps_only_the_matching_gearboxes(tmp_path):
    from schemas.recording import channel_spec_for
    from services.recording.writer import RecordingWriter

    mcap = tmp_path / "two.mcap"
    writer = RecordingWriter(mcap)
    for gearbox in ("gb-1", "gb-2", "other"):
        key = f"gearmon/{gearbox}/chart/ewma"
        point = _chart(0).model_copy(update={"gearbox": gearbox})
        writer.write(channel_spec_for(key), point.model_dump_json().encode(), log_time=1, publish_time=1)
    writer.close()
    result = view_recording(mcap, ViewConfig(sink="none", save=tmp_path / "gb.rrd", gearbox="gb-*"))
    assert result.gearboxes == ["gb-1", "gb-2"]


def test_settings_from_toml_and_flags(tmp_path):
    from services.cli import build_parser
    from services.nodes.view import config_from_args

    toml = tmp_path / "gearmon.toml"
    toml.write_text('connect = ["tcp/127.0.0.1:7999"]\n[view]\nenvelope = 100\nteeth = 15\n')
    parser, _ = build_parser("view")
    args = parser.parse_args(["--config", str(toml), "--envelope", "25", "--save", "x.rrd",
                              "--connect", "rerun+http://127.0.0.1:9877/proxy"])
    config = config_from_args(args)
    assert (config.envelope, config.teeth) == (25, 15)  # the flag wins over the file
    assert config.connect == ["tcp/127.0.0.1:7999"]  # Zenoh endpoints from the file ...
    assert (config.sink, config.url) == ("connect", "rerun+http://127.0.0.1:9877/proxy")  # ... the viewer from the flag


def test_rrd_condition_reads_alarm_after_the_raised_transition(synthetic_rrd):
    _, rows, _, _, alarm, _ = synthetic_rrd
    docs = _rows_with_time(rows[GearboxPaths("gb1").condition])
    before = [r for r in docs if r["sensor_time"] < alarm.window_end_s]
    assert before and before[-1]["TextDocument:text"].startswith("### gb1: in control")
    last = docs[-1]
    assert last["sensor_time"] == pytest.approx(alarm.window_end_s, abs=1e-9)
    assert last["TextDocument:text"].startswith("### gb1: ALARM")
    assert "| ewma | ALARM, above UCL | window 12 (" in last["TextDocument:text"]
    assert "| cusum | in control | |" in last["TextDocument:text"]


def _rows_with_time(rows):
    return [r for r in rows if "sensor_time" in r]


def test_status_lines_only_on_change_and_never_the_views_own(tmp_path):
    from schemas.messages import NodeStatus

    config = ViewConfig(sink="none", save=tmp_path / "status.rrd")
    rec = new_recording()
    sinks = Sinks(rec, config)
    view = RerunView(rec, config, own_node="view-self")

    def status(node, role, state, fault=False):
        msg = NodeStatus(gearbox="gb1", node=node, role=role, state=state, sensor_fault=fault,
                         faults=["gap of 308 samples"] if fault else [], wall_time_s=0.0)
        view.handle("gearmon/gb1/status", msg.model_dump_json().encode())

    for _ in range(3):
        status("monitor-a", "monitor", "monitoring")  # periodic, unchanged: one line
    status("monitor-a", "monitor", "monitoring", fault=True)
    status("view-self", "view", "running")
    sinks.close()
    lines = [(r["TextLog:level"], r["TextLog:text"]) for r in recorded_rows(tmp_path / "status.rrd")[GearboxPaths("gb1").status]]
    assert lines == [
        ("INFO", "monitor-a (monitor): monitoring"),
        ("WARN", "monitor-a (monitor): monitoring · SENSOR FAULT: gap of 308 samples"),
    ]


def test_fleet_overview_is_worst_first_and_names_each_gearbox_s_tab():
    from services.viewer.markdown import fleet_markdown

    raised = Alarm(gearbox="gb1", chart="ewma", feature="std", window_index=12, window_start_s=_window_times(12)[0],
                   window_end_s=_window_times(12)[1], statistic=0.084, cl=0.078, ucl=0.0811, lcl=0.075,
                   direction="above", transition="raised", severity="alarm")
    later = raised.model_copy(update={"gearbox": "gb-late", "window_index": 20, "window_end_s": 9.0})
    rows = [
        ("gb-ok", "monitoring", {"ewma": None}, []),
        ("gb-learn", "learning", {}, []),
        ("gb-late", "monitoring", {"ewma": later}, []),
        ("gb-fault", "monitoring", {"ewma": None}, ["gap of 308 samples"]),
        ("gb1", "monitoring", {"ewma": raised}, []),
        ("gb-new", None, {}, []),
    ]
    text = fleet_markdown(rows)
    order = [line.split("|")[1].strip() for line in text.splitlines() if line.startswith("| gb")]
    assert order == ["gb1", "gb-late", "gb-fault", "gb-new", "gb-learn", "gb-ok"]
    assert "6 gearboxes (2 alarm, 1 sensor fault, 1 waiting, 1 learning, 1 in control)" in text
    assert f"**ALARM** ewma (std above) since {raised.window_end_s:.2f} s (window 12)" in text
    assert "**SENSOR FAULT** gap of 308 samples" in text and "tab `gb-fault`" in text


def test_the_fleet_tab_comes_first(synthetic_rrd):
    import rerun.blueprint as rrb

    from services.viewer.entities import FLEET_OVERVIEW

    *_, view = synthetic_rrd
    root = blueprint(view.layout(), orders=frozenset({"gb1"})).root_container
    assert isinstance(root, rrb.Tabs)
    _, rows, *_ = synthetic_rrd
    latest = rows[FLEET_OVERVIEW][-1]["TextDocument:text"]
    assert "| gb1 | **ALARM** ewma" in latest, latest


def test_junk_gearbox_ids_add_no_tab_and_no_layout(tmp_path):
    """Only a gearbox whose message was accepted gets a tab: 200 ids whose payloads are all refused
    leave the layout, and the layouts written to the file, as a clean run's."""
    def run(path, junk):
        config = ViewConfig(sink="none", save=path)
        rec = new_recording()
        sinks = Sinks(rec, config)
        view = RerunView(rec, config)
        view.handle("gearmon/gb1/accel", accel_chunk.encode(0, FS, 0.0, _signal(3080)))
        for i in range(junk):
            view.handle(f"gearmon/junk-{i}/feature", b"{not json")
            view.handle(f"gearmon/junk-{i}/accel", b"GMAC short")
        view.finish()
        sinks.close()
        return view

    from rerun.chunk import RrdReader

    clean, dirty = run(tmp_path / "clean.rrd", 0), run(tmp_path / "dirty.rrd", 200)
    assert list(dirty.layout()) == list(clean.layout()) == ["gb1"]
    assert dirty.rejected == {"feature": 200, "accel": 200}
    assert len(RrdReader(str(tmp_path / "dirty.rrd")).blueprints()) == len(RrdReader(str(tmp_path / "clean.rrd")).blueprints())
