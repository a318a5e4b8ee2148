"""Print the gear model's parameters: value, unit and register status (given, derived, assumed,
assumed (calibrated)) with the note that justifies each. Derived quantities the model uses
(direction cosines, mean radii, mesh frequency, ...) are listed after the fields.

JSON (--json): an object mapping each name to {"value", "unit", "status", "note"}.
"""

from __future__ import annotations

import argparse
import json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the register as one JSON object")


def run(args: argparse.Namespace) -> int:
    from gearmodel.parameters import GearParameters

    entries = GearParameters().register()
    if args.json:
        print(json.dumps({e.name: e.as_dict() for e in entries}, indent=2))
        return 0
    width = max(len(e.name) for e in entries)
    for e in entries:
        value = f"{e.value:.6g}" if isinstance(e.value, float) else str(e.value)
        print(f"{e.name:<{width}}  {value:>12} {e.unit:<13} {e.status}")
    print("\n`gearmon params --json` adds the note on each entry; docs/model.md has the register.")
    return 0
