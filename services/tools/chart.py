"""Run a control chart over numbers read from stdin, one number per line (blank lines skipped).

The centre and sigma come from --mu0/--sigma, from a saved baseline (--baseline FILE), or from
a Phase I design on the first N numbers (--phase1 N; those N are charted too). All input is read
and checked first: a line that is not a finite number is reported with its line number (exit 2).

With --json, one JSON object per plotted point: i (1-based), x, statistic, cl, ucl, lcl
(null for an upper one-sided chart), out_of_control, direction ("above", "below" or null), and
for CUSUM c_plus, c_minus, n_plus, n_minus, for Shewhart with --rules the names of the rules
that fired. Without --json, a table.

examples:
  printf '9.45\\n7.99\\n9.29\\n11.66\\n' | gearmon chart --chart cusum --mu0 10 --sigma 1 --json
  gearmon chart --chart ewma --phase1 30 --lam 0.2 --L 3 < std_values.txt
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from typing import Any, Iterable

from services.errors import UsageError

CHART_NAMES = ("shewhart", "ewma", "cusum")

# chart parameter -> (flag, the charts it applies to)
_FLAGS: dict[str, tuple[str, tuple[str, ...]]] = {
    "K": ("--L", ("shewhart",)),
    "L": ("--L", ("ewma",)),
    "lam": ("--lam", ("ewma",)),
    "limits": ("--limits", ("ewma",)),
    "fir": ("--fir", ("ewma",)),
    "k": ("--k", ("cusum",)),
    "h": ("--h", ("cusum",)),
    "head_start": ("--head-start", ("cusum",)),
    "reset": ("--reset", ("cusum",)),
    "subgroup": ("--subgroup", ("shewhart",)),
    "rules": ("--rules", ("shewhart",)),
    "sided": ("--sided", ("ewma", "cusum")),
}
_FLAG_OF = {"mu0": "--mu0", "sigma": "--sigma", **{p: f for p, (f, _) in _FLAGS.items()}}


def add_chart_arguments(parser: argparse.ArgumentParser, *, online: bool) -> None:
    """The chart choice and its parameters (shared by `gearmon chart` and `gearmon arl`)."""
    g = parser.add_argument_group("chart")
    g.add_argument("--chart", required=True, choices=CHART_NAMES, help="which control chart")
    g.add_argument("--L", "--K", dest="L", type=float, metavar="X",
                   help="limit width in sigma: EWMA L (Eq 17) or Shewhart K (Eq 14); default 3")
    g.add_argument("--lam", type=float, metavar="X", help="EWMA smoothing constant in (0, 1]; default 0.2")
    g.add_argument("--limits", choices=("exact", "asymptotic"),
                   help="EWMA limits: exact time-varying (Eq 17-19, default) or asymptotic")
    g.add_argument("--fir", action="store_true", default=None,
                   help="EWMA fast initial response (Steiner 1999): narrowed limits at start-up")
    g.add_argument("--k", type=float, metavar="X", help="CUSUM reference value in sigma; default 0.5")
    g.add_argument("--h", type=float, metavar="X", help="CUSUM decision interval in sigma; default 5")
    g.add_argument("--head-start", type=float, metavar="X",
                   help="CUSUM head start in sigma, in [0, h) (Lucas & Crosier FIR); default 0")
    g.add_argument("--sided", choices=("two", "upper"),
                   help="two-sided (default) or upper one-sided (EWMA, CUSUM"
                        + (")" if online else ", Shewhart)"))
    g.add_argument("--subgroup", type=int, metavar="N",
                   help="Shewhart X-bar subgroup size (consecutive numbers); default 1")
    if online:
        g.add_argument("--reset", action="store_true", default=None,
                       help="CUSUM: restart both sums from the head start after a signal")
        g.add_argument("--rules", choices=("western_electric", "nelson"),
                       help="Shewhart run rules (the rules that fired are reported)")


def chart_params(args: argparse.Namespace) -> dict[str, Any]:
    """The chart parameters given on the command line; a flag for another chart is an error."""
    params = {}
    for name, (flag, charts) in _FLAGS.items():
        value = getattr(args, "L" if name == "K" else name, None)
        if value is None:
            continue
        if args.chart not in charts:
            if name in ("K", "L") and args.chart in ("shewhart", "ewma"):
                continue  # --L is K for one and L for the other; the matching entry takes it
            raise UsageError(f"{flag} does not apply to the {args.chart} chart")
        params[name] = value
    return params


def usage_from(exc: ValueError) -> UsageError:
    """A parameter error with the parameter's name replaced by its command-line flag."""
    msg = str(exc)
    m = re.match(r"^(\w+) ", msg)
    if m and m.group(1) in _FLAG_OF:
        msg = _FLAG_OF[m.group(1)] + msg[len(m.group(1)):]
    return UsageError(msg)


def configure(parser: argparse.ArgumentParser) -> None:
    add_chart_arguments(parser, online=True)
    d = parser.add_argument_group("design (one of)")
    d.add_argument("--mu0", type=float, metavar="M", help="centre line (with --sigma)")
    d.add_argument("--sigma", type=float, metavar="S", help="process sigma, > 0 (with --mu0)")
    d.add_argument("--phase1", type=int, metavar="N",
                   help="estimate mu0 and sigma from the first N numbers (which are charted too)")
    d.add_argument("--baseline", metavar="FILE", help="a saved baseline JSON file (its primary feature)")
    d.add_argument("--sigma-estimator", choices=("sd", "moving-range"), default="sd",
                   help="with --phase1: sample SD (n - 1, default) or mean moving range / d2")
    d.add_argument("--save-baseline", metavar="FILE", help="with --phase1: write the baseline JSON here")
    parser.add_argument("--json", action="store_true", help="one JSON object per point instead of a table")


def read_numbers(lines: Iterable[str]) -> list[float]:
    """The numbers of the non-blank lines; a bad line is a UsageError naming its line number."""
    values = []
    for number, line in enumerate(lines, start=1):
        text = line.strip()
        if not text:
            continue
        try:
            v = float(text)
        except ValueError:
            raise UsageError(f"stdin line {number}: {text[:40]!r} is not a number") from None
        if v != v or v in (float("inf"), float("-inf")):
            raise UsageError(f"stdin line {number}: {text[:40]!r} is not a finite number")
        values.append(v)
    return values


def _design(args: argparse.Namespace, values: list[float]):
    from diagnostics.baseline import Baseline, design_baseline
    from diagnostics.errors import DiagnosticsError

    given = [args.mu0 is not None or args.sigma is not None, args.phase1 is not None,
             args.baseline is not None]
    if sum(given) != 1:
        raise UsageError("give exactly one of --mu0/--sigma, --phase1 N or --baseline FILE")
    if args.save_baseline and args.phase1 is None:
        raise UsageError("--save-baseline needs --phase1")
    if args.phase1 is not None:
        n = args.phase1
        if n < 2:
            raise UsageError(f"--phase1 must be at least 2, got {n}")
        if n > len(values):
            raise UsageError(f"--phase1 {n} is larger than the data ({len(values)} numbers on stdin)")
        try:
            baseline = design_baseline(values[:n], feature="value", estimator=args.sigma_estimator)
        except DiagnosticsError as exc:
            raise UsageError(f"--phase1: {exc}") from None
        if args.save_baseline:
            try:
                with open(args.save_baseline, "w") as f:
                    f.write(baseline.model_dump_json(indent=2))
            except OSError as exc:
                raise UsageError(f"--save-baseline: cannot write {args.save_baseline}: {exc.strerror}") from None
        return baseline.mu0, baseline.sigma
    if args.baseline is not None:
        try:
            with open(args.baseline) as f:
                baseline = Baseline.model_validate_json(f.read())
        except OSError as exc:
            raise UsageError(f"--baseline: cannot read {args.baseline}: {exc.strerror}") from None
        except ValueError as exc:
            first = str(exc).splitlines()[0]
            raise UsageError(f"--baseline: {args.baseline} is not a baseline JSON file ({first})") from None
        return baseline.mu0, baseline.sigma
    if args.mu0 is None or args.sigma is None:
        raise UsageError("--mu0 and --sigma go together")
    return args.mu0, args.sigma


def _table_row(p, cusum: bool) -> str:
    lcl = "" if p.lcl is None else f"{p.lcl:.6g}"
    signal = f"OUT {p.direction or ''}".rstrip() if p.out_of_control else ""
    row = f"{p.i:>6}  {p.x:>12.6g}  {p.statistic:>12.6g}  {lcl:>12}  {p.cl:>12.6g}  {p.ucl:>12.6g}"
    if cusum:
        row += f"  {p.extra['c_plus']:>10.4g}  {p.extra['c_minus']:>10.4g}"
    if p.extra.get("rules"):
        signal += " " + ",".join(p.extra["rules"])
    return (row + f"  {signal}").rstrip()


def main(chart_name: str, mu0: float, sigma: float, params: dict[str, Any], values: list[float],
         as_json: bool, out=None) -> int:
    """Chart ``values`` and write one line per point to ``out`` (default: stdout)."""
    from diagnostics.charts import chart_from_spec

    out = sys.stdout if out is None else out
    try:
        chart = chart_from_spec(chart_name, mu0, sigma, **params)
    except ValueError as exc:
        raise usage_from(exc) from None
    cusum = chart_name == "cusum"
    if not as_json:
        settings = ", ".join(f"{k}={v}" for k, v in chart.params().items())
        out.write(f"# {chart_name} chart: {settings}\n")
        head = f"{'i':>6}  {'x':>12}  {'statistic':>12}  {'lcl':>12}  {'cl':>12}  {'ucl':>12}"
        out.write(head + (f"  {'C+':>10}  {'C-':>10}" if cusum else "") + "  signal\n")
    for x in values:
        p = chart.update(x)
        if p is None:
            continue
        out.write((json.dumps(p.to_dict()) if as_json else _table_row(p, cusum)) + "\n")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.subgroup is not None and args.subgroup < 1:
        raise UsageError(f"--subgroup must be at least 1, got {args.subgroup}")
    params = chart_params(args)
    values = read_numbers(sys.stdin)
    mu0, sigma = _design(args, values)
    return main(args.chart, mu0, sigma, params, values, args.json)
