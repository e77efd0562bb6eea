"""One base error for everything that is wrong with a message, specific subclasses that
build their own text (in the spirit of mcap's `exceptions.py`).

Every failure to decode or validate a message raises a `BusSchemaError`; no other
exception type escapes the codec, whatever the input bytes are.
"""

from __future__ import annotations


class BusSchemaError(Exception):
    """A message that does not match the bus schema."""


class MalformedMessage(BusSchemaError):
    """The bytes are not a well-formed msgpack envelope."""

    def __init__(self, reason: str) -> None:
        super().__init__(f"malformed message: {reason}")
        self.reason = reason


class MessageTooLarge(BusSchemaError):
    def __init__(self, size: int, limit: int) -> None:
        super().__init__(f"message of {size} bytes exceeds the limit of {limit} bytes")
        self.size = size
        self.limit = limit


class UnknownKind(BusSchemaError):
    def __init__(self, kind: object) -> None:
        super().__init__(f"unknown event kind {kind!r}")
        self.kind = kind


class UnsupportedVersion(BusSchemaError):
    def __init__(self, kind: str, version: object, supported: int) -> None:
        super().__init__(
            f"event kind {kind!r} version {version!r} is not supported "
            f"(this build reads versions 1..{supported})"
        )
        self.kind = kind
        self.version = version
        self.supported = supported


class FieldError(BusSchemaError):
    """A field is missing, unexpected, or of the wrong type or value."""

    def __init__(self, path: str, reason: str) -> None:
        super().__init__(f"field {path}: {reason}")
        self.path = path
        self.reason = reason


class NonFiniteNumber(FieldError):
    def __init__(self, path: str, value: object) -> None:
        super().__init__(path, f"must be a finite number, got {value!r}")


class ArrayError(FieldError):
    """An array field has a refused dtype, shape or size."""
