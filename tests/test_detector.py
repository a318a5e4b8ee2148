"""Detector presets: the file format against its JSON Schema, the presets `gearmon signature` and the
study write, `--detector` in the monitor, analyze and up (flags override, a bad file is one line and
exit 2), and a real run: router, simulator with a 1 % crack at an onset, the monitor with the
crack-signature preset and the alarm printer, each a subprocess, over Zenoh on 127.0.0.1."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import jsonschema
import pytest

from schemas import keys
from schemas.detector import DetectorPreset, load_detector
from services import cli
from services.settings import MonitorNodeConfig, UpConfig
from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from services.nodes.up import NodeProcess, free_port, wait_for_port
from study import detectors
from test_analyze import wait_alive

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = json.loads((ROOT / "schemas" / "json" / "detector.schema.json").read_text())
FS, WINDOW = 30800.0, 2800


@pytest.fixture(scope="module")
def preset_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("detector") / "crack-signature.json"
    assert cli.main(["signature", "--out", str(path)]) == 0
    return path


def test_the_signature_preset_round_trips_through_its_json_schema(preset_file):
    data = json.loads(preset_file.read_text())
    jsonschema.Draft202012Validator(SCHEMA).validate(data)
    preset = load_detector(preset_file)
    assert DetectorPreset.model_validate_json(preset.dumps()) == preset
    assert json.loads(preset.dumps()) == data
    config = preset.monitor_config()
    assert config.features == ["crack_signature"] and config.learn_windows == 300
    assert len(config.signature) == config.points_per_revolution == 1400
    assert len(config.feature_names) == 14
    # The bank of 14 Shewhart charts at ARL0 10 000 together: each chart at 140 000, K from the
    # normal tail, 2 (1 - Phi(K)) = 1 / 140 000.
    from scipy.stats import norm

    assert config.charts[0].K == pytest.approx(norm.isf(1 / (2 * 140_000)), rel=1e-9)
    assert preset.arl0 == 10_000


def test_the_schema_rejects_what_the_model_rejects(preset_file):
    data = json.loads(preset_file.read_text())
    validator = jsonschema.Draft202012Validator(SCHEMA)
    for bad in ({**data, "format": "other"}, {**data, "unknown": 1}, {**data, "charts": [{"chart": "bogus"}]},
                {k: v for k, v in data.items() if k != "features"}):
        assert list(validator.iter_errors(bad)), bad
        with pytest.raises(ValueError):
            DetectorPreset.model_validate(bad)


def test_the_signature_is_the_one_the_study_computes():
    from study.beyond import WindowFeatures, crack_signature, window_pulses
    from study.cases import simulate_cases

    cases = simulate_cases(30)
    probe = WindowFeatures(window_pulses(cases["healthy"]), 1400)
    assert detectors.model_signature() == crack_signature(cases, probe).tolist()


def test_flags_override_the_preset(preset_file):
    config = MonitorNodeConfig(detector=preset_file, learn=40).monitor_config()
    assert config.learn_windows == 40 and config.features == ["crack_signature"]
    config = MonitorNodeConfig(detector=preset_file, features=["fm4"], charts=["cusum"]).monitor_config()
    assert config.features == ["fm4"] and [c.chart for c in config.charts] == ["cusum"]
    assert UpConfig(detector=preset_file).learn_windows == 300
    assert UpConfig(detector=preset_file, learn=50).learn_windows == 50
    assert UpConfig().learn_windows == 30


def _bad_files(tmp: Path, good: Path) -> dict[str, Path]:
    data = json.loads(good.read_text())
    files = {
        "not JSON": "{ nope",
        "not a detector preset": json.dumps({"features": ["std"]}),
        "signature": json.dumps({**data, "signature": data["signature"][:700]}),  # mismatched with the model
        "multiple of teeth": json.dumps({**data, "teeth": 13}),
        "unknown feature": json.dumps({**data, "features": ["no_such_feature"]}),
    }
    out = {}
    for i, (expect, text) in enumerate(files.items()):
        out[expect] = tmp / f"bad{i}.json"
        out[expect].write_text(text)
    out["No such file"] = tmp / "missing.json"
    return out


def test_a_bad_or_mismatched_file_is_one_line_naming_it_and_exit_2(preset_file, tmp_path):
    bad = _bad_files(tmp_path, preset_file)
    argvs = {
        "monitor": lambda f: ["monitor", "--detector", str(f), "--connect", "tcp/127.0.0.1:1"],
        "analyze": lambda f: ["analyze", str(tmp_path / "none.mcap"), "--detector", str(f)],
        "up": lambda f: ["up", "--detector", str(f), "--duration", "1"],
    }
    procs = {(cmd, expect): subprocess.Popen([str(ROOT / ".venv" / "bin" / "gearmon"), *argv(f)], cwd=tmp_path,
                                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for cmd, argv in argvs.items() for expect, f in bad.items()}
    for (cmd, expect), p in procs.items():
        out, err = p.communicate(timeout=120)  # 15 processes at once: start-up on a loaded machine
        assert p.returncode == 2, (cmd, expect, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, (cmd, expect, err)
        assert expect in lines[0] and str(bad[expect]) in lines[0], (cmd, lines[0])


def test_signature_rejects_bad_arguments(tmp_path, capsys):
    assert cli.main(["signature", "--out", str(tmp_path / "nodir" / "x.json")]) == 2
    assert cli.main(["signature", "--out", str(tmp_path), "--arl0", "100"]) == 2
    assert cli.main(["signature", "--out", str(tmp_path / "x.json"), "--arl0", "0.5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("gearmon signature: error: --") for line in err)


def charted(session, gearbox: str, n: int, timeout: float = 60.0) -> None:
    """Until the monitor's state (gearmon/<gearbox>/state) counts n windows."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for reply in session.get(keys.state(gearbox), timeout=1.0):
            if reply.ok is not None and json.loads(reply.ok.payload.to_bytes())["counters"].get("windows", 0) >= n:
                return
        time.sleep(0.2)
    raise AssertionError(f"the monitor did not chart {n} windows within {timeout} s")


ONSET_S = 28.0  # after the 300 windows (27.3 s) of phase I
ONSET_WINDOW = round(ONSET_S * FS) // WINDOW  # 308: the first window with the crack


def test_the_monitor_with_the_preset_detects_a_1_percent_crack_after_the_onset_and_never_before(preset_file,
                                                                                                    tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = NodeProcess("router", "--listen", endpoint)
    wait_for_port("127.0.0.1", port, process=router)
    # Files, not pipes: nobody reads a pipe until the nodes stop, and a full pipe (64 KiB of alarms)
    # would block the writer and so its shutdown.
    monitor_log, alarm_lines = tmp_path / "monitor.log", tmp_path / "alarms.jsonl"
    with open(monitor_log, "wb") as log_file, open(alarm_lines, "wb") as alarm_file:
        monitor = NodeProcess("monitor", "--connect", endpoint, "--detector", preset_file,
                              "--state-dir", tmp_path / "state", stderr=log_file)
        alarms = NodeProcess("alarms", "--connect", endpoint, "--gearbox", "gbd", stdout=alarm_file)
    with open_session(zenoh_config(connect=[endpoint])) as session:
        wait_alive(session, "monitor")
        wait_alive(session, "alarms")
        sim = NodeProcess("sim", "--connect", endpoint, "--gearbox", "gbd", "--crack", "0.01",
                          "--onset", f"{ONSET_S:g}", "--duration", "31", "--speed", "max", "--seed", "3")
        assert sim.wait(60) == 0
        charted(session, "gbd", 341)
    assert monitor.stop(30) == 0
    log = monitor_log.read_text()
    assert alarms.stop() == 0
    router.stop()
    assert "baseline learned at window 299" in log and "341 windows" in log, log
    printed = [json.loads(line) for line in alarm_lines.read_text().splitlines() if line.strip()]
    raised = [a for a in printed if a["transition"] == "raised"]
    assert raised, "the 1 % crack raised no alarm"
    assert all(a["window_start_s"] >= ONSET_S for a in printed), "an alarm before the onset"
    first = min(a["window_index"] for a in raised)
    # The study: median 1 window after the onset, at most 2 in 20 runs.
    assert ONSET_WINDOW <= first <= ONSET_WINDOW + 2, first
    assert {a["feature"] for a in raised} <= {f"crack_signature.{j:02d}" for j in range(14)}
    assert all(a["chart"] == "shewhart" for a in raised)
    # The cracked tooth is the one at the tach pulse: its least-squares crack fraction rises first.
    earliest = min(raised, key=lambda a: (a["window_index"], a["feature"]))
    assert earliest["feature"] == "crack_signature.00" and earliest["direction"] == "above", \
        [(a["window_index"], a["feature"], a["direction"]) for a in raised]


def test_up_passes_the_preset_to_its_monitor_with_the_preset_phase_one(preset_file, tmp_path):
    port = free_port()
    up = subprocess.Popen(
        [str(ROOT / ".venv" / "bin" / "gearmon"), "up", "--detector", str(preset_file), "--duration", "0",
         "--speed", "max", "--no-view", "--no-record", "--listen", f"tcp/127.0.0.1:{port}", "--out", str(tmp_path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    # Until the monitor has saved the gearbox's state (however slow the start-up), then Ctrl-C.
    state = tmp_path / "state" / "gb1.state.json"
    deadline = time.monotonic() + 120
    while not state.exists() and up.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    up.send_signal(signal.SIGINT)
    _, err = up.communicate(timeout=60)
    assert up.returncode == 0, err
    assert "phase I on the first 300 windows" in err
    saved = json.loads((tmp_path / "state" / "gb1.state.json").read_text())
    assert saved["monitor"]["config"]["features"] == ["crack_signature"] and saved["monitor"]["config"]["learn_windows"] == 300
    assert saved["monitor"]["config"]["signature"] == json.loads(preset_file.read_text())["signature"]
