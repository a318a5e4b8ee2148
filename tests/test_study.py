"""The study end to end at CI sizes: the report files, the keys of results.json, determinism, the CLI.

The --quick run is made once per module (about 20 s of CPU) and its outputs are checked against what
the issue promises; determinism is checked on a second, smaller configuration run twice.
"""

from __future__ import annotations

import json
import math

import pytest

from services import cli
from study.pipeline import StudyConfig, main

CASES = ("healthy", "crack1", "crack2", "crack3")
QUANTILES = ("q05", "q25", "q50", "q75", "q95")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("study_quick")
    results = main(StudyConfig.quick_sizes(out, seed=0, progress=False))
    return out, results


def test_quick_run_writes_the_report_with_every_figure(quick):
    out, _ = quick
    md = (out / "report.md").read_text(encoding="utf-8")
    html = (out / "report.html").read_text(encoding="utf-8")
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    for n in range(5, 16):
        assert any(name.startswith(f"fig{n:02d}") for name in figures), n
    for name in figures:
        assert f"figures/{name}" in md and f"figures/{name}" in html
        assert (out / "figures" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for heading in ("Table 3", "Table 4", "claims hold", "Beyond the paper", "run-up", "Robustness", "Moonshot"):
        assert heading in md and heading in html


def test_results_json_has_the_keys_the_issue_lists(quick):
    out, _ = quick
    r = json.loads((out / "results.json").read_text(encoding="utf-8"))
    for case in CASES:
        for var in ("0.001", "0.002", "0.003"):
            assert math.isfinite(r["snr_db"][case][var])
        e = r["effect_size"][case]
        assert math.isfinite(e["effect_size"])
    assert r["effect_size"]["healthy"]["shift"] == 0.0
    for chart in ("shewhart", "ewma"):
        d = r["design"][chart]
        assert d["sigma"] > 0 and math.isfinite(d["cl"]) and "limits" in d
        for case in CASES[1:]:
            t4 = r["table4"][chart][case]
            assert 0 <= t4["out_of_control"] <= 30
            assert t4["first_signal"] is None or 1 <= t4["first_signal"] <= 30
        for case in CASES:
            m = r["monte_carlo"][chart][case]
            assert m["runs"] >= 50
            assert 0.0 <= m["p_signal"] <= 1.0 and 0.0 <= m["false_alarm_rate"] <= 1.0
            assert set(QUANTILES) <= set(m["delay_windows"]) and set(QUANTILES) <= set(m["delay_seconds"])
            assert sum(m["out_of_control"]["histogram"]) == m["runs"]
    # The X-bar limits are the design's K sigma around the centre line.
    d = r["design"]["shewhart"]
    assert d["limits"]["ucl"] == pytest.approx(d["cl"] + 3 * d["sigma"], rel=1e-12)


def test_the_numbers_are_consistent_with_the_model_and_the_charts(quick):
    _, r = quick
    mc = r["monte_carlo"]
    # The 10 % crack shifts the STD by several window-to-window SDs: both charts see it at once.
    assert r["effect_size"]["crack3"]["effect_size"] > 3
    assert mc["ewma"]["crack3"]["p_signal"] == 1.0
    # Healthy windows: a 3-sigma Shewhart chart with its own 30-window design flags about 0.27 % of
    # windows in the long run; 50 runs x 30 windows cannot pin it down, but it cannot be large.
    assert mc["shewhart"]["healthy"]["false_alarm_rate"] < 0.05
    # The paper's design centre line is the calibration target.
    assert r["design_spread"]["cl_mean"] == pytest.approx(0.07839, rel=0.01)
    # The window-to-window SD of the STD is the noise's, in closed form (pooled over 50 x 30 windows:
    # the SE of an SD from 1 450 degrees of freedom is under 2 %).
    for case in CASES:
        e = r["effect_size"][case]
        assert e["sd_within"] == pytest.approx(e["sd_closed_form"], rel=0.08)
    best = r["best_detector"]["10000"]
    assert best is not None and best["median_delay_s"] <= 5.0


def small(out):
    return StudyConfig(out=out, seed=7, runs=2, quick=True, arl_runs=2, arl_cap=60, beyond_runs=2,
                       phase1_windows=30, horizon_windows=10, runup_runs=1, robustness_runs=2, robustness_learn=30,
                       robustness_horizon=10, design_windows=100, design_crack_runs=2, arl0_runs=1, arl0_windows=100,
                       design_draws=10, design_streams=2, bootstrap_monitors=20, bootstrap_windows=200, progress=False)


def test_same_seed_same_report(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    main(small(a))
    main(small(b))
    for name in ("report.md", "report.html", "results.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for png in sorted((a / "figures").glob("*.png")):
        assert png.read_bytes() == (b / "figures" / png.name).read_bytes(), png.name


def test_cli_rejects_bad_arguments(tmp_path, capsys):
    assert cli.main(["study", "--out", str(tmp_path / "x"), "--quick", "--runs", "10"]) == 2
    assert "--runs" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(["study", "--out", str(blocker), "--quick"]) == 2
    assert "--out" in capsys.readouterr().err


def test_the_study_writes_its_detectors_as_presets_the_monitor_loads(quick):
    from schemas.detector import load_detector

    out, results = quick
    assert results["detector_files"] == ["detector-crack-signature.json", "detector-fm4-cusum.json"]
    r = json.loads((out / "results.json").read_text(encoding="utf-8"))
    cs = load_detector(out / "detector-crack-signature.json")
    assert cs.signature == r["beyond"]["signature"] and cs.arl0 == 10000
    assert cs.learn_windows == r["config"]["phase1_windows"]
    assert cs.charts[0].model_dump() == r["beyond"]["detectors"]["crack_signature/shewhart/10000"]["spec"]
    assert cs.measured["crack1"]["p_signal"] == r["beyond"]["detectors"]["crack_signature/shewhart/10000"]["cases"]["crack1"]["p_signal"]
    fm4 = load_detector(out / "detector-fm4-cusum.json")
    assert fm4.monitor_config().features == ["fm4"] and fm4.signature is None
    assert fm4.charts[0].model_dump() == r["beyond"]["detectors"]["fm4/cusum/10000"]["spec"]
    assert fm4.charts[0].reset  # its ARL0 is a run length from a fresh start: the chart restarts after a signal
    if r["monitor_option"] is not None and r["monitor_option"]["detector"] == "crack_signature/shewhart/10000":
        assert cs.monitor_config().model_dump(mode="json") == r["monitor_option"]["monitor_config"]
        assert cs.measured["monitor_check"]["runs"] == r["monitor_option"]["check"]["runs"]


def test_robustness_rows_cover_every_detector_scenario_and_crack(quick):
    from study.robustness import DETECTORS, ORACLE, SCENARIOS

    out, _ = quick
    r = json.loads((out / "results.json").read_text(encoding="utf-8"))
    rows = r["robustness"]
    keys = {"detector", "scenario", "runs", "median_delay_s", "p_detect", "false_alarm_rate", "design_false_alarm_rate"}
    assert {(x["detector"], x["scenario"], x["crack"]) for x in rows} == {
        (d, s, c) for d in DETECTORS for s in SCENARIOS for c in (0.01, 0.05)}
    for x in rows:
        assert keys <= set(x) and x["runs"] == r["config"]["robustness_runs"]
        assert 0.0 <= x["p_detect"] <= 1.0 and x["false_alarm_rate"] >= 0.0 and 0 < x["design_false_alarm_rate"] < 1
        assert x["median_delay_s"] is None or x["median_delay_s"] > 0
        assert x["oracle"] == (x["detector"] == ORACLE)
    # The paper's X-bar (K = 3) is designed for ARL0 370.4; the healthy-designed charts for 10 000 or
    # what their healthy distribution allows.
    xbar = next(x for x in rows if x["detector"].startswith("std / X-bar"))
    assert xbar["design_false_alarm_rate"] == pytest.approx(1 / 370.4, rel=1e-3)
    # Nominal: the 5 % crack is found by FM4 within the horizon in every run (effect >> 1 SD).
    fm4 = next(x for x in rows if x["detector"].startswith("fm4") and x["scenario"] == "nominal" and x["crack"] == 0.05)
    assert fm4["p_detect"] == 1.0
    check = r["arl0_check"]
    assert sum(c["recommended"] for c in check.values()) == 1 and ORACLE in check
    for c in check.values():
        assert {"design_arl0", "measured_arl0", "windows", "alarms"} <= set(c)
        assert c["windows"] == r["config"]["arl0_runs"] * r["config"]["arl0_windows"]
        assert len(c["alarms_per_run"]) == r["config"]["arl0_runs"] and sum(c["alarms_per_run"]) == c["alarms"]
        lo, hi = c["measured_arl0_90"]
        assert lo is None or c["measured_arl0"] is None or lo <= c["measured_arl0"] <= (hi or float("inf"))
    for s in r["robustness_design"]["designs"].values():  # every CUSUM's h from the block bootstrap
        for f in ("std", "fm4", "na4"):
            d = s["shapes"][f]
            assert d["block"] >= 1 and d["h"] > 0 and d["bootstrap_monitors"] == r["robustness_design"]["bootstrap_monitors"]
    m = r["moonshot"]
    assert m["scenario"] == "realistic" and m["crack"] == 0.01 and isinstance(m["reached"], bool)
