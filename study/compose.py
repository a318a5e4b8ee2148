"""What the study found, as results.json (every table as data) and as the report's text and tables."""

from __future__ import annotations

import numpy as np

from study.paper import CASES, DESIGN, NOISE_VARIANCES, SNR_DB, TABLE4
from study.report import Report

CHART_LABELS = {"shewhart": "X-bar (K = 3)", "ewma": "EWMA (λ = 0.2, L = 3)"}
GOAL_SECONDS = 5.0


def _register():
    from gearmodel.parameters import ASSUMED, CALIBRATED, GearParameters

    entries = GearParameters().register()
    return [e.__dict__ | {} for e in entries if e.status in (CALIBRATED, ASSUMED)]


# The study's feature names that the ConditionMonitor knows, with the monitor's name.
MONITOR_FEATURES = {"std": "std", "rms": "rms", "kurtosis": "kurtosis", "crest_factor": "crest_factor",
                    "fm0": "fm0", "fm4": "fm4", "na4": "na4", "energy_ratio": "energy_ratio",
                    "sideband_energy_ratio": "sideband_energy_ratio", "tooth_sector": "tooth_residual",
                    "crack_signature": "crack_signature"}


def best_detector(cmp: dict, arl0: float, features=None) -> dict | None:
    """The detector at this ARL0 that meets the goal (median delay <= 5 s) at the smallest crack.

    Ties are broken by the median delay at that crack level, then by the false alarms on healthy data.
    `features` restricts the choice (e.g. to what the monitor can compute).
    """
    best = None
    for key, d in cmp["detectors"].items():
        if d["arl0"] != arl0 or (features is not None and d["feature"] not in features):
            continue
        for level, case in enumerate(("crack1", "crack2", "crack3")):
            med = d["cases"][case]["delay_seconds"]["q50"]
            if med is not None and med <= GOAL_SECONDS:
                rank = (level, med, d["cases"]["healthy"]["p_signal"])
                if best is None or rank < best[0]:
                    best = (rank, key, case)
                break
    if best is None:
        return None
    (_, med, _), key, case = best
    return {"key": key, "smallest_crack": case, "median_delay_s": med, **cmp["detectors"][key]}


def monitor_option(best: dict | None, learn_windows: int, signature: list[float]) -> dict | None:
    """The best detector as a validated MonitorConfig (with the model's signature when it needs one).

    Per-tooth features get one chart per tooth from the monitor; the spec's limit is already the one
    for ARL0 x teeth (see study.beyond), so the bank keeps the target ARL0.
    """
    if best is None:
        return None
    from diagnostics.monitor import MonitorConfig

    feature = MONITOR_FEATURES[best["feature"]]
    extra = {"signature": signature} if feature == "crack_signature" else {}
    config = MonitorConfig(features=[feature], charts=[dict(best["spec"])], learn_windows=learn_windows, **extra)
    return {"detector": best["key"], "smallest_crack": best["smallest_crack"],
            "median_delay_s": best["median_delay_s"], "monitor_config": config.model_dump(mode="json")}


def smallest_crack(cmp: dict, best: dict | None) -> dict | None:
    """The smallest crack (the sweep, then the paper's levels) some chart detects within the goal."""
    from study.paper import CASES as LEVELS

    candidates = []
    for e in cmp.get("sweep", {}).get("cracks", {}).values():
        for chart, c in e["charts"].items():
            med = c["delay_seconds"]["q50"]
            if med is not None and med <= GOAL_SECONDS:
                candidates.append((e["crack"], med, chart, _spec_text(c["spec"])))
    if best is not None:
        candidates.append((LEVELS[best["smallest_crack"]], best["median_delay_s"], best["chart"],
                           _spec_text(best["spec"])))
    if not candidates:
        return None
    crack, med, chart, design = min(candidates)
    return {"crack": crack, "median_delay_s": med, "chart": chart, "design": design}


def results(config, cases, one, many, cmp, ramp, option, checked, robust=None) -> dict:
    """Every table of the report as plain data (results.json)."""
    c0 = next(iter(cases.values()))
    b = one["baseline"]
    from diagnostics.charts import EwmaChart

    K = DESIGN["shewhart_K"]
    ewma_points = one["charts"]["healthy"]["ewma"]
    w_inf = EwmaChart(b.mu0, b.sigma, DESIGN["ewma_lambda"], DESIGN["ewma_L"], limits="asymptotic").half_width(1)
    design = {
        "shewhart": {"cl": b.mu0, "sigma": b.sigma, "K": K,
                     "limits": {"ucl": b.mu0 + K * b.sigma, "lcl": b.mu0 - K * b.sigma}},
        "ewma": {"cl": b.mu0, "sigma": b.sigma, "lam": DESIGN["ewma_lambda"], "L": DESIGN["ewma_L"],
                 "limits": {"ucl": [p.ucl for p in ewma_points], "lcl": [p.lcl for p in ewma_points],
                            "ucl_asymptotic": b.mu0 + w_inf, "lcl_asymptotic": b.mu0 - w_inf}},
        "paper": {"cl": DESIGN["cl"], "sigma": DESIGN["sigma"]},
    }
    best = {str(int(a)): best_detector(cmp, a) for a in config.arl0_targets}
    res = {
        "config": {"seed": config.seed, "runs": config.runs, "quick": config.quick, "noise_var": config.noise_var,
                   "arl_runs": min(config.arl_runs, config.runs), "arl_cap": config.arl_cap,
                   "beyond_runs": config.beyond_runs, "phase1_windows": config.phase1_windows,
                   "horizon_windows": config.horizon_windows, "arl0_targets": list(config.arl0_targets),
                   "runup_runs": config.runup_runs, "robustness_runs": config.robustness_runs,
                   "robustness_learn": config.robustness_learn, "robustness_horizon": config.robustness_horizon,
                   "design_windows": config.design_windows, "design_crack_runs": config.design_crack_runs,
                   "arl0_runs": config.arl0_runs, "arl0_windows": config.arl0_windows,
                   "design_draws": config.design_draws},
        "model": {"fs": c0.fs, "shaft_hz": c0.shaft_hz, "window_seconds": c0.window_seconds,
                  "clean_std": {n: float(c.windows(1)[0].std(ddof=1)) for n, c in cases.items()},
                  "register_assumed": _register()},
        "snr_db": one["snr_db"],
        "paper": {"snr_db": {n: {f"{v:g}": x for v, x in row.items()} for n, row in SNR_DB.items()},
                  "design": DESIGN, "table4": TABLE4},
        "design": design,
        "std_windows": {n: v.tolist() for n, v in one["std_windows"].items()},
        "normality": _normality(b),
        "sidebands": {n: s.summary() for n, s in one["spectra"].items()},
        "table4": one["table4"],
        "effect_size": many["effect_size"],
        "design_spread": many["design_spread"],
        "monte_carlo": many["monte_carlo"],
        "beyond": cmp,
        "best_detector": best,
        "monitor_option": None if option is None else {**option, "check": checked},
        "runup": ramp["results"],
    }
    res["smallest_crack"] = smallest_crack(cmp, best.get(str(int(max(config.arl0_targets)))))
    if robust is not None:
        res["robustness"] = robust["rows"]
        res["arl0_check"] = robust["arl0_check"]
        res["robustness_design"] = {k: v for k, v in robust.items() if k not in ("rows", "arl0_check")}
        res["moonshot"] = moonshot(robust)
    res["claims"] = claims(res)
    return res


def _normality(baseline) -> dict:
    n = baseline.normality
    return {"shapiro_wilk_W": n.shapiro_wilk.statistic, "shapiro_wilk_p": n.shapiro_wilk.p_value,
            "anderson_darling_A2": n.anderson_darling.statistic, "anderson_darling_p": n.anderson_darling.p_value,
            "anderson_darling_note": n.anderson_darling.note,
            "probability_plot_r": baseline.primary.probability_plot.r}


def claims(r: dict) -> list[dict]:
    """The paper's claims, each with what the Monte Carlo says and whether it holds."""
    mcr = r["monte_carlo"]
    out = []

    def add(claim, holds, evidence):
        out.append({"claim": claim, "holds": holds, "evidence": evidence})

    s = r["design_spread"]
    add("Healthy STD: CL 0.07839, sigma 0.002845 over 30 windows (Section 4.3)",
        abs(s["cl_mean"] - DESIGN["cl"]) / DESIGN["cl"] < 0.05 and abs(s["sigma_mean"] / DESIGN["sigma"] - 1) < 0.5,
        f"model: CL {s['cl_mean']:.5f} (sd {s['cl_sd']:.2g} over {s['runs']} runs), "
        f"sigma {s['sigma_mean']:.3g} (sd {s['sigma_sd']:.2g}; noise-only closed form "
        f"{r['effect_size']['healthy']['sd_closed_form']:.3g}); the CL is calibrated, sigma is a prediction")
    x1 = mcr["shewhart"]["crack1"]
    add("X-bar misses crack 1 (type II error)", x1["p_signal"] < 0.5,
        f"X-bar signals in {x1['p_signal']:.1%} of {x1['runs']} runs of 30 windows")
    for case, n_paper in (("crack1", 1), ("crack2", 11), ("crack3", 15)):
        e = mcr["ewma"][case]
        add(f"EWMA detects {case} within the 30 windows (paper: {n_paper} out-of-control windows)",
            e["p_signal"] >= 0.9,
            f"EWMA signals in {e['p_signal']:.1%} of {e['runs']} runs; out-of-control windows: median "
            f"{e['out_of_control']['q50']:g}, 5-95 % {e['out_of_control']['q05']:g}-{e['out_of_control']['q95']:g}")
    h = mcr["ewma"]["healthy"]
    add("EWMA records no type I error on healthy data", h["p_signal"] < 0.05,
        f"EWMA false alarms within 30 healthy windows in {h['p_signal']:.1%} of runs "
        f"(rate {h['false_alarm_rate']:.2%} of windows); Monte Carlo ARL0 {h['arl_monte_carlo']['mean']:.0f} "
        f"vs computed {h['arl_computed']:.0f} with known parameters")
    better = all(mcr["ewma"][c]["p_signal"] >= mcr["shewhart"][c]["p_signal"] for c in ("crack1", "crack2", "crack3"))
    add("EWMA detects the cracks better than X-bar", better,
        "; ".join(f"{c}: EWMA {mcr['ewma'][c]['p_signal']:.0%} vs X-bar {mcr['shewhart'][c]['p_signal']:.0%}"
                  for c in ("crack1", "crack2", "crack3")))
    es = r["effect_size"]
    add("The STD rises with the crack level", es["crack1"]["shift"] < es["crack2"]["shift"] < es["crack3"]["shift"],
        "; ".join(f"{c}: {es[c]['effect_size']:+.3f} SD" for c in ("crack1", "crack2", "crack3")))
    sb = {n: _sideband_ratio(r["sidebands"][n], 3) for n in CASES}
    add("Sidebands around 3 f_m grow at 5 % and 10 %, not visibly at 1 %",
        sb["crack2"] > sb["healthy"] and sb["crack3"] > sb["crack2"],
        "mean sideband/harmonic ratio around 3 f_m: " + ", ".join(f"{n} {v:.3g}" for n, v in sb.items()))
    norm = r.get("normality") or {}
    p = norm.get("shapiro_wilk_p") if isinstance(norm, dict) else None
    add("The healthy STD is normally distributed (Fig 11)", None if p is None else p > 0.05,
        f"Shapiro-Wilk p = {p:.3g} on one realisation of 30 windows" if p is not None else "no test result")
    return out


def _sideband_ratio(summary: dict, harmonic: int) -> float:
    h = next(h for h in summary["harmonics"] if h["order"] == harmonic)
    return float(np.mean([sb["ratio"] for sb in h["sidebands"]]))


def _q(d: dict, key: str) -> str:
    v = d.get(key)
    return "—" if v is None else f"{v:.3g}"


def document(r: dict, figs: dict[str, str]) -> Report:
    cfg = r["config"]
    doc = Report("gearmon study: the paper reproduced end to end, measured, and beaten")
    doc.paragraph(
        f"Seed {cfg['seed']}, {cfg['runs']} Monte Carlo runs of the paper's design and test"
        f"{' (quick sizes)' if cfg['quick'] else ''}, noise variance σ² = {cfg['noise_var']:g}. "
        "Every number below is computed by this run; the paper's numbers are beside them. "
        "At constant speed the clean response is deterministic: each case is simulated once and every run "
        "adds its own independent Gaussian noise (Eq 8)."
    )
    doc.heading("The model and its calibration")
    doc.paragraph(
        f"Sample rate {r['model']['fs']:g} Hz, pinion {r['model']['shaft_hz']:g} Hz, windows of 2 800 samples "
        f"({r['model']['window_seconds']:.4f} s, two revolutions). Parameters the paper does not give are "
        "assumed or calibrated as listed (from the parameter register)."
    )
    doc.table(["parameter", "value", "unit", "status", "why"],
              [[e["name"], e["value"], e["unit"], e["status"], e["note"]] for e in r["model"]["register_assumed"]])
    doc.table(["case", "STD of the clean window (m/s²)"], [[n, v] for n, v in r["model"]["clean_std"].items()])
    doc.figure(figs["fig5"], "Fig 5: mesh stiffness, healthy and 1 / 5 / 10 % cracks")
    doc.figure(figs["fig6"], "Fig 6: clean acceleration")
    doc.figure(figs["fig7"], "Fig 7: noisy acceleration (σ² = 0.001)")
    doc.figure(figs["fig8"], "Fig 8: one window of two revolutions")

    doc.heading("Table 3: SNR (dB)")
    rows = []
    for n in CASES:
        rows.append([n] + [x for v in NOISE_VARIANCES for x in (r["snr_db"][n][f"{v:g}"], SNR_DB[n][v])])
    doc.table(["case"] + [f"{h} σ²={v:g}" for v in NOISE_VARIANCES for h in ("model", "paper")], rows)
    doc.paragraph(
        "The SNR falls with the noise variance by construction (the signal is fixed), so 'the highest SNR' "
        "chooses the smallest of the three variances, 0.001, as the paper did; that is a choice, not a finding."
    )
    px = 0.001 * 10 ** (SNR_DB["healthy"][0.001] / 10)
    var_clean = DESIGN["cl"] ** 2 - 0.001
    doc.paragraph(
        f"The paper's Table 3 and its healthy STD do not fit one zero-mean signal: 11.82 dB at σ² = 0.001 means a "
        f"clean mean-square power P_x = {px:.4f} (m/s²)², while an STD of {DESIGN['cl']} with noise of variance "
        f"0.001 leaves a clean variance of {var_clean:.5f}; the two agree only if the clean signal has a mean of "
        f"{np.sqrt(max(px - var_clean, 0)):.3f} m/s². The model is calibrated on the STD (the quantity the charts "
        "use), so its SNR is lower; the differences between the rows (the crack's effect) are the comparable part."
    )

    doc.heading("STD of the 30 windows, design of the charts (Fig 9, 11, 12)")
    d = r["design"]
    doc.table(["", "model (this realisation)", "paper"],
              [["CL", d["shewhart"]["cl"], DESIGN["cl"]], ["σ", d["shewhart"]["sigma"], DESIGN["sigma"]],
               ["X-bar UCL", d["shewhart"]["limits"]["ucl"], DESIGN["cl"] + 3 * DESIGN["sigma"]],
               ["X-bar LCL", d["shewhart"]["limits"]["lcl"], DESIGN["cl"] - 3 * DESIGN["sigma"]],
               ["EWMA UCL (asymptotic)", d["ewma"]["limits"]["ucl_asymptotic"],
                DESIGN["cl"] + 3 * DESIGN["sigma"] * np.sqrt(0.2 / 1.8)]])
    s = r["design_spread"]
    doc.paragraph(
        f"Over {s['runs']} runs the designed CL is {s['cl_mean']:.5f} ± {s['cl_sd']:.2g} and σ is "
        f"{s['sigma_mean']:.3g} ± {s['sigma_sd']:.2g} (mean ± SD over runs)."
    )
    doc.figure(figs["fig9"], "Fig 9: STD of each window, four cases")
    norm = r.get("normality")
    if isinstance(norm, dict):
        doc.table(["test", "value"], [[k, v] for k, v in norm.items() if not isinstance(v, (list, dict))])
    doc.figure(figs["fig11"], "Fig 11: normality of the healthy STD")
    doc.figure(figs["fig12"], "Fig 12: X-bar and EWMA on the healthy design data")

    doc.heading("Spectra and sidebands (Fig 10)")
    rows = []
    for n in CASES:
        for h in r["sidebands"][n]["harmonics"]:
            rows.append([n, h["order"], h["frequency"], h["amplitude"]]
                        + [sb["ratio"] for sb in h["sidebands"]])
    sb_orders = [sb["order"] for sb in r["sidebands"]["healthy"]["harmonics"][0]["sidebands"]]
    doc.table(["case", "m", "f (Hz)", "amplitude"] + [f"ratio k={k:+d}" for k in sb_orders], rows,
              caption="Mesh harmonics m·f_m and the sideband-to-harmonic amplitude ratios at m·f_m + k·f")
    doc.figure(figs["fig10"], "Fig 10: spectra of the whole 2.7 s signal, harmonics and sidebands marked")

    doc.heading("Table 4: the paper's test on one realisation (Fig 13-15)")
    rows = []
    for n in ("crack1", "crack2", "crack3"):
        row = [n]
        for c in ("shewhart", "ewma"):
            m, p = r["table4"][c][n], TABLE4[c][n]
            row += [m["out_of_control"], m["first_signal"], p["out_of_control"], p["first_signal"]]
        rows.append(row)
    doc.table(["case", "X-bar ooc", "X-bar first", "paper ooc", "paper first",
               "EWMA ooc", "EWMA first", "paper ooc", "paper first"], rows)
    for n, k in (("crack1", 13), ("crack2", 14), ("crack3", 15)):
        doc.figure(figs[f"fig{k}"], f"Fig {k}: charts on {n}")

    doc.heading("What the paper did not measure: the same test over many seeds")
    es = r["effect_size"]
    doc.table(["case", "mean STD", "shift", "window-to-window SD", "SD, closed form (noise only)",
               "effect size (SD)", "± SE"],
              [[n, e["mean"], e["shift"], e["sd_within"], e["sd_closed_form"], e["effect_size"], e["effect_size_se"]]
               for n, e in es.items()])
    doc.paragraph(
        "At constant speed every window's clean part is the same, so the noise alone makes the STD vary from "
        "window to window; its closed form (Var S² = (4σ²E + 2σ⁴)/(n − 1)) matches the Monte Carlo. The "
        f"paper's σ = {DESIGN['sigma']} is {DESIGN['sigma'] / es['healthy']['sd_closed_form']:.1f} times that: its "
        "windows must have differed in more than noise (a transient or a response not periodic with the window), "
        "which would also explain why its charts needed larger shifts."
    )
    rows = []
    for c in ("shewhart", "ewma"):
        for n in CASES:
            m = r["monte_carlo"][c][n]
            rows.append([CHART_LABELS[c], n, m["runs"], m["p_signal"], m["out_of_control"]["mean"],
                         m["out_of_control"]["q05"], m["out_of_control"]["q50"], m["out_of_control"]["q95"],
                         m["delay_windows"]["q50"], m["delay_seconds"]["q50"], m["delay_seconds"]["q95"],
                         m["false_alarm_rate"]])
    doc.table(["chart", "case", "runs", "P(any signal)", "ooc mean", "ooc q05", "ooc q50", "ooc q95",
               "delay q50 (win)", "delay q50 (s)", "delay q95 (s)", "ooc fraction"], rows,
              caption="30 windows per run; design on a separate healthy realisation per run; '—': not reached")
    rows = []
    for c in ("shewhart", "ewma"):
        for n in CASES:
            m = r["monte_carlo"][c][n]
            a = m["arl_monte_carlo"]
            rows.append([CHART_LABELS[c], n, m["arl_computed_shift"], m["arl_computed"], a["mean"], a["median"],
                         a["runs"], a["censored"]])
    doc.table(["chart", "case", "shift (SD)", "ARL computed", "ARL Monte Carlo", "median RL", "runs", "censored"],
              rows, caption="Computed: known parameters and the mean shift; Monte Carlo: each run's own 30-window design")
    doc.figure(figs["mc_counts"], "Distribution of out-of-control windows among 30, per chart and case")

    doc.heading("Which of the paper's claims hold")
    doc.table(["claim", "holds", "evidence"], [[c["claim"], c["holds"], c["evidence"]] for c in r["claims"]])

    doc.heading("Beyond the paper: features x charts at equal ARL0")
    b = r["beyond"]
    doc.paragraph(
        f"{b['runs']} runs; each designs on {b['phase1_windows']} healthy windows and watches "
        f"{b['horizon_windows']} windows ({b['horizon_seconds']:.1f} s) from the onset, on the paper's idealised "
        "stream (the scenario `nominal` of the robustness section). EWMA λ and CUSUM k tuned to the 1 % crack's "
        "predicted shift, i.e. to the crack being scored, and limits from the ARL integral equations for normal "
        "data with known parameters: the idealised upper bound of these features and charts on this stream, "
        "not an honest design, kept as a reference. The per-tooth "
        "projections are banks of 14 charts at ARL0 × 14. The ranking below is on the scored runs themselves, so "
        "it is descriptive; the honest designs and the recommendation are in the robustness section. Goal: "
        "median delay ≤ 5 s at ARL0 ≥ 10 000 windows."
    )
    for arl0 in cfg["arl0_targets"]:
        rows = []
        for key, dd in b["detectors"].items():
            if dd["arl0"] != arl0:
                continue
            rows.append([dd["feature"], dd["chart"], _spec_text(dd["spec"])]
                        + [dd["cases"][n]["delay_seconds"]["q50"] for n in ("crack1", "crack2", "crack3")]
                        + [dd["cases"]["crack1"]["p_within_goal"], dd["cases"]["healthy"]["p_signal"]])
        doc.table(["feature", "chart", "design", "crack1 median delay (s)", "crack2", "crack3",
                   "P(crack1 ≤ 5 s)", "P(false alarm in horizon)"], rows,
                  caption=f"ARL0 = {arl0:g} windows; '—': median not reached within the horizon")
        doc.figure(figs[f"beyond_{int(arl0)}"], f"Median detection delay, ARL0 = {arl0:g}")
        best = r["best_detector"][str(int(arl0))]
        if best:
            doc.paragraph(
                f"**Fastest on these runs at ARL0 = {arl0:g}** (picked on the scored runs themselves, idealised "
                f"stream: descriptive, not a recommendation): {best['feature']} with {best['chart']} "
                f"({_spec_text(best['spec'])}) meets the goal from {best['smallest_crack']} on, median delay "
                f"{best['median_delay_s']:.3g} s."
            )
        else:
            doc.paragraph(f"At ARL0 = {arl0:g} no detector meets the goal at any crack level.")
    sw = b.get("sweep")
    if sw:
        rows = []
        for label, e in sw["cracks"].items():
            for chart, c in e["charts"].items():
                rows.append([f"{e['crack']:.1%}", e["effect_size"], chart, _spec_text(c["spec"]),
                             c["delay_seconds"]["q50"], c["delay_seconds"]["q95"], c["p_within_goal"], c["p_signal"]])
        doc.table(["crack", "effect (SD)", "chart", "design", "median delay (s)", "q95 delay (s)", "P(≤ 5 s)",
                   f"P(signal in {sw['horizon_windows']} windows)"], rows,
                  caption=f"Smaller cracks: the crack-signature bank at ARL0 = {sw['arl0']:g}, each chart tuned "
                          f"to the crack size it looks for ({sw['runs']} runs)")
        smallest = r.get("smallest_crack")
        if smallest:
            doc.paragraph(f"**Smallest crack meeting the goal** (median delay ≤ 5 s at ARL0 = {sw['arl0']:g}): "
                          f"{smallest['crack']:.1%} with {smallest['chart']} ({smallest['design']}), median delay "
                          f"{smallest['median_delay_s']:.3g} s.")
    mo = r.get("monitor_option")
    if mo:
        cfg_m = mo["monitor_config"]
        doc.paragraph(
            f"**The best detector as a monitor option** (ARL0 = {max(cfg['arl0_targets']):g}): {mo['detector']}, "
            f"from {mo['smallest_crack']} on with median delay {mo['median_delay_s']:.3g} s. As a monitor "
            f"configuration: features = {cfg_m['features']}, charts = {cfg_m['charts']}, "
            f"learn_windows = {cfg_m['learn_windows']}"
            + (", signature = the model's (its 1 400 values are in results.json, monitor_option)."
               if cfg_m.get("signature") else ".")
        )
        ch = mo.get("check")
        if ch:
            doc.paragraph(
                f"Checked through the ConditionMonitor itself ({ch['runs']} runs: phase I learned by the monitor on "
                f"{ch['learn_windows']} healthy windows, then the {ch['crack']:.0%} crack set in the simulator "
                f"mid-stream): detected in {ch['p_detected']:.0%} of runs within {ch['windows_after_onset']} "
                f"windows, median delay {_q(ch, 'median_delay_s')} s, false alarms before the onset in "
                f"{ch['false_alarms_before_onset']} runs."
            )
    doc.table(["feature"] + [f"effect {n} (SD)" for n in ("crack1", "crack2", "crack3")],
              [[n] + [e[c] for c in ("crack1", "crack2", "crack3")] for n, e in b["effect_size"].items()],
              caption="Shift of each feature's mean (largest tooth for the projection), in healthy window-to-window SDs")

    if r.get("robustness"):
        robustness_section(doc, r, figs)

    doc.heading("Non-stationary operation: a run-up")
    ru = r["runup"]
    doc.paragraph(ru.get("summary", ""))
    if ru.get("table"):
        doc.table(ru["table"]["headers"], ru["table"]["rows"])
    from study.runup import DESIGNS

    for k, v in figs.items():
        if k.startswith("runup_"):
            doc.figure(v, f"Run-up, EWMA charts of STD and FM4, {DESIGNS[k.removeprefix('runup_')]} (run 0)")
    return doc


def _spec_text(spec: dict) -> str:
    keys = {"shewhart": ("K",), "ewma": ("lam", "L"), "cusum": ("k", "h")}[spec["chart"]]
    return ", ".join(f"{k}={spec[k]:.3g}" for k in keys)


def moonshot(robust: dict) -> dict:
    """The goal under `realistic`: the recommended (healthy-designed) detector on the 1 % crack, median
    delay <= 5 s, and its measured ARL0 through the monitor >= 10 000 windows."""
    d = robust["recommended"]
    row = next(r for r in robust["rows"] if r["detector"] == d and r["scenario"] == "realistic" and r["crack"] == 0.01)
    check = robust["arl0_check"][d]
    delay_ok = row["median_delay_s"] is not None and row["median_delay_s"] <= GOAL_SECONDS
    arl_ok = check["measured_arl0"] is None or check["measured_arl0"] >= 10_000
    best = min((r for r in robust["rows"] if r["scenario"] == "realistic" and r["crack"] == 0.01),
               key=lambda r: (r["median_delay_s"] is None, r["median_delay_s"] or 0.0, -r["p_detect"]))
    return {"detector": d, "scenario": "realistic", "crack": 0.01, "median_delay_s": row["median_delay_s"],
            "p_detect": row["p_detect"], "runs": row["runs"], "measured_arl0": check["measured_arl0"],
            "arl0_alarms": check["alarms"], "arl0_windows": check["windows"], "reached": bool(delay_ok and arl_ok),
            "fastest_under_realistic": {k: best[k] for k in ("detector", "median_delay_s", "p_detect", "oracle")}}


def robustness_section(doc: Report, r: dict, figs: dict[str, str]) -> None:
    """The robustness tables, the ARL0 check and the moonshot, as report text."""
    rd = r["robustness_design"]
    doc.heading("Robustness: realism, honest designs, measured through the monitor")
    doc.paragraph(
        f"Each scenario below is a setting of the simulator (docs/model.md). Every chart is designed for that "
        f"scenario before any crack is seen, from a healthy design set of {rd['design_windows']} windows (from "
        f"{rd.get('design_streams', 1)} streams, each its own start in the machine's cycle, its own phase I and "
        f"noise) and the prior 'detect a shift of {rd['prior_shift_sd']:g} SD': upper CUSUMs (k = 0.5, restarting "
        f"after a signal) with h simulated on {rd.get('bootstrap_monitors', '—')} block-bootstrap monitors of the "
        "design streams (blocks keep the features' autocorrelation, a generalised Pareto fit their tail; each "
        f"monitor estimates its mean and SD from its own phase I of {rd['learn_windows']} windows: study/design.py); "
        "the crack-signature bank (the model's step signature: an "
        "oracle, kept as a reference) with the same correction; the paper's two STD charts as the paper designed "
        f"them. {rd['runs']} runs per scenario, each through its own ConditionMonitor (phase I learned by the "
        f"monitor, then {rd['horizon_windows']} windows healthy, with the 1 % and with the 5 % crack, the same noise)."
    )
    doc.table(["scenario", "what it is"], [[k, v] for k, v in rd["scenarios"].items()])
    rows = []
    for row in r["robustness"]:
        rows.append([row["detector"], row["scenario"], f"{row['crack']:.0%}", row["runs"],
                     _q(row, "median_delay_s"), f"{_q(row, 'delay_q25_s')}–{_q(row, 'delay_q75_s')}",
                     f"{row['p_detect']:.0%} ± {row['p_detect_se']:.0%}", row["false_alarm_rate"],
                     row["design_false_alarm_rate"]])
    doc.table(["detector", "scenario", "crack", "runs", "median delay (s)", "25–75 % (s)", "P(detect) ± SE",
               "false alarms / window", "designed"], rows,
              caption="'—': not reached within the horizon (undetected runs count as infinite delay); false alarms "
                      "are raised alarms per window on the healthy continuation (few windows: see the ARL0 check)")
    doc.figure(figs["robustness"], "Detection delay by scenario (median, 25–75 % range), 1 % and 5 % cracks")
    doc.paragraph(f"**Recommended** (picked on {rd['design_crack_runs']} runs of design cracks, 1 % under `realistic`, "
                  f"never scored): {rd['recommended']}.")
    def interval(c):
        lo, hi = c.get("measured_arl0_90", [None, None])
        return f"{_q({'v': lo}, 'v')}–{_q({'v': hi}, 'v')}"

    def spread(c):
        a = c.get("alarms_per_run") or [0]
        return f"{min(a)} / {int(np.median(a))} / {max(a)}"

    doc.table(["detector", "design ARL0", "measured ARL0", "90 % interval", "alarms", "per stream min / median / max",
               "windows", "streams", "recommended"],
              [[d, c["design_arl0"], c["measured_arl0"], interval(c), c["alarms"], spread(c), c["windows"], c["runs"],
                c["recommended"]] for d, c in r["arl0_check"].items()],
              caption="ARL0 through the ConditionMonitor on healthy `realistic` streams, each with its own phase I; "
                      "measured = windows / raised alarms; the interval resamples the streams ('—': no alarm)")
    shapes = rd["designs"]["realistic"]["shapes"]
    doc.table(["feature", "skewness", "excess kurtosis", "design values", "lag-1 autocorrelation", "block",
               "h (bootstrap)", "h (independent windows)"],
              [[f, s["skewness"], s["excess_kurtosis"], s["design_windows"], s.get("lag1", "—"), s.get("block", "—"),
                s.get("h", "—"), s.get("h_independent", "—")] for f, s in shapes.items()],
              caption="The healthy features under `realistic` (design set) and the CUSUMs' h")
    m = r["moonshot"]
    doc.paragraph(
        f"**Moonshot** (1 % crack, median delay ≤ 5 s at a measured ARL0 ≥ 10 000 windows, under `realistic`, "
        f"designed from healthy data): {'reached' if m['reached'] else 'not reached'}. The recommended detector, "
        f"{m['detector']}, has median delay {_q(m, 'median_delay_s')} s (detected in {m['p_detect']:.0%} of "
        f"{m['runs']} runs within the horizon) and measured ARL0 {_q(m, 'measured_arl0')} ({m['arl0_alarms']} alarms "
        f"in {m['arl0_windows']} windows). Fastest of all under `realistic` at 1 %: "
        f"{m['fastest_under_realistic']['detector']}, median {_q(m['fastest_under_realistic'], 'median_delay_s')} s."
    )
