"""A chart named with its parameters, as a monitor configuration holds it (pydantic): ChartSpec."""

from __future__ import annotations

from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

from diagnostics.charts.base import ControlChart
from diagnostics.errors import ParameterError


class _SpecBase(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    def params(self) -> dict[str, Any]:
        return self.model_dump(exclude={"chart"})

    def build(self, mu0: float, sigma: float) -> ControlChart:
        """The chart this spec names, centred on mu0 with process sigma."""
        from diagnostics.charts import CHARTS

        return CHARTS[self.chart](mu0, sigma, **self.params())

    @model_validator(mode="after")
    def _check_with_the_chart(self):
        # The chart's constructor is the one place that knows the allowed ranges.
        self.build(0.0, 1.0)
        return self


class ShewhartSpec(_SpecBase):
    chart: Literal["shewhart"] = "shewhart"
    K: float = 3.0
    subgroup: int = 1
    rules: Literal["western_electric", "nelson"] | list[str] | None = None


class EwmaSpec(_SpecBase):
    chart: Literal["ewma"] = "ewma"
    lam: float = 0.2
    L: float = 3.0
    limits: Literal["exact", "asymptotic"] = "exact"
    fir: bool = False
    fir_f: float = 0.5
    sided: Literal["two", "upper"] = "two"


class CusumSpec(_SpecBase):
    chart: Literal["cusum"] = "cusum"
    k: float = 0.5
    h: float = 5.0
    head_start: float = 0.0
    reset: bool = False
    sided: Literal["two", "upper"] = "two"


ChartSpec = Annotated[Union[ShewhartSpec, EwmaSpec, CusumSpec], Field(discriminator="chart")]
"""A chart named by ``chart`` ("shewhart", "ewma", "cusum") with its parameters (pydantic)."""


def chart_from_spec(name: str, mu0: float, sigma: float, **params: Any) -> ControlChart:
    """Build the chart called ``name`` with the given parameters, e.g.
    ``chart_from_spec("ewma", 0.078, 0.0028, lam=0.2, L=3.0)``."""
    from diagnostics.charts import CHARTS

    try:
        cls = CHARTS[name]
    except KeyError:
        raise ParameterError(f"chart must be one of {', '.join(map(repr, CHARTS))}, got {name!r}") from None
    try:
        return cls(mu0, sigma, **params)
    except TypeError as exc:  # an argument the chart does not take
        raise ParameterError(f"{name} chart: {exc}") from None
