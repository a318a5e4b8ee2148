"""Where gearmon's data goes in a Rerun recording, and how it is laid out for a person watching.

Pure: entity paths, the min/max envelope of the raw trace, and the blueprint are computed here from
plain values; nothing is logged and no viewer is contacted (``services.view`` does that). Only
Rerun's path escaping and blueprint *description* classes are used.

Entity tree (one subtree per gearbox, ``<g>`` escaped as one entity-path part)::

    /gearbox/<g>/accel/max, /accel/min          envelope of the raw acceleration (one point per bucket)
    /gearbox/<g>/feature/<name>                 the feature value of each window
    /gearbox/<g>/chart/<chart>/statistic        the charted statistic (X-bar: x; EWMA: z; CUSUM: C+ or -C-)
    /gearbox/<g>/chart/<chart>/cl, /ucl, /lcl   centre line and control limits
    /gearbox/<g>/chart/<chart>/out_of_control   the statistic again, only where it is out of control
    /gearbox/<g>/alarms                         alarm transitions as a text log
    /gearbox/<g>/spectrum/magnitude             the latest window's amplitude spectrum (bar chart)
    /gearbox/<g>/spectrum/harmonics, /sidebands the same bars, only at mesh harmonics / sidebands
    /gearbox/<g>/condition                      phase and each chart's alarm state, as of the cursor (text)
    /gearbox/<g>/baseline                       the baseline the limits come from (text)
    /gearbox/<g>/status                         node status lines (text log)
    /view/dropped/<lane>                        messages the viewer dropped for itself, cumulative
    /fleet/overview                             every gearbox's state, worst first (text, the first tab)

Timelines: ``sensor_time`` (duration, seconds from the stream start) on everything measured, and
``window`` (sequence) on features and chart points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from rerun import escape_entity_path_part

SENSOR_TIME = "sensor_time"
WINDOW = "window"

# RGB colours chosen to read on Rerun's dark background.
COLOR_TRACE = (120, 170, 255)
COLOR_STATISTIC = (230, 230, 230)
COLOR_CL = (90, 200, 90)
COLOR_LIMIT = (240, 80, 60)
COLOR_OUT_OF_CONTROL = (255, 40, 200)
COLOR_SPECTRUM = (140, 140, 160)
COLOR_HARMONIC = (255, 200, 40)
COLOR_SIDEBAND = (255, 110, 40)


def escape_part(name: str) -> str:
    """One entity-path part for an arbitrary name (Rerun's own escaping of '/', spaces, ...)."""
    return escape_entity_path_part(name)


@dataclass(frozen=True)
class GearboxPaths:
    """Entity paths of one gearbox's subtree."""

    gearbox: str

    @property
    def root(self) -> str:
        return f"/gearbox/{escape_part(self.gearbox)}"

    @property
    def accel(self) -> str:
        return f"{self.root}/accel"

    @property
    def accel_max(self) -> str:
        return f"{self.accel}/max"

    @property
    def accel_min(self) -> str:
        return f"{self.accel}/min"

    @property
    def features(self) -> str:
        return f"{self.root}/feature"

    def feature(self, name: str) -> str:
        return f"{self.features}/{escape_part(name)}"

    def chart(self, chart: str) -> str:
        return f"{self.root}/chart/{escape_part(chart)}"

    def chart_line(self, chart: str, line: str) -> str:
        """``line`` is one of CHART_LINES."""
        if line not in CHART_LINES:
            raise ValueError(f"chart line must be one of {CHART_LINES}, got {line!r}")
        return f"{self.chart(chart)}/{line}"

    @property
    def alarms(self) -> str:
        return f"{self.root}/alarms"

    @property
    def spectrum(self) -> str:
        return f"{self.root}/spectrum"

    @property
    def spectrum_magnitude(self) -> str:
        return f"{self.spectrum}/magnitude"

    @property
    def spectrum_harmonics(self) -> str:
        return f"{self.spectrum}/harmonics"

    @property
    def spectrum_sidebands(self) -> str:
        return f"{self.spectrum}/sidebands"

    @property
    def baseline(self) -> str:
        return f"{self.root}/baseline"

    @property
    def condition(self) -> str:
        return f"{self.root}/condition"

    @property
    def status(self) -> str:
        return f"{self.root}/status"


CHART_LINES = ("statistic", "cl", "ucl", "lcl", "out_of_control")
VIEW_DROPPED = "/view/dropped"
FLEET_OVERVIEW = "/fleet/overview"
FLEET_TAB = "fleet"


def dropped_path(lane: str) -> str:
    return f"{VIEW_DROPPED}/{escape_part(lane)}"


@dataclass(frozen=True)
class Envelope:
    """Min/max of consecutive buckets of samples: ``start_index[k]`` is the first sample of bucket k."""

    start_index: np.ndarray  # int64
    low: np.ndarray  # float64
    high: np.ndarray  # float64

    def __len__(self) -> int:
        return int(self.start_index.size)


def _empty_envelope() -> Envelope:
    return Envelope(np.empty(0, np.int64), np.empty(0), np.empty(0))


def _concat(parts: list[Envelope]) -> Envelope:
    parts = [p for p in parts if len(p)]
    if not parts:
        return _empty_envelope()
    if len(parts) == 1:
        return parts[0]
    return Envelope(
        np.concatenate([p.start_index for p in parts]),
        np.concatenate([p.low for p in parts]),
        np.concatenate([p.high for p in parts]),
    )


class EnvelopeDecimator:
    """Streaming min/max envelope of a sampled signal, in buckets of ``bucket`` samples.

    Buckets are aligned to absolute sample indices (bucket k covers samples [k·bucket, (k+1)·bucket)),
    so the envelope does not depend on how the stream was chunked. A bucket left incomplete by a gap
    in the indices is emitted as it is (its range is still the true range of the samples it holds).
    Non-finite samples are ignored; a bucket with none finite has NaN bounds (a break in the plot).
    The envelope's overall min and max equal the raw signal's: the trace's range stays true.
    """

    def __init__(self, bucket: int) -> None:
        if int(bucket) != bucket or bucket < 1:
            raise ValueError(f"bucket must be an integer >= 1, got {bucket!r}")
        self.bucket = int(bucket)
        self._reset()

    def _reset(self) -> None:
        self._pending = np.empty(0)
        self._pending_start = 0  # sample index of _pending[0]

    @property
    def next_index(self) -> int:
        """Index of the sample that would continue the pending bucket."""
        return self._pending_start + self._pending.size

    def push(self, first_index: int, samples) -> Envelope:
        """Add samples starting at ``first_index``; return the buckets completed by them."""
        x = np.asarray(samples, dtype=np.float64).ravel()
        if first_index < 0:
            raise ValueError(f"first_index must be >= 0, got {first_index}")
        out: list[Envelope] = []
        if self._pending.size and first_index != self.next_index:
            out.append(self.flush())
        if not self._pending.size:
            self._pending_start = int(first_index)
        data = np.concatenate([self._pending, x]) if self._pending.size else x
        start = self._pending_start
        # Bucket boundaries at multiples of self.bucket, strictly inside (start, start + len(data)].
        b = self.bucket
        first_edge = (start // b + 1) * b
        edges = np.arange(first_edge, start + data.size + 1, b, dtype=np.int64)
        if edges.size:
            cut = int(edges[-1] - start)
            offsets = np.concatenate([[0], edges[:-1] - start]).astype(np.intp)
            out.append(_reduce(data[:cut], offsets, start))
            self._pending = data[cut:].copy()
            self._pending_start = int(edges[-1])
        else:
            self._pending = data.copy()
        return _concat(out)

    def flush(self) -> Envelope:
        """Emit the pending partial bucket (at a gap or the end of the stream)."""
        if not self._pending.size:
            return _empty_envelope()
        env = _reduce(self._pending, np.zeros(1, np.intp), self._pending_start)
        self._reset()
        return env


def _reduce(data: np.ndarray, offsets: np.ndarray, start: int) -> Envelope:
    # fmin/fmax skip NaN unless a whole bucket is NaN; +-inf are not samples either.
    clean = np.where(np.isfinite(data), data, np.nan)
    with np.errstate(invalid="ignore"):
        low = np.fmin.reduceat(clean, offsets)
        high = np.fmax.reduceat(clean, offsets)
    return Envelope(offsets.astype(np.int64) + start, low, high)


def blueprint(layout: dict[str, list[str]], *, trace_seconds: float = 1.0, orders: frozenset[str] = frozenset()):
    """The blueprint for the gearboxes seen so far: ``layout`` maps gearbox id -> chart names;
    ``orders``: the gearboxes whose spectrum is in orders of the shaft speed (they have a tach).

    The first tab is the fleet: every gearbox's state, worst first (/fleet/overview), the one a
    person reads first; then one tab per gearbox, named by its id. Left, stacked on the shared ``sensor_time`` axis: the raw trace's envelope
    (the last ``trace_seconds``), the feature, then one view per control chart (statistic, CL,
    UCL/LCL, out-of-control points), all from the start of the stream up to the time cursor so the
    change at a crack's onset stays in sight. Right: the latest spectrum with harmonics and
    sidebands, the alarm log, the baseline, the viewer's own drop count and node status.
    Colours are named in the view titles instead of legends, which would hide the newest points.
    """
    import rerun.blueprint as rrb

    no_legend = rrb.PlotLegend(visible=False)
    cursor = rrb.TimeRangeBoundary.cursor_relative()
    start = rrb.TimeRangeBoundary.infinite()
    # The last trace_seconds only: a whole run's envelope would be an unreadable band.
    trace_start = rrb.TimeRangeBoundary.cursor_relative(seconds=-trace_seconds)
    # What is queried (time_ranges) and what the x axis spans (axis_x) are set alike.
    history = {
        "time_ranges": rrb.VisibleTimeRange(SENSOR_TIME, start=start, end=cursor),
        "axis_x": rrb.TimeAxis(view_range=rrb.TimeRange(start=start, end=cursor)),
    }
    recent = {
        "time_ranges": rrb.VisibleTimeRange(SENSOR_TIME, start=trace_start, end=cursor),
        "axis_x": rrb.TimeAxis(view_range=rrb.TimeRange(start=trace_start, end=cursor)),
    }
    tabs = []
    for gearbox in sorted(layout):
        p = GearboxPaths(gearbox)
        charts = [
            rrb.TimeSeriesView(
                origin=p.chart(c), name=f"{c} chart: statistic (white), CL (green), UCL/LCL (red), out of control (×)",
                plot_legend=no_legend, **history,
            )
            for c in _chart_order(layout[gearbox])
        ]
        left = rrb.Vertical(
            rrb.TimeSeriesView(
                origin=p.accel, name=f"{gearbox} · acceleration, min/max envelope", plot_legend=no_legend, **recent,
            ),
            rrb.TimeSeriesView(origin=p.features, name=f"{gearbox} · feature per window", **history),
            *charts,
        )
        right = rrb.Vertical(
            rrb.BarChartView(
                origin=p.spectrum,
                name=f"{gearbox} · latest spectrum, x: "
                + ("order of the shaft speed (tach)" if gearbox in orders else "frequency, Hz")
                + " · mesh harmonics (yellow), sidebands (orange)",
                plot_legend=no_legend,
            ),
            rrb.TextLogView(origin=p.alarms, name=f"{gearbox} · alarms", columns=_log_columns()),
            rrb.Horizontal(
                rrb.Vertical(
                    rrb.TextDocumentView(origin=p.condition, name=f"{gearbox} · condition"),
                    rrb.TextDocumentView(origin=p.baseline, name="baseline"),
                    row_shares=[3, 2],
                ),
                rrb.Vertical(
                    rrb.TimeSeriesView(origin=VIEW_DROPPED, name="viewer drops (cumulative)", **history),
                    rrb.TextLogView(origin=p.status, name="node status", columns=_log_columns()),
                ),
                column_shares=[3, 2],
            ),
            row_shares=[4, 2, 5],
        )
        tabs.append(rrb.Horizontal(left, right, column_shares=[3, 2], name=gearbox))
    if not tabs:
        root = rrb.Vertical(rrb.TimeSeriesView(origin=VIEW_DROPPED, name="viewer drops (cumulative)"))
    else:
        fleet = rrb.TextDocumentView(origin=FLEET_OVERVIEW, name=f"{FLEET_TAB}: every gearbox, worst first")
        root = rrb.Tabs(fleet, *tabs, active_tab=0)
    return rrb.Blueprint(
        root,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        # Following: the time cursor stays on the newest data, as a person watching expects.
        rrb.TimePanel(state="collapsed", timeline=SENSOR_TIME, play_state="following"),
    )


def _log_columns():
    """Sensor time, level and text: the entity path is the same on every row of these logs."""
    import rerun.blueprint as rrb
    from rerun.blueprint.encodings import TextLogColumn, TextLogColumnKind, TimelineColumn

    return rrb.TextLogColumns(
        timeline_columns=[TimelineColumn(SENSOR_TIME)],
        text_log_columns=[
            TextLogColumn(TextLogColumnKind.EntityPath, visible=False),
            TextLogColumn(TextLogColumnKind.LogLevel),
            TextLogColumn(TextLogColumnKind.Body),
        ],
    )


# X-bar first, then EWMA, then CUSUM, then anything else in name order: the paper's reading order.
_CHART_RANK = {"shewhart": 0, "xbar": 0, "x-bar": 0, "ewma": 1, "cusum": 2}


def _chart_order(charts) -> list[str]:
    return sorted(set(charts), key=lambda c: (_CHART_RANK.get(c.lower(), 9), c))
