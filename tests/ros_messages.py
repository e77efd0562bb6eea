"""Reading bags back in the tests, and comparing decoded ROS messages field by field."""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np


def read_topics(bag: Path) -> dict[str, list[tuple[str, int, Any]]]:
    """topic -> [(type, bag time, message)] in time order, as rosbags decodes a ROS 2 or
    ROS 1 bag (a ROS 2 bag's types from ROS 2 Humble's store)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list[tuple[str, int, Any]]] = defaultdict(list)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, t, raw in reader.messages():
            out[conn.topic].append((conn.msgtype, t, reader.deserialize(raw, conn.msgtype)))
    return out


def assert_same_fields(ours: Any, theirs: Any, where: str,
                       skip: Collection[str] = ()) -> None:
    """A message as rosbags decodes it (`ours`) against another decoding of the same
    (`theirs`: rosbags', Foxglove's decoder's), field by field: numbers, strings, arrays
    (float arrays with their inf and nan; `theirs` may hold them as lists or bytes) and
    nested messages; the fields named in `skip` (e.g. ROS 1's `seq`) and ROS constants
    are left out."""
    if dataclasses.is_dataclass(ours):
        for f in dataclasses.fields(ours):
            if f.name == "__msgtype__" or f.name.isupper() or f.name in skip:
                continue
            assert_same_fields(getattr(ours, f.name), getattr(theirs, f.name),
                               f"{where}.{f.name}", skip)
    elif isinstance(ours, list):
        assert len(ours) == len(theirs), where
        for k, (a, b) in enumerate(zip(ours, theirs, strict=True)):
            assert_same_fields(a, b, f"{where}[{k}]", skip)
    elif isinstance(ours, np.ndarray):
        other = (np.frombuffer(theirs, dtype=ours.dtype) if isinstance(theirs, bytes)
                 else np.asarray(theirs, dtype=ours.dtype))
        assert np.array_equal(ours, other, equal_nan=ours.dtype.kind == "f"), where
    else:
        assert ours == theirs, where
