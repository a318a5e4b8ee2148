"""Detectors against a real machine: each scenario of realism, honest designs, scored through the monitor.

Scenarios (gearmodel options; `nominal` is the paper's stream):

- smooth_crack: the potential-energy root crack (docs/model.md), the same peak loss of k_e;
- antialias: a 4-pole Butterworth at 10 kHz (0.32 fs, a usual front end) on the model integrated 4x finer;
- tach_offset: the tach 350.5 samples (90.1 degrees) after the cracked tooth's entry, jitter SD 0.5 sample;
- speed_fluctuation: 0.3 % at 0.5 Hz (the shaft wanders by tenths of a percent, slowly);
- coloured_noise: pink (1/f) noise of the same variance;
- realistic: all of them at once.

Everything runs through the ConditionMonitor: one monitor per run learns its own phase I on healthy
windows, then copies of it watch the healthy stream going on and the same stream with the crack
(1 % and 5 %) from the onset, each for the horizon. Every chart is designed before any of it, for
that scenario, from healthy data and a stated prior only:

- the paper's charts of the STD as the paper designed them (X-bar K = 3, EWMA lambda 0.2, L = 3);
- an upper CUSUM (restarting after each signal) per scalar feature (STD, FM4, NA4), k = 0.5 from
  the prior "detect a shift of one window-to-window SD", h for ARL0 = 10 000 windows from the
  feature's distribution in a healthy design set (study.design: its shape and the phase I size);
- the crack-signature bank with the model's *step* signature (an oracle: it needs the model's
  exact crack, and is kept as a labelled reference), Shewhart per tooth, K for the bank's ARL0
  with the phase I correction (the projection is Gaussian by construction).

The detector the study recommends is picked on a design set of 1 % cracks under `realistic` with its
own noise (never scored); its ARL0 and every other designed chart's are then measured on long
healthy streams through the monitor (arl0_check).

Clean signals are simulated once per (scenario, crack) over SEGMENT seconds (a whole number of
fluctuation periods and of revolutions, so that the stream repeats seamlessly) and every run adds
its own noise (and starts at its own point of the segment: its own phase of the fluctuation).
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable

import numpy as np

from schemas.geometry import PAPER_SAMPLE_RATE
from study.paper import WINDOW_SIZE

FS = PAPER_SAMPLE_RATE
SEGMENT_S = 10.0  # 5 periods of the 0.5 Hz fluctuation, 220 revolutions
NOISE_VAR = 0.001
ARL0 = 10_000.0
PRIOR_SHIFT = 1.0  # the prior: detect a shift of one window-to-window SD (CUSUM k = 0.5)
CRACKS = {"crack_1pct": 0.01, "crack_5pct": 0.05}
ROLE_KEYS = {"robustness": 0, "design_cracks": 1}
# Where each run starts in the repeating segment: its own stream per (role, scenario, run), the
# SeedSequence spawn keys (role, 100 + crc32(scenario), run) (scenario names are no case of
# study.cases, so these never meet its streams).
OFFSET_ROLES = {"robustness": 9, "design_cracks": 10, "arl0_check": 11, "design": 12}


def start_offset(seed: int, role: str, scenario: str, run: int, period: int) -> int:
    import zlib

    key = (OFFSET_ROLES[role], 100 + zlib.crc32(scenario.encode()), run)
    return int(np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key)).integers(0, period))
SCENARIO_TEXT = {
    "nominal": "the paper's stream: step crack, sampled directly, 22 Hz exactly, tach on the tooth, white noise",
    "smooth_crack": "potential-energy root crack (peak loss of k_e = the crack level), no jump",
    "antialias": "causal 4-pole Butterworth at 10 kHz (0.32 fs) on the model integrated 4x finer",
    "tach_offset": "tach 350.5 samples (90.1 degrees) after the cracked tooth's entry, jitter SD 0.5 sample",
    "speed_fluctuation": "shaft speed 22 Hz x (1 + 0.3 % sin(2 pi 0.5 Hz t))",
    "coloured_noise": "pink (1/f) noise of the same variance 0.001",
    "realistic": "all of the above at once",
}
SCENARIOS = tuple(SCENARIO_TEXT)


def scenario_options(name: str) -> dict:
    """Gearbox keyword arguments of a scenario."""
    from gearmodel.measurement import MeasurementChain

    antialias = dict(antialias_hz=10000.0, antialias_order=4, oversample=4)
    tach = dict(tach_offset=350.5, tach_jitter=0.5)
    speed = dict(speed_fluctuation=0.003, fluctuation_hz=0.5)
    options = {
        "nominal": {},
        "smooth_crack": {"crack_profile": "smooth"},
        "antialias": {"chain": MeasurementChain(**antialias)},
        "tach_offset": {"chain": MeasurementChain(**tach)},
        "speed_fluctuation": speed,
        "coloured_noise": {"chain": MeasurementChain(noise_colour="pink")},
        "realistic": {"crack_profile": "smooth", **speed,
                      "chain": MeasurementChain(**antialias, **tach, noise_colour="pink")},
    }
    return options[name]


@functools.lru_cache(maxsize=32)
def segment(scenario: str, crack: float) -> tuple[np.ndarray, np.ndarray]:
    """(clean signal, tach pulses) of SEGMENT_S seconds that repeat seamlessly (read-only)."""
    from gearmodel.gearbox import Gearbox
    from gearmodel.simulation import simulate

    options = scenario_options(scenario)
    n = int(round(SEGMENT_S * FS))
    if options.get("speed_fluctuation"):
        block = Gearbox(crack=crack, seed=0, **options).generate(n)
        clean, tach = block.clean, block.tach_indices
    else:
        sim = simulate(crack=crack, duration=SEGMENT_S, method="periodic", seed=0, **options)
        clean, tach = sim.clean, sim.tach_indices
    clean, tach = np.array(clean), np.array(tach, dtype=np.int64)
    clean.setflags(write=False)
    tach.setflags(write=False)
    return clean, tach


class Stream:
    """One run's samples: the scenario's clean segment from its own offset, plus its own noise.

    ``crack_from`` (a sample index) switches to the cracked segment at the same point of the
    repeat (the tach and the speed are the same with and without the crack)."""

    def __init__(self, scenario: str, offset: int, seed: np.random.SeedSequence):
        from gearmodel.measurement import make_noise

        self.scenario, self.offset = scenario, int(offset)
        self.healthy, self.tach = segment(scenario, 0.0)
        chain = scenario_options(scenario).get("chain")
        from gearmodel.measurement import MeasurementChain

        self.noise = make_noise(NOISE_VAR, seed, chain or MeasurementChain(), FS)
        self.period = self.healthy.size
        self.next = 0

    def chunk(self, n: int, crack: float = 0.0) -> tuple[int, np.ndarray, np.ndarray]:
        """The next n samples: (first index, samples, tach pulses among them)."""
        clean = self.healthy if crack == 0.0 else segment(self.scenario, crack)[0]
        start = self.next
        pos = (self.offset + start + np.arange(n)) % self.period
        x = clean[pos] + self.noise.draw(n)
        # Pulses of the repeats that fall in [start, start + n).
        first_rep = (self.offset + start) // self.period
        reps = np.arange(first_rep, (self.offset + start + n) // self.period + 1)
        pulses = (self.tach[None, :] + reps[:, None] * self.period - self.offset).ravel()
        pulses = pulses[(pulses >= start) & (pulses < start + n)]
        self.next += n
        return start, x, np.sort(pulses)


# ------------------------------------------------------------------------------------------------
# Detectors and their designs


@functools.lru_cache(maxsize=1)
def oracle_signature() -> tuple[float, ...]:
    from study.detectors import model_signature

    return tuple(model_signature())


def feature_config(learn: int, charts: list | None = None):
    """A MonitorConfig computing every feature the robustness detectors chart."""
    from diagnostics.charts import ShewhartSpec
    from diagnostics.monitor import MonitorConfig

    return MonitorConfig(features=["std", "fm4", "na4", "crack_signature"], signature=list(oracle_signature()),
                         charts=charts or [ShewhartSpec(K=3.0)], learn_windows=learn)


DETECTORS = {
    # label: (feature family, chart label in the scoring config, honest design?)
    "std / X-bar K = 3 (paper)": ("std", "shewhart", False),
    "std / EWMA λ = 0.2, L = 3 (paper)": ("std", "ewma", False),
    "std / CUSUM (healthy design)": ("std", "cusum", True),
    "fm4 / CUSUM (healthy design)": ("fm4", "cusum_2", True),
    "na4 / CUSUM (healthy design)": ("na4", "cusum_3", True),
    "crack_signature / Shewhart bank (oracle: the model's step signature)": ("crack_signature", "shewhart_2", True),
}
ORACLE = "crack_signature / Shewhart bank (oracle: the model's step signature)"


def design(scenario: str, seed: int, learn: int, windows: int, draws: int,
           bootstrap: tuple[int, int] = (500, 6000), streams: int = 5) -> dict:
    """Every chart of the scenario, from healthy design streams and the prior.

    ``windows`` healthy windows in all, from ``streams`` design streams, each with its own phase I,
    its own start in the machine's cycle and its own noise (the monitors' population: where a
    stream's windows fall in the speed's cycle changes its features' deterministic part).
    The CUSUMs' h comes from the block bootstrap of the design stream (``bootstrap``: monitors,
    phase II windows each; study.design.bootstrap_cusum_h), which keeps the features'
    autocorrelation; the h that would hold for independent windows is kept beside it."""
    from diagnostics import arl
    from diagnostics.charts import CusumSpec, EwmaSpec, ShewhartSpec
    from diagnostics.monitor import ConditionMonitor, FeatureEvent
    from study import design as honest

    config = feature_config(learn)
    period = segment(scenario, 0.0)[0].size
    per_stream: list[dict[str, list[float]]] = []
    for r in range(streams):
        monitor = ConditionMonitor(config)
        stream = Stream(scenario, start_offset(seed, "design", scenario, r, period),
                        np.random.SeedSequence(seed, spawn_key=(40, SCENARIOS.index(scenario), r)))
        own: dict[str, list[float]] = {}
        total = learn + -(-windows // streams)
        while stream.next < total * WINDOW_SIZE:
            n = min(110 * WINDOW_SIZE, total * WINDOW_SIZE - stream.next)
            for e in monitor.push(*stream.chunk(n)):
                if isinstance(e, FeatureEvent) and e.phase == "monitoring":
                    for name, v in e.values.items():
                        own.setdefault(name, []).append(v)
        per_stream.append(own)
    values = {name: [v for own in per_stream for v in own[name]] for name in per_stream[0]}
    k = PRIOR_SHIFT / 2
    teeth = [n for n in values if n.startswith("crack_signature.")]
    specs, shapes = {}, {}
    for feature in ("std", "fm4", "na4"):
        x = np.array(values[feature])
        s = honest.shape(x, learn, draws, seed)
        shapes[feature] = {"skewness": s.skewness, "excess_kurtosis": s.excess_kurtosis, "design_windows": s.n,
                           "h_independent": honest.cusum_h(s, k, ARL0)[0]}
        b = honest.bootstrap_cusum_h([own[feature] for own in per_stream], learn, k, ARL0, *bootstrap, seed)
        shapes[feature].update(design_arl0=b.arl0 if b.arl0 < ARL0 else ARL0, h=b.h, block=b.block, lag1=b.lag1,
                               bootstrap_monitors=b.monitors, bootstrap_windows=b.windows, bootstrap_alarms=b.alarms)
        specs[feature] = CusumSpec(k=k, h=b.h, reset=True, sided="upper")
    bank = np.array([values[t] for t in teeth]).T
    s = honest.shape(bank, learn, draws, seed)
    shapes["crack_signature"] = {"skewness": s.skewness, "excess_kurtosis": s.excess_kurtosis, "design_windows": s.n}
    K = honest.shewhart_K(honest.normal_shape(learn, draws, seed), ARL0 * len(teeth))
    charts = [ShewhartSpec(K=3.0), EwmaSpec(lam=0.2, L=3.0, limits="exact"), specs["std"], specs["fm4"], specs["na4"],
              ShewhartSpec(K=K)]
    paper_ewma_arl0 = arl.ewma_arl(0.2, 3.0, limits="exact")
    design_arl0 = {label: (arl.shewhart_arl(K=3.0) if "X-bar" in label else paper_ewma_arl0 if "EWMA" in label
                           else shapes[family].get("design_arl0", ARL0))
                   for label, (family, _, _) in DETECTORS.items()}
    return {"charts": charts, "design_arl0": design_arl0, "shapes": shapes,
            "normal_theory": {"cusum_h": arl.solve_limit("cusum", ARL0, k=k, sided="upper")[1],
                              "bank_K": arl.solve_limit("shewhart", ARL0 * len(teeth))[1]}}


def _watch(monitor, stream: Stream, windows: int, crack: float) -> dict[str, list[int]]:
    """Windows (1-based from the onset) at which each detector raised an alarm over `windows`."""
    from diagnostics.monitor import AlarmEvent

    raised: dict[str, list[int]] = {d: [] for d in DETECTORS}
    onset = stream.next // WINDOW_SIZE
    done = 0
    while done < windows:
        n = min(110, windows - done)
        events = monitor.push(*stream.chunk(n * WINDOW_SIZE, crack))
        for e in events:
            if not (isinstance(e, AlarmEvent) and e.transition == "raised"):
                continue
            for d, (family, label, _) in DETECTORS.items():
                if e.chart == label and (e.feature == family or e.feature.startswith(family + ".")):
                    w = e.window_index - onset + 1
                    if not raised[d] or raised[d][-1] != w:
                        raised[d].append(w)
        done += n
    return raised


def score(scenario: str, charts: list, seed: int, runs: int, learn: int, horizon: int, role: str,
          cracks: dict[str, float], progress: Callable[[int], None] = lambda n: None) -> dict:
    """Per detector and case: first alarm windows of every run (None: none within the horizon)
    and the healthy runs' alarm counts."""
    from diagnostics.monitor import ConditionMonitor

    config = feature_config(learn, charts)
    period = segment(scenario, 0.0)[0].size
    out = {case: {d: [] for d in DETECTORS} for case in ("healthy", *cracks)}
    healthy_alarms = {d: 0 for d in DETECTORS}
    for r in range(runs):
        offset = start_offset(seed, role, scenario, r, period)
        stream = Stream(scenario, offset, np.random.SeedSequence(seed, spawn_key=(41, SCENARIOS.index(scenario), r,
                                                                                 ROLE_KEYS[role])))
        monitor = ConditionMonitor(config)
        while monitor.baseline is None:
            monitor.push(*stream.chunk(WINDOW_SIZE))
        for case, crack in {"healthy": 0.0, **cracks}.items():
            m, s = copy.deepcopy(monitor), copy.deepcopy(stream)
            raised = _watch(m, s, horizon, crack)
            for d, ws in raised.items():
                out[case][d].append(ws[0] if ws else None)
                if case == "healthy":
                    healthy_alarms[d] += len(ws)
        progress(1)
    return {"first": out, "healthy_alarms": healthy_alarms, "runs": runs, "horizon": horizon}


def arl0_check(scenario: str, charts: list, seed: int, runs: int, learn: int, windows: int,
               design_arl0: dict, progress: Callable[[int], None] = lambda n: None,
               run_ids: range | None = None) -> dict:
    """Raised alarms of every designed chart over long healthy streams through the monitor.

    ``run_ids`` picks which of the runs to make (to share the work out; counts then add up)."""
    from diagnostics.monitor import ConditionMonitor

    config = feature_config(learn, charts)
    period = segment(scenario, 0.0)[0].size
    alarms = {d: 0 for d in DETECTORS}
    per_run: dict[str, list[int]] = {d: [] for d in DETECTORS}
    watched = 0
    run_ids = range(runs) if run_ids is None else run_ids
    for r in run_ids:
        offset = start_offset(seed, "arl0_check", scenario, r, period)
        stream = Stream(scenario, offset, np.random.SeedSequence(seed, spawn_key=(42, SCENARIOS.index(scenario), r)))
        monitor = ConditionMonitor(config)
        while monitor.baseline is None:
            monitor.push(*stream.chunk(WINDOW_SIZE))
        raised = _watch(monitor, stream, windows, 0.0)
        for d, ws in raised.items():
            alarms[d] += len(ws)
            per_run[d].append(len(ws))
        watched += windows
        progress(1)
    return {d: {"design_arl0": design_arl0[d], "measured_arl0": (watched / alarms[d]) if alarms[d] else None,
                "measured_arl0_90": arl0_interval(per_run[d], windows),
                "windows": watched, "alarms": alarms[d], "alarms_per_run": per_run[d], "runs": len(run_ids),
                "learn_windows": learn,
                "scenario": scenario}
            for d in DETECTORS if DETECTORS[d][2]}


def arl0_interval(alarms_per_run: list[int], windows: int, resamples: int = 2000) -> list[float | None]:
    """90 % interval of windows / alarms with the streams resampled (percentile bootstrap, a fixed
    generator): the monitors differ by their phase I, so alarms cluster in a few streams and a
    Poisson interval would be too narrow. None for a bound with no alarm in the resample."""
    a = np.asarray(alarms_per_run, dtype=float)
    if a.size == 0:
        return [None, None]
    rng = np.random.default_rng(0)
    total = a[rng.integers(0, a.size, (resamples, a.size))].sum(axis=1)
    lo, hi = np.quantile(total, [0.05, 0.95])
    return [a.size * windows / hi if hi > 0 else None, a.size * windows / lo if lo > 0 else None]


def rows(scenario: str, scored: dict, design_arl0: dict, window_seconds: float, cracks: dict[str, float]) -> list[dict]:
    """The robustness rows of one scenario."""
    out = []
    horizon, runs = scored["horizon"], scored["runs"]
    for d in DETECTORS:
        far = scored["healthy_alarms"][d] / (runs * horizon)
        for case, crack in cracks.items():
            first = scored["first"][case][d]
            delays = np.array([np.inf if f is None else f * window_seconds for f in first])
            detected = np.isfinite(delays)
            q = {p: float(np.quantile(delays, p / 100, method="inverted_cdf")) for p in (25, 50, 75)}
            out.append({
                "detector": d, "scenario": scenario, "crack": crack, "runs": runs,
                "median_delay_s": q[50] if np.isfinite(q[50]) else None,
                "delay_q25_s": q[25] if np.isfinite(q[25]) else None,
                "delay_q75_s": q[75] if np.isfinite(q[75]) else None,
                "p_detect": float(detected.mean()),
                "p_detect_se": float(np.sqrt(detected.mean() * (1 - detected.mean()) / runs)),
                "false_alarm_rate": far, "false_alarm_windows": runs * horizon,
                "design_false_alarm_rate": 1.0 / design_arl0[d],
                "oracle": d == ORACLE,
            })
    return out


def recommend(scored: dict, window_seconds: float) -> str:
    """The signature-free healthy-designed detector with the shortest median delay on the design
    cracks (then the largest share detected)."""
    best = None
    for d, (_, _, honest) in DETECTORS.items():
        if not honest or d == ORACLE:
            continue
        first = scored["first"]["crack_1pct"][d]
        delays = np.array([np.inf if f is None else f for f in first])
        rank = (float(np.median(delays)), -float(np.isfinite(delays).mean()))
        if best is None or rank < best[0]:
            best = (rank, d)
    return best[1]


def study(seed: int, runs: int, learn: int, horizon: int, design_windows: int, design_runs: int,
          check_runs: int, check_windows: int, draws: int, progress: Callable[[int], None] = lambda n: None,
          bootstrap: tuple[int, int] = (500, 6000), design_streams: int = 5) -> dict:
    """The whole robustness study: designs, scores, the recommendation and its ARL0 check."""
    window_seconds = WINDOW_SIZE / FS
    designs, table = {}, []
    for scenario in SCENARIOS:
        designs[scenario] = design(scenario, seed, learn, design_windows, draws, bootstrap, design_streams)
        scored = score(scenario, designs[scenario]["charts"], seed, runs, learn, horizon, "robustness", CRACKS,
                       progress)
        table += rows(scenario, scored, designs[scenario]["design_arl0"], window_seconds, CRACKS)
    picked = score("realistic", designs["realistic"]["charts"], seed, design_runs, learn, horizon, "design_cracks",
                   {"crack_1pct": 0.01}, progress)
    recommended = recommend(picked, window_seconds)
    picked_rows = rows("realistic", picked, designs["realistic"]["design_arl0"], window_seconds, {"crack_1pct": 0.01})
    check = arl0_check("realistic", designs["realistic"]["charts"], seed, check_runs, learn, check_windows,
                       designs["realistic"]["design_arl0"], progress)
    for d, c in check.items():
        c["recommended"] = d == recommended
        c["oracle"] = d == ORACLE
    return {
        "scenarios": SCENARIO_TEXT, "runs": runs, "learn_windows": learn, "horizon_windows": horizon,
        "design_windows": design_windows, "design_streams": design_streams,
        "bootstrap_monitors": bootstrap[0], "bootstrap_windows": bootstrap[1], "design_crack_runs": design_runs, "prior_shift_sd": PRIOR_SHIFT,
        "designs": {s: {"charts": [c.model_dump() for c in d["charts"]], "shapes": d["shapes"],
                        "normal_theory": d["normal_theory"], "design_arl0": d["design_arl0"]}
                    for s, d in designs.items()},
        "rows": table, "recommended": recommended,
        "design_cracks": picked_rows,
        "arl0_check": check,
    }
