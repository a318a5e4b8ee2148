"""Phase I: the healthy windows' feature values, and the baseline designed from them.

:class:`PhaseOne` collects the finite feature values of the first ``learn_windows`` windows and,
for the per-tooth features, their TSAs. When it is complete it designs the
:class:`~diagnostics.baseline.Baseline` (mu0 and sigma per feature). The per-tooth features of
phase I are taken leave-one-out: each window against the mean TSA of the others, so that the phase I
spread matches what a new window shows in phase II instead of shrinking by (n - 1) / n; the
reference of phase II is the mean TSA of all of them.

NA4's values are emitted with the running mean residual variance up to their window (its
definition), but learned against the mean of the whole phase I, the denominator phase II starts
with: the first windows (a first window whose synchronous average holds one revolution has twice
the residual variance) keep the running denominators above it, which had NA4 learned 0.05-0.2 SD
low and its CUSUM at ARL0 10 000 alarming 3-9 times as often as designed (docs/study.md).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from pydantic import BaseModel, ConfigDict

from diagnostics.baseline import Baseline, design_baseline
from diagnostics.errors import DiagnosticsError
from schemas.geometry import Geometry

# The per-tooth feature values of a TSA against a reference TSA.
ToothValues = Callable[[np.ndarray, np.ndarray], dict[str, float]]


class PhaseOneState(BaseModel):
    """The values learned so far per feature, the windows counted, the TSAs kept for the per-tooth
    features, and the healthy reference TSA once known."""

    model_config = ConfigDict(extra="forbid")

    learning: dict[str, list[float]] = {}
    learn_count: int = 0
    learn_tsas: list[list[float]] = []
    reference: list[float] | None = None
    na4_denominators: list[float] = []


class PhaseOne:
    """Phase I of the ``features`` (names as charted); ``reference``: a healthy TSA given from
    outside, used as it is (else the mean TSA of phase I)."""

    def __init__(self, features: list[str], points: int, reference: np.ndarray | None = None):
        self._features = features
        self._points = points
        self.learning: dict[str, list[float]] = {n: [] for n in features}
        self.count = 0
        self._tsas: list[np.ndarray] = []
        self.reference = reference
        self._na4_denominators: list[float] = []  # the denominator of each NA4 value learned

    def learn(self, values: dict[str, float], count: bool = True) -> None:
        """One window's values (``count``: a window of its own, not values added to one)."""
        self.count += count
        for name, value in values.items():
            if math.isfinite(value):
                self.learning[name].append(value)

    def learn_na4_denominator(self, denominator: float) -> None:
        """The running mean residual variance that a finite NA4 value of this window was divided by."""
        self._na4_denominators.append(denominator)

    def learn_tsa(self, tsa: np.ndarray) -> None:
        """A phase I window's TSA, for the per-tooth features."""
        self._tsas.append(tsa)

    def design(self, estimator: str, geometry: Geometry, tooth_values: ToothValues | None,
               residual_variance: float = float("nan")) -> tuple[Baseline | None, dict[str, str]]:
        """The baseline of what was learned (None when no feature could be designed: phase I
        starts again) and the features left without one, with the reason. ``residual_variance``:
        the mean residual variance of the whole phase I, NA4's learned values are taken against."""
        if tooth_values is not None:
            self._tooth_learning(tooth_values)
        self._na4_learning(residual_variance)
        designed, missing = {}, {}
        for name in self._features:
            try:
                designed[name] = design_baseline(self.learning[name], feature=name, estimator=estimator)[name]
            except DiagnosticsError as exc:
                missing[name] = str(exc)
        self.learning = {n: [] for n in self._features}
        if not designed:
            self.count = 0
            return None, missing
        return Baseline(features=designed, geometry=geometry), missing

    def _na4_learning(self, residual_variance: float) -> None:
        """NA4's learned values, each against ``residual_variance`` instead of its running mean."""
        learned, denominators = self.learning.get("na4"), self._na4_denominators
        self._na4_denominators = []
        if learned and len(learned) == len(denominators) and residual_variance > 0:
            self.learning["na4"] = [v * (d / residual_variance) ** 2 for v, d in zip(learned, denominators)]

    def _tooth_learning(self, tooth_values: ToothValues) -> None:
        """Phase I values of the per-tooth features, each window against the mean TSA of the others."""
        stack = np.array(self._tsas).reshape(-1, self._points)
        self._tsas = []
        if len(stack) < 2:
            return
        given = self.reference is not None  # a reference passed in is used as it is
        total = stack.sum(axis=0)
        if not given:
            self.reference = total / len(stack)
        for tsa in stack:
            reference = self.reference if given else (total - tsa) / (len(stack) - 1)
            self.learn(tooth_values(tsa, reference), count=False)

    def state(self) -> PhaseOneState:
        return PhaseOneState.model_construct(
            learning={n: list(v) for n, v in self.learning.items()},
            learn_count=self.count,
            learn_tsas=[t.tolist() for t in self._tsas],
            reference=None if self.reference is None else self.reference.tolist(),
            na4_denominators=list(self._na4_denominators),
        )

    def restore(self, state: PhaseOneState) -> None:
        self.learning = {n: [float(v) for v in vs] for n, vs in state.learning.items()}
        self.count = int(state.learn_count)
        self._tsas = [np.asarray(t, dtype=np.float64) for t in state.learn_tsas]
        if state.reference is not None:
            self.reference = np.asarray(state.reference, dtype=np.float64)
        self._na4_denominators = [float(v) for v in state.na4_denominators]
