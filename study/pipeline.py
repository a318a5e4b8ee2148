"""`gearmon study` end to end: simulate, reproduce, repeat over seeds, compare, write the report.

`main(config)` is the whole study; the CLI (services/tools/study.py) only parses arguments into a
StudyConfig. The same config (and so the same seed) gives byte-identical report files.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from study import figures
from study.cases import simulate_cases
from study.paper import CASES, CHOSEN_NOISE_VARIANCE, WINDOWS_PER_SIGNAL


class StudyConfig(BaseModel):
    """Sizes of the study. `quick()` gives the CI sizes (>= 50 Monte Carlo runs, under a minute)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    out: Path
    seed: int = Field(0, ge=0)
    runs: int = Field(1000, ge=2, description="Monte Carlo runs of the paper's design and test")
    quick: bool = False
    noise_var: float = Field(CHOSEN_NOISE_VARIANCE, gt=0)
    arl_runs: int = Field(300, ge=2, description="runs of the Monte Carlo run length (each until a signal)")
    arl_cap: int = Field(5000, ge=30, description="longest simulated in-control run (windows)")
    beyond_runs: int = Field(200, ge=2, description="runs of the feature x chart comparison")
    phase1_windows: int = Field(300, ge=30, description="healthy windows that design each chart beyond the paper")
    horizon_windows: int = Field(110, ge=10, description="windows after the onset that each run watches")
    arl0_targets: tuple[float, ...] = (370.0, 10000.0)
    sweep_cracks: tuple[float, ...] = (0.001, 0.002, 0.003, 0.005)
    runup_runs: int = Field(20, ge=1)
    robustness_runs: int = Field(40, ge=2, description="runs per scenario of the robustness study")
    robustness_learn: int = Field(300, ge=30, description="phase I windows of each robustness monitor")
    robustness_horizon: int = Field(110, ge=10, description="windows each robustness run watches from the onset")
    design_windows: int = Field(5000, ge=100, description="healthy windows of each scenario's design set")
    design_crack_runs: int = Field(20, ge=2, description="runs of the design cracks the recommendation is picked on")
    arl0_runs: int = Field(30, ge=1, description="healthy streams of the ARL0 check, each with its own phase I (monitors differ by their phase I: many short streams rather than a few long ones)")
    arl0_windows: int = Field(10000, ge=100, description="windows each ARL0 check stream watches after phase I")
    design_draws: int = Field(100, ge=10, description="phase I draws the limits are corrected over")
    design_streams: int = Field(5, ge=1, description="healthy streams the design windows come from (own start, own noise)")
    bootstrap_monitors: int = Field(500, ge=10, description="block-bootstrap monitors each CUSUM's h is designed on")
    bootstrap_windows: int = Field(6000, ge=100, description="phase II windows of each block-bootstrap monitor")
    progress: bool = True

    @model_validator(mode="after")
    def _design_streams_long_enough(self):
        if self.design_windows < 30 * self.design_streams:
            raise ValueError(f"design_windows ({self.design_windows}) must give each of the {self.design_streams} "
                             "design streams at least 30 windows")
        return self

    @classmethod
    def quick_sizes(cls, out: Path, seed: int = 0, runs: int | None = None, **kw) -> "StudyConfig":
        return cls(out=out, seed=seed, runs=runs or 50, quick=True, arl_runs=50, arl_cap=1000,
                   beyond_runs=20, phase1_windows=100, horizon_windows=60, runup_runs=2, robustness_runs=4,
                   robustness_learn=100, robustness_horizon=40, design_windows=400, design_crack_runs=3,
                   arl0_runs=2, arl0_windows=2000, design_draws=30,
                   bootstrap_monitors=100, bootstrap_windows=2000,
                   design_streams=2, **kw)


class Progress:
    """One tqdm bar over the whole study (stderr), advanced by each stage's units of work."""

    def __init__(self, total: int, enabled: bool):
        from tqdm import tqdm

        self._bar = tqdm(total=total, disable=not enabled, file=sys.stderr, unit="run", dynamic_ncols=True)

    def stage(self, name: str):
        self._bar.set_description(name)
        return lambda n: self._bar.update(n)

    def close(self) -> None:
        self._bar.close()


def main(config: StudyConfig) -> dict:
    """Run the whole study and write report.md, report.html, results.json and figures into config.out."""
    from study import beyond, compose, detectors, monitor_check, reproduction, robustness, runup
    from study import report as report_writer

    out = Path(config.out)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    stages = (config.runs + 4 * min(config.arl_runs, config.runs) + config.beyond_runs + 2 * config.runup_runs
              + 7 * config.robustness_runs + config.design_crack_runs + config.arl0_runs)
    bar = Progress(stages, config.progress)
    try:
        tick = bar.stage("simulating the four cases")
        n_sim = max(WINDOWS_PER_SIGNAL, config.horizon_windows, config.phase1_windows)
        cases = simulate_cases(n_sim)
        tick(0)
        tick = bar.stage("paper: one realisation")
        one = reproduction.reproduce(cases, config.seed, config.noise_var, WINDOWS_PER_SIGNAL, _std())
        tick = bar.stage("paper: Monte Carlo")
        many = reproduction.monte_carlo(
            cases, config.seed, config.runs, config.noise_var, WINDOWS_PER_SIGNAL, _std(),
            arl_runs=config.arl_runs, arl_cap=config.arl_cap, progress=tick,
        )
        tick = bar.stage("beyond: features x charts")
        cmp = beyond.compare(
            cases, config.seed, config.beyond_runs, config.noise_var, config.phase1_windows,
            config.horizon_windows, config.arl0_targets, progress=tick, sweep=config.sweep_cracks,
        )
        tick = bar.stage("monitor check")
        option = compose.monitor_option(
            compose.best_detector(cmp, max(config.arl0_targets), compose.MONITOR_FEATURES),
            config.phase1_windows, cmp["signature"])
        checked = monitor_check.check(option, config.seed, config.runup_runs, config.noise_var, 0.01,
                                      config.horizon_windows, cases["healthy"].window_seconds, progress=tick)
        tick = bar.stage("run-up")
        ramp = runup.study(config.seed, config.runup_runs, config.noise_var, config.quick, progress=tick)
        tick = bar.stage("robustness: scenarios x detectors")
        robust = robustness.study(config.seed, config.robustness_runs, config.robustness_learn,
                                  config.robustness_horizon, config.design_windows, config.design_crack_runs,
                                  config.arl0_runs, config.arl0_windows, config.design_draws, progress=tick,
                                  bootstrap=(config.bootstrap_monitors, config.bootstrap_windows),
                                  design_streams=config.design_streams)
    finally:
        bar.close()
    figs = draw_figures(fig_dir, cases, one, many, cmp, ramp)
    figs["robustness"] = figures.robustness(fig_dir, "robustness_delay.png", robust["rows"], robustness.SCENARIOS,
                                            config.robustness_horizon * cases["healthy"].window_seconds)
    results = compose.results(config, cases, one, many, cmp, ramp, option, checked, robust)
    doc = compose.document(results, {k: f"figures/{v}" for k, v in figs.items()})
    report_writer.write(doc, results, out)
    presets = detectors.study_presets(cmp, option, checked, config.phase1_windows, max(config.arl0_targets))
    results["detector_files"] = [p.name for p in detectors.write(presets, out)]
    return results


def _std():
    from diagnostics.features import FEATURES

    return FEATURES["std"]


def draw_figures(fig_dir: Path, cases, one, many, cmp, ramp) -> dict[str, str]:
    from study.paper import MESH_HZ, SHAFT_HZ

    c0 = next(iter(cases.values()))
    rev = int(round(c0.fs / c0.shaft_hz))
    t_rev = np.arange(2 * rev) / c0.fs
    f: dict[str, str] = {}
    f["fig5"] = figures.four_panels(fig_dir, "fig05_mesh_stiffness.png",
                                    {n: (t_rev, c.mesh_stiffness[: 2 * rev]) for n, c in cases.items()},
                                    "k_e (N/m)", title="Mesh stiffness over two pinion revolutions (Fig 5)")
    full_t = np.arange(WINDOWS_PER_SIGNAL * 2 * rev) / c0.fs
    f["fig6"] = figures.four_panels(fig_dir, "fig06_clean.png",
                                    {n: (full_t, c.windows(WINDOWS_PER_SIGNAL).ravel()) for n, c in cases.items()},
                                    "m/s²", title="Clean acceleration, pinion y (Fig 6)")
    f["fig7"] = figures.four_panels(fig_dir, "fig07_noisy.png",
                                    {n: (full_t, one["signals"][n].ravel()) for n in cases},
                                    "m/s²", title="Noisy acceleration, σ² = 0.001 (Fig 7)")
    f["fig8"] = figures.four_panels(fig_dir, "fig08_window.png",
                                    {n: (t_rev, one["signals"][n][0]) for n in cases},
                                    "m/s²", title="One window: two pinion revolutions (Fig 8)")
    f["fig9"] = figures.feature_lines(fig_dir, "fig09_std.png", one["std_windows"], "STD (m/s²)",
                                      "STD of the 30 windows (Fig 9)")
    sidebands = {n: [sb.nominal_hz for h in s.harmonics for sb in h.sidebands] for n, s in one["spectra"].items()}
    f["fig10"] = figures.spectra(fig_dir, "fig10_spectra.png",
                                 {n: (s.frequencies, s.amplitudes) for n, s in one["spectra"].items()},
                                 [m * MESH_HZ for m in range(1, 5)], sidebands, fmax=5 * MESH_HZ)
    pp = one["baseline"].primary.probability_plot
    f["fig11"] = figures.normality(fig_dir, "fig11_normality.png", one["std_windows"]["healthy"],
                                   np.array(pp.normal_quantile), np.array(pp.values), pp.line_slope,
                                   pp.line_intercept, "STD (m/s²)")
    labels = {"shewhart": "X-bar (K = 3)", "ewma": "EWMA (λ = 0.2, L = 3)"}
    for n, fig_no in zip(CASES, (12, 13, 14, 15)):
        panels = [(labels[c], one["charts"][n][c]) for c in ("shewhart", "ewma")]
        f[f"fig{fig_no}"] = figures.charts(fig_dir, f"fig{fig_no}_charts_{n}.png", panels,
                                           title=f"{figures.CASE_LABELS[n]} (Fig {fig_no})")
    hists = [(labels[c], {n: np.asarray(many["monte_carlo"][c][n]["out_of_control"]["histogram"])
                          for n in CASES}) for c in ("shewhart", "ewma")]
    f["mc_counts"] = figures.histograms(fig_dir, "mc_out_of_control.png", hists, "out-of-control windows of 30")
    for arl0 in sorted({d["arl0"] for d in cmp["detectors"].values()}):
        dets = [d for d in cmp["detectors"].values() if d["arl0"] == arl0]
        f[f"beyond_{int(arl0)}"] = figures.delay_bars(
            fig_dir, f"beyond_delay_arl0_{int(arl0)}.png", [f'{d["feature"]}/{d["chart"]}' for d in dets],
            {n: [d["cases"][n]["delay_seconds"]["q50"] for d in dets] for n in CASES if n != "healthy"},
            cap=cmp["horizon_seconds"], goal=5.0,
            title=f"Median detection delay at ARL0 = {arl0:g} windows")
    f.update(_runup_figures(fig_dir, ramp))
    return f


def _runup_figures(fig_dir: Path, ramp: dict) -> dict[str, str]:
    out = {}
    for key, panels in ramp["panels"].items():
        out[f"runup_{key}"] = figures.charts(fig_dir, f"runup_{key}.png", panels["panels"], title=panels["title"])
    return out
