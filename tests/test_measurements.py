"""Measurement files: every format read back to the sample from files made here with known content,
the rate taken or checked, channels by name and index; bad input one line naming the file and the
line or channel, exit code 2, nothing half-written; `gearmon analyze FILE` on them, the same alarms
from a CSV channel and the WAV made of it, and a baseline learned on part of a file, saved, used on
the rest."""

from __future__ import annotations

import gzip
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.io import savemat, wavfile

from services.measurements import MeasurementError, open_measurement, stream
from services.measurements.base import TachEdges

FS = 20000.0
N = 5000
ROOT = Path(__file__).resolve().parents[1]


def known(n: int = N, channels: int = 3, seed: int = 0) -> np.ndarray:
    """Samples exactly representable in float32 and in 9 significant digits."""
    x = np.random.default_rng(seed).normal(size=(n, channels)).astype(np.float32).astype(np.float64)
    return np.round(x, 6)


def read_all(path, wanted=None, size=777, sample_rate=None):
    m = open_measurement(path)
    with m:
        channels = m.select(wanted)
        rate = m.rate(sample_rate)
        blocks = list(stream(m, channels, size=size))
    out = {}
    for b in blocks:
        out.setdefault(b.channel.name, []).append((b.first_index, b.samples))
    arrays = {}
    for name, parts in out.items():
        firsts = [f for f, _ in parts]
        assert firsts == sorted(firsts) and firsts[0] == 0
        arrays[name] = np.concatenate([s for _, s in parts])
    return m, rate, arrays


def write_csv(path: Path, x: np.ndarray, header: list[str] | None, delimiter: str = ",", time: bool = False,
              opener=open, fmt: str = "%.6f") -> None:
    cols = x
    if time:
        cols = np.column_stack([np.arange(len(x)) / FS, x])
    with opener(path, "wt") as f:
        if header is not None:
            f.write(delimiter.join(header) + "\n")
        for row in cols:
            f.write(delimiter.join(fmt % v for v in row) + "\n")


# -- every format, known content -------------------------------------------------------------------


def test_csv_with_a_header_channels_by_name_and_index(tmp_path):
    x = known()
    path = tmp_path / "rig.csv"
    write_csv(path, x, ["acc_x", "acc_y", "acc_z"])
    m, rate, got = read_all(path, ["acc_z", 0], sample_rate=FS)
    assert [c.name for c in m.channels] == ["acc_x", "acc_y", "acc_z"]
    assert rate == FS and m.sample_rate is None
    np.testing.assert_array_equal(got["acc_z"], x[:, 2])
    np.testing.assert_array_equal(got["acc_x"], x[:, 0])


def test_csv_without_a_header_gzipped_and_every_block_size_gives_the_same_samples(tmp_path):
    x = known()
    path = tmp_path / "rig.csv.gz"
    write_csv(path, x, None, opener=gzip.open)
    m, _, got = read_all(path, None, size=4096, sample_rate=FS)
    assert [c.name for c in m.channels] == ["ch0", "ch1", "ch2"]
    for j in range(3):
        np.testing.assert_array_equal(got[f"ch{j}"], x[:, j])
    _, _, again = read_all(path, ["ch1"], size=333, sample_rate=FS)
    np.testing.assert_array_equal(again["ch1"], x[:, 1])


def test_csv_time_column_gives_the_rate_and_is_not_a_channel(tmp_path):
    x = known()
    path = tmp_path / "timed.csv"
    write_csv(path, x, ["Time [s]", "a", "b", "c"], fmt="%.9f", time=True)
    m, rate, got = read_all(path)
    assert [c.name for c in m.channels] == ["a", "b", "c"]
    assert rate == pytest.approx(FS, rel=1e-9)
    np.testing.assert_allclose(got["b"], x[:, 1], atol=1e-9)
    # Without a header, a first column that rises by one step is the time too.
    bare = tmp_path / "bare.csv"
    write_csv(bare, x, None, time=True, fmt="%.9f")
    m, rate, got = read_all(bare)
    assert [c.name for c in m.channels] == ["ch1", "ch2", "ch3"] and rate == pytest.approx(FS, rel=1e-9)


def test_csv_semicolons_with_decimal_commas_and_a_units_row(tmp_path):
    x = known(200)
    path = tmp_path / "export.csv"
    lines = ["x;y;z", "g;g;g"] + [";".join(f"{v:.6f}".replace(".", ",") for v in row) for row in x]
    path.write_text("\n".join(lines) + "\n")
    m, _, got = read_all(path, ["y"], sample_rate=FS)
    assert m.units == "g"
    np.testing.assert_array_equal(got["y"], x[:, 1])


@pytest.mark.parametrize("dtype", ["float32", "int16", "int32"])
def test_wav_of_every_sample_type_with_its_rate(tmp_path, dtype):
    x = known(channels=2)
    data = (x * 1000).astype(dtype) if dtype != "float32" else x.astype(np.float32)
    path = tmp_path / f"rig-{dtype}.wav"
    wavfile.write(path, 25600, data)
    m, rate, got = read_all(path)
    assert rate == 25600.0 and [c.name for c in m.channels] == ["ch0", "ch1"]
    assert m.units == ("counts" if dtype != "float32" else "m/s^2")
    np.testing.assert_array_equal(got["ch1"], data[:, 1].astype(np.float64))
    with pytest.raises(MeasurementError, match="contradicts its header"):
        m.rate(20000.0)


def test_npy_vector_matrix_and_transposed_matrix(tmp_path):
    x = known()
    np.save(tmp_path / "v.npy", x[:, 0])
    np.save(tmp_path / "m.npy", x)
    np.save(tmp_path / "t.npy", x.T.copy())
    _, _, got = read_all(tmp_path / "v.npy", sample_rate=FS)
    np.testing.assert_array_equal(got["ch0"], x[:, 0])
    for name in ("m.npy", "t.npy"):
        m, _, got = read_all(tmp_path / name, ["ch2"], sample_rate=FS)
        assert len(m.channels) == 3
        np.testing.assert_array_equal(got["ch2"], x[:, 2])
    with pytest.raises(MeasurementError, match="does not carry its sample rate"):
        open_measurement(tmp_path / "v.npy").rate(None)


def test_npz_with_its_rate_and_time_vector(tmp_path):
    x = known()
    path = tmp_path / "run.npz"
    np.savez(path, fs=np.array(FS), t=np.arange(N) / FS, left=x[:, 0], both=x[:, 1:], note=np.array("text"))
    m, rate, got = read_all(path)
    assert rate == FS
    assert [c.name for c in m.channels] == ["left", "both.0", "both.1"]
    np.testing.assert_array_equal(got["both.1"], x[:, 2])


def test_gearmon_simulate_npz_is_read_as_it_is(tmp_path):
    path = tmp_path / "sim.npz"
    subprocess.run([sys.executable, "-m", "services.cli", "simulate", "--crack", "0", "--duration", "0.05", "--out", str(path)],
                   check=True, capture_output=True, cwd=ROOT)
    with np.load(path) as z:
        signal, fs = z["signal"], float(z["fs"])
    m, rate, got = read_all(path, ["signal"])
    assert rate == fs
    np.testing.assert_array_equal(got["signal"], signal)


def test_mat_v5_and_v73(tmp_path):
    import h5py

    x = known()
    v5 = tmp_path / "v5.mat"
    savemat(v5, {"Fs": FS, "acc": x, "tacho": np.zeros(N)})
    m, rate, got = read_all(v5, ["acc.1"])
    assert rate == FS and m.rate_source == "its variable 'Fs'"
    np.testing.assert_array_equal(got["acc.1"], x[:, 1])
    # A MATLAB 7.3 file: HDF5 after a 512-byte text header, arrays stored column-major (transposed).
    v73 = tmp_path / "v73.mat"
    with h5py.File(v73, "w", userblock_size=512) as f:
        f["acc"] = x.T
        f["acc"].attrs["MATLAB_class"] = np.bytes_("double")
        f["fs"] = np.array([[FS]])
    with open(v73, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Fri Dec 18 10:00:00 2026 HDF5 schema 1.00 .")
    m, rate, got = read_all(v73, ["acc.2"], size=1000)
    assert m.format == "MATLAB 7.3 file" and rate == FS
    np.testing.assert_array_equal(got["acc.2"], x[:, 2])


def test_mcap_recording_channels_are_its_gearboxes(tmp_path):
    from schemas import accel_chunk, keys
    from schemas.recording import channel_spec_for
    from services.recording.writer import RecordingWriter

    x = known(channels=1)[:, 0].astype(np.float32)
    path = tmp_path / "run.mcap"
    writer = RecordingWriter(path)
    spec = channel_spec_for(keys.accel("gb7"))
    for first in range(0, N, 500):
        writer.write(spec, accel_chunk.encode(first, FS, first / FS, x[first:first + 500]), log_time=first, publish_time=first)
    writer.close()
    m, rate, got = read_all(path)
    assert [c.name for c in m.channels] == ["gb7"] and rate == FS
    np.testing.assert_array_equal(got["gb7"], x.astype(np.float64))


def test_tach_edges_are_found_once_whatever_the_blocks():
    pulse = np.zeros(1000)
    for start in (10, 250, 499, 500, 750):
        pulse[start:start + 3] = 5.0
    whole = TachEdges(2.5).push(0, pulse)
    edges = TachEdges(2.5)
    parts = np.concatenate([edges.push(i, pulse[i:i + 97]) for i in range(0, 1000, 97)])
    np.testing.assert_array_equal(whole, [10, 250, 499, 750])  # 499..502 and 500: one pulse
    np.testing.assert_array_equal(parts, whole)


# -- bad input -------------------------------------------------------------------------------------


def gearmon(*argv, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "services.cli", *map(str, argv)], capture_output=True, text=True, cwd=cwd)


def broken_csv(tmp_path, line: int, text: str) -> Path:
    """A good 3-channel CSV whose data line ``line`` (1 is the header) is replaced by ``text``."""
    path = tmp_path / "bad.csv"
    write_csv(path, known(3000), ["a", "b", "c"])
    lines = path.read_text().splitlines()
    lines[line - 1] = text
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("replacement, expected", [
    ("0.1,zz,0.3", "line 1201: field 2 is 'zz', not a number"),
    ("0.1,0.2", "line 1201: 2 fields where the file has 3"),
    ("0.1,,0.3", "line 1201: field 2 is empty"),
    ("0.1,nan,0.3", "line 1201: channel 'b': not a finite number (nan)"),
])
def test_a_malformed_line_is_one_line_naming_the_file_and_line_exit_2_nothing_saved(tmp_path, replacement, expected):
    path = broken_csv(tmp_path, 1201, replacement)
    saved = tmp_path / "b.json"
    # --learn 4 finishes phase I long before the bad line: still, no baseline is written.
    r = gearmon("analyze", path, "--sample-rate", FS, "--channel", "b", "--window", 200, "--learn", 4,
                "--save-baseline", saved)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and str(path) in r.stderr and expected in r.stderr, r.stderr
    assert not saved.exists() and not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("make, expected", [
    (lambda p: p.write_text(""), "empty: no rows"),
    (lambda p: p.write_text("a,b,c\n"), "a header but no data rows"),
    (lambda p: p.write_text("a,b\n1,2\n3,4\n"), "no such channel (the file has: a, b)"),
])
def test_empty_files_and_misnamed_channels(tmp_path, make, expected):
    path = tmp_path / "x.csv"
    make(path)
    r = gearmon("analyze", path, "--sample-rate", FS, "--channel", "c")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and str(path) in r.stderr and expected in r.stderr, r.stderr


def test_a_rate_contradicting_the_time_column_and_a_missing_row(tmp_path):
    x = known(2000)
    path = tmp_path / "timed.csv"
    write_csv(path, x, ["t", "a", "b", "c"], time=True, fmt="%.9f")
    r = gearmon("analyze", path, "--sample-rate", 25000)
    assert r.returncode == 2 and "--sample-rate 25000 Hz contradicts its time column 't' (20000 Hz)" in r.stderr, r.stderr
    lines = path.read_text().splitlines()
    del lines[1500]
    path.write_text("\n".join(lines) + "\n")
    r = gearmon("analyze", path, "--window", 100)
    assert r.returncode == 2 and "line 1501: time" in r.stderr and "a row is missing" in r.stderr, r.stderr


def test_truncated_files_of_every_kind(tmp_path):
    x = known()
    gz = tmp_path / "cut.csv.gz"
    write_csv(gz, x, ["a", "b", "c"], opener=gzip.open)
    gz.write_bytes(gz.read_bytes()[: gz.stat().st_size // 2])
    wav = tmp_path / "cut.wav"
    wavfile.write(wav, 20000, x.astype(np.float32))
    wav.write_bytes(wav.read_bytes()[: wav.stat().st_size // 2])
    npy = tmp_path / "cut.npy"
    np.save(npy, x)
    npy.write_bytes(npy.read_bytes()[: npy.stat().st_size // 2])
    npz = tmp_path / "cut.npz"
    np.savez(npz, fs=FS, a=x[:, 0])
    npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])
    plain = tmp_path / "cut.csv"
    write_csv(plain, x, ["a", "b", "c"])
    plain.write_bytes(plain.read_bytes()[: plain.stat().st_size // 2 + 5])  # cut inside a line
    mat = tmp_path / "cut.mat"
    savemat(mat, {"fs": FS, "acc": x})
    mat.write_bytes(mat.read_bytes()[: mat.stat().st_size // 2])
    for path, expected in [(gz, "truncated"), (wav, "not a readable WAV file"), (npy, "not a readable .npy"),
                           (npz, ".npz"), (plain, "fields where the file has 3"), (mat, "not a readable MATLAB file")]:
        r = gearmon("analyze", path, "--sample-rate", FS, "--window", 100)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and str(path) in r.stderr and expected in r.stderr, (path, r.stderr)


def test_unknown_endings_and_missing_files(tmp_path):
    r = gearmon("analyze", tmp_path / "x.xlsx")
    assert r.returncode == 2 and "unknown kind of file" in r.stderr
    r = gearmon("analyze", tmp_path / "none.csv")
    assert r.returncode == 2 and "none.csv: no such file" in r.stderr


# -- analyze FILE ----------------------------------------------------------------------------------

WINDOW = 400


def rig(n_healthy: int, n_damaged: int, seed: int = 1) -> np.ndarray:
    """Two accelerometer channels: white noise whose spread grows by 30 % on channel 0 and falls
    by 30 % on channel 1 after ``n_healthy`` samples (a fault may move an indicator either way)."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n_healthy + n_damaged, 2))
    x[n_healthy:, 0] *= 1.3
    x[n_healthy:, 1] *= 0.7
    return np.round(x.astype(np.float32).astype(np.float64), 6)


def alarms_of(stdout: str) -> list[tuple]:
    return [(a["gearbox"], a["chart"], a["window_index"], a["transition"], a["direction"], a["statistic"],
             a["window_start_s"]) for a in map(json.loads, stdout.splitlines())]


def test_learn_on_part_save_then_analyze_the_rest_and_the_wav_of_a_channel_alike(tmp_path):
    healthy_n = 60 * WINDOW
    x = rig(healthy_n, 30 * WINDOW)
    csv = tmp_path / "rig.csv"
    write_csv(csv, x, ["acc_a", "acc_b"])
    common = ["--sample-rate", FS, "--window", WINDOW]
    part = healthy_n / 2 / FS  # the first half of the healthy part learns
    saved = tmp_path / "baselines"
    r = gearmon("analyze", csv, *common, "--end", part, "--learn", 30, "--save-baseline", saved, "--json")
    assert r.returncode == 0, r.stderr
    files = sorted(p.name for p in saved.iterdir())
    assert files == ["acc_a.baseline.json", "acc_b.baseline.json"]
    from diagnostics.baseline import Baseline

    b = Baseline.model_validate_json((saved / "acc_a.baseline.json").read_text())
    assert b.n == 30 and b.mu0 == pytest.approx(1.0, abs=0.05)
    r = gearmon("analyze", csv, *common, "--start", part, "--baseline", saved, "--json")
    assert r.returncode == 0, r.stderr
    alarms = alarms_of(r.stdout)
    onset = healthy_n / FS
    # After the damage, each channel's charts go out on its own side (a false alarm before it may
    # happen: at three charts per channel, phase II's healthy 30 windows can hold one).
    raised = {(g, d) for g, _, _, t, d, _, start in alarms if t == "raised" and start >= onset}
    assert ("rig.acc_a", "above") in raised and ("rig.acc_b", "below") in raised
    # Windows count from where the analysis starts; their times are the file's.
    assert min(start for *_, start in alarms) >= part
    # One channel as a float32 WAV: the same alarms as the CSV's channel.
    wav = tmp_path / "acc_b.wav"
    wavfile.write(wav, int(FS), x[:, 1].astype(np.float32))
    r_csv = gearmon("analyze", csv, *common, "--channel", "acc_b", "--gearbox", "rig", "--start", part,
                    "--baseline", saved / "acc_b.baseline.json", "--json")
    r_wav = gearmon("analyze", wav, "--window", WINDOW, "--gearbox", "rig", "--start", part,
                    "--baseline", saved / "acc_b.baseline.json", "--json")
    assert r_csv.returncode == 0 and r_wav.returncode == 0, (r_csv.stderr, r_wav.stderr)
    assert alarms_of(r_wav.stdout) == alarms_of(r_csv.stdout) and alarms_of(r_csv.stdout)


def test_gearbox_ids_follow_one_rule_and_are_checked(tmp_path):
    path = tmp_path / "my rig (1).csv"
    write_csv(path, known(WINDOW * 3), ["acc x", "acc-y", "z"])
    r = gearmon("analyze", path, "--sample-rate", FS, "--window", WINDOW, "--learn", 2)
    assert r.returncode == 0, r.stderr
    assert [line.split(":")[0] for line in r.stdout.splitlines()[:3]] == ["my_rig_1.acc_x", "my_rig_1.acc-y", "my_rig_1.z"]
    r = gearmon("analyze", path, "--sample-rate", FS, "--channel", "z", "--gearbox", "bad/id")
    assert r.returncode == 2 and "--gearbox: gearbox id 'bad/id'" in r.stderr, r.stderr
    clash = tmp_path / "clash.csv"
    write_csv(clash, known(100, 2), ["a b", "a_b"])
    r = gearmon("analyze", clash, "--sample-rate", FS)
    assert r.returncode == 2 and "gives the gearbox id 'clash.a_b'" in r.stderr, r.stderr


def test_save_baseline_needs_phase_one_to_finish(tmp_path):
    path = tmp_path / "short.csv"
    write_csv(path, known(WINDOW * 5, 1), ["a"])
    saved = tmp_path / "a.json"
    r = gearmon("analyze", path, "--sample-rate", FS, "--window", WINDOW, "--save-baseline", saved)
    assert r.returncode == 2 and "did not finish phase I (5 windows read)" in r.stderr and not saved.exists()


# -- several healthy files make one baseline -------------------------------------------------------


def test_baseline_pools_phase_one_over_files_and_reports_each_files_share(tmp_path):
    from diagnostics.baseline import Baseline, design_baseline
    from diagnostics.features import FEATURES

    spreads = (1.0, 1.2, 0.8)  # the same machine at three loads
    paths = []
    for i, s in enumerate(spreads):
        x = np.round(np.random.default_rng(10 + i).normal(size=(40 * WINDOW, 1)) * s, 6)
        paths.append(tmp_path / f"load{i}.csv")
        write_csv(paths[-1], x, ["acc"])
    out = tmp_path / "pooled.json"
    r = gearmon("baseline", *paths, "--sample-rate", FS, "--window", WINDOW, "--learn", 35, "--features", "std", "rms",
                "--out", out)
    assert r.returncode == 0, r.stderr
    pooled = Baseline.model_validate_json(out.read_text())
    assert pooled.features["std"].n == 3 * 35 and pooled.geometry.sample_rate == FS and pooled.geometry.window == WINDOW
    # The pool is the first 35 windows of each file, designed as phase I designs one stream's.
    values = {"std": [], "rms": []}
    for p in paths:
        x = np.loadtxt(p, skiprows=1).astype(np.float32).astype(np.float64)
        for w in range(35):
            for name in values:
                values[name].append(FEATURES[name](x[w * WINDOW:(w + 1) * WINDOW]))
    expected = design_baseline(values, geometry=pooled.geometry)
    for name in values:
        assert pooled.features[name].mu0 == pytest.approx(expected.features[name].mu0, rel=1e-12)
        assert pooled.features[name].sigma == pytest.approx(expected.features[name].sigma, rel=1e-9)
    for p, s in zip(paths, spreads):
        line = next(line for line in r.stdout.splitlines() if str(p) in line and "std" not in line)
        assert "35 windows" in line
        mean = float(re.search(r"mean ([\d.]+)", line).group(1))
        assert mean == pytest.approx(s, rel=0.05)
    # One file, --learn N: the very baseline `analyze --learn N --save-baseline` writes.
    alone = tmp_path / "alone.json"
    assert gearmon("baseline", paths[0], "--sample-rate", FS, "--window", WINDOW, "--learn", 30, "--out", alone).returncode == 0
    via_analyze = tmp_path / "analyze.json"
    r = gearmon("analyze", paths[0], "--sample-rate", FS, "--window", WINDOW, "--learn", 30, "--save-baseline", via_analyze)
    assert r.returncode == 0, r.stderr
    assert json.loads(alone.read_text()) == json.loads(via_analyze.read_text())


def test_baseline_refuses_files_of_different_rates_and_bad_files_writing_nothing(tmp_path):
    a, b = tmp_path / "a.wav", tmp_path / "b.wav"
    wavfile.write(a, 20000, known(WINDOW * 4, 1)[:, 0].astype(np.float32))
    wavfile.write(b, 25000, known(WINDOW * 4, 1)[:, 0].astype(np.float32))
    out = tmp_path / "x.json"
    r = gearmon("baseline", a, b, "--window", WINDOW, "--out", out)
    assert r.returncode == 2 and "different sample rates" in r.stderr and not out.exists(), r.stderr
    bad = broken_csv(tmp_path, 2000, "1,2")
    r = gearmon("baseline", bad, "--sample-rate", FS, "--window", WINDOW, "--out", out)
    assert r.returncode == 2 and "line 2000: 2 fields where the file has 3" in r.stderr and not out.exists(), r.stderr


def test_a_tach_channel_feeds_the_synchronous_features_and_without_one_the_tach_is_derived(tmp_path):
    from diagnostics.baseline import Baseline

    fs, shaft, teeth = 20000.0, 25.0, 14  # 800 samples a revolution
    n = 800 * 120
    t = np.arange(n) / fs
    rng = np.random.default_rng(2)
    mesh = np.sin(2 * np.pi * teeth * shaft * t) + 0.3 * np.sin(2 * np.pi * 2 * teeth * shaft * t)
    accel = np.round(mesh + 0.2 * rng.normal(size=n), 6)
    tach = np.where((np.arange(n) % 800) < 20, 5.0, 0.0)  # a 5 V pulse at the start of each revolution
    path = tmp_path / "geared.csv"
    write_csv(path, np.column_stack([accel, tach]), ["acc", "tacho"])
    saved = tmp_path / "b.json"
    common = ["--sample-rate", fs, "--teeth", teeth, "--shaft-hz", shaft, "--window-revs", 2, "--features", "std", "fm4"]
    r = gearmon("analyze", path, *common, "--tach-channel", "tacho", "--learn", 40, "--save-baseline", saved)
    assert r.returncode == 0, r.stderr
    assert "geared: " in r.stdout  # one stream: the tach is no channel of its own
    b = Baseline.model_validate_json(saved.read_text())
    # The pulse at sample 0 is no rising edge (it may have begun before the recording), so the first
    # window holds no whole revolution: fm4 is not computable there and phase I has 39 of it.
    assert set(b.features) == {"std", "fm4"} and b.features["std"].n == 40 and b.features["fm4"].n == 39
    assert np.isfinite(b.features["fm4"].mu0)
    assert b.geometry.teeth == teeth and b.geometry.window == 1600
    # Without the tach channel (as most field data), the revolutions come from the mesh harmonic's phase.
    derived = tmp_path / "derived.json"
    r = gearmon("analyze", path, *common, "--channel", "acc", "--learn", 40, "--save-baseline", derived)
    assert r.returncode == 0, r.stderr
    d = Baseline.model_validate_json(derived.read_text())
    assert d.features["fm4"].n >= 30 and np.isfinite(d.features["fm4"].mu0)


def test_csv_exports_with_quotes_trailing_delimiters_and_a_latin1_header(tmp_path):
    x = known(300, 2)
    quoted = tmp_path / "quoted.csv"
    quoted.write_text('"Acc X","Acc Y"\n' + "".join(f'"{a:.6f}","{b:.6f}"\n' for a, b in x))
    trailing = tmp_path / "trailing.csv"
    trailing.write_text("ax,ay,\n" + "".join(f"{a:.6f},{b:.6f},\n" for a, b in x))
    latin = tmp_path / "latin.csv"
    latin.write_bytes(("a [m/s²];b [m/s²]\n" + "".join(f"{a:.6f};{b:.6f}\n" for a, b in x)).encode("latin-1"))
    for path, names in [(quoted, ["Acc X", "Acc Y"]), (trailing, ["ax", "ay"]), (latin, ["a [m/s²]", "b [m/s²]"])]:
        m, _, got = read_all(path, sample_rate=FS)
        assert [c.name for c in m.channels] == names, path
        np.testing.assert_array_equal(got[names[1]], x[:, 1])
