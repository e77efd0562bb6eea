"""Fuzzing of every reducer with well-typed but hostile events (the design's rule 6:
bad input is data, not a crash).

`hostile_envelopes(ctx)` draws envelopes of every event kind of the registry whose
values the codec accepts but which make no sense to the agent: unknown request ids,
wrong requesters and targets, answers to requests never made, interventions of the
wrong type, timers that were never set, duplicate ids, huge or negative integers,
extreme finite floats, empty or large arrays within the codec's limits, stamps out of
order. Ids are drawn mostly from the names that matter to the agent under test (its
own id, its peers, its open requests), so that the hostile events reach deep paths.

`REDUCERS` builds each agent kind of the catalogue in a realistic state (a scenario's
config, a task fed, a map folded); `check(case, events)` feeds the events to a copy of
that state and returns what went wrong: a step that raised, an output that does not
round-trip through the codec, or a rejection (every output an `error` about the input)
that changed the state. The suite (`test_fuzz_reducers.py`) and the benchmark
(`benchmarks/fuzz_reducers.py`) share it.
"""

from __future__ import annotations

import copy
import dataclasses
import enum
import hashlib
import traceback
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

import numpy as np
from hypothesis import strategies as st

from agents.runtime.catalog import AGENT_KINDS, make_reducer
from bus_schema import REGISTRY, BusSchemaError, Envelope, Event, decode, encode
from bus_schema.events import Error
from bus_schema.types import ArraySpec, JSONValue

SESSION = "s"
U63 = (1 << 63) - 1
GIANT = 1 << 16
"""The most elements a hostile array gets (the codec's own limits are higher for some
fields; this keeps an input to a few hundred kilobytes)."""

EDGE_INTS = (0, 1, -1, 2, 3, 7, 47, 48, 100, 240, 241, 800, 801, 1 << 31, -(1 << 31),
             U63, -(1 << 63), (1 << 64) - 1, 10**9, 10**12, -10**9)
EDGE_FLOATS = (0.0, -0.0, 1.0, -1.0, 0.5, 1e-300, -1e-300, 5e-324, 1e300, -1e300,
               1.7976931348623157e308, -1.7976931348623157e308, 3.141592653589793, 1e9,
               -2.0, 20.0)

ints = st.one_of(st.sampled_from(EDGE_INTS), st.integers(-5, 60),
                 st.integers(-(1 << 63), (1 << 64) - 1))
floats = st.one_of(st.sampled_from(EDGE_FLOATS),
                   st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False),
                   st.floats(allow_nan=False, allow_infinity=False))
texts = st.text(max_size=12)
EDIT_KEYS = ("x", "y", "theta", "turns", "pieces", "frame", "layout", "scan", "pose",
             "cluster", "height", "width", "goal", "part", "image", "covariance", "mean",
             "agent_kinds", "location", "sides", "entropy")
json_leaves = st.one_of(st.none(), st.booleans(), ints, floats, texts)
json_values = st.recursive(
    json_leaves,
    lambda inner: st.lists(inner, max_size=5)
    | st.dictionaries(st.sampled_from(EDIT_KEYS) | texts, inner, max_size=5),
    max_leaves=12)


@dataclass(frozen=True)
class Names:
    """The names that matter to one agent: ids, request ids, timer ids, tasks."""

    agent: str
    peers: tuple[str, ...]
    request_ids: tuple[str, ...]
    timer_ids: tuple[str, ...]

    @staticmethod
    def around(agent: str, extra_requests: tuple[str, ...] = ()) -> Names:
        peers = (agent, "coordinator", "supervisor", "launcher", "world", "robot", "arhmd",
                 "puzzle1", "puzzle2", "console", "recorder", "nobody")
        owners = (agent, "puzzle1", "robot", "arhmd", "supervisor")
        rids = (*(f"{a}-{n}" for a in owners for n in (0, 1, 2)), "", "-", "ask-1",
                *extra_requests)
        prefixes = ("answer:", "slam-answer:", "noresponse:", "presence:")
        timers = ("back", "", *prefixes, *(f"{p}{r}" for p in prefixes for r in rids[:9]))
        return Names(agent, peers, rids, timers)


TASKS = ("merge_approval", "trim_approval", "pose_estimation", "hmd_relocalize", "map_area",
         "load_probe")
ID_FIELDS = {"requester", "responder", "target", "supervisor", "agent_id", "gap_source"}


def ids(names: Names) -> st.SearchStrategy[str]:
    random_id = st.from_regex(r"^[A-Za-z0-9_\-]{1,10}$", fullmatch=True)
    return st.one_of(st.sampled_from(names.peers), random_id)


def _hostile_array(spec: ArraySpec, names_field: str) -> st.SearchStrategy[np.ndarray[Any, Any]]:
    def build(dtype: str, shape: tuple[int, ...], fill: str, seed: int) -> np.ndarray[Any, Any]:
        dt = np.dtype(dtype)
        rng = np.random.default_rng(seed)
        n = int(np.prod(shape)) if shape else 1
        if dt.kind == "b":
            return rng.integers(0, 2, size=shape).astype(dt)
        if dt.kind == "f":
            if fill == "extreme":
                vals = rng.choice(np.array(EDGE_FLOATS, dtype=np.float64), size=n)
            elif fill == "zero":
                vals = np.zeros(n)
            else:
                vals = rng.normal(scale=5.0, size=n)
            limit = float(np.finfo(dt).max)  # what the dtype holds stays finite
            return np.asarray(np.clip(vals, -limit, limit).reshape(shape), dtype=dt)
        info = np.iinfo(dt)
        if fill == "extreme":
            edges = np.array([info.min, info.max, 0, -1 if info.min < 0 else 1, 1],
                             dtype=np.int64 if info.min < 0 else np.uint64)
            return rng.choice(edges, size=n).astype(dt).reshape(shape)
        if fill == "zero":
            return np.zeros(shape, dtype=dt)
        return rng.integers(max(info.min, -3), min(info.max, 60), size=shape, dtype=dt,
                            endpoint=True)

    def shape_for(n: int) -> st.SearchStrategy[tuple[int, ...]]:
        small = st.tuples(*[st.sampled_from((0, 1, 2, 3, 5))] * n)
        if n == 0:
            return st.just(())
        big = max(1, min(spec.max_elements, GIANT))
        giant = st.tuples(st.integers(1, big), *[st.just(1)] * (n - 1))
        realistic = {"covariance": (3, 3), "particles": (8, 3), "route": (4, 2),
                     "cells": (3, 2), "layout": (6, 5), "pieces": (2, 28, 28, 3)}
        options = [small, giant]
        want = realistic.get(names_field)
        if want is not None and len(want) == n:
            options.append(st.just(want))
        return st.one_of(*options)

    ndims = [n for n in spec.ndim if n <= 4]
    return st.builds(
        build, st.sampled_from(spec.dtypes),
        st.sampled_from(ndims).flatmap(shape_for).filter(
            lambda shape: int(np.prod(shape)) <= spec.max_elements),
        st.sampled_from(("random", "extreme", "zero")), st.integers(0, 2**32 - 1))


def strategy_for(annotation: Any, names: Names, name: str = "") -> st.SearchStrategy[Any]:
    """Hostile but well-typed values of `annotation` (field `name`)."""
    if annotation is int:
        return ints
    if annotation is float:
        return floats
    if annotation is bool:
        return st.booleans()
    if annotation is str:
        if name == "request_id" or name == "intervention_id":
            return st.one_of(st.sampled_from(names.request_ids), texts)
        if name in ID_FIELDS:
            return st.one_of(ids(names), texts)
        if name == "timer_id":
            return st.one_of(st.sampled_from(names.timer_ids), texts)
        if name == "task":
            return st.one_of(st.sampled_from(TASKS), texts)
        if name == "reason":
            return st.sampled_from(("awaiting pose", "resume", "", "goal", "finished"))
        return texts
    if annotation is bytes:
        return st.binary(max_size=256)
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is typing.Annotated:
        for m in args[1:]:
            if m is JSONValue:
                return json_values
            if isinstance(m, ArraySpec):
                return _hostile_array(m, name)
        return strategy_for(args[0], names, name)
    if origin is Literal:
        return st.sampled_from(args)
    if origin in (Union, types.UnionType):
        return st.one_of(*[st.none() if a is type(None) else strategy_for(a, names, name)
                           for a in args])
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            inner = strategy_for(args[0], names, name)
            return st.lists(inner, max_size=6).map(tuple)
        return st.tuples(*[strategy_for(a, names, name) for a in args])
    if origin is dict:
        keys = st.one_of(st.sampled_from(EDIT_KEYS + names.peers), texts)
        return st.dictionaries(keys, strategy_for(args[1], names, name), max_size=3)
    if dataclasses.is_dataclass(annotation):
        return body_strategy(annotation, names)  # type: ignore[arg-type]
    raise TypeError(annotation)


def body_strategy(cls: type, names: Names) -> st.SearchStrategy[Any]:
    hints = get_type_hints(cls, include_extras=True)
    return st.builds(cls, **{f.name: strategy_for(hints[f.name], names, f.name)
                             for f in dataclasses.fields(cls) if f.init})


ALL_KINDS: tuple[type[Event], ...] = tuple(
    sorted(REGISTRY.kinds.values(), key=lambda c: c.KIND))


@dataclass
class Context:
    """Where the fuzzed agent stands: its names and the stamp of its last input."""

    names: Names
    now_ns: int


def hostile_envelopes(ctx: Context) -> st.SearchStrategy[Envelope]:
    names = ctx.names
    stamps = st.one_of(st.integers(ctx.now_ns, ctx.now_ns + 10**10),  # in order
                       st.integers(0, max(ctx.now_ns - 1, 0)),  # out of order
                       st.sampled_from((0, U63, ctx.now_ns)))
    return st.sampled_from(ALL_KINDS).flatmap(lambda cls: st.builds(
        Envelope, session=st.just(SESSION), source=ids(names),
        seq=st.one_of(st.integers(0, 20), st.just(U63)), stamp_ns=stamps,
        body=body_strategy(cls, names)))


# ---------------------------------------------------------------- the state's fingerprint


def fingerprint(obj: Any) -> str:
    """A hash of everything reachable from a reducer state (dataclasses, containers,
    arrays, random generators): stronger than a reducer's own digest, which may leave
    out what it does not publish."""
    h = hashlib.sha256()
    seen: set[int] = set()
    alive: list[Any] = []  # what was walked stays alive: no id is reused meanwhile

    def walk(o: Any) -> None:
        if o is None or isinstance(o, bool | int | float | str | bytes | complex):
            h.update(f"{type(o).__name__}:{o!r};".encode())
            return
        if isinstance(o, np.ndarray):
            h.update(f"nd{o.dtype.str}{o.shape};".encode())
            h.update(np.ascontiguousarray(o).tobytes() if o.dtype != object else
                     repr(o.tolist()).encode())
            return
        if isinstance(o, np.generic):
            h.update(repr(o.item()).encode())
            return
        if isinstance(o, enum.Enum):
            h.update(f"enum:{o!r};".encode())
            return
        if isinstance(o, type | types.FunctionType | types.BuiltinFunctionType
                      | types.ModuleType | types.MethodType):
            h.update(f"code:{getattr(o, '__qualname__', o)!s};".encode())
            return
        if id(o) in seen:
            h.update(b"<cycle>")
            return
        seen.add(id(o))
        alive.append(o)
        if isinstance(o, np.random.Generator):
            walk(o.bit_generator.state)
            return
        if isinstance(o, Mapping):
            items = sorted(((fingerprint_key(k), v) for k, v in o.items()),
                           key=lambda kv: kv[0])
            h.update(f"map{len(items)}(".encode())
            for k, v in items:
                h.update(k.encode())
                walk(v)
            h.update(b")")
            return
        if isinstance(o, list | tuple):
            h.update(f"seq{len(o)}(".encode())
            for v in o:
                walk(v)
            h.update(b")")
            return
        if isinstance(o, set | frozenset):
            keys = sorted(fingerprint_key(v) for v in o)
            h.update(f"set{keys}".encode())
            return
        h.update(f"obj:{type(o).__qualname__}(".encode())
        if dataclasses.is_dataclass(o):
            for f in dataclasses.fields(o):
                h.update(f.name.encode())
                walk(getattr(o, f.name))
        else:
            attrs = dict(getattr(o, "__dict__", {}))
            for slot in getattr(type(o), "__slots__", ()):
                if hasattr(o, slot):
                    attrs[slot] = getattr(o, slot)
            walk(attrs)
        h.update(b")")

    walk(obj)
    return h.hexdigest()


def fingerprint_key(k: Any) -> str:
    return k if isinstance(k, str) else repr(k)


# ---------------------------------------------------------------- reducers in a realistic state


@dataclass
class Case:
    """One agent kind in a realistic state, and the names that matter to it."""

    kind: str
    agent_id: str
    reducer: Any
    state: Any
    ctx: Context
    fingerprinted: bool = True
    """Whether rejections are checked with the full `fingerprint` besides the digest."""
    counters: tuple[tuple[str, ...], ...] = ()
    """Counters a rejection may raise (rule 6: rejected, *counted*, published): each an
    attribute path to a `Counter` and its key, e.g. `("counts", "missing_original")`."""


class _Feeder:
    def __init__(self, kind: str, agent_id: str, config: Mapping[str, Any],
                 seed: int = 7) -> None:
        self.kind, self.agent_id = kind, agent_id
        self.reducer = make_reducer(kind)
        self.state = self.reducer.init(agent_id, config, seed)
        self.seq: dict[str, int] = {}
        self.t = 0
        self.outputs: list[Event] = []

    def __call__(self, source: str, body: Event, dt_ns: int = 100_000_000) -> list[Event]:
        self.t += dt_ns
        seq = self.seq.get(source, 0)
        self.seq[source] = seq + 1
        self.state, out = self.reducer.step(self.state, Envelope(SESSION, source, seq, self.t,
                                                                 body))
        self.outputs += out
        return list(out)

    def case(self, counters: tuple[tuple[str, ...], ...] = ()) -> Case:
        rids = tuple(sorted({o.request_id for o in self.outputs
                             if hasattr(o, "request_id")}))
        return Case(self.kind, self.agent_id, self.reducer, self.state,
                    Context(Names.around(self.agent_id, rids), self.t), counters=counters)


@cache
def _puzzle_events() -> tuple[Event, ...]:
    from coordinator.session.puzzle_scenarios import PuzzleSpec, puzzle_events

    spec = PuzzleSpec("puzzle1", "skimage:chelsea", 28, 224, 168)  # 8 x 6 pieces
    return tuple(puzzle_events((spec,), 0))


def _task_and_truth() -> tuple[Event, Event]:
    task, truth = _puzzle_events()
    return task, truth


def _own_request() -> Event:
    """A real request of the puzzle agent (its first merge request)."""
    from bus_schema.events import HelpRequest

    return next(o for o in _puzzle_feeder().outputs if isinstance(o, HelpRequest))


@cache
def _puzzle_feeder_cached() -> _Feeder:
    from coordinator.session.puzzle_scenarios import ASKING

    # Every merge asks (as tests/jisa_puzzle/helpers.py): a request is open.
    f = _Feeder("puzzle", "puzzle1", {"mode": "jisa", **ASKING, "sc_policy": "entropy",
                                      "sc_threshold": 9.0, "sure_score": 0.0})
    task, _ = _task_and_truth()
    f("launcher", task)
    return f


def _puzzle_feeder() -> _Feeder:
    return _puzzle_feeder_cached()


def _build_puzzle() -> Case:
    return copy.deepcopy(_puzzle_feeder()).case()


def _slam_config() -> dict[str, Any]:
    from coordinator.session.slam_scenarios import slam_scenario

    return {p.agent_id: dict(p.config) for p in slam_scenario("jisa").agents}


def _build_coordinator() -> Case:
    from coordinator.session.puzzle_scenarios import puzzle_scenario

    cfg = next(p.config for p in puzzle_scenario("jisa").agents if p.kind == "coordinator")
    f = _Feeder("coordinator", "coordinator", cfg)
    from bus_schema.events import AgentHello

    f("puzzle1", AgentHello("puzzle1", "puzzle", {}, 0, "v"))
    f("robot", AgentHello("robot", "robot", {}, 0, "v"))
    f("arhmd", AgentHello("arhmd", "arhmd", {}, 0, "v"))
    f("puzzle1", _own_request())
    return f.case()


def _build_slam_coordinator() -> Case:
    from bus_schema.events import AgentHello, HelpRequest

    cfg = _slam_config()["coordinator"]
    f = _Feeder("slam-coordinator", "coordinator", cfg)
    f("robot", AgentHello("robot", "robot", {}, 0, "v"))
    f("arhmd", AgentHello("arhmd", "arhmd", {}, 0, "v"))
    robot = _robot_feeder()
    for o in robot.outputs:
        if getattr(o, "layer", None) == "robot" or isinstance(o, HelpRequest):
            f("robot", o, 0)
    return f.case()


def _world_feeder() -> _Feeder:
    from bus_schema.events import Clock

    f = _Feeder("world", "world", _slam_config()["world"])
    for _ in range(4):
        f("launcher", Clock())
    return f


def _build_world() -> Case:
    return _world_feeder().case()


@cache
def _robot_feeder_cached() -> _Feeder:
    from bus_schema.events import Clock
    from bus_schema.slam import SlamCmd, SlamScan

    world = _Feeder("world", "world", _slam_config()["world"])
    robot = _Feeder("robot", "robot", {**_slam_config()["robot"], "particles": 8,
                                       "r_th": 1.01})  # every full update asks
    for _ in range(30):
        for ev in world("launcher", Clock()):
            if isinstance(ev, SlamScan):
                for o in robot("world", ev, 0):
                    if isinstance(o, SlamCmd):
                        world("robot", o, 0)
    return robot


def _robot_feeder() -> _Feeder:
    return _robot_feeder_cached()


def _build_robot() -> Case:
    return copy.deepcopy(_robot_feeder()).case()


def _build_arhmd() -> Case:
    from bus_schema.events import Intervention
    from bus_schema.interventions import HeadsetMapper
    from bus_schema.slam import SlamTruth

    f = _Feeder("arhmd", "arhmd", {**_slam_config()["arhmd"], "publish_every": 1})
    f("coordinator", Intervention("iv", "arhmd", HeadsetMapper(True), "supervisor"))
    f("world", SlamTruth(0, (1.0, 1.0, 0.0), (3.0, 2.5, 0.0)))
    f("world", SlamTruth(1, (1.0, 1.0, 0.0), (3.2, 2.5, 0.1)))
    return f.case()


def _build_sim_supervisor() -> Case:
    from coordinator.session.puzzle_scenarios import puzzle_scenario

    cfg = next(p.config for p in puzzle_scenario("jisa").agents if p.kind == "sim-supervisor")
    f = _Feeder("sim-supervisor", "supervisor", cfg)
    task, truth = _task_and_truth()
    f("launcher", task)
    f("launcher", truth)
    f("puzzle1", _own_request())
    return f.case(counters=(("counts", "missing_original"),))


def _build_slam_supervisor() -> Case:
    from bus_schema.events import HelpRequest
    from bus_schema.slam import SlamMapDelta, SlamTruth

    f = _Feeder("slam-supervisor", "supervisor", _slam_config()["supervisor"])
    f("world", SlamTruth(0, (1.0, 1.0, 0.0), (0.6, 0.6, 0.0)))
    for o in _robot_feeder().outputs:
        if isinstance(o, SlamMapDelta) and o.keyframe:
            f("coordinator", SlamMapDelta("global", 0, True, o.x0, o.y0, o.delta, o.rows,
                                          o.cols, o.index, o.values))
            break
    req = next(o for o in _robot_feeder().outputs if isinstance(o, HelpRequest))
    f("robot", req)
    return f.case(counters=(("counts", "missing_original"),
                            ("puzzle", "counts", "missing_original")))


def _build_console() -> Case:
    from bus_schema.events import AgentHello, SessionStart
    from bus_schema.slam import SlamMapDelta

    f = _Feeder("console", "console", {})
    f("launcher", SessionStart("puzzle", 0, ("coordinator", "puzzle1", "console"),
                               {"agent_kinds": {"puzzle1": "puzzle"}}))
    f("puzzle1", AgentHello("puzzle1", "puzzle", {}, 0, "v"))
    task, _ = _task_and_truth()
    f("launcher", task)
    req = _own_request()
    f("puzzle1", req)
    from bus_schema.events import offer_of

    f("coordinator", offer_of(req))  # type: ignore[arg-type]
    for o in _robot_feeder().outputs:
        if isinstance(o, SlamMapDelta) and o.keyframe:
            f("coordinator", SlamMapDelta("global", 0, True, o.x0, o.y0, o.delta, o.rows,
                                          o.cols, o.index, o.values))
            break
    return f.case()


def _build_log_world() -> Case:
    """Half a log arrived: the next chunk, the timers and the end are all still ahead."""
    from bus_schema.slam import SlamLog

    f = _Feeder("log-world", "world", {"player": "launcher"})
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.1], [1.0, 0.1, 0.2]])
    f("launcher", SlamLog("fuzz.log", 0, 6, np.array([10**8, 2 * 10**8, 3 * 10**8]),
                          np.full((3, 4), 2.0), -1.5, 1.0, 81.0, poses, poses.copy()))
    return f.case()


def _build_simple(kind: str, agent_id: str, config: Mapping[str, Any]) -> Callable[[], Case]:
    def build() -> Case:
        from bus_schema.events import Clock

        f = _Feeder(kind, agent_id, config)
        f("launcher", Clock())
        return f.case()

    return build


SCRIPT = [{"at_s": 1.0, "kind": "help.response",
           "body": {"request_id": "puzzle1-1", "decision": "decline"}},
          {"at_s": 2.0, "kind": "intervention",
           "body": {"intervention_id": "s-1", "target": "puzzle1",
                    "body": {"type": "puzzle.delete_pieces", "cluster": 7, "pieces": [40]}}}]

REDUCERS: dict[str, Callable[[], Case]] = {
    "load": _build_simple("load", "load", {"burst": 2, "size": 64}),
    "asker": _build_simple("asker", "asker", {"period_s": 0.5}),
    "echo": _build_simple("echo", "echo", {}),
    "coordinator": _build_coordinator,
    "puzzle": _build_puzzle,
    "sim-supervisor": _build_sim_supervisor,
    "console": _build_console,
    "world": _build_world,
    "log-world": _build_log_world,
    "robot": _build_robot,
    "arhmd": _build_arhmd,
    "slam-coordinator": _build_slam_coordinator,
    "slam-supervisor": _build_slam_supervisor,
    "scripted": _build_simple("scripted", "scripted", {"script": SCRIPT}),
}
assert set(REDUCERS) == set(AGENT_KINDS), "every agent kind of the catalogue is fuzzed"


@cache
def base_case(kind: str) -> Case:
    return REDUCERS[kind]()


def fresh(kind: str) -> Case:
    """A copy of the kind's realistic state, for one example."""
    base = base_case(kind)
    return dataclasses.replace(base, state=copy.deepcopy(base.state))


# ---------------------------------------------------------------- the properties


@dataclass
class Problem:
    kind: str
    what: str
    """crash, unencodable output, or state changed on rejection."""
    event: Envelope
    detail: str

    def signature(self) -> tuple[str, str, str, str]:
        """What makes two problems the same bug: kind, what, input kind, where."""
        return (self.kind, self.what, self.event.kind, self.detail.splitlines()[-1][:160])


@dataclass
class Tally:
    inputs: int = 0
    rejections: int = 0
    problems: list[Problem] = field(default_factory=list)


def wire_round_trip(env: Envelope) -> Envelope:
    """The input as an agent gets it: encoded and decoded by the codec."""
    return decode(encode(env))


def _round_trips(agent_id: str, stamp_ns: int, seq: int, out: Event) -> str | None:
    try:
        if not isinstance(out, Event):
            return f"output {out!r} is not an event"
        env = Envelope(SESSION, agent_id, seq, min(max(stamp_ns, 0), U63), out)
        wire = encode(env)
        back = decode(wire)
        if encode(back) != wire:
            return f"{out.KIND} does not re-encode to the same bytes"
    except (BusSchemaError, OverflowError, TypeError, ValueError) as exc:
        return f"{type(out).__name__}: {type(exc).__name__}: {exc}"
    return None


def is_rejection(env: Envelope, outs: Any) -> bool:
    """Every output is an `error` that names the input."""
    outs = list(outs)
    return bool(outs) and all(isinstance(o, Error) and o.rejected_id == env.id for o in outs)


def _counter(state: Any, path: tuple[str, ...]) -> tuple[Any, str]:
    *attrs, key = path
    obj = state
    for a in attrs:
        obj = getattr(obj, a)
    return obj, key


def _uncounted(case: Case, before: list[int]) -> Callable[[], None]:
    """Put the rejection counters back to `before` for a comparison; returns the undo."""
    now = []
    for path, old in zip(case.counters, before, strict=True):
        counter, key = _counter(case.state, path)
        now.append(counter.get(key))
        if old:
            counter[key] = old
        else:
            counter.pop(key, None)

    def undo() -> None:
        for path, value in zip(case.counters, now, strict=True):
            counter, key = _counter(case.state, path)
            if value is not None:
                counter[key] = value

    return undo


def feed(case: Case, env: Envelope, tally: Tally) -> None:
    """Step `case` with `env`; record in `tally` what breaks the properties."""
    r = case.reducer
    tally.inputs += 1
    counted = [_counter(case.state, p)[0].get(_counter(case.state, p)[1], 0)
               for p in case.counters]
    digest = r.digest(case.state)
    print_before = fingerprint(case.state) if case.fingerprinted else ""
    try:
        case.state, outs = r.step(case.state, env)
        outs = list(outs)
    except Exception:  # the property under test: nothing escapes a step
        tally.problems.append(Problem(case.kind, "crash", env, traceback.format_exc(limit=-3)))
        case.state = copy.deepcopy(base_case(case.kind).state)  # what a restart would be
        return
    for i, o in enumerate(outs):
        why = _round_trips(case.agent_id, env.stamp_ns, i, o)
        if why is not None:
            tally.problems.append(Problem(case.kind, "unencodable output", env, why))
    if is_rejection(env, outs):
        tally.rejections += 1
        undo = _uncounted(case, counted)
        after = r.digest(case.state)
        same = fingerprint(case.state) == print_before if case.fingerprinted else True
        undo()
        if after != digest:
            tally.problems.append(Problem(case.kind, "state changed on rejection", env,
                                          f"digest {digest} -> {after}: "
                                          f"{outs[0].reason}"))  # type: ignore[attr-defined]
        elif not same:
            tally.problems.append(Problem(case.kind, "state changed on rejection", env,
                                          "the digest holds but the state changed: "
                                          f"{outs[0].reason}"))  # type: ignore[attr-defined]


def check(kind: str, events: list[Envelope], tally: Tally | None = None) -> Tally:
    """Feed `events` (through the codec) to a fresh copy of `kind`'s realistic state."""
    tally = tally if tally is not None else Tally()
    case = fresh(kind)
    for env in events:
        try:
            wired = wire_round_trip(env)
        except BusSchemaError as exc:  # not well-typed after all: the codec's own tests
            tally.problems.append(Problem(kind, "input the codec refuses", env, str(exc)))
            continue
        feed(case, wired, tally)
    return tally


def inputs_for(kind: str, max_events: int = 4) -> st.SearchStrategy[list[Envelope]]:
    ctx = base_case(kind).ctx
    return st.lists(hostile_envelopes(ctx), min_size=1, max_size=max_events)
