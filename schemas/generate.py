"""Write the JSON Schema of every message to schemas/json/<name>.schema.json.

    python -m schemas.generate          # rewrite the files (and docs/formats.md, the reference)
    python -m schemas.generate --check  # exit 1 if a checked-in file drifted from the models
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from schemas import keys
from schemas.accel_chunk import HEADER_DTYPE
from schemas.messages import MESSAGES

JSON_DIR = Path(__file__).with_name("json")
# The generated reference of every format (in a source tree; an installed package has no docs/).
REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "formats.md"
DIALECT = "https://json-schema.org/draft/2020-12/schema"

# Where each message travels; recorded in the schema so a reader needs nothing else.
KEYS = {
    "accel_chunk": keys.accel("<gearbox>"),
    "tach": keys.tach("<gearbox>"),
    "feature_sample": keys.feature("<gearbox>"),
    "chart_point": keys.chart("<gearbox>", "<chart>"),
    "alarm": keys.alarm("<gearbox>"),
    "node_status": keys.status("<gearbox>"),
    "monitor_state": keys.state("<gearbox>") + " (queryable) and <state-dir>/<gearbox>.state.json",
    "source": keys.source("<gearbox>") + " (queryable) and the recording's gearmon.source/<gearbox> metadata",
    "detector": "a file: gearmon monitor/analyze/up --detector FILE.json (written by gearmon study and gearmon signature)",
}


def _extra_models() -> dict[str, type]:
    """File formats defined by the pure core (the baseline file), when that core provides them."""
    try:
        from diagnostics.baseline import Baseline
        from schemas.detector import DetectorPreset
    except ImportError:
        return {}
    return {"baseline": Baseline, "detector": DetectorPreset}


def _feature_properties() -> dict[str, dict]:
    """The scalar features a monitor may publish, each a field of ``FeatureSample.values``, so that
    a plotting tool offers ``values.std`` and the like (the per-tooth families, ``<family>.<tooth>``,
    stay under additionalProperties: their names are not plain field names)."""
    try:
        from diagnostics.features import FEATURES
        from diagnostics.indicators import GEAR_INDICATORS
    except ImportError:
        return {}
    return {
        name: {"type": "number", "description": ((function.__doc__ or name).strip().splitlines() or [name])[0]}
        for name, function in {**FEATURES, **GEAR_INDICATORS}.items()
    }


def one_type_per_field(schema: dict) -> dict:
    """Rewrite a message's schema, in place, so that every field has one JSON type.

    pydantic writes a field that may be None as ``anyOf [T, {"type": "null"}]``; the messages leave
    such a field out when it is None (schemas.messages.Message.model_dump_json), so it becomes T and
    is no longer required. An object without ``properties`` gets an empty one (older schema parsers
    iterate it unconditionally). The JSON stays valid against the schema, and a parser that maps each
    field to one type (Foxglove's and Lichtblick's, docs/ecosystem.md) takes every field."""
    if schema.get("type") != "object":
        return schema
    properties = schema.setdefault("properties", {})
    required = schema.get("required", [])
    for name, field in properties.items():
        alternatives = field.get("anyOf")
        if isinstance(alternatives, list) and {"type": "null"} in alternatives:
            rest = [a for a in alternatives if a != {"type": "null"}]
            if len(rest) == 1:
                del field["anyOf"]
                field.update(rest[0])
                if "default" in field and field["default"] is None:
                    del field["default"]
                if name in required:
                    required.remove(name)
        one_type_per_field(field)
        if field.get("type") == "array" and isinstance(field.get("items"), dict):
            one_type_per_field(field["items"])
    if "required" in schema and not required:
        del schema["required"]
    return schema


def inline_refs(schema: dict) -> dict:
    """Put each ``$ref`` to the schema's ``$defs`` in place (a nested model, e.g. NodeStatus.group),
    the field's own keys (its description) kept, and drop ``$defs``: the plotting tools' schema
    parsers read no references (docs/ecosystem.md)."""
    defs = schema.pop("$defs", {})

    def resolve(node):
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                node = {**resolve(defs[ref.removeprefix("#/$defs/")]),
                        **{k: v for k, v in node.items() if k != "$ref"}}
            return {k: resolve(v) for k, v in node.items()}
        if isinstance(node, list):
            return [resolve(v) for v in node]
        return node

    return resolve(schema)


def schemas() -> dict[str, dict]:
    out = {}
    for name, model in {**MESSAGES, **_extra_models()}.items():
        schema = {"$schema": DIALECT, **model.model_json_schema(mode="serialization")}
        if name == "feature_sample":
            schema["properties"]["values"]["properties"] = _feature_properties()
        if name in MESSAGES:
            schema = inline_refs(schema)
            one_type_per_field(schema)
        if name in KEYS:
            schema["x-gearmon-key"] = KEYS[name]
        if name == "accel_chunk":
            schema["x-gearmon-encoding"] = {
                "description": "On the wire this message is binary, not JSON: see schemas/accel_chunk.md. "
                "This schema describes the decoded header fields and samples.",
                "header": [[field, HEADER_DTYPE.fields[field][0].str, HEADER_DTYPE.fields[field][1]] for field in HEADER_DTYPE.names],
                "header_size": HEADER_DTYPE.itemsize,
                "samples": "<f4",
            }
        out[name] = schema
    return out


def render(schema: dict) -> str:
    return json.dumps(schema, indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="report drift instead of writing")
    args = parser.parse_args(argv)
    drift = []
    JSON_DIR.mkdir(exist_ok=True)
    generated = schemas()
    outputs = [(JSON_DIR / f"{name}.schema.json", render(schema)) for name, schema in generated.items()]
    if REFERENCE.parent.is_dir():
        from schemas.reference import render_reference

        outputs.append((REFERENCE, render_reference(generated)))
    for path, text in outputs:
        if args.check:
            if not path.exists() or path.read_text() != text:
                drift.append(path.name)
        else:
            path.write_text(text)
    if drift:
        sys.stderr.write(f"schemas drifted from the models: {', '.join(drift)} (run python -m schemas.generate)\n")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
