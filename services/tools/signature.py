"""Write the crack-signature detector preset straight from the model, without running the study.

The signature is the model's TSA change per unit crack fraction (the 1 % crack's clean response minus
the healthy one, on the tooth meshing at the tach pulse), the same values `gearmon study` computes;
the charts are one Shewhart chart per tooth designed so the bank of 14 has the in-control ARL --arl0.

    gearmon signature --out crack-signature.json
    gearmon monitor --detector crack-signature.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from services.errors import UsageError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, metavar="FILE.json",
                        help="the preset file to write (schemas/json/detector.schema.json)")
    parser.add_argument("--arl0", type=float, default=10_000.0, metavar="WINDOWS",
                        help="in-control ARL of the whole bank of per-tooth charts, in windows (default 10000, "
                        "the study's; at 11 windows/s that is 4 false alarms an hour: 28512000 is one a month)")
    parser.add_argument("--learn", type=int, default=300, metavar="N",
                        help="phase I windows the monitor learns the baseline on (default 300, 27 s)")


def main(out: Path, arl0: float, learn: int) -> Path:
    from study import detectors

    preset = detectors.crack_signature_preset(
        detectors.model_signature(), arl0, learn,
        measured={"source": "gearmon signature (no measurement: see gearmon study and docs/study.md)"})
    return detectors.write({out.name: preset}, out.parent)[0]


def run(args: argparse.Namespace) -> int:
    if not args.arl0 > 1:
        raise UsageError(f"--arl0 must be greater than 1 window, got {args.arl0:g}")
    if args.learn < 2:
        raise UsageError(f"--learn must be at least 2 windows, got {args.learn}")
    if args.out.is_dir():
        raise UsageError(f"--out {args.out} is a directory; give a file name")
    if not args.out.parent.is_dir():
        raise UsageError(f"--out {args.out}: directory {args.out.parent} does not exist")
    path = main(args.out, args.arl0, args.learn)
    print(f"detector preset: {path} (gearmon monitor --detector {path})")
    return 0
