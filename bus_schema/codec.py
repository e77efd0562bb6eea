"""The msgpack codec: type-driven conversion between event dataclasses and wire values,
with validation on decode.

Theory of operation. Each event kind is a frozen dataclass; its type hints are compiled
once into a pair of functions per field (`to_wire`, `from_wire`). `from_wire` checks the
type and range of every value and raises `FieldError` (a `BusSchemaError`) naming the
field path; it never trusts the bytes. msgpack itself runs with length limits and with
ext types refused, so hostile sizes are rejected before anything is allocated.

The canonical form of an event (`canonical_bytes`) is the msgpack of `[kind, body]` with
fields in declaration order and arrays as `{dtype, shape, data}` in C order: replay
compares outputs byte for byte in that form.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import msgpack
import numpy as np

from .errors import ArrayError, FieldError, MalformedMessage, MessageTooLarge, NonFiniteNumber
from .types import ArraySpec, JSONValue

ToWire = Callable[[Any], Any]
FromWire = Callable[[Any, str], Any]

MAX_JSON_DEPTH = 32
DEFAULT_MAX_MESSAGE_BYTES = 16 << 20
"""The largest message a consumer takes by default (16 MiB; 64 MiB before the bounded
intake, which let a few hundred large junk messages fill an agent's memory). Measured,
the largest legitimate messages are a map keyframe of the loop world (821 x 1121
cells), 0.92 MB, and a puzzle agent's help request with its cluster image, 0.11 MB;
the largest a SLAM agent can send on the loop world is a delta that lists every cell
(9 bytes a cell), 8.3 MB, too close to 8 MiB for that to be the limit."""


def _fail(path: str, expected: str, value: object) -> FieldError:
    return FieldError(path, f"expected {expected}, got {type(value).__name__}")


# ---------------------------------------------------------------- scalar converters


def _int_from(value: Any, path: str) -> int:
    if type(value) is not int:
        raise _fail(path, "an integer", value)
    return value


def _float_from(value: Any, path: str) -> float:
    if type(value) is int:
        return float(value)
    if type(value) is not float:
        raise _fail(path, "a number", value)
    if not math.isfinite(value):
        raise NonFiniteNumber(path, value)
    return value


def _float_to(value: Any) -> float:
    return float(value)


def _exact(expected_type: type, label: str) -> FromWire:
    def convert(value: Any, path: str) -> Any:
        if type(value) is not expected_type:
            raise _fail(path, label, value)
        return value

    return convert


def _identity(value: Any) -> Any:
    return value


# ---------------------------------------------------------------- JSON-like values


def _json_from(value: Any, path: str, depth: int = 0) -> Any:
    if depth > MAX_JSON_DEPTH:
        raise FieldError(path, f"nested deeper than {MAX_JSON_DEPTH} levels")
    t = type(value)
    if value is None or t is bool or t is int or t is str:
        return value
    if t is float:
        if not math.isfinite(value):
            raise NonFiniteNumber(path, value)
        return value
    if t is list:
        return [_json_from(v, f"{path}[{i}]", depth + 1) for i, v in enumerate(value)]
    if t is dict:
        out = {}
        for k, v in value.items():
            if type(k) is not str:
                raise FieldError(path, "JSON object keys must be strings")
            out[k] = _json_from(v, f"{path}.{k}", depth + 1)
        return out
    raise _fail(path, "a JSON-like value", value)


def _json_to(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_json_to(v) for v in value]
    if isinstance(value, list):
        return [_json_to(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _json_to(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


# ---------------------------------------------------------------- arrays


def _array_to(value: Any) -> dict[str, Any]:
    arr = np.asarray(value)
    if arr.dtype.byteorder == ">" or (arr.dtype.byteorder == "=" and not _LITTLE):
        arr = arr.astype(arr.dtype.newbyteorder("<"))
    if not arr.flags.c_contiguous:
        arr = arr.copy(order="C")  # (np.ascontiguousarray would turn 0-d into 1-d)
    return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}


_LITTLE = np.little_endian


def _array_from(spec: ArraySpec) -> FromWire:
    def convert(value: Any, path: str) -> np.ndarray[Any, Any]:
        if type(value) is not dict or set(value) != {"dtype", "shape", "data"}:
            raise ArrayError(path, "an array must be a map with exactly dtype, shape, data")
        dtype, shape, data = value["dtype"], value["shape"], value["data"]
        if type(dtype) is not str or dtype not in spec.dtypes:
            raise ArrayError(path, f"dtype {dtype!r} not allowed here (allowed: {spec.dtypes})")
        if type(shape) is not list or not all(type(n) is int and n >= 0 for n in shape):
            raise ArrayError(path, "shape must be a list of non-negative integers")
        if len(shape) not in spec.ndim:
            raise ArrayError(path, f"rank {len(shape)} not allowed here (allowed: {spec.ndim})")
        count = 1
        for n in shape:
            count *= n
        if count > spec.max_elements:
            raise ArrayError(path, f"{count} elements exceed the limit of {spec.max_elements}")
        if type(data) is not bytes:
            raise ArrayError(path, "data must be bytes")
        dt = np.dtype(dtype)
        if len(data) != count * dt.itemsize:
            raise ArrayError(
                path, f"data holds {len(data)} bytes, shape {shape} of {dtype} needs "
                f"{count * dt.itemsize}"
            )
        arr = np.frombuffer(data, dtype=dt).reshape(tuple(shape))
        if dt.kind == "b" and count and np.any(np.frombuffer(data, dtype=np.uint8) > 1):
            raise ArrayError(path, "bool array holds bytes other than 0 and 1")
        if spec.finite and dt.kind == "f" and not np.all(np.isfinite(arr)):
            raise NonFiniteNumber(path, "an array with NaN or infinity")
        return arr

    return convert


# ---------------------------------------------------------------- compound converters


def _tuple_var(inner: tuple[ToWire, FromWire]) -> tuple[ToWire, FromWire]:
    to_inner, from_inner = inner

    def to(value: Any) -> list[Any]:
        return [to_inner(v) for v in value]

    def frm(value: Any, path: str) -> tuple[Any, ...]:
        if type(value) is not list:
            raise _fail(path, "a list", value)
        return tuple(from_inner(v, f"{path}[{i}]") for i, v in enumerate(value))

    return to, frm


def _tuple_fixed(items: list[tuple[ToWire, FromWire]]) -> tuple[ToWire, FromWire]:
    def to(value: Any) -> list[Any]:
        return [c[0](v) for c, v in zip(items, value, strict=True)]

    def frm(value: Any, path: str) -> tuple[Any, ...]:
        if type(value) is not list or len(value) != len(items):
            raise _fail(path, f"a list of {len(items)} items", value)
        pairs = enumerate(zip(items, value, strict=True))
        return tuple(c[1](v, f"{path}[{i}]") for i, (c, v) in pairs)

    return to, frm


def _dict_str(inner: tuple[ToWire, FromWire]) -> tuple[ToWire, FromWire]:
    to_inner, from_inner = inner

    def to(value: Any) -> dict[str, Any]:
        return {str(k): to_inner(v) for k, v in value.items()}

    def frm(value: Any, path: str) -> dict[str, Any]:
        if type(value) is not dict:
            raise _fail(path, "a map", value)
        out = {}
        for k, v in value.items():
            if type(k) is not str:
                raise FieldError(path, "map keys must be strings")
            out[k] = from_inner(v, f"{path}.{k}")
        return out

    return to, frm


def _optional(inner: tuple[ToWire, FromWire]) -> tuple[ToWire, FromWire]:
    to_inner, from_inner = inner

    def to(value: Any) -> Any:
        return None if value is None else to_inner(value)

    def frm(value: Any, path: str) -> Any:
        return None if value is None else from_inner(value, path)

    return to, frm


def _literal(options: tuple[Any, ...]) -> tuple[ToWire, FromWire]:
    def frm(value: Any, path: str) -> Any:
        if not any(type(value) is type(o) and value == o for o in options):
            raise FieldError(path, f"must be one of {list(options)}, got {value!r}")
        return value

    return _identity, frm


def _tagged_union(classes: tuple[type, ...]) -> tuple[ToWire, FromWire]:
    """A union of dataclasses, each with a class attribute TYPE; the wire map carries
    the tag under "type" next to the fields."""
    by_tag: dict[str, type] = {}
    for cls in classes:
        tag = getattr(cls, "TYPE", None)
        if not isinstance(tag, str):
            raise TypeError(f"{cls.__name__} in a union needs a str class attribute TYPE")
        by_tag[tag] = cls

    def to(value: Any) -> dict[str, Any]:
        conv = dataclass_converter(type(value))
        return {"type": type(value).TYPE, **conv[0](value)}

    def frm(value: Any, path: str) -> Any:
        if type(value) is not dict:
            raise _fail(path, "a map", value)
        tag = value.get("type")
        cls = by_tag.get(tag) if type(tag) is str else None
        if cls is None:
            raise FieldError(path, f"type must be one of {sorted(by_tag)}, got {tag!r}")
        rest = {k: v for k, v in value.items() if k != "type"}
        return dataclass_converter(cls)[1](rest, path)

    return to, frm


_SCALARS: dict[Any, tuple[ToWire, FromWire]] = {
    int: (int, _int_from),
    float: (_float_to, _float_from),
    bool: (bool, _exact(bool, "a boolean")),
    str: (str, _exact(str, "a string")),
    bytes: (bytes, _exact(bytes, "bytes")),
}


def converter_for(annotation: Any) -> tuple[ToWire, FromWire]:
    """Compile an annotation into a `(to_wire, from_wire)` pair."""
    if annotation in _SCALARS:
        return _SCALARS[annotation]
    origin = get_origin(annotation)
    args = get_args(annotation)
    if origin is typing.Annotated:
        meta = args[1:]
        for m in meta:
            if m is JSONValue:
                return _json_to, _json_from
            if isinstance(m, ArraySpec):
                return _array_to, _array_from(m)
        return converter_for(args[0])
    if origin is Literal:
        return _literal(args)
    if origin in (Union, types.UnionType):
        non_none = tuple(a for a in args if a is not type(None))
        if len(non_none) < len(args):
            inner = non_none[0] if len(non_none) == 1 else Union[non_none]  # noqa: UP007
            return _optional(converter_for(inner))
        if all(dataclasses.is_dataclass(a) for a in non_none):
            return _tagged_union(non_none)
        raise TypeError(f"unsupported union {annotation!r}")
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _tuple_var(converter_for(args[0]))
        return _tuple_fixed([converter_for(a) for a in args])
    if origin in (dict, Mapping) and args and args[0] is str:
        return _dict_str(converter_for(args[1]))
    if dataclasses.is_dataclass(annotation) and isinstance(annotation, type):
        return dataclass_converter(annotation)
    raise TypeError(f"the bus codec does not support the annotation {annotation!r}")


_DATACLASS_CACHE: dict[type, tuple[ToWire, FromWire]] = {}


def dataclass_converter(cls: type) -> tuple[ToWire, FromWire]:
    """Converters for a dataclass: a map of its fields in declaration order."""
    cached = _DATACLASS_CACHE.get(cls)
    if cached is not None:
        return cached
    hints = get_type_hints(cls, include_extras=True)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    names = tuple(f.name for f in fields)
    name_set = frozenset(names)
    required = frozenset(
        f.name
        for f in fields
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )
    # Placeholder breaks recursion for self-referencing dataclasses.
    convs: list[tuple[str, ToWire, FromWire]] = []

    def to(value: Any) -> dict[str, Any]:
        return {name: t(getattr(value, name)) for name, t, _ in convs}

    def frm(value: Any, path: str) -> Any:
        if type(value) is not dict:
            raise _fail(path or cls.__name__, "a map", value)
        keys = value.keys()
        if keys - name_set:
            extra = sorted(str(k) for k in keys - name_set)
            raise FieldError(path or cls.__name__, f"unexpected fields {extra}")
        missing = required - keys
        if missing:
            raise FieldError(path or cls.__name__, f"missing fields {sorted(missing)}")
        kwargs = {}
        for name, _, f in convs:
            if name in value:
                kwargs[name] = f(value[name], f"{path}.{name}" if path else name)
        return cls(**kwargs)

    _DATACLASS_CACHE[cls] = (to, frm)
    for name in names:
        t, f = converter_for(hints[name])
        convs.append((name, t, f))
    return to, frm


# ---------------------------------------------------------------- msgpack layer


def _refuse_ext(code: int, data: bytes) -> Any:
    raise MalformedMessage(f"msgpack ext type {code} is refused")


def packb(value: Any) -> bytes:
    """msgpack with bin type for bytes; Python floats always as float64."""
    return msgpack.packb(value, use_bin_type=True)  # type: ignore[no-any-return]


def check_size(size: int, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> None:
    """Refuse a message by its size alone, before a byte of it is parsed (or, for a node
    shell, copied out of the transport)."""
    if size > max_bytes:
        raise MessageTooLarge(size, max_bytes)


def _bounded(data: bytes, max_bytes: int) -> dict[str, Any]:
    """The options of a msgpack read of `data`: every length bounded by the message
    size, ext types refused (after checking it is bytes of an admissible size)."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise MalformedMessage(f"expected bytes, got {type(data).__name__}")
    check_size(len(data), max_bytes)
    n = len(data)
    return {"raw": False, "use_list": True, "strict_map_key": True, "ext_hook": _refuse_ext,
            "timestamp": 0, "max_str_len": n, "max_bin_len": n, "max_array_len": n,
            "max_map_len": n // 2 + 1, "max_ext_len": 0}


@contextlib.contextmanager
def _malformed() -> Iterator[None]:
    """msgpack's many error types as one `MalformedMessage`."""
    try:
        yield
    except MalformedMessage:
        raise
    except RecursionError:
        raise MalformedMessage("nested too deeply") from None
    except Exception as exc:  # msgpack raises several unrelated types
        raise MalformedMessage(f"{type(exc).__name__}: {exc}") from None


def unpackb(data: bytes, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> Any:
    """Unpack with every length bounded by the message size and ext types refused."""
    options = _bounded(data, max_bytes)
    with _malformed():
        return msgpack.unpackb(data, **options)


def head_bytes(data: bytes, max_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
               skip: str = "body") -> bytes:
    """The message re-encoded with the value under `skip` replaced by an empty map, read
    without building that value (msgpack skips over it): the cheap way to learn a
    message's header (`decode_header` of the result) when its body is not wanted, e.g.
    to count a message that is dropped unread."""
    options = _bounded(data, max_bytes)
    unpacker = msgpack.Unpacker(max_buffer_size=max(len(data), 1), **options)
    head: dict[Any, Any] = {}
    with _malformed():
        unpacker.feed(data)
        for _ in range(unpacker.read_map_header()):
            key = unpacker.unpack()
            if key == skip:
                unpacker.skip()
                head[key] = {}
            else:
                head[key] = unpacker.unpack()
        if unpacker.tell() != len(data):
            raise MalformedMessage("extra bytes after the message")
    return packb(head)
