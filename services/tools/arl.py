"""Average run length of a control chart for a standardized normal process whose mean shifts by
--shift D sigma (D = 0: the in-control ARL0), or, with --target-arl0 A, the limit (Shewhart K,
EWMA L, CUSUM h) that gives ARL0 = A.

Methods: Shewhart in closed form; EWMA and CUSUM by their integral equations on Gauss-Legendre
nodes (EWMA exact limits: the time-varying limits carried step by step until they converge);
--monte-carlo RUNS adds a simulation with the chart itself and its 95 % confidence interval.

JSON (--json): {"chart", "arl", "arl0", "shift", "sided", "method", "parameters": {...}} and,
with --target-arl0, "target_arl0" and "solved": {"L" | "h" | "K": value}; with --monte-carlo,
"monte_carlo": {"arl", "std_error", "ci95": [low, high], "runs", "seed"}.

examples:
  gearmon arl --chart ewma --lam 0.1 --L 2.814 --limits asymptotic --json   # ARL0 ~ 500
  gearmon arl --chart cusum --k 0.5 --h 5 --shift 1 --json                  # ~ 10.4
  gearmon arl --chart ewma --lam 0.2 --target-arl0 370.4 --json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from services.errors import UsageError
from services.tools.chart import add_chart_arguments, chart_params, usage_from

_LIMIT_FLAG = {"shewhart": "--L", "ewma": "--L", "cusum": "--h"}
_DEFAULTS = {
    "shewhart": {"K": 3.0, "subgroup": 1, "sided": "two"},
    "ewma": {"lam": 0.2, "L": 3.0, "limits": "exact", "fir": False, "sided": "two"},
    "cusum": {"k": 0.5, "h": 5.0, "head_start": 0.0, "sided": "two"},
}
_METHOD = {
    "shewhart": "closed form 1/P(point beyond the limits)",
    "ewma": "integral equation (Crowder 1987), Nystrom on Gauss-Legendre nodes",
    "cusum": "integral equation of the one-sided CUSUM, Nystrom on Gauss-Legendre nodes; "
             "two-sided by 1/ARL = 1/ARL+ + 1/ARL- (Lucas & Crosier 1982)",
}


def configure(parser: argparse.ArgumentParser) -> None:
    add_chart_arguments(parser, online=False)
    parser.add_argument("--shift", type=float, default=0.0, metavar="D",
                        help="mean shift in sigma, from the first point on (default 0: in control)")
    parser.add_argument("--target-arl0", type=float, metavar="A",
                        help="solve for the limit (--L, or --h for CUSUM) that gives ARL0 = A")
    parser.add_argument("--monte-carlo", type=int, metavar="RUNS",
                        help="also simulate RUNS runs of the chart (95 %% confidence interval)")
    parser.add_argument("--seed", type=int, default=0, help="seed of --monte-carlo (default 0)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def main(chart: str, params: dict[str, Any], shift: float = 0.0, target_arl0: float | None = None,
         monte_carlo: int | None = None, seed: int = 0) -> dict[str, Any]:
    """The ARL report (what --json prints) for the chart with these parameters."""
    from diagnostics.arl import average_run_length, monte_carlo_arl, solve_limit
    from diagnostics.charts import chart_from_spec

    p = {**_DEFAULTS[chart], **params}
    report: dict[str, Any] = {"chart": chart}
    try:
        if target_arl0 is not None:
            name, value = solve_limit(chart, target_arl0, **p)
            p[name] = value
            report["target_arl0"] = target_arl0
            report["solved"] = {name: value}
        arl = average_run_length(chart, shift, **p)
        arl0 = arl if shift == 0.0 else average_run_length(chart, 0.0, **p)
    except ValueError as exc:
        raise usage_from(exc) from None
    except RuntimeError as exc:  # a target no limit in range reaches
        raise UsageError(f"--target-arl0: {exc}") from None
    method = _METHOD[chart]
    if chart == "ewma":
        method += "; exact time-varying limits" if p["limits"] == "exact" else "; asymptotic limits"
    report.update(arl=arl, arl0=arl0, shift=shift, sided=p["sided"], method=method, parameters=p)
    if monte_carlo is not None:
        if monte_carlo < 2:
            raise UsageError(f"--monte-carlo must be at least 2 runs, got {monte_carlo}")
        if chart == "shewhart" and p["sided"] != "two":
            raise UsageError("--monte-carlo simulates the two-sided Shewhart chart only")
        chart_kwargs = {k: v for k, v in p.items() if not (chart == "shewhart" and k == "sided")}
        mc = monte_carlo_arl(lambda: chart_from_spec(chart, 0.0, 1.0, **chart_kwargs), shift,
                             runs=monte_carlo, seed=seed)
        report["monte_carlo"] = {"arl": mc.arl, "std_error": mc.std_error,
                                 "ci95": [mc.ci_low, mc.ci_high], "runs": mc.runs,
                                 "censored": mc.censored, "seed": seed}
    return report


def run(args: argparse.Namespace) -> int:
    if args.target_arl0 is not None:
        limit = "h" if args.chart == "cusum" else "L"
        if getattr(args, limit) is not None:
            raise UsageError(f"give {_LIMIT_FLAG[args.chart]} or --target-arl0, not both")
        if not (math.isfinite(args.target_arl0) and args.target_arl0 > 1):
            raise UsageError(f"--target-arl0 must be a number > 1, got {args.target_arl0}")
    if not math.isfinite(args.shift):
        raise UsageError(f"--shift must be a finite number, got {args.shift}")
    if args.subgroup is not None and args.subgroup < 1:
        raise UsageError(f"--subgroup must be at least 1, got {args.subgroup}")
    sided = args.sided
    if args.chart == "shewhart":
        args.sided = None  # the online Shewhart chart is two-sided; its ARL may be one-sided
    params = chart_params(args)
    if args.chart == "shewhart" and sided is not None:
        params["sided"] = sided
    report = main(args.chart, params, args.shift, args.target_arl0, args.monte_carlo, args.seed)
    if args.json:
        print(json.dumps(report))
        return 0
    out = sys.stdout
    settings = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                         for k, v in report["parameters"].items())
    out.write(f"{args.chart} chart ({settings})\n")
    if "solved" in report:
        (name, value), = report["solved"].items()
        out.write(f"  {name} for ARL0 = {report['target_arl0']:g}: {value:.6g}\n")
    out.write(f"  ARL at shift {report['shift']:g} sigma: {report['arl']:.6g}\n")
    if report["shift"] != 0.0:
        out.write(f"  ARL0 (in control): {report['arl0']:.6g}\n")
    if "monte_carlo" in report:
        mc = report["monte_carlo"]
        out.write(f"  Monte Carlo ({mc['runs']} runs): {mc['arl']:.6g} "
                  f"[{mc['ci95'][0]:.6g}, {mc['ci95'][1]:.6g}] 95 %\n")
    out.write(f"  method: {report['method']}\n")
    return 0
