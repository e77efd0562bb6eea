"""Hypothesis strategies derived from the event dataclasses' type hints, so every kind
(and every kind added later) is covered without a hand-written strategy."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import numpy as np
from hypothesis import strategies as st

from bus_schema import REGISTRY, Envelope, Event
from bus_schema.types import ArraySpec, JSONValue

ids = st.from_regex(r"^[A-Za-z0-9_\-]{1,16}$", fullmatch=True)
u63 = st.integers(min_value=0, max_value=(1 << 63) - 1)
finite = st.floats(allow_nan=False, allow_infinity=False)
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(1 << 63), (1 << 63) - 1) | finite | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=12,
)


def arrays(spec: ArraySpec) -> st.SearchStrategy[np.ndarray[Any, Any]]:
    def build(dtype: str, shape: tuple[int, ...], seed: int) -> np.ndarray[Any, Any]:
        rng = np.random.default_rng(seed)
        dt = np.dtype(dtype)
        if dt.kind == "b":
            return rng.integers(0, 2, size=shape).astype(dt)
        if dt.kind == "f":
            return rng.normal(size=shape).astype(dt)
        info = np.iinfo(dt)
        return rng.integers(info.min, info.max, size=shape, dtype=dt, endpoint=True)

    ndims = [n for n in spec.ndim if n <= 4]
    return st.builds(
        build,
        st.sampled_from(spec.dtypes),
        st.sampled_from(ndims).flatmap(lambda n: st.tuples(*[st.integers(0, 3)] * n)),
        st.integers(0, 2**32 - 1),
    )


def strategy_for(annotation: Any) -> st.SearchStrategy[Any]:
    if annotation is int:
        return u63
    if annotation is float:
        return finite
    if annotation is bool:
        return st.booleans()
    if annotation is str:
        return st.text(max_size=20)
    if annotation is bytes:
        return st.binary(max_size=64)
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is typing.Annotated:
        for m in args[1:]:
            if m is JSONValue:
                return json_values
            if isinstance(m, ArraySpec):
                return arrays(m)
        return strategy_for(args[0])
    if origin is Literal:
        return st.sampled_from(args)
    if origin in (Union, types.UnionType):
        return st.one_of(*[st.none() if a is type(None) else strategy_for(a) for a in args])
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(strategy_for(args[0]), max_size=4).map(tuple)
        return st.tuples(*[strategy_for(a) for a in args])
    if origin is dict:
        return st.dictionaries(st.text(max_size=8), strategy_for(args[1]), max_size=3)
    if dataclasses.is_dataclass(annotation):
        return dataclass_strategy(annotation)
    raise TypeError(annotation)


def dataclass_strategy(cls: Any) -> st.SearchStrategy[Any]:
    hints = get_type_hints(cls, include_extras=True)
    return st.builds(cls, **{f.name: strategy_for(hints[f.name])
                             for f in dataclasses.fields(cls)})


def envelopes(cls: type[Event]) -> st.SearchStrategy[Envelope]:
    return st.builds(
        Envelope,
        session=ids, source=ids, seq=u63, stamp_ns=u63, body=dataclass_strategy(cls),
        causes=st.lists(st.tuples(ids, u63), max_size=4).map(tuple), wall_ns=u63,
    )


ALL_KINDS = sorted(REGISTRY.kinds.values(), key=lambda c: c.KIND)
