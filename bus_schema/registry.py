"""Event kinds and their versions: the registry the codec decodes against.

An event kind is a frozen dataclass decorated with `@event_kind("name", version=N)`.
When a kind's body changes, its version goes up and an upcaster from the previous
version is registered (`@upcaster("name", from_version=N-1)`): a function from the old
wire body (a dict) to the new one. Decoding an old message runs the chain of upcasters,
so old recordings keep replaying (the eventsourcing `upcast_v1_v2` pattern).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, is_dataclass
from typing import Any, ClassVar, TypeVar

from .errors import UnknownKind, UnsupportedVersion

Upcaster = Callable[[dict[str, Any]], dict[str, Any]]
T = TypeVar("T", bound=type)


class Event:
    """Base of every event body. Subclasses are frozen dataclasses; the decorator sets
    `KIND`, `VERSION` and `STREAM` (the last segment of the key expression)."""

    KIND: ClassVar[str]
    VERSION: ClassVar[int]
    STREAM: ClassVar[str]


@dataclass
class Registry:
    kinds: dict[str, type[Event]] = field(default_factory=dict)
    upcasters: dict[tuple[str, int], Upcaster] = field(default_factory=dict)

    def register(self, cls: type[Event]) -> None:
        if cls.KIND in self.kinds and self.kinds[cls.KIND] is not cls:
            raise ValueError(f"event kind {cls.KIND!r} registered twice")
        self.kinds[cls.KIND] = cls

    def lookup(self, kind: object, version: object) -> type[Event]:
        cls = self.kinds.get(kind) if isinstance(kind, str) else None
        if cls is None:
            raise UnknownKind(kind)
        if type(version) is not int or not 1 <= version <= cls.VERSION:
            raise UnsupportedVersion(str(kind), version, cls.VERSION)
        return cls

    def upcast(self, kind: str, version: int, body: dict[str, Any]) -> dict[str, Any]:
        cls = self.kinds[kind]
        while version < cls.VERSION:
            step = self.upcasters.get((kind, version))
            if step is None:
                raise UnsupportedVersion(kind, version, cls.VERSION)
            body = step(dict(body))
            version += 1
        return body


REGISTRY = Registry()


def event_kind(
    kind: str, version: int = 1, stream: str | None = None, registry: Registry | None = None
) -> Callable[[T], T]:
    """Class decorator: register a frozen dataclass as the body of event `kind`."""

    def wrap(cls: T) -> T:
        if not is_dataclass(cls):
            raise TypeError(f"{cls.__name__} must be a dataclass")
        cls.KIND = kind  # type: ignore[attr-defined]
        cls.VERSION = version  # type: ignore[attr-defined]
        cls.STREAM = stream or kind.replace(".", "_")  # type: ignore[attr-defined]
        (registry or REGISTRY).register(cls)  # type: ignore[arg-type]
        return cls

    return wrap


def upcaster(
    kind: str, from_version: int, registry: Registry | None = None
) -> Callable[[Upcaster], Upcaster]:
    def wrap(fn: Upcaster) -> Upcaster:
        (registry or REGISTRY).upcasters[(kind, from_version)] = fn
        return fn

    return wrap
