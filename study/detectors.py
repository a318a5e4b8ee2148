"""The study's detectors as preset files (schemas.detector) that `gearmon monitor --detector` loads.

Two presets: the crack-signature bank (the best detector; needs the model's signature, which this
module computes from the model) and FM4 with a CUSUM chart (the best without a signature). Both are
designed for an in-control ARL of 10 000 windows for the whole detector.
"""

from __future__ import annotations

from pathlib import Path

from schemas.detector import DetectorPreset

ARL0 = 10_000.0
LEARN_WINDOWS = 300
CRACK_SIGNATURE_FILE = "detector-crack-signature.json"
FM4_FILE = "detector-fm4-cusum.json"

CRACK_SIGNATURE_TEXT = (
    "Matched filter for the model's crack signature, one Shewhart chart per pinion tooth "
    "(crack_signature.00 .. .13), each at ARL0 = 14 x {arl0:g} so the bank keeps ARL0 {arl0:g} windows "
    "(union bound). Phase I: {learn} healthy windows. Constant speed (22 Hz) only: the signature is the "
    "model's TSA change per unit crack fraction at that speed."
)
FM4_TEXT = (
    "FM4 (kurtosis of the difference signal, needs the tach) with a one-sided CUSUM, k = shift / 2 for the "
    "1 % crack, h for ARL0 {arl0:g} windows. Needs no model. Phase I: {learn} healthy windows."
)


def crack_signature_preset(signature, arl0: float = ARL0, learn_windows: int = LEARN_WINDOWS,
                           measured: dict | None = None) -> DetectorPreset:
    """The crack-signature bank with Shewhart charts designed for the bank's ARL0."""
    from study.beyond import component_arl0, design_spec
    from study.paper import PINION_TEETH

    spec = design_spec("shewhart", component_arl0(arl0, PINION_TEETH), 0.0)
    return DetectorPreset(
        name="crack-signature", description=CRACK_SIGNATURE_TEXT.format(arl0=arl0, learn=learn_windows),
        features=["crack_signature"], charts=[spec], learn_windows=learn_windows, arl0=arl0,
        teeth=PINION_TEETH, points_per_revolution=len(signature), signature=[float(v) for v in signature],
        measured=measured or {},
    )


def model_signature() -> list[float]:
    """The model's TSA change per unit crack fraction: the 1 % crack's clean first window minus the
    healthy one, exactly as `gearmon study` computes it (study.beyond.crack_signature)."""
    from study.beyond import WindowFeatures, crack_signature, window_pulses
    from study.cases import simulate_case
    from study.paper import CASES

    cases = {"healthy": simulate_case("healthy", CASES["healthy"], 1),
             "crack1": simulate_case("crack1", CASES["crack1"], 1)}
    healthy = cases["healthy"]
    probe = WindowFeatures(window_pulses(healthy), int(round(healthy.fs / healthy.shaft_hz)))
    return crack_signature(cases, probe).tolist()


def _measured(cmp: dict, key: str, checked: dict | None = None) -> dict:
    """The comparison's figures for one detector (and the end-to-end monitor check, if any)."""
    d = cmp["detectors"][key]
    out = {"source": "gearmon study", "comparison_runs": cmp["runs"], "phase1_windows": cmp["phase1_windows"],
           "horizon_windows": cmp["horizon_windows"]}
    for case in ("healthy", "crack1", "crack2", "crack3"):
        c = d["cases"][case]
        out[case] = {"p_signal": c["p_signal"], "median_delay_s": c["delay_seconds"]["q50"]}
    if checked is not None:
        out["monitor_check"] = {k: checked[k] for k in ("runs", "p_detected", "false_alarms_before_onset",
                                                        "median_delay_windows", "median_delay_s")}
    return out


def study_presets(cmp: dict, option: dict | None, checked: dict | None, learn_windows: int,
                  arl0: float = ARL0) -> dict[str, DetectorPreset]:
    """file name -> preset for the detectors the comparison designed at ARL0."""
    presets: dict[str, DetectorPreset] = {}
    key = f"crack_signature/shewhart/{int(arl0)}"
    if key in cmp["detectors"]:
        ours = option is not None and option["detector"] == key
        presets[CRACK_SIGNATURE_FILE] = crack_signature_preset(
            cmp["signature"], arl0, learn_windows, _measured(cmp, key, checked if ours else None))
    key = f"fm4/cusum/{int(arl0)}"
    if key in cmp["detectors"]:
        presets[FM4_FILE] = DetectorPreset(
            name="fm4-cusum", description=FM4_TEXT.format(arl0=arl0, learn=learn_windows), features=["fm4"],
            charts=[cmp["detectors"][key]["spec"]], learn_windows=learn_windows, arl0=arl0,
            measured=_measured(cmp, key),
        )
    return presets


def write(presets: dict[str, DetectorPreset], out: Path) -> list[Path]:
    paths = []
    for name, preset in presets.items():
        path = Path(out) / name
        path.write_text(preset.dumps())
        paths.append(path)
    return paths
