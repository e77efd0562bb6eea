"""Annotations the codec understands beyond plain Python types.

- `JSONField`: a JSON-like value (None, bool, int, finite float, str, list, str-keyed
  dict), for free-form configuration and payloads.
- `Array(ArraySpec(...))`: a numpy array with constraints on dtype, rank and size,
  carried on the wire as a map `{dtype, shape, data}` (never a msgpack ext type).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, TypeAlias

import numpy.typing as npt


class JSONValue:
    """Annotation marker for JSON-like fields (used through `JSONField`)."""


JSONField: TypeAlias = Annotated[Any, JSONValue]

# dtypes allowed on the wire: fixed-size numbers and bool, in little-endian byte order.
WIRE_DTYPES: tuple[str, ...] = (
    "|b1", "|u1", "|i1", "<u2", "<i2", "<u4", "<i4", "<u8", "<i8", "<f4", "<f8",
)


@dataclass(frozen=True)
class ArraySpec:
    """Constraints for an array field. `dtypes` are numpy dtype strings (e.g. '<f8'),
    `ndim` the allowed ranks, `max_elements` a bound on the product of the shape;
    `finite` demands that a float array holds no NaN or infinity."""

    dtypes: tuple[str, ...] = WIRE_DTYPES
    ndim: tuple[int, ...] = (0, 1, 2, 3, 4)
    max_elements: int = 1 << 26
    finite: bool = True


def Array(spec: ArraySpec | None = None) -> Any:
    """The annotation of a constrained ndarray field: `Array(ArraySpec(ndim=(2,)))`."""
    return Annotated[npt.NDArray[Any], spec or ArraySpec()]


NDArray: TypeAlias = npt.NDArray[Any]
