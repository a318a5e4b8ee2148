"""Sensor faults of one window: data no machine could have made, told apart from machine faults.

A dead or broken accelerometer does not stop sending numbers: it sends a flat line (stuck at 0, or
at a constant such as 9.81), a saturated signal (clipped at its full scale, e.g. +/-3e38), or sparse
huge spikes (a loose connector, an electrical fault). Fed to the control charts, each of these
raises machine alarms (a flat line's STD is 0, far below the lower limit; a saturated or spiky
one's is huge). :func:`sensor_faults` names them, per window, so that the ConditionMonitor keeps
such windows out of phase I and out of the charts and the node reports a sensor fault instead.

The three checks, on the samples ``x`` of one window (n samples, steps ``d = diff(x)``):

- **flat line**: at least ``flat_fraction`` of the steps are exactly zero, or ``flat_run`` samples
  in a row are equal. Sensor noise and vibration make equal consecutive samples rare (a float32
  noise of any useful level almost never repeats a value); a stuck sensor repeats one value for
  ever, so a window in which it dies (or comes back) part way holds one long run of it.
- **clipping**: at least ``clip_min_steps`` zero steps at the window's largest, or at its
  smallest, value: a signal cut at its full scale stays there for consecutive samples, while a
  vibration passes through its extreme (even a periodic one, whose every peak has the same value).
- **spikes**: a sample further than ``spike_factor`` robust standard deviations (1.4826 times the
  median absolute deviation) from the window's median while both its neighbours stay within a tenth
  of that distance: out and back in one sample. The median and its deviation ignore a few huge
  values and any DC offset (gravity). Size alone does not tell: the impacts of a large tooth crack
  reach hundreds of robust standard deviations in the model (up to 840 at a 90 % crack), but a
  mechanical response lasts several samples; an electrical glitch lasts one.

The checks are exact comparisons and order statistics on the window alone: no baseline is needed,
so they also guard phase I. Cost on a 2 800-sample window: a comparison of neighbours, the extremes,
and the median and its deviation on a tenth of the samples (docs/benchmarks.md, features).

>>> import numpy as np
>>> check = SensorCheck()
>>> sensor_faults(np.full(2800, 9.81), check)
('flat line at 9.81 (2799 of 2799 steps zero, 2800 equal samples in a row)',)
>>> x = np.random.default_rng(0).normal(0.0, 0.08, 2800)
>>> sensor_faults(x, check)
()
>>> x[1000] = 1e6
>>> sensor_faults(x, check)[0].startswith("spikes")
True
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class SensorCheck(BaseModel):
    """Thresholds of the sensor-fault checks (see the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = Field(True, description="Check every window for sensor faults (off: every window is charted).")
    flat_fraction: float = Field(0.5, gt=0.0, le=1.0, description="Share of zero steps that makes a flat line.")
    flat_run: int = Field(64, ge=3, description="Equal samples in a row that make a flat line.")
    clip_min_steps: int = Field(3, ge=1, description="Zero steps at the window's extreme value that make clipping.")
    spike_factor: float = Field(100.0, gt=1.0, description="A sample this many robust standard deviations from the median is a spike.")


# The median and the median absolute deviation are taken on every k-th sample, k such that about
# this many remain: the robust scale of 280 samples is within a few % of that of 2 800, at a tenth
# of the cost, and the full deviations are only looked at when the window's extremes go past it.
_SCALE_SAMPLES = 256


def _longest_run(same: np.ndarray) -> tuple[int, int]:
    """The longest run of True in ``same`` (zero steps) and the index of the sample it starts at."""
    edges = np.diff(np.concatenate(([0], same.view(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    i = int(np.argmax(ends - starts))
    return int(ends[i] - starts[i]), int(starts[i])


def sensor_faults(x: np.ndarray, check: SensorCheck) -> tuple[str, ...]:
    """The sensor faults of one window's samples ``x`` (float64, finite), as short reasons; () when
    the window looks like a working sensor."""
    n = len(x)
    if not check.enabled or n < 2:
        return ()
    same = x[1:] == x[:-1]  # the zero steps
    zero = int(np.count_nonzero(same))
    top, bottom = float(x.max()), float(x.min())
    at_rail = {}
    if zero >= check.clip_min_steps and top != bottom:
        at_rail = {v: int(np.count_nonzero(same & (x[1:] == v))) for v in (top, bottom)}
    longest, value = _longest_run(same) if zero >= check.flat_run - 1 else (0, 0)
    # Stuck on one value: one long run of it, or mostly zero steps that are not those of a signal
    # cut at its rails.
    if longest >= check.flat_run - 1 or (zero >= check.flat_fraction * (n - 1) and sum(at_rail.values()) < zero / 2):
        stuck_at = x[value] if longest >= check.flat_run - 1 else float(np.median(x[1:][same]))
        return (f"flat line at {stuck_at:.6g} ({zero} of {n - 1} steps zero, {longest + 1} equal samples in a row)",)
    faults = []
    clipped = [f"{count} zero steps at {value:.6g}" for value, count in at_rail.items() if count >= check.clip_min_steps]
    if clipped:
        faults.append(f"clipping: {', '.join(clipped)}")
    sample = x[:: max(1, n // _SCALE_SAMPLES)]
    k = len(sample) // 2
    median = float(np.partition(sample, k)[k])
    scale = 1.4826 * float(np.partition(np.abs(sample - median), k)[k])
    limit = check.spike_factor * scale
    if scale > 0.0 and (top - median > limit or median - bottom > limit):
        deviation = np.abs(x - median)
        far = np.flatnonzero(deviation > limit)
        # A sample at the window's edge has one neighbour in it.
        before = np.where(far > 0, deviation[np.maximum(far - 1, 0)], 0.0)
        after = np.where(far < n - 1, deviation[np.minimum(far + 1, n - 1)], 0.0)
        alone = (before < 0.1 * deviation[far]) & (after < 0.1 * deviation[far])
        spikes = int(np.count_nonzero(alone))
        if spikes:
            faults.append(f"spikes: {spikes} single samples over {check.spike_factor:g} robust standard "
                          f"deviations ({scale:.3g}) from the median {median:.6g}")
    return tuple(faults)
