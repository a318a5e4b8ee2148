"""Online control charts: Shewhart (individuals / X-bar, run rules), EWMA and tabular CUSUM.

One small class per chart, a module each (base, shewhart, ewma, cusum; specs: the pydantic
configuration). The constructor arguments are stored under the same public names, the
running state is private (``_reset()`` clears it), ``update(x)`` returns an immutable
:class:`PlottedPoint`, and ``state()`` / ``Cls.from_state(d)`` round-trip the chart through JSON
exactly, so a restarted monitor produces the same next points, to the bit.

References
----------
- Paper Eq 13-15 (Shewhart), Eq 16-19 (EWMA with exact time-varying limits).
- D. C. Montgomery, *Introduction to Statistical Quality Control*, ch. 6 and 9 (tabular CUSUM
  with K = k*sigma, H = h*sigma; EWMA; Western Electric rules, sec. 5.3.6).
- L. S. Nelson (1984), "The Shewhart control chart - tests for special causes", J. Qual. Technol.
  16(4), 237-239 (the eight Nelson tests).
- J. M. Lucas, R. B. Crosier (1982), "Fast initial response for CUSUM quality-control schemes",
  Technometrics 24(3), 199-205 (head start).
- S. H. Steiner (1999), "EWMA control charts with time-varying control limits and fast initial
  response", J. Qual. Technol. 31(1), 75-86 (the EWMA FIR used here).

>>> c = EwmaChart(mu0=10.0, sigma=1.0, lam=0.1, L=2.7)
>>> p = c.update(9.45)
>>> round(p.statistic, 4), round(p.ucl, 2), p.out_of_control
(9.945, 10.27, False)
"""

from __future__ import annotations

from diagnostics.charts.base import ControlChart, PlottedPoint
from diagnostics.charts.cusum import CusumChart
from diagnostics.charts.ewma import EwmaChart, ewma_fir_factor, ewma_limit_factor
from diagnostics.charts.shewhart import RULE_SETS, ShewhartChart
from diagnostics.charts.specs import ChartSpec, CusumSpec, EwmaSpec, ShewhartSpec, chart_from_spec

__all__ = [
    "PlottedPoint",
    "ControlChart",
    "ShewhartChart",
    "EwmaChart",
    "CusumChart",
    "CHARTS",
    "RULE_SETS",
    "ShewhartSpec",
    "EwmaSpec",
    "CusumSpec",
    "ChartSpec",
    "chart_from_spec",
    "ewma_fir_factor",
    "ewma_limit_factor",
]

CHARTS: dict[str, type[ControlChart]] = {
    "shewhart": ShewhartChart,
    "ewma": EwmaChart,
    "cusum": CusumChart,
}
