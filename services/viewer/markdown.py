"""What a person reads in the viewer's text panels: the condition, the fleet, the baseline.

Pure: Markdown from the messages' own models (an alarm's line is schemas.messages.Alarm.line);
nothing is logged here.
"""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from schemas.messages import Alarm


def condition_markdown(gearbox: str, phase: str | None, alarms: dict[str, Alarm | None]) -> str:
    """One heading a person can read at a glance (ALARM / in control / learning), then each chart."""
    raised = [a for a in alarms.values() if a is not None and a.transition == "raised"]
    if raised:
        verdict = "ALARM"
    elif phase == "monitoring":
        verdict = "in control"
    elif phase == "learning":
        verdict = "learning the baseline (phase I)"
    else:
        verdict = "waiting for data"
    lines = [f"### {gearbox}: {verdict}", ""]
    if alarms:
        lines += ["| chart | state | since |", "| --- | --- | --- |"]
        for chart in sorted(alarms):
            a = alarms[chart]
            if a is None:
                lines.append(f"| {chart} | in control | |")
            else:
                state = f"ALARM, {a.direction} {'UCL' if a.direction == 'above' else 'LCL'}" if a.transition == "raised" else "in control (cleared)"
                lines.append(f"| {chart} | {state} | window {a.window_index} ({a.window_end_s:.2f} s) |")
    return "\n".join(lines) + "\n"


def _gearbox_state(phase: str | None, alarms: dict[str, Alarm | None], faults: list[str]) -> tuple[int, float, str]:
    """(rank, since, text) of one gearbox for the fleet overview; rank 0 is the worst."""
    raised = sorted((a for a in alarms.values() if a is not None and a.transition == "raised"),
                    key=lambda a: a.window_end_s)
    if raised:
        charts = ", ".join(f"{a.chart} ({a.feature} {a.direction})" for a in raised)
        first = raised[0]
        return 0, first.window_end_s, f"**ALARM** {charts} since {first.window_end_s:.2f} s (window {first.window_index})"
    if faults:
        return 1, 0.0, "**SENSOR FAULT** " + "; ".join(dict.fromkeys(faults))
    if phase == "monitoring":
        return 4, 0.0, "in control"
    if phase == "learning":
        return 3, 0.0, "learning the baseline (phase I)"
    return 2, 0.0, "waiting for data"


def fleet_markdown(rows: list[tuple[str, str | None, dict[str, Alarm | None], list[str]]]) -> str:
    """Every gearbox's state in one table, worst first: alarms (the oldest first), sensor faults,
    no data yet, learning, in control; each row names the tab with the gearbox's own view.
    ``rows``: (gearbox, phase, chart -> last alarm transition, sensor faults)."""
    states = sorted(((*_gearbox_state(phase, alarms, faults), gearbox) for gearbox, phase, alarms, faults in rows),
                    key=lambda r: (r[0], r[1], r[3]))
    counts: dict[str, int] = {}
    for rank, _, _, _ in states:
        label = ("alarm", "sensor fault", "waiting", "learning", "in control")[rank]
        counts[label] = counts.get(label, 0) + 1
    summary = ", ".join(f"{n} {label}" for label, n in counts.items()) or "no gearbox yet"
    lines = [f"### Fleet: {len(states)} gearbox{'es' if len(states) != 1 else ''} ({summary})", "",
             "| gearbox | state | its view |", "| --- | --- | --- |"]
    lines += [f"| {gearbox} | {text} | tab `{gearbox}` |" for _, _, text, gearbox in states]
    return "\n".join(lines) + "\n"


def baseline_markdown(baseline: dict[str, Any]) -> str:
    """The baseline as a person reads it: one row per feature (n, mu0, sigma, how sigma was
    estimated, the normality verdict); anything that is not a diagnostics Baseline as key/value rows."""
    from diagnostics.baseline import Baseline

    try:
        b = Baseline.model_validate(baseline)
    except ValidationError:
        rows = [f"| {k} | {_fmt(v)} |" for k, v in baseline.items() if not isinstance(v, (dict, list))]
        return "\n".join(["### Baseline", "", "| field | value |", "| --- | --- |", *rows]) + "\n"
    lines = [
        "### Baseline (phase I)", "",
        "| feature | n | mu0 (CL) | sigma | estimator | Shapiro-Wilk p | normality |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, f in b.features.items():
        sw = f.normality.shapiro_wilk if f.normality is not None else None
        p_value = _fmt(sw.p_value) if sw is not None else "-"
        verdict = sw.verdict if sw is not None else "-"
        lines.append(f"| {name} | {f.n} | {_fmt(f.mu0)} | {_fmt(f.sigma)} | {f.estimator} | {p_value} | {verdict} |")
    return "\n".join(lines) + "\n"


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)
