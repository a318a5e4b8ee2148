"""The report's figures (matplotlib, PNG), one function per figure, each returning its file name.

Figures are drawn with the Agg backend and saved without timestamps, so the same data give the same
file.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

CASE_LABELS = {"healthy": "healthy", "crack1": "crack 1 (1 %)", "crack2": "crack 2 (5 %)", "crack3": "crack 3 (10 %)"}
_SAVE = {"dpi": 90, "metadata": {"Software": None}}


def _save(fig, out_dir: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out_dir / name, **_SAVE)
    plt.close(fig)
    return name


def _envelope(x: np.ndarray, y: np.ndarray, bins: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of y per bin, interleaved: what a plot of many samples shows at screen width."""
    if y.size <= 2 * bins:
        return x, y
    n = y.size // bins * bins
    yb = y[:n].reshape(bins, -1)
    xb = x[:n].reshape(bins, -1)[:, 0]
    return np.repeat(xb, 2), np.column_stack([yb.min(axis=1), yb.max(axis=1)]).ravel()


def four_panels(out_dir: Path, name: str, series: dict[str, tuple[np.ndarray, np.ndarray]], ylabel: str,
                xlabel: str = "time (s)", title: str = "") -> str:
    """One panel per case: series[case] = (x, y)."""
    fig, axes = plt.subplots(len(series), 1, figsize=(9, 1.8 * len(series)), sharex=True)
    for ax, (case, (x, y)) in zip(np.atleast_1d(axes), series.items()):
        ax.plot(*_envelope(np.asarray(x), np.asarray(y)), lw=0.6)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.set_title(CASE_LABELS.get(case, case), fontsize=9, loc="left")
    np.atleast_1d(axes)[-1].set_xlabel(xlabel)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, out_dir, name)


def feature_lines(out_dir: Path, name: str, values: dict[str, np.ndarray], ylabel: str, title: str) -> str:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for case, v in values.items():
        ax.plot(np.arange(1, len(v) + 1), v, "o-", ms=3, lw=0.8, label=CASE_LABELS.get(case, case))
    ax.set_xlabel("window")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return _save(fig, out_dir, name)


def spectra(out_dir: Path, name: str, spectra: dict[str, tuple[np.ndarray, np.ndarray]],
            harmonics: list[float], sidebands: dict[str, list[float]], fmax: float) -> str:
    fig, axes = plt.subplots(len(spectra), 1, figsize=(9, 1.9 * len(spectra)), sharex=True)
    for ax, (case, (f, a)) in zip(np.atleast_1d(axes), spectra.items()):
        keep = f <= fmax
        ax.semilogy(f[keep], a[keep], lw=0.6)
        for h in harmonics:
            ax.axvline(h, color="tab:red", lw=0.6, alpha=0.6)
        for s in sidebands.get(case, []):
            ax.axvline(s, color="tab:green", lw=0.5, ls="--", alpha=0.6)
        ax.set_title(CASE_LABELS.get(case, case), fontsize=9, loc="left")
        ax.set_ylabel("amplitude", fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel("frequency (Hz)  (red: mesh harmonics, green: sidebands)")
    return _save(fig, out_dir, name)


def normality(out_dir: Path, name: str, values: np.ndarray, osm: np.ndarray, osr: np.ndarray,
              slope: float, intercept: float, xlabel: str) -> str:
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5))
    a.hist(values, bins="auto", edgecolor="k")
    a.set_xlabel(xlabel)
    a.set_ylabel("windows")
    a.set_title("histogram", fontsize=10)
    b.plot(osr, osm, "o", ms=3)
    b.plot(slope * osm + intercept, osm, "-", lw=1)
    b.set_xlabel(xlabel)
    b.set_ylabel("normal quantile")
    b.set_title("normal probability plot", fontsize=10)
    return _save(fig, out_dir, name)


def charts(out_dir: Path, name: str, panels: list[tuple[str, list]], title: str = "") -> str:
    """Control charts: panels = [(label, chart points)], points with statistic, cl, ucl, lcl, out_of_control."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.6 * len(panels)))
    for ax, (label, points) in zip(np.atleast_1d(axes), panels):
        i = np.arange(1, len(points) + 1)
        stat = np.array([p.statistic for p in points], dtype=float)
        ooc = np.array([p.out_of_control for p in points], dtype=bool)
        ax.plot(i, stat, "o-", ms=3, lw=0.8, color="tab:blue")
        ax.plot(i[ooc], stat[ooc], "o", ms=5, color="tab:red")
        ax.step(i, [p.ucl for p in points], where="mid", color="k", lw=0.8)
        ax.step(i, [p.lcl for p in points], where="mid", color="k", lw=0.8)
        ax.plot(i, [p.cl for p in points], color="tab:green", lw=0.8)
        ax.set_title(label, fontsize=9, loc="left")
        ax.set_xlabel("window")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, out_dir, name)


def histograms(out_dir: Path, name: str, panels: list[tuple[str, dict[str, np.ndarray]]], xlabel: str) -> str:
    """Distributions (e.g. out-of-control counts) per chart: panels = [(chart, {case: histogram})]."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.5), sharey=True)
    for ax, (label, hists) in zip(np.atleast_1d(axes), panels):
        width = 0.8 / max(1, len(hists))
        for j, (case, h) in enumerate(hists.items()):
            h = np.asarray(h, dtype=float)
            ax.bar(np.arange(h.size) + j * width, h / h.sum(), width=width, label=CASE_LABELS.get(case, case))
        ax.set_title(label, fontsize=10)
        ax.set_xlabel(xlabel)
    np.atleast_1d(axes)[0].set_ylabel("fraction of runs")
    np.atleast_1d(axes)[0].legend(fontsize=8)
    return _save(fig, out_dir, name)


def delay_bars(out_dir: Path, name: str, labels: list[str], medians: dict[str, list[float | None]],
               cap: float, goal: float, title: str) -> str:
    """Median delay (s) per detector and crack level; None (not detected within cap) drawn at cap."""
    fig, ax = plt.subplots(figsize=(8, 0.16 * len(labels) + 1.5))
    height = 0.8 / max(1, len(medians))
    y = np.arange(len(labels))
    for j, (case, vals) in enumerate(medians.items()):
        v = np.array([cap if m is None else m for m in vals], dtype=float)
        ax.barh(y + j * height, v, height=height, label=CASE_LABELS.get(case, case))
    ax.axvline(goal, color="tab:red", lw=1, ls="--", label=f"goal {goal:g} s")
    ax.set_yticks(y + 0.4 - height / 2, labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("median detection delay (s); bars at the horizon: not detected")
    ax.set_xlim(0, cap * 1.02)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, out_dir, name)


def robustness(out_dir: Path, name: str, rows: list[dict], scenarios: tuple[str, ...], cap: float) -> str:
    """Median delay per scenario, one line per detector, the 25-75 % range as error bars; one panel
    per crack level. Not detected by the median: drawn at the horizon."""
    cracks = sorted({r["crack"] for r in rows})
    detectors = list(dict.fromkeys(r["detector"] for r in rows))
    fig, axes = plt.subplots(1, len(cracks), figsize=(11, 4.2), sharey=True)
    axes = np.atleast_1d(axes)
    x = np.arange(len(scenarios))
    for ax, crack in zip(axes, cracks):
        for j, d in enumerate(detectors):
            pick = {r["scenario"]: r for r in rows if r["detector"] == d and r["crack"] == crack}
            med = np.array([cap if pick[s]["median_delay_s"] is None else pick[s]["median_delay_s"] for s in scenarios])
            lo = np.array([cap if pick[s]["delay_q25_s"] is None else pick[s]["delay_q25_s"] for s in scenarios])
            hi = np.array([cap if pick[s]["delay_q75_s"] is None else pick[s]["delay_q75_s"] for s in scenarios])
            off = (j - (len(detectors) - 1) / 2) * 0.08
            ax.errorbar(x + off, med, yerr=[med - lo, hi - med], marker="o", ms=3, lw=1, capsize=2,
                        label=d if len(d) < 40 else d[:38] + "…")
        ax.axhline(5.0, color="tab:red", lw=1, ls="--")
        ax.set_xticks(x, scenarios, rotation=35, ha="right", fontsize=7)
        ax.set_title(f"crack {crack:.0%}", fontsize=10)
        ax.set_ylim(0, cap * 1.05)
    axes[0].set_ylabel("detection delay (s): median, 25-75 %;\nat the top: not detected by then")
    axes[-1].legend(fontsize=6, loc="lower right")
    return _save(fig, out_dir, name)
