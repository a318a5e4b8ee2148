"""Beyond the paper: every feature under every chart, at equal in-control ARL, designed on healthy data.

For each Monte Carlo run a healthy phase I (its own noise) fixes each feature's centre line and sigma
(and the healthy references the synchronous features need: the reference TSA of the tooth-sector
projection, the mean residual variance of NA4). Each chart is then designed for a target in-control ARL0
(370 and 10 000 windows) by the ARL computations of the diagnostics core, and run from the onset of
each crack level on fresh noise until it signals or the horizon ends; on healthy data the same run gives
the false alarms.

The tooth-sector projection and the crack-signature projection (the model's predicted change per unit
crack, moved to each tooth: a matched filter, see diagnostics.signature) are vectors, one value per
pinion tooth: each is charted by a bank of one chart per tooth, each designed for ARL0 x teeth so that the bank's false-alarm rate is at most the
target's (a union bound; the bank signals when any tooth's chart does).

The EWMA's lambda and the CUSUM's k are tuned to the 1 % crack's shift as the model predicts it
(the smallest fault one wants to see, in units of the healthy window-to-window SD); the limits come
from healthy data only.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from study import montecarlo as mc
from study.cases import CleanCase, noise_rng
from study.paper import PINION_TEETH

SCALAR_FEATURES = ("std", "rms", "kurtosis", "crest_factor")
GEAR_FEATURES = ("fm0", "fm4", "na4", "residual_variance", "energy_ratio", "sideband_energy_ratio")
VECTOR_FEATURES = ("tooth_sector", "crack_signature")
ALL_FEATURES = SCALAR_FEATURES + GEAR_FEATURES + VECTOR_FEATURES
EWMA_LAMBDAS = (0.02, 0.05, 0.1, 0.2, 0.4)


@dataclass(frozen=True)
class Reference:
    """What phase I learns for the synchronous features: the healthy TSA and mean residual variance."""

    tsa: np.ndarray
    mean_residual_variance: float


class WindowFeatures:
    """Every compared feature of a window (two revolutions, tach pulses at known positions)."""

    def __init__(self, pulses: np.ndarray, points: int, signature: np.ndarray | None = None,
                 teeth: int = PINION_TEETH):
        self.pulses = np.asarray(pulses, dtype=np.int64)
        self.points = int(points)
        self.teeth = int(teeth)
        self.signature = signature

    def synchronous(self, samples: np.ndarray):
        from diagnostics.synchronous import angle_resample, decompose, synchronous_average

        revs = angle_resample(samples, 0, self.pulses, self.points)
        return decompose(synchronous_average(revs), self.teeth)

    def reference(self, signals: list) -> Reference:
        from diagnostics.indicators import residual_variance

        return Reference(
            tsa=np.mean([s.tsa for s in signals], axis=0),
            mean_residual_variance=float(np.mean([residual_variance(s) for s in signals])),
        )

    def compute(self, windows: np.ndarray, reference: Reference | None, signals: list | None = None,
                only: tuple[str, ...] | None = None) -> dict:
        """name -> (n_windows, components) array. Without a reference, the phase-I pass computes one.

        `only` restricts the work to the named features."""
        from diagnostics.features import FEATURES
        from diagnostics.indicators import GEAR_INDICATORS, na4, residual_variance, tooth_sector_projection
        from diagnostics.signature import crack_signature_projection

        if signals is None:
            signals = [self.synchronous(w) for w in windows]
        if reference is None:
            reference = self.reference(signals)
        out: dict[str, np.ndarray] = {}
        wanted = set(ALL_FEATURES if only is None else only)
        for name in wanted.intersection(SCALAR_FEATURES):
            out[name] = mc.feature_matrix(windows, FEATURES[name])[:, None]
        for name in wanted.intersection(GEAR_FEATURES):
            if name == "na4":
                f = lambda s: na4(s, reference.mean_residual_variance)  # noqa: E731
            elif name == "residual_variance":
                f = residual_variance
            else:
                f = GEAR_INDICATORS[name]
            out[name] = np.array([f(s) for s in signals], dtype=float)[:, None]
        if "tooth_sector" in wanted:
            out["tooth_sector"] = np.array(
                [tooth_sector_projection(s.tsa, reference.tsa, self.teeth) for s in signals], dtype=float
            )
        if self.signature is not None and "crack_signature" in wanted:
            out["crack_signature"] = np.array(
                [crack_signature_projection(s.tsa, reference.tsa, self.signature, self.teeth) for s in signals]
            )
        return out, reference


# ------------------------------------------------------------------------------------------------
# Chart design at a target ARL0 (the ARL computations are the diagnostics core's)


def design_spec(chart: str, arl0: float, shift: float):
    """The chart spec with the in-control ARL0 target, tuned to detect a standardised shift.

    EWMA: the lambda of EWMA_LAMBDAS with the shortest ARL at the shift (asymptotic limits: the crack
    may come long after the start, when the exact limits have reached them). CUSUM: k = shift / 2 on a
    0.05 grid, within [0.25, 1.5] (below 0.25 no h in the ARL solver's range gives ARL0 = 10 000 x 14).
    """
    from diagnostics import arl
    from diagnostics.charts import CusumSpec, EwmaSpec, ShewhartSpec

    shift = abs(float(shift))
    if chart == "shewhart":
        return ShewhartSpec(K=_limit("shewhart", arl0))
    if chart == "ewma":
        best = min(
            (arl.ewma_arl(lam, _limit("ewma", arl0, lam=lam), shift=shift, limits="asymptotic"), lam)
            for lam in EWMA_LAMBDAS
        )
        return EwmaSpec(lam=best[1], L=_limit("ewma", arl0, lam=best[1]), limits="asymptotic")
    if chart == "cusum":
        k = round(min(max(shift / 2, 0.25), 1.5) * 20) / 20
        # The ARL0 is the mean run length to a signal from a fresh start: the chart restarts after
        # each signal (without, a monitor's CUSUM stays near h after a false alarm and raises again
        # as soon as it has cleared, more often than the ARL0 says).
        return CusumSpec(k=k, h=_limit("cusum", arl0, k=k), reset=True)
    raise ValueError(f"chart must be shewhart, ewma or cusum, got {chart!r}")


@functools.lru_cache(maxsize=None)
def _limit(chart: str, arl0: float, **params) -> float:
    """K, L (asymptotic limits) or h for the in-control ARL0, solved once per parameter set."""
    from diagnostics import arl

    if chart == "ewma":
        params["limits"] = "asymptotic"
    return arl.solve_limit(chart, float(arl0), **params)[1]


@dataclass(frozen=True)
class Detector:
    """A feature, a chart spec designed for arl0, one chart per component of the feature."""

    feature: str
    chart: str
    arl0: float
    spec: object

    @property
    def label(self) -> str:
        return f"{self.feature}/{self.chart}"

    def first_signal(self, mu0: np.ndarray, sigma: np.ndarray, values: np.ndarray) -> int | None:
        """1-based window of the bank's first signal over values (n_windows, components)."""
        charts = [self.spec.build(float(m), float(s)) for m, s in zip(mu0, sigma)]
        for i, row in enumerate(values):
            if any(c.update(float(x)).out_of_control for c, x in zip(charts, row)):
                return i + 1
        return None


def component_arl0(arl0: float, components: int) -> float:
    """Per-chart ARL0 of a bank of `components` charts whose union keeps ARL0 (union bound)."""
    return arl0 * components


def compare(
    cases: dict[str, CleanCase],
    seed: int,
    runs: int,
    noise_var: float,
    phase1_windows: int,
    horizon: int,
    arl0_targets: tuple[float, ...],
    progress: Callable[[int], None] = lambda n: None,
    sweep: tuple[float, ...] = (),
) -> dict:
    """Median delays and false alarms of every feature x chart at each ARL0 target, over `runs` runs.

    `sweep`: smaller crack fractions on which the crack-signature bank is tried at the largest ARL0.
    """
    healthy = cases["healthy"]
    window_seconds = healthy.window_seconds
    points = int(round(healthy.fs / healthy.shaft_hz))
    probe = WindowFeatures(window_pulses(healthy), points)
    wf = WindowFeatures(window_pulses(healthy), points, signature=crack_signature(cases, probe))
    # Pass 1: features of every run (phase I, and the test streams of every case).
    phase1: dict[str, np.ndarray] = {}
    tests: dict[str, dict[str, np.ndarray]] = {c: {} for c in cases}
    per_run_p1, per_run_test, refs = [], [], []
    for r in range(runs):
        w1 = healthy.noisy_windows(phase1_windows, noise_var, noise_rng(seed, "beyond_design", "healthy", r))
        f1, ref = wf.compute(w1, None)
        per_run_p1.append(f1)
        refs.append(ref)
        per_run_test.append({
            c: wf.compute(case.noisy_windows(horizon, noise_var, noise_rng(seed, "beyond_test", c, r)), ref)[0]
            for c, case in cases.items()
        })
        progress(1)
    for name in ALL_FEATURES:
        phase1[name] = np.stack([f[name] for f in per_run_p1])  # (runs, n1, k)
        for c in cases:
            tests[c][name] = np.stack([t[c][name] for t in per_run_test])  # (runs, H, k)
    # Design per run and component; effect sizes pooled over runs, in window-to-window SDs.
    mu0 = {n: phase1[n].mean(axis=1) for n in ALL_FEATURES}  # (runs, k)
    sigma = {n: phase1[n].std(axis=1, ddof=1) for n in ALL_FEATURES}
    effect = {
        n: {c: float(np.max(np.abs(((tests[c][n] - mu0[n][:, None, :]) / sigma[n][:, None, :]).mean(axis=(0, 1)))))
            for c in cases}
        for n in ALL_FEATURES
    }
    results: dict = {"runs": runs, "phase1_windows": phase1_windows, "horizon_windows": horizon,
                     "horizon_seconds": horizon * window_seconds, "effect_size": effect, "detectors": {},
                     "signature": wf.signature.tolist()}
    for arl0 in arl0_targets:
        for name in ALL_FEATURES:
            k = phase1[name].shape[2]
            for chart in ("shewhart", "ewma", "cusum"):
                spec = design_spec(chart, component_arl0(arl0, k), effect[name]["crack1"])
                det = Detector(name, chart, arl0, spec)
                entry = {"feature": name, "chart": chart, "arl0": arl0, "components": k,
                         "spec": spec.model_dump(), "cases": {}}
                for c in cases:
                    first = [det.first_signal(mu0[name][r], sigma[name][r], tests[c][name][r]) for r in range(runs)]
                    entry["cases"][c] = delay_summary(first, horizon, window_seconds)
                results["detectors"][f"{name}/{chart}/{int(arl0)}"] = entry
        progress(0)
    if sweep:
        name = "crack_signature"
        results["sweep"] = crack_sweep(wf, refs, mu0[name], sigma[name], seed, noise_var, horizon,
                                       max(arl0_targets), sweep, window_seconds)
    return results


def crack_sweep(wf: WindowFeatures, refs: list[Reference], mu0: np.ndarray, sigma: np.ndarray, seed: int,
                noise_var: float, horizon: int, arl0: float, cracks: tuple[float, ...],
                window_seconds: float) -> dict:
    """The crack-signature bank on smaller cracks: each chart tuned to the crack size it looks for.

    Each run keeps its phase-I design (reference TSA, centre lines, sigmas) from `compare`.
    """
    from study.cases import simulate_case

    runs = len(refs)
    out: dict = {"feature": "crack_signature", "arl0": arl0, "runs": runs, "horizon_windows": horizon,
                 "cracks": {}}
    for crack in cracks:
        label = f"crack_{crack:g}"
        case = simulate_case(label, crack, horizon)
        values = np.stack([
            wf.compute(case.noisy_windows(horizon, noise_var, noise_rng(seed, "beyond_test", label, r)), refs[r],
                       only=("crack_signature",))[0]["crack_signature"]
            for r in range(runs)
        ])
        effect = float(np.max(((values - mu0[:, None, :]) / sigma[:, None, :]).mean(axis=(0, 1))))
        entry = {"crack": crack, "effect_size": effect, "charts": {}}
        for chart in ("shewhart", "ewma", "cusum"):
            spec = design_spec(chart, component_arl0(arl0, values.shape[2]), effect)
            det = Detector("crack_signature", chart, arl0, spec)
            first = [det.first_signal(mu0[r], sigma[r], values[r]) for r in range(runs)]
            entry["charts"][chart] = {"spec": spec.model_dump(), **delay_summary(first, horizon, window_seconds)}
        out["cracks"][label] = entry
    return out


def delay_summary(first: list[int | None], horizon: int, window_seconds: float, goal_s: float = 5.0) -> dict:
    """Detection (or false alarm) summary of first-signal windows; None = no signal within horizon."""
    flags = np.zeros((len(first), horizon), dtype=bool)
    for r, f in enumerate(first):
        if f is not None:
            flags[r, f - 1] = True
    s = mc.summarise_flags(flags, window_seconds)
    delays = np.array([np.inf if f is None else f * window_seconds for f in first])
    return {
        "runs": s["runs"],
        "p_signal": s["p_signal"],
        "delay_windows": s["delay_windows"],
        "delay_seconds": s["delay_seconds"],
        "p_within_goal": float(np.mean(delays <= goal_s)),
    }


def crack_signature(cases: dict[str, CleanCase], wf: WindowFeatures, case: str = "crack1") -> np.ndarray:
    """The model's TSA change per unit crack fraction (clean windows, so no noise enters it)."""
    healthy = wf.synchronous(cases["healthy"].windows(1)[0]).tsa
    cracked = wf.synchronous(cases[case].windows(1)[0]).tsa
    return (cracked - healthy) / cases[case].crack


def window_pulses(case: CleanCase) -> np.ndarray:
    """Tach pulses relative to a window's first sample; the same for every window at constant speed."""
    from study.paper import WINDOW_SIZE

    t = case.tach_indices
    rev = int(round(case.fs / case.shaft_hz))
    if WINDOW_SIZE % rev:
        raise ValueError(f"a window of {WINDOW_SIZE} samples is not a whole number of revolutions of {rev}")
    phase = int(t[0] % rev) if t.size else 0
    return np.arange(phase - rev, WINDOW_SIZE + rev + 1, rev)
