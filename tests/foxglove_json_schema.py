# This file follows the behaviour of parseJsonSchema in lichtblick-suite/lichtblick
# (packages/mcap-support/src/parseJsonSchema.ts, as of August 2026), the parser Lichtblick and
# Foxglove run on the schema of every MCAP channel with the "json" message encoding. That parser is
# licensed under the Mozilla Public License 2.0, and so is this file: a copy of the MPL is at
# http://mozilla.org/MPL/2.0/.
"""The JSON Schema parser of Foxglove and Lichtblick, rule for rule, in Python.

``parse_json_schema(schema, root_name)`` returns the datatypes the viewer builds (type name ->
list of field definitions) or raises :class:`SchemaRejected` with the message the viewer shows.
What it accepts, it can decode and plot; what it rejects, the viewer cannot open at all. The rules:

- every (sub)schema that is walked must have ``"type": "object"``; its ``properties`` are walked
  in order (a missing ``properties`` is no fields: ``strict_properties=True`` keeps the rule of
  the releases before November 2023, which fail on it);
- a property with ``oneOf`` must have only numeric ``const`` alternatives (an enum of constants);
- otherwise its ``type`` must be a single string: boolean, string (``contentEncoding`` none or
  base64), number, integer (uint32 with a minimum or exclusiveMinimum >= 0, else int32), object
  (walked), or array whose ``items`` has one of those types; ``null``, a list of types, or no type
  (``anyOf``, ``$ref``) is rejected.
"""

from __future__ import annotations


class SchemaRejected(ValueError):
    """The viewer refuses the channel's schema; the message is the one it shows."""


def _json(value) -> str:
    import json

    return "undefined" if value is _MISSING else json.dumps(value, separators=(",", ":"))


_MISSING = object()


def _integer_type(schema: dict) -> str:
    for bound in ("minimum", "exclusiveMinimum"):
        value = schema.get(bound)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value >= 0:
            return "uint32"
    return "int32"


def parse_json_schema(schema: dict, root_name: str, *, strict_properties: bool = False) -> dict[str, list[dict]]:
    datatypes: dict[str, list[dict]] = {}

    def walk(node: dict, type_name: str, key_path: list[str]) -> None:
        fields: list[dict] = []
        kind = node.get("type", _MISSING)
        if kind != "object":
            raise SchemaRejected(f'Expected "type": "object" for schema {type_name}, got {_json(kind)}')
        properties = node.get("properties", _MISSING)
        if properties is _MISSING:
            if strict_properties:
                raise SchemaRejected("TypeError: Cannot convert undefined or null to object")
            properties = {}
        for name, field in properties.items():
            path = ".".join([*key_path, name])
            one_of = field.get("oneOf")
            if isinstance(one_of, list):
                if all(isinstance(a.get("const"), (int, float)) and not isinstance(a.get("const"), bool) for a in one_of):
                    fields += [{"name": a.get("title"), "type": "uint32", "isConstant": True, "value": a["const"]} for a in one_of]
                    fields.append({"name": name, "type": "uint32"})
                    continue
                raise SchemaRejected(f"Unsupported type for {path}: oneOf alternatives must have number values")
            kind = field.get("type", _MISSING)
            if kind == "boolean":
                fields.append({"name": name, "type": "bool"})
            elif kind == "string":
                encoding = field.get("contentEncoding", _MISSING)
                if encoding is _MISSING:
                    fields.append({"name": name, "type": "string"})
                elif encoding == "base64":
                    fields.append({"name": name, "type": "uint8", "isArray": True})
                else:
                    raise SchemaRejected(f"Unsupported contentEncoding {_json(encoding)} in {path}")
            elif kind == "number":
                fields.append({"name": name, "type": "float64"})
            elif kind == "integer":
                fields.append({"name": name, "type": _integer_type(field)})
            elif kind == "object":
                nested = f"{type_name}.{name}"
                walk(field, nested, [*key_path, name])
                fields.append({"name": name, "type": nested, "isComplex": True})
            elif kind == "array":
                items = field.get("items")
                if not isinstance(items, dict):
                    raise SchemaRejected(f"TypeError: Cannot read properties of undefined (reading 'type') at {path}")
                item_kind = items.get("type", _MISSING)
                if item_kind == "boolean":
                    fields.append({"name": name, "type": "bool", "isArray": True})
                elif item_kind == "string":
                    if "contentEncoding" in items:
                        raise SchemaRejected(
                            f"Unsupported contentEncoding {_json(items['contentEncoding'])} for array item {path}"
                        )
                    fields.append({"name": name, "type": "string", "isArray": True})
                elif item_kind == "number":
                    fields.append({"name": name, "type": "float64", "isArray": True})
                elif item_kind == "integer":
                    fields.append({"name": name, "type": _integer_type(items), "isArray": True})
                elif item_kind == "object":
                    nested = f"{type_name}.{name}"
                    walk(items, nested, [*key_path, name])
                    fields.append({"name": name, "type": nested, "isComplex": True, "isArray": True})
                else:
                    raise SchemaRejected(f"Unsupported type {_json(item_kind)} for array item {path}")
            else:
                raise SchemaRejected(f"Unsupported type {_json(kind)} for {path}")
        datatypes[type_name] = fields

    walk(schema, root_name, [])
    return datatypes


def plottable_paths(datatypes: dict[str, list[dict]], root_name: str) -> dict[str, str]:
    """Every numeric or boolean field the viewer's Plot panel offers, as its message path after the
    topic (``.values.std``) -> field type; arrays as ``[:]``."""
    out: dict[str, str] = {}

    def visit(type_name: str, prefix: str) -> None:
        for f in datatypes[type_name]:
            if f.get("isConstant"):
                continue
            path = f"{prefix}.{f['name']}" + ("[:]" if f.get("isArray") else "")
            if f.get("isComplex"):
                visit(f["type"], path)
            elif f["type"] in ("float64", "int32", "uint32", "bool", "float32", "uint64", "int64"):
                out[path] = f["type"]

    visit(root_name, "")
    return out
