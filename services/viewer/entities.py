"""Where gearmon's data goes in a Rerun recording: the entity paths and the timelines.

Pure: paths are computed from plain values with Rerun's own path escaping; nothing is logged.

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

from rerun import escape_entity_path_part

SENSOR_TIME = "sensor_time"
WINDOW = "window"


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
