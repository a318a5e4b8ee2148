"""The best detector as a monitor option, checked end to end through the ConditionMonitor.

The comparison in `study.beyond` charts feature matrices; this runs the same detector the way the
monitor node would: a stream of samples with tach pulses, phase I learned by the monitor itself on
healthy windows, then the crack appearing mid-stream in the simulator (`Gearbox.crack` set at the
onset, so the transient of the change is in the signal too).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from schemas.geometry import PAPER_SAMPLE_RATE
from study.cases import noise_rng, read_only
from study.paper import WINDOW_SIZE


def onset_stream(crack: float, before: int, after: int):
    """Clean signal and tach: `before` healthy windows, then the crack for `after` windows."""
    from gearmodel.gearbox import Gearbox

    gb = Gearbox()
    first = gb.generate(before * WINDOW_SIZE)
    gb.crack = crack
    second = gb.generate(after * WINDOW_SIZE)
    return (read_only(np.concatenate([first.clean, second.clean])),
            read_only(np.concatenate([first.tach_indices, second.tach_indices]), np.int64))


def check(option: dict | None, seed: int, runs: int, noise_var: float, crack: float, after: int,
          window_seconds: float, progress: Callable[[int], None] = lambda n: None) -> dict | None:
    """Windows from the onset to the monitor's first alarm, per run, for the option's MonitorConfig."""
    if option is None:
        return None
    from diagnostics.monitor import AlarmEvent, ConditionMonitor, MonitorConfig

    config = MonitorConfig(**option["monitor_config"])
    before = config.learn_windows
    clean, tach = onset_stream(crack, before, after)
    onset = before * WINDOW_SIZE
    first_alarm: list[int | None] = []
    for r in range(runs):
        x = clean + np.sqrt(noise_var) * noise_rng(seed, "monitor_check", f"crack_{crack:g}", r).standard_normal(clean.size)
        monitor = ConditionMonitor(config)
        hit = None
        for start in range(0, x.size, int(PAPER_SAMPLE_RATE)):  # one-second chunks
            stop = min(start + int(PAPER_SAMPLE_RATE), x.size)
            for e in monitor.push(start, x[start:stop], tach[(tach >= start) & (tach < stop)]):
                if hit is None and isinstance(e, AlarmEvent) and e.transition == "raised":
                    hit = (e.start_sample - onset) // WINDOW_SIZE + 1
            if hit is not None:
                break
        first_alarm.append(hit)
        progress(1)
    detected = [h for h in first_alarm if h is not None and h > 0]
    false_alarms = sum(1 for h in first_alarm if h is not None and h <= 0)
    median = float(np.median(detected)) if len(detected) * 2 > runs else None
    return {
        "crack": crack, "runs": runs, "learn_windows": before, "windows_after_onset": after,
        "first_alarm_windows": first_alarm, "p_detected": len(detected) / runs, "false_alarms_before_onset": false_alarms,
        "median_delay_windows": median, "median_delay_s": None if median is None else median * window_seconds,
    }
