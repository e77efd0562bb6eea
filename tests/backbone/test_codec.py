"""The codec round-trips every event kind and rejects everything else with a
BusSchemaError, never another exception, never a hang."""

from __future__ import annotations

import contextlib
import dataclasses
import math
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bus_schema import (
    BusSchemaError,
    Envelope,
    FieldError,
    MalformedMessage,
    MessageTooLarge,
    NonFiniteNumber,
    Registry,
    UnknownKind,
    UnsupportedVersion,
    canonical_bytes,
    decode,
    decode_header,
    encode,
    event_kind,
    upcaster,
)
from bus_schema.events import HelpRequest, HelpResponse, Intervention, LoadSample, TimerSet
from bus_schema.interventions import SetCells

from .strategies import ALL_KINDS, envelopes

SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray):
        return (isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                and a.tobytes() == b.tobytes())
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(
            _equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return type(a) is type(b) and len(a) == len(b) and all(map(_equal, a, b))
    if isinstance(a, float) and math.isnan(a):
        return False
    return bool(a == b) and type(a) is type(b)


@pytest.mark.parametrize("cls", ALL_KINDS, ids=lambda c: c.KIND)
@SETTINGS
@given(data=st.data())
def test_every_kind_round_trips(cls: Any, data: st.DataObject) -> None:
    env = data.draw(envelopes(cls))
    wire = encode(env)
    back = decode(wire)
    assert _equal(back.body, env.body)
    assert (back.session, back.source, back.seq, back.stamp_ns, back.causes, back.wall_ns) == (
        env.session, env.source, env.seq, env.stamp_ns, env.causes, env.wall_ns)
    assert encode(back) == wire  # re-encoding is byte-identical: canonical form
    assert canonical_bytes(back.body) == canonical_bytes(env.body)
    header = decode_header(wire)
    assert (header.kind, header.seq) == (cls.KIND, env.seq)


def _sample() -> bytes:
    return encode(Envelope("s1", "a1", 7, 100, HelpRequest(
        "r1", "a1", "merge_approval", "entropy", 1.5, 2.0, "timeout_default", 10**9, True,
        "approve", {"cluster": 3}, {"image": np.zeros((4, 4, 3), np.uint8)})))


@SETTINGS
@given(st.binary(max_size=512))
def test_random_bytes_rejected_cleanly(data: bytes) -> None:
    with contextlib.suppress(BusSchemaError):
        decode(data)


@SETTINGS
@given(cut=st.integers(min_value=0))
def test_truncated_messages_rejected(cut: int) -> None:
    wire = _sample()
    with pytest.raises(BusSchemaError):
        decode(wire[: cut % len(wire)])


@SETTINGS
@given(pos=st.integers(min_value=0), byte=st.integers(0, 255))
def test_mutated_bytes_never_raise_anything_else(pos: int, byte: int) -> None:
    wire = bytearray(_sample())
    wire[pos % len(wire)] = byte
    try:
        env = decode(bytes(wire))
    except BusSchemaError:
        return
    # A mutation that still decodes must give a valid, re-encodable envelope.
    assert decode(encode(env)).kind == env.kind


def _raw() -> dict[str, Any]:
    return msgpack.unpackb(_sample(), raw=False)  # type: ignore[no-any-return]


def _pack(raw: dict[str, Any]) -> bytes:
    return msgpack.packb(raw, use_bin_type=True)  # type: ignore[no-any-return]


def test_unknown_kind() -> None:
    raw = _raw()
    raw["kind"] = "no.such.kind"
    with pytest.raises(UnknownKind, match=r"no\.such\.kind"):
        decode(_pack(raw))


def test_future_version() -> None:
    raw = _raw()
    raw["version"] = 99
    with pytest.raises(UnsupportedVersion, match="version 99"):
        decode(_pack(raw))


@pytest.mark.parametrize(("field", "value"), [
    ("sc_value", "high"), ("timeout_ns", 1.5), ("blocking", 1), ("request_id", None),
    ("no_response_strategy", "shrug"), ("payload", {"k": b"raw bytes"}),
])
def test_wrong_field_types(field: str, value: Any) -> None:
    raw = _raw()
    raw["body"][field] = value
    with pytest.raises(FieldError, match=field):
        decode(_pack(raw))


def test_missing_and_extra_fields() -> None:
    raw = _raw()
    del raw["body"]["task"]
    with pytest.raises(FieldError, match="missing fields"):
        decode(_pack(raw))
    raw = _raw()
    raw["body"]["surprise"] = 1
    with pytest.raises(FieldError, match="unexpected fields"):
        decode(_pack(raw))


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_numbers_rejected(bad: float) -> None:
    raw = _raw()
    raw["body"]["sc_value"] = bad
    with pytest.raises(NonFiniteNumber):
        decode(_pack(raw))
    raw = _raw()
    raw["body"]["payload"] = {"x": [1.0, bad]}
    with pytest.raises(NonFiniteNumber):
        decode(_pack(raw))
    arr = np.array([[0.0, bad]], np.float64)
    env = Envelope("s", "a", 0, 0, HelpResponse("r", "edit", "sup", edit_arrays={"p": arr}))
    with pytest.raises(NonFiniteNumber):
        decode(encode(env))


def test_array_limits() -> None:
    raw = _raw()
    raw["body"]["arrays"]["image"]["shape"] = [1 << 20, 1 << 20]
    with pytest.raises(BusSchemaError, match="exceed"):
        decode(_pack(raw))
    raw = _raw()
    raw["body"]["arrays"]["image"]["dtype"] = "|O"
    with pytest.raises(BusSchemaError, match="dtype"):
        decode(_pack(raw))
    raw = _raw()
    raw["body"]["arrays"]["image"]["data"] = b"\x00" * 3
    with pytest.raises(BusSchemaError, match="needs"):
        decode(_pack(raw))
    cells = np.zeros((3,), np.int32)  # rank 1 where (K, 2) is required
    env = Envelope("s", "a", 0, 0, Intervention("i", "robot", SetCells(cells, True)))
    with pytest.raises(BusSchemaError, match="rank"):
        decode(encode(env))


def test_huge_declared_lengths_rejected_fast() -> None:
    # A bin32 header that claims 4 GiB, a map32 that claims 2^32 entries.
    for blob in (b"\xc6\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff", b"\xdd\xff\xff\xff\xff"):
        with pytest.raises(MalformedMessage):
            decode(blob)


def test_size_limit_and_ext_types() -> None:
    wire = encode(Envelope("s", "a", 0, 0, LoadSample(0, b"x" * 5000)))
    with pytest.raises(MessageTooLarge, match="exceeds"):
        decode(wire, max_bytes=1000)
    ext = msgpack.packb(msgpack.ExtType(5, b"boom"))
    with pytest.raises(MalformedMessage, match="ext"):
        decode(ext)
    nested = b"\x91" * 100_000 + b"\xc0"
    with pytest.raises(BusSchemaError):
        decode(nested)


def test_bad_envelope_fields() -> None:
    for field, value in (("seq", -1), ("session", "a/b"), ("causes", [["x"]]), ("schema", 2),
                         ("source", "")):
        raw = _raw()
        raw[field] = value
        with pytest.raises(BusSchemaError):
            decode(_pack(raw))


def test_upcaster_chain() -> None:
    reg = Registry()

    @event_kind("test.thing", version=3, registry=reg)
    @dataclasses.dataclass(frozen=True)
    class Thing:
        name: str
        count: int
        unit: str

    @upcaster("test.thing", from_version=1, registry=reg)
    def v1_v2(body: dict[str, Any]) -> dict[str, Any]:
        body["count"] = body.pop("n")
        return body

    @upcaster("test.thing", from_version=2, registry=reg)
    def v2_v3(body: dict[str, Any]) -> dict[str, Any]:
        body["unit"] = "m"
        return body

    old = _pack({"schema": 1, "kind": "test.thing", "version": 1, "session": "s", "source": "a",
                 "seq": 0, "stamp_ns": 0, "wall_ns": 0, "causes": [],
                 "body": {"name": "x", "n": 4}})
    env = decode(old, registry=reg)
    assert env.body == Thing("x", 4, "m")


def test_a_v1_slam_pose_decodes_without_particles() -> None:
    from bus_schema.slam import SlamPose

    cov = {"dtype": "<f8", "shape": [3, 3], "data": np.eye(3).tobytes()}
    old = _pack({"schema": 1, "kind": "slam.pose", "version": 1, "session": "s",
                 "source": "robot", "seq": 0, "stamp_ns": 0, "wall_ns": 0, "causes": [],
                 "body": {"scan": 4, "pose": [1.0, 2.0, 0.5], "mean": [1.0, 2.0, 0.5],
                          "covariance": cov, "n_eff": 7.0, "updated": True,
                          "corrected": False}})
    body = decode(old).body
    assert isinstance(body, SlamPose) and SlamPose.VERSION == 2
    assert body.scan == 4 and body.particles.shape == (0, 3)
    parts = np.array([[1.0, 2.0, 0.5], [1.1, 2.0, 0.4]])
    env = Envelope("s", "robot", 1, 0, SlamPose(4, (1.0, 2.0, 0.5), (1.0, 2.0, 0.5), np.eye(3),
                                                 7.0, True, particles=parts))
    assert np.array_equal(decode(encode(env)).body.particles, parts)  # type: ignore[attr-defined]


def test_timer_and_canonical_stability() -> None:
    a = canonical_bytes(TimerSet("t1", 5, "x"))
    assert a == canonical_bytes(TimerSet("t1", 5, "x"))
    assert a != canonical_bytes(TimerSet("t1", 6, "x"))
