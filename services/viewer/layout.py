"""How gearmon's data is laid out for a person watching: the blueprint and the colours.

Pure: the blueprint is computed from plain values (the gearboxes seen and their charts) with
Rerun's blueprint *description* classes; nothing is logged and no viewer is contacted. The colours
are named in the view titles, so the styles logged with the series (services.viewer.rerun_view)
take them from here.
"""

from __future__ import annotations

from services.viewer.entities import FLEET_OVERVIEW, FLEET_TAB, SENSOR_TIME, VIEW_DROPPED, GearboxPaths

# RGB colours chosen to read on Rerun's dark background.
COLOR_TRACE = (120, 170, 255)
COLOR_STATISTIC = (230, 230, 230)
COLOR_CL = (90, 200, 90)
COLOR_LIMIT = (240, 80, 60)
COLOR_OUT_OF_CONTROL = (255, 40, 200)
COLOR_SPECTRUM = (140, 140, 160)
COLOR_HARMONIC = (255, 200, 40)
COLOR_SIDEBAND = (255, 110, 40)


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
