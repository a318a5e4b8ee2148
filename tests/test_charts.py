"""Control charts: textbook worked examples, the generic chart contract, run rules, properties."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import TypeAdapter, ValidationError

from diagnostics.charts import (
    CHARTS,
    PlottedPoint,
    ChartSpec,
    ControlChart,
    CusumChart,
    EwmaChart,
    ShewhartChart,
    chart_from_spec,
    ewma_fir_factor,
)
from diagnostics.errors import ObservationError, ParameterError, StateError

# Montgomery, Introduction to Statistical Quality Control (6th ed.), Table 9.1: 30 observations,
# the first 20 from N(10, 1), the last 10 from N(11, 1). Used by Example 9.1 (tabular CUSUM,
# mu0 = 10, sigma = 1, k = 1/2, h = 5) and Example 9.2 (EWMA, lambda = 0.1, L = 2.7). The same
# data is printed in the IMSL C# chart manual's EWMA example ("Montgomery 428").
MONTGOMERY_9_1 = [
    9.45, 7.99, 9.29, 11.66, 12.16, 10.18, 8.04, 11.46, 9.20, 10.34,
    9.03, 11.47, 10.51, 9.40, 10.08, 9.37, 10.62, 10.31, 8.52, 10.84,
    10.90, 9.33, 12.29, 11.50, 10.60, 11.08, 10.38, 11.62, 11.31, 10.52,
]


def close(a, b, rtol=1e-12, atol=1e-12):
    """Scaled error (a - b)/(atol + rtol*|b|) within 1, elementwise."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return bool(np.all(np.abs(a - b) <= atol + rtol * np.abs(b)))


# ---------------------------------------------------------------------------------------------
# Worked examples


def test_cusum_montgomery_example_9_1():
    chart = CusumChart(mu0=10.0, sigma=1.0, k=0.5, h=5.0)
    points = [chart.update(x) for x in MONTGOMERY_9_1]
    c_plus = [p.extra["c_plus"] for p in points]
    # Table 9.2 (two decimals): C+_4 = 1.16, C+_5 = 2.82, C+_6 = 2.50, C+_29 = 5.28, C+_30 = 5.30;
    # C-_2 = 1.56 (= 0.05 + 9.5 - 7.99).
    for period, value in [(4, 1.16), (5, 2.82), (6, 2.50), (29, 5.28), (30, 5.30)]:
        assert round(c_plus[period - 1], 2) == value
    assert round(points[1].extra["c_minus"], 2) == 1.56
    # "The CUSUM signals at period 29 ... N+ = 7, so the shift occurred after period 22."
    first = next(p for p in points if p.out_of_control)
    assert (first.i, first.direction, first.extra["n_plus"]) == (29, "above", 7)
    assert first.ucl == 5.0 and first.lcl == -5.0 and first.cl == 0.0


def test_ewma_montgomery_example_9_2():
    chart = EwmaChart(mu0=10.0, sigma=1.0, lam=0.1, L=2.7, limits="exact")
    points = [chart.update(x) for x in MONTGOMERY_9_1]
    # Example 9.2: z_1 = 9.945, z_2 = 9.7495, UCL_1 = 10.27, LCL_1 = 9.73, UCL_2 = 10.36, LCL_2 = 9.64.
    assert close(points[0].statistic, 9.945) and close(points[1].statistic, 9.7495)
    assert (round(points[0].ucl, 2), round(points[0].lcl, 2)) == (10.27, 9.73)
    assert (round(points[1].ucl, 2), round(points[1].lcl, 2)) == (10.36, 9.64)
    # Asymptotic limits 10 +/- 2.7*sqrt(0.1/1.9) = 10.62 / 9.38, reached within 2 decimals.
    assert (round(points[-1].ucl, 2), round(points[-1].lcl, 2)) == (10.62, 9.38)
    # The EWMA first exceeds the UCL at observation 29 (z_28 = 10.573 < UCL, z_29 = 10.647).
    first = next(p for p in points if p.out_of_control)
    assert first.i == 29 and first.direction == "above"
    assert round(points[27].statistic, 3) == 10.573 and round(first.statistic, 3) == 10.647


def test_shewhart_limits_of_the_paper_eq_13_15():
    # Paper Sec 4.3: CL 0.07839, sigma 0.002845, K = 3.
    chart = ShewhartChart(mu0=0.07839, sigma=0.002845, K=3.0)
    p = chart.update(0.08)
    assert close([p.cl, p.ucl, p.lcl], [0.07839, 0.07839 + 3 * 0.002845, 0.07839 - 3 * 0.002845])
    assert not p.out_of_control and p.statistic == 0.08
    assert chart.update(0.0870).out_of_control and chart.update(0.0698).direction == "below"


# ---------------------------------------------------------------------------------------------
# The generic contract, run over every chart class

def _chart_classes() -> list[type[ControlChart]]:
    """Every chart there is: the subclasses of ControlChart, found, not listed."""
    found, todo = set(), [ControlChart]
    while todo:
        for sub in todo.pop().__subclasses__():
            found.add(sub)
            todo.append(sub)
    return sorted(found, key=lambda cls: cls.__name__)


# The options each chart has, exercised beyond its defaults.
VARIANTS = {
    "shewhart": lambda: ShewhartChart(1.0, 2.0, K=2.5),
    "shewhart-xbar-rules": lambda: ShewhartChart(1.0, 2.0, subgroup=4, rules="nelson"),
    "ewma-exact": lambda: EwmaChart(1.0, 2.0, lam=0.15, L=2.8),
    "ewma-asymptotic-fir-upper": lambda: EwmaChart(1.0, 2.0, lam=0.3, L=2.5, limits="asymptotic",
                                                   fir=True, sided="upper"),
    "cusum": lambda: CusumChart(1.0, 2.0, k=0.5, h=4.0),
    "cusum-headstart-reset": lambda: CusumChart(1.0, 2.0, k=0.25, h=3.0, head_start=1.5, reset=True),
}
# The contract runs over every chart found, at its defaults, and over the variants.
FACTORIES = {
    **{f"{cls.__name__}-defaults": (lambda cls=cls: cls(1.0, 2.0)) for cls in _chart_classes()},
    **VARIANTS,
}


def test_every_chart_is_registered_has_a_spec_and_variants():
    classes = _chart_classes()
    assert set(CHARTS.values()) == set(classes)
    kinds = {TypeAdapter(ChartSpec).validate_python({"chart": kind}).build(1.0, 2.0).__class__ for kind in CHARTS}
    assert kinds == set(classes)
    for cls in classes:
        assert any(type(make()) is cls for make in VARIANTS.values()), f"{cls.__name__} has no variant"


def stream(n=400, seed=7):
    rng = np.random.default_rng(seed)
    x = 1.0 + 2.0 * rng.standard_normal(n)
    x[n // 2:] += 3.0  # a shift, so that signals (and resets) happen
    return x.tolist()


def run(chart, xs):
    return [p for p in (chart.update(x) for x in xs) if p is not None]


@pytest.mark.parametrize("name", FACTORIES)
def test_contract_state_round_trip_continues_to_the_bit(name):
    xs = stream()
    whole = run(FACTORIES[name](), xs)
    for cut in (0, 1, 7, 123, 399):
        first = FACTORIES[name]()
        head = run(first, xs[:cut])
        saved = json.loads(json.dumps(first.state()))
        restored = ControlChart.from_state(saved)
        assert type(restored) is type(first) and restored.params() == first.params()
        assert head + run(restored, xs[cut:]) == whole  # dataclass equality: every float exact


@pytest.mark.parametrize("name", FACTORIES)
def test_contract_reset_params_and_point(name):
    xs = stream()
    chart = FACTORIES[name]()
    first = run(chart, xs)
    clone = type(chart)(**chart.params())
    assert run(clone, xs) == first
    assert any(p.out_of_control for p in first)
    p = first[0]
    assert isinstance(p, PlottedPoint) and p.i == 1
    assert [q.i for q in first] == list(range(1, len(first) + 1))
    d = p.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert {"i", "x", "statistic", "cl", "ucl", "lcl", "out_of_control", "direction"} <= set(d)
    with pytest.raises(AttributeError):
        p.statistic = 0.0  # frozen


@pytest.mark.parametrize("name", FACTORIES)
def test_contract_bad_observation_is_rejected_and_leaves_the_state(name):
    chart = FACTORIES[name]()
    run(chart, stream()[:10])
    before = chart.state()
    for bad in (math.nan, math.inf, -math.inf, "x", None):
        with pytest.raises(ObservationError):
            chart.update(bad)
    assert chart.state() == before


@pytest.mark.parametrize("cls", _chart_classes())
def test_contract_sigma_must_be_positive(cls):
    for sigma in (0.0, -1.0, math.nan):
        with pytest.raises(ParameterError, match="sigma"):
            cls(0.0, sigma)
    with pytest.raises(ParameterError, match="mu0"):
        cls(math.inf, 1.0)


def test_from_state_rejects_a_foreign_state():
    s = EwmaChart(0.0, 1.0).state()
    with pytest.raises(StateError):
        CusumChart.from_state(s)
    with pytest.raises(StateError):
        ControlChart.from_state({"chart": "ewma"})
    with pytest.raises(StateError):
        EwmaChart.from_state({**s, "running": {"i": 3}})
    with pytest.raises(StateError, match="lam"):
        EwmaChart.from_state({**s, "params": {**s["params"], "lam": 7.0}})


# ---------------------------------------------------------------------------------------------
# Incremental equals batch (independent closed forms)


def test_ewma_incremental_equals_the_weighted_sum():
    lam, mu0, sigma, L = 0.2, 0.5, 1.5, 3.0
    xs = np.array(stream(200))
    points = run(EwmaChart(mu0, sigma, lam=lam, L=L), xs)
    i = np.arange(1, len(xs) + 1)
    for n in (1, 2, 10, 50, 200):
        w = lam * (1 - lam) ** (n - np.arange(1, n + 1))
        z = (1 - lam) ** n * mu0 + np.sum(w * xs[:n])
        assert close(points[n - 1].statistic, z, rtol=1e-12)
    half = L * sigma * np.sqrt(lam / (2 - lam) * (1 - (1 - lam) ** (2 * i)))
    assert close([p.ucl for p in points], mu0 + half) and close([p.lcl for p in points], mu0 - half)


@pytest.mark.parametrize("head_start", [0.0, 2.0])
def test_cusum_incremental_equals_lindley_closed_form(head_start):
    mu0, sigma, k, h = 0.5, 1.5, 0.5, 5.0
    xs = np.array(stream(300))
    points = run(CusumChart(mu0, sigma, k=k, h=h, head_start=head_start), xs)
    # C+_i = S_i - min(-c0, min_{j<=i} S_j), S_i = sum_j (x_j - mu0 - K): Lindley's recursion solved.
    c0 = head_start * sigma
    s_plus = np.cumsum(xs - mu0 - k * sigma)
    s_minus = np.cumsum(mu0 - k * sigma - xs)
    c_plus = s_plus - np.minimum(-c0, np.minimum.accumulate(s_plus))
    c_minus = s_minus - np.minimum(-c0, np.minimum.accumulate(s_minus))
    assert close([p.extra["c_plus"] for p in points], c_plus, rtol=1e-9, atol=1e-9)
    assert close([p.extra["c_minus"] for p in points], c_minus, rtol=1e-9, atol=1e-9)
    expected = (c_plus > h * sigma) | (c_minus > h * sigma)
    assert [p.out_of_control for p in points] == expected.tolist()


def test_cusum_reset_restarts_from_the_head_start():
    chart = CusumChart(0.0, 1.0, k=0.5, h=2.0, head_start=1.0, reset=True)
    p = chart.update(3.0)  # C+ = 1 + 3 - 0.5 = 3.5 > 2
    assert p.out_of_control and p.extra["c_plus"] == 3.5
    q = chart.update(0.5)  # restarted at 1.0: C+ = 1.0 + 0.5 - 0.5
    assert q.i == 2 and q.extra["c_plus"] == 1.0 and not q.out_of_control


def test_xbar_updates_once_per_subgroup_with_sigma_over_sqrt_n():
    chart = ShewhartChart(10.0, 2.0, K=3.0, subgroup=4)
    xs = [9.0, 11.0, 13.0, 12.0, 8.0, 8.0, 8.0, 8.0]
    out = [chart.update(x) for x in xs]
    assert out[:3] == [None] * 3 and out[4:7] == [None] * 3
    p, q = out[3], out[7]
    assert (p.i, p.statistic, q.i, q.statistic) == (1, 11.25, 2, 8.0)
    assert close([p.ucl, p.lcl], [13.0, 7.0])
    assert not p.out_of_control and not q.out_of_control


# ---------------------------------------------------------------------------------------------
# Run rules (Western Electric, Nelson)


def rules_fired(rules, u):
    chart = ShewhartChart(0.0, 1.0, K=3.0, rules=rules)
    return [chart.update(v).extra["rules"] for v in u]


@pytest.mark.parametrize(
    "rules, u, rule, at, direction",
    [
        ("western_electric", [0.5, 3.2], "WE1", 2, "above"),
        ("western_electric", [2.5, -0.3, 2.1], "WE2", 3, "above"),
        ("western_electric", [-1.5, -1.2, 0.3, -1.1, -1.8], "WE3", 5, "below"),
        ("western_electric", [0.2] * 8, "WE4", 8, "above"),
        ("nelson", [-0.1] * 9, "N2", 9, "below"),
        ("nelson", [-1.0, -0.6, -0.2, 0.1, 0.4, 0.8], "N3", 6, "above"),
        ("nelson", [0.5, -0.5] * 7, "N4", 14, None),
        ("nelson", [0.5, -0.5, 0.6, -0.4, 0.3, -0.2, 0.55, -0.45, 0.35, -0.25, 0.6, -0.5, 0.2,
                    -0.3, 0.1], "N7", 15, None),
        ("nelson", [1.5, -1.5, 1.2, -1.2, 1.6, -1.6, 1.3, -1.1], "N8", 8, None),
    ],
)
def test_run_rule_fires_at_the_point_that_completes_it(rules, u, rule, at, direction):
    chart = ShewhartChart(0.0, 1.0, K=3.0, rules=rules)
    points = [chart.update(v) for v in u]
    assert all(rule not in p.extra["rules"] for p in points[: at - 1])
    last = points[at - 1]
    assert rule in last.extra["rules"] and last.out_of_control
    if direction is not None:
        assert last.direction == direction


def test_run_rules_in_units_of_the_subgroup_sigma_and_quiet_in_control():
    # Zones scale with sigma/sqrt(n): means 2.5 sigma_x above the CL, twice in three.
    chart = ShewhartChart(0.0, 4.0, subgroup=4, rules="western_electric")
    pts = [chart.update(v) for v in [5.0] * 4 + [0.0] * 4 + [5.0] * 4]
    assert pts[-1].extra["rules"] == ["WE2"] and pts[-1].direction == "above"
    # 300 in-control points with Nelson's eight tests: few signals, none from test 1 beyond 3 sigma
    # absent such points.
    u = np.clip(np.random.default_rng(3).standard_normal(300), -2.9, 2.9)
    fired = [r for rs in rules_fired("nelson", u) for r in rs]
    assert "N1" not in fired and len(fired) < 20


def test_rules_by_name_and_unknown_rules():
    chart = ShewhartChart(0.0, 1.0, rules=["WE2", "N3"])
    assert chart.rules == ("WE2", "N3") and chart.params()["rules"] == ["WE2", "N3"]
    with pytest.raises(ParameterError, match="rules"):
        ShewhartChart(0.0, 1.0, rules="westinghouse")
    with pytest.raises(ParameterError, match="rules"):
        ShewhartChart(0.0, 1.0, rules=["WE9"])


# ---------------------------------------------------------------------------------------------
# EWMA limits: properties


@given(lam=st.floats(0.01, 1.0), L=st.floats(0.5, 4.0), sigma=st.floats(1e-3, 1e3))
def test_ewma_exact_limits_grow_monotonically_to_the_asymptotic_ones(lam, L, sigma):
    exact = EwmaChart(0.0, sigma, lam=lam, L=L, limits="exact")
    asym = EwmaChart(0.0, sigma, lam=lam, L=L, limits="asymptotic")
    i = [1, 2, 3, 5, 10, 20, 50, 100, 1000, 10_000]
    w = [exact.half_width(j) for j in i]
    w_inf = asym.half_width(1)
    assert all(a <= b for a, b in zip(w, w[1:]))
    assert w[-1] <= w_inf * (1 + 1e-15) and math.isclose(w[-1], w_inf, rel_tol=1e-9)
    assert math.isclose(w[0], L * sigma * lam, rel_tol=1e-12)  # sigma_z1 = lam * sigma


def test_ewma_with_lambda_one_is_the_shewhart_chart():
    xs = stream(100)
    e = run(EwmaChart(1.0, 2.0, lam=1.0, L=3.0), xs)
    s = run(ShewhartChart(1.0, 2.0, K=3.0), xs)
    assert [p.statistic for p in e] == [p.statistic for p in s]
    assert close([p.ucl for p in e], [p.ucl for p in s], rtol=1e-15)
    assert [p.out_of_control for p in e] == [p.out_of_control for p in s]


def test_ewma_fir_narrows_the_start_and_fades_by_point_20():
    assert math.isclose(ewma_fir_factor(1, 0.5), 0.5)
    assert math.isclose(ewma_fir_factor(20, 0.5), 0.99)
    fir = EwmaChart(0.0, 1.0, lam=0.2, L=3.0, fir=True)
    plain = EwmaChart(0.0, 1.0, lam=0.2, L=3.0)
    ratios = [fir.half_width(i) / plain.half_width(i) for i in range(1, 60)]
    assert all(a < b for a, b in zip(ratios, ratios[1:])) and ratios[-1] > 0.9999


def test_upper_one_sided_charts_ignore_the_lower_side():
    e = EwmaChart(0.0, 1.0, lam=0.5, L=2.0, sided="upper")
    c = CusumChart(0.0, 1.0, k=0.5, h=2.0, sided="upper")
    pe = [e.update(-5.0) for _ in range(5)]
    pc = [c.update(-5.0) for _ in range(5)]
    assert not any(p.out_of_control for p in pe + pc)
    assert all(p.lcl is None for p in pe + pc) and pc[-1].extra["c_minus"] == 22.5


@pytest.mark.parametrize(
    "cls, kwargs, name",
    [
        (EwmaChart, {"lam": 0.0}, "lam"),
        (EwmaChart, {"lam": 1.5}, "lam"),
        (EwmaChart, {"L": 0.0}, "L"),
        (EwmaChart, {"limits": "wide"}, "limits"),
        (ShewhartChart, {"K": -3.0}, "K"),
        (ShewhartChart, {"subgroup": 0}, "subgroup"),
        (CusumChart, {"h": 0.0}, "h"),
        (CusumChart, {"k": -0.1}, "k"),
        (CusumChart, {"head_start": 5.0}, "head_start"),
        (CusumChart, {"sided": "lower"}, "sided"),
        (EwmaChart, {"lam": "fast"}, "lam"),
        (CusumChart, {"k": None}, "k"),
    ],
)
def test_bad_parameters_name_the_parameter(cls, kwargs, name):
    with pytest.raises(ParameterError, match=rf"^{name} "):
        cls(0.0, 1.0, **kwargs)


# ---------------------------------------------------------------------------------------------
# Configuration


def test_chart_spec_parses_builds_and_validates():
    adapter = TypeAdapter(list[ChartSpec])
    specs = adapter.validate_json(
        '[{"chart": "shewhart", "K": 3}, {"chart": "ewma", "lam": 0.2, "L": 3},'
        ' {"chart": "cusum", "h": 4, "head_start": 2}]')
    charts = [s.build(0.07839, 0.002845) for s in specs]
    assert [type(c) for c in charts] == [ShewhartChart, EwmaChart, CusumChart]
    assert charts[1].limits == "exact" and charts[2].head_start == 2.0
    assert json.loads(adapter.dump_json(specs)) == [s.model_dump() for s in specs]
    with pytest.raises(ValidationError, match="lam must be in"):
        adapter.validate_python([{"chart": "ewma", "lam": 1.2}])
    with pytest.raises(ValidationError):
        adapter.validate_python([{"chart": "ewma", "lambda": 0.2}])  # unknown field


def test_chart_from_spec():
    c = chart_from_spec("ewma", 0.078, 0.0028, lam=0.2, L=3.0)
    assert isinstance(c, EwmaChart) and c.lam == 0.2 and c.mu0 == 0.078
    with pytest.raises(ParameterError, match="chart must be one of"):
        chart_from_spec("xbar", 0.0, 1.0)
    with pytest.raises(ParameterError, match="ewma chart"):
        chart_from_spec("ewma", 0.0, 1.0, h=5.0)


@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=60),
       st.integers(0, 60), st.sampled_from(sorted(FACTORIES)))
def test_state_round_trip_property(xs, cut, name):
    cut = min(cut, len(xs))
    whole = run(FACTORIES[name](), xs)
    first = FACTORIES[name]()
    head = run(first, xs[:cut])
    restored = ControlChart.from_state(json.loads(json.dumps(first.state())))
    assert head + run(restored, xs[cut:]) == whole


@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=1, max_size=50),
       st.floats(0.01, 1.0), st.floats(-1e3, 1e3))
def test_ewma_is_a_convex_combination_and_cusum_sums_are_non_negative(xs, lam, mu0):
    ewma = run(EwmaChart(mu0, 1.0, lam=lam), xs)
    lo, hi = min(mu0, *xs), max(mu0, *xs)
    slack = 1e-9 * max(1.0, abs(lo), abs(hi))
    assert all(lo - slack <= p.statistic <= hi + slack for p in ewma)
    cusum = run(CusumChart(mu0, 1.0, k=0.5, h=5.0), xs)
    assert all(p.extra["c_plus"] >= 0 and p.extra["c_minus"] >= 0 for p in cusum)
    # With k >= 0 an observation cannot push both sums up: x - mu0 - K > 0 excludes mu0 - K - x > 0.
    sums = [(0.0, 0.0)] + [(p.extra["c_plus"], p.extra["c_minus"]) for p in cusum]
    assert not any(b[0] > a[0] and b[1] > a[1] for a, b in zip(sums, sums[1:]))


def test_docstring_examples():
    import doctest

    import diagnostics.arl
    import diagnostics.baseline
    import diagnostics.charts

    for module in (diagnostics.charts, diagnostics.baseline, diagnostics.arl):
        result = doctest.testmod(module)
        assert result.attempted > 0 and result.failed == 0, module.__name__


def test_golden_detection_on_a_seeded_stream_with_known_onset():
    # N(0, 1) for 200 points, then a 1-sigma shift (seed 2026). A regression summary: the false
    # alarms before the onset and the first signal after it, per chart.
    rng = np.random.default_rng(2026)
    x = rng.standard_normal(400)
    x[200:] += 1.0
    golden = {
        "shewhart": ([50, 189], 235),
        "western_electric": ([49, 50, 51, 134, 189], 204),
        "ewma": ([50, 51, 52], 208),
        "cusum": ([50, 51, 52, 53, 54], 208),
    }
    charts = {
        "shewhart": ShewhartChart(0.0, 1.0),
        "western_electric": ShewhartChart(0.0, 1.0, rules="western_electric"),
        "ewma": EwmaChart(0.0, 1.0, lam=0.2, L=3.0),
        "cusum": CusumChart(0.0, 1.0, k=0.5, h=5.0),
    }
    for name, chart in charts.items():
        signals = [p.i for p in run(chart, x.tolist()) if p.out_of_control]
        before = [i for i in signals if i <= 200][:5]
        after = next(i for i in signals if i > 200)
        assert (before, after) == golden[name], name
