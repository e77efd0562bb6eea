"""JSON Schemas generated from the event dataclasses, written into MCAP schema records
(schema encoding `jsonschema`, message encoding `msgpack`).

msgpack `bin` values have no JSON counterpart; they are described as strings with
`contentEncoding: base64`, the convention MCAP viewers use for bytes in JSON data.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

from .envelope import ENVELOPE_SCHEMA
from .registry import Event
from .types import ArraySpec, JSONValue

_BYTES = {"type": "string", "contentEncoding": "base64"}


def _schema(annotation: Any) -> dict[str, Any]:
    if annotation is int:
        return {"type": "integer"}
    if annotation is float:
        return {"type": "number"}
    if annotation is bool:
        return {"type": "boolean"}
    if annotation is str:
        return {"type": "string"}
    if annotation is bytes:
        return dict(_BYTES)
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is typing.Annotated:
        for m in args[1:]:
            if m is JSONValue:
                return {"description": "any JSON-like value"}
            if isinstance(m, ArraySpec):
                return {
                    "type": "object",
                    "description": "numpy array, C order, little-endian",
                    "properties": {
                        "dtype": {"type": "string", "enum": list(m.dtypes)},
                        "shape": {"type": "array", "items": {"type": "integer", "minimum": 0},
                                  "maxItems": max(m.ndim)},
                        "data": dict(_BYTES),
                    },
                    "required": ["dtype", "shape", "data"],
                    "additionalProperties": False,
                }
        return _schema(args[0])
    if origin is Literal:
        return {"enum": list(args)}
    if origin in (Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        options = [_schema(a) for a in non_none]
        if len(non_none) < len(args):
            options.append({"type": "null"})
        return {"anyOf": options}
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _schema(args[0])}
        return {"type": "array", "prefixItems": [_schema(a) for a in args],
                "minItems": len(args), "maxItems": len(args)}
    if origin is dict:
        return {"type": "object", "additionalProperties": _schema(args[1])}
    if dataclasses.is_dataclass(annotation) and isinstance(annotation, type):
        return dataclass_schema(annotation)
    raise TypeError(f"no JSON Schema for {annotation!r}")


def dataclass_schema(cls: type) -> dict[str, Any]:
    hints = get_type_hints(cls, include_extras=True)
    props: dict[str, Any] = {}
    required = []
    tag = getattr(cls, "TYPE", None)
    if isinstance(tag, str):
        props["type"] = {"const": tag}
        required.append("type")
    for f in dataclasses.fields(cls):
        props[f.name] = _schema(hints[f.name])
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            required.append(f.name)
    return {"type": "object", "title": cls.__name__, "properties": props,
            "required": required, "additionalProperties": False}


def envelope_schema(cls: type[Event]) -> dict[str, Any]:
    """The schema of a whole message of kind `cls`: envelope fields plus its body."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"jisa {cls.KIND} v{cls.VERSION}",
        "type": "object",
        "properties": {
            "schema": {"const": ENVELOPE_SCHEMA},
            "kind": {"const": cls.KIND},
            "version": {"type": "integer", "minimum": 1, "maximum": cls.VERSION},
            "session": {"type": "string"},
            "source": {"type": "string"},
            "seq": {"type": "integer", "minimum": 0},
            "stamp_ns": {"type": "integer", "minimum": 0,
                         "description": "logical (simulation or log) time"},
            "wall_ns": {"type": "integer", "minimum": 0,
                        "description": "publisher wall clock, never used by logic"},
            "causes": {"type": "array", "items": {
                "type": "array", "prefixItems": [{"type": "string"}, {"type": "integer"}]}},
            "body": dataclass_schema(cls),
        },
        "required": ["schema", "kind", "version", "session", "source", "seq", "stamp_ns",
                     "wall_ns", "causes", "body"],
        "additionalProperties": False,
    }


def envelope_schema_bytes(cls: type[Event]) -> bytes:
    return json.dumps(envelope_schema(cls), sort_keys=True).encode()
