"""Hostile input: every service free-running (--realtime shells on one isolated session) fed
>= 100,000 hostile payloads on every input key of the topology. No crash, no non-finite or
out-of-limit command on cmd/drive or cmd/turntable, every refusal counted in the status.

Payloads are built before the clock starts (a seeded generator) and sent in bursts. The
services run with small frames (PARAMS) and the valid bodies are of those sizes, so a
schema-valid hostile value reaches each Logic.step's real arithmetic. The same payloads
also go to each Logic.step in-process (deterministic: the figures of a seed are its own),
where the only raise allowed is a named size refusal (SIZE_REFUSALS) and a warning is an
error (pytest's filterwarnings, which the shells' threads obey too).
"""

import copy
import functools
import math
import random
import re
import time

import msgpack
import numpy as np
import pytest

from services.common import bus, codec, vectors
from services.common.bus import key
from services.common.launch import make_logic
from services.common.runtime import ServiceShell
from services.common.topology import ROBOT_EXTRAS, SERVICE_ORDER, load_topology
from tests.grids import FREE, uniform_grid

TOPO = load_topology()
# every robot node with inputs (the sources have none; the referee is the simulator)
# every node with inputs: the pipeline, the extras and the optional ones (people)
OPTIONAL = tuple(s.name for s in TOPO.services.values() if s.only_with)
FUZZED = (*SERVICE_ORDER, *ROBOT_EXTRAS, *OPTIONAL)
INPUT_KEYS = sorted({k for name in FUZZED for k in TOPO.services[name].inputs})
# the only raises allowed: a frame or array of another size than the params', refused
# with its shape named (their means, cells and sums are made for one size)
SIZE_REFUSALS = {
    "kinect": "depth image (#",
    "people": "depth image (#",
    "decider": "has shape (#",
}
TOTAL = 100_000
SEED = 2212  # any seed: the assertions hold for every payload, not for this set
V_MAX, W_MAX = 0.5, 1.5  # the referee profile's drive limits (and cmd.drive's bounds)
HEAD_LIMIT, HEAD_RATE = 2.9670597, 2.0943951

BAD_VALUES = [
    "x",
    "",
    [],
    {},
    None,
    True,
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    2**63,
    -(2**63),
    -1,
    -1e9,
    [[1, 2], [3]],
    {"shape": [2], "dtype": "float64", "data": b"\0" * 8},
    {"shape": [1, 1], "dtype": "float64", "data": b"\xff" * 8},  # a NaN array
]
EXTREME_NUMBERS = [0.0, -0.0, 5e-324, 1e300, -1e300, 3.0, -3.0, 1e6, -1e6]


def header(schema: str, rng: random.Random) -> dict:
    stamp = rng.choice([rng.randrange(0, 10**12), 0, 2**62, -(2**40)])
    return codec.make_header(schema, stamp_ns=stamp, tick=-1, seq=rng.randrange(1000), sender="f")


def paths(value, prefix=()):
    """Every (path) to a field, list item or array inside a decoded body."""
    out = []
    if isinstance(value, dict) and set(value) != {"shape", "dtype", "data"}:
        for k, v in value.items():
            out.append((*prefix, k))
            out += paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out.append((*prefix, i))
            out += paths(v, (*prefix, i))
    return out


def set_at(body, path, value):
    target = body
    for p in path[:-1]:
        target = target[p]
    target[path[-1]] = value


def get_at(body, path):
    for p in path:
        body = body[p]
    return body


# Every service configured for small frames (a 12 x 16 depth image, 4 cells as the vectors'
# arrays have, a 2 m grid of 0.1 m cells), and valid bodies of those sizes: a schema-valid
# hostile value then reaches each Logic.step's real arithmetic, not a size refusal, and a
# payload stays cheap. The shells and the in-process runs below are made with these params.
DEPTH_H, DEPTH_W, CELLS = 12, 16, 4
PARAMS = {
    "kinect": {
        "width": DEPTH_W,
        "height": DEPTH_H,
        "cells": CELLS,
        "top_trim": 1,
        "bottom_trim": 3,
    },
    "ultrasonic": {"cells": CELLS, "width": DEPTH_W},
    "mapper": {
        "width_px": DEPTH_W,
        "height_px": DEPTH_H,
        "size_m": 2.0,
        "resolution_m": 0.1,
        "recentre_m": 0.5,
    },
    "decider": {"cells": CELLS},
    "locker": {"cells": CELLS},
    "people": {"width": DEPTH_W, "height": DEPTH_H},
}


def depth_frame() -> np.ndarray:
    """A wall at 2 m, a box at 0.8 m in columns 4-7, one dropout high up (mm)."""
    image = np.full((DEPTH_H, DEPTH_W), 2000, np.uint16)
    image[3:10, 4:8] = 800
    image[1, 12] = 0
    return image


def ir_frame() -> np.ndarray:
    """Two saturated 2 x 2 LEDs 10 px apart on a dark 24 x 32 frame: a visible marker."""
    image = np.full((24, 32), 10, np.uint8)
    image[8:10, 10:12] = 255
    image[8:10, 20:22] = 255
    return image


SMALL = {"kinect.depth": {"image": depth_frame()}, "airmt.frame": {"image": ir_frame()}}


@functools.cache
def _packed(schema: str) -> dict:
    body = SMALL.get(schema) or vectors.samples()[schema]
    return {k: (codec.pack_array(v) if isinstance(v, np.ndarray) else v) for k, v in body.items()}


def make(name: str):
    """A service's logic as the fuzz runs it (small frames)."""
    return make_logic(name, PARAMS.get(name))


def valid_body(schema: str) -> dict:
    """A valid body of the fuzz's sizes, arrays packed (a fresh copy each call)."""
    return copy.deepcopy(_packed(schema))


def random_msgpack(rng: random.Random, depth: int = 0):
    kind = rng.randrange(7 if depth < 3 else 4)
    if kind == 0:
        return rng.randrange(-(2**63), 2**63)
    if kind == 1:
        return rng.choice([rng.random(), math.nan, math.inf, -1e308])
    if kind == 2:
        return rng.choice(["", "header", "v", "\x00", "é" * 3])
    if kind == 3:
        return rng.randbytes(rng.randrange(8))
    if kind == 4:
        return [random_msgpack(rng, depth + 1) for _ in range(rng.randrange(4))]
    keys = ["header", "v", "w", "angle", "image", "bodies", rng.choice(["x", "ranges_mm"])]
    return {rng.choice(keys): random_msgpack(rng, depth + 1) for _ in range(rng.randrange(4))}


def extreme_array(rng: random.Random, array: dict) -> dict:
    """The same dtype, another size or extreme finite values (schema-valid unless x-shape)."""
    dtype = np.dtype(array["dtype"])
    shape = rng.choice([[0], [1], [3], [0, 0], [1, 1], [2, 700]]) if rng.random() < 0.5 else None
    shape = shape or array["shape"]
    n = math.prod(shape)
    if dtype.kind == "f":
        values = np.array([rng.choice(EXTREME_NUMBERS) for _ in range(n)], dtype=dtype)
    else:
        info = np.iinfo(dtype)
        values = np.array([rng.choice([info.min, info.max, 0]) for _ in range(n)], dtype=dtype)
    return codec.pack_array(values.reshape(shape))


def mutate(schema: str, rng: random.Random) -> bytes:
    """One hostile payload for a key of `schema`."""
    kind = rng.randrange(10)
    if kind == 0:
        return rng.randbytes(rng.randrange(64))
    if kind == 1:
        return msgpack.packb(random_msgpack(rng), use_bin_type=True)
    msg = {"header": header(schema, rng), **valid_body(schema)}
    if kind == 2:  # the header itself
        field = rng.choice(list(msg["header"]))
        msg["header"][field] = rng.choice(BAD_VALUES + [0, 99, "kinect.depth"])
    elif kind == 3 and len(msg) > 2:  # a field missing
        del msg[rng.choice([k for k in msg if k != "header"])]
    else:
        where = paths({k: v for k, v in msg.items() if k != "header"})
        if where:
            path = rng.choice(where)
            old = get_at(msg, path)
            if kind < 7:  # one field of the wrong type or value
                set_at(msg, path, rng.choice(BAD_VALUES))
            elif isinstance(old, dict) and set(old) == {"shape", "dtype", "data"}:
                set_at(msg, path, extreme_array(rng, old))  # schema-valid hostile
            elif isinstance(old, float):
                set_at(msg, path, rng.choice(EXTREME_NUMBERS))
            elif isinstance(old, int) and not isinstance(old, bool):
                set_at(msg, path, rng.choice([0, -1, 65535, 2**31, -(2**31)]))
            elif isinstance(old, list):
                set_at(msg, path, old[:0] if rng.random() < 0.5 else old * 3)
    try:
        return msgpack.packb(msg, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return rng.randbytes(8)


def build_payloads(total: int, seed: int):
    """[(key, payload, the decoded message or None when the codec refuses it)] round-robin
    over every input key."""
    rng = random.Random(seed)
    out = []
    for i in range(total):
        topic = INPUT_KEYS[i % len(INPUT_KEYS)]
        schema = TOPO.schema_of(topic)
        payload = mutate(schema, rng)
        try:
            msg = codec.decode(payload, schema)
        except codec.MessageError:
            msg = None
        out.append((topic, payload, msg))
    return out


def check_drive(msg) -> str | None:
    v, w = msg["v"], msg["w"]
    if not (math.isfinite(v) and math.isfinite(w)) or abs(v) > V_MAX or abs(w) > W_MAX:
        return f"cmd/drive {v}, {w}"
    return None


def check_head(msg) -> str | None:
    a, r = msg["angle"], msg["rate"]
    if (
        not (math.isfinite(a) and math.isfinite(r))
        or abs(a) > HEAD_LIMIT
        or not 0 <= r <= HEAD_RATE
    ):
        return f"cmd/turntable {a}, {r}"
    return None


class Commands:
    """Every cmd/* payload the statemachine published, checked raw (decoded without the
    codec's own bounds, then by hand)."""

    def __init__(self, session, robot):
        self.count, self.bad = {"cmd/drive": 0, "cmd/turntable": 0}, []
        check = {"cmd/drive": check_drive, "cmd/turntable": check_head}
        self.subs = [
            session.declare_subscriber(key(robot, t), self._on(t, check[t])) for t in check
        ]

    def _on(self, topic, check):
        def on(sample):
            msg = msgpack.unpackb(sample.payload.to_bytes())
            self.count[topic] += 1
            problem = check(msg)
            if problem:
                self.bad.append(problem)

        return on

    def close(self):
        for s in self.subs:
            s.undeclare()


@pytest.fixture(scope="module")
def payloads():
    return build_payloads(TOTAL, SEED)


def status_of(session, robot, name):
    reply = session.get(key(robot, f"{name}/status")).recv()
    return msgpack.unpackb(reply.ok.payload.to_bytes())


def settled_statuses(session, robot, names, timeout_s: float = 30.0) -> dict:
    """Every service's status once its counts stop moving: read every 0.25 s until two reads
    in a row agree on what each received and dropped (a loaded machine still works through
    the last bursts 0.5 s after them: a status read then missed 10 of 5560 refusals in a CI
    run beside two suites)."""

    def counts(statuses):
        return {n: (st["received"], st["dropped"]) for n, st in statuses.items()}

    deadline = time.monotonic() + timeout_s
    last = {name: status_of(session, robot, name) for name in names}
    while time.monotonic() < deadline:
        time.sleep(0.25)
        now = {name: status_of(session, robot, name) for name in names}
        if counts(now) == counts(last):
            return now
        last = now
    return last


def fault_problems(name: str, faults: dict) -> list[str]:
    """Fault types a service must not have: anything but its named size refusal."""
    allowed = {"ValueError"} if name in SIZE_REFUSALS else set()
    return [f"{name}: {kind} x {n}" for kind, n in faults.items() if kind not in allowed]


def test_hostile_payloads_free_running(payloads):
    robot = "fuzz"
    with bus.open_session(bus.isolated_config()) as session:
        shells = [
            ServiceShell(session, name, make(name), robot=robot, realtime=True) for name in FUZZED
        ]
        commands = Commands(session, robot)
        pubs = {t: session.declare_publisher(key(robot, t)) for t in INPUT_KEYS}
        try:
            for i in range(0, len(payloads), 500):  # bursts of 500, a breath between
                for topic, payload, _ in payloads[i : i + 500]:
                    pubs[topic].put(payload)
                time.sleep(0.001)
            time.sleep(0.5)  # the statemachine's clock steps on: still commands
            statuses = settled_statuses(session, robot, FUZZED)
            alive = [s._worker.is_alive() for s in shells]
        finally:
            for p in pubs.values():
                p.undeclare()
            commands.close()
            for s in shells:
                s.close()
    print({n: (s["steps"], s["faults"], s["logic"]) for n, s in statuses.items()})
    assert all(alive)
    assert commands.bad == [], commands.bad[:5]
    assert commands.count["cmd/drive"] > 1000 and commands.count["cmd/turntable"] > 1000
    # no warning, no raise but a named size refusal; the state machine never raises
    problems = [p for n in FUZZED for p in fault_problems(n, statuses[n]["faults"])]
    assert problems == []
    sent: dict[str, int] = {}
    refused: dict[str, int] = {}
    for topic, _, msg in payloads:
        sent[topic] = sent.get(topic, 0) + 1
        refused[topic] = refused.get(topic, 0) + (msg is None)
    for name in FUZZED:
        st = statuses[name]
        first = TOPO.services[name].inputs[0]
        # each of the fuzzer's own first-input messages the codec let through gave a step
        # (or, for kinect and decider, a size refusal), and most of the steps ran the real
        # path (how many more depends on which hostile sizes the free-running join paired)
        faults = sum(st["faults"].values())
        assert st["steps"] + faults >= sent[first] - refused[first], name
        assert st["steps"] > faults, name
        for topic in TOPO.services[name].inputs:
            # every refusal counted: ours, and none of the services' own messages
            assert st["dropped"].get(topic, 0) == refused[topic], (name, topic)
            own = [s for s in FUZZED if topic in TOPO.services[s].outputs]
            assert st["received"].get(topic, 0) >= sent[topic] - refused[topic], (name, topic)
            if not own:
                assert st["received"].get(topic, 0) == sent[topic] - refused[topic]
    assert statuses["statemachine"]["clock_steps"] >= 1
    # the hostile but schema-valid values the services refuse themselves, counted
    assert statuses["statemachine"]["logic"]["refused_input"] > 0
    assert statuses["mapper"]["logic"]["refused_pose"] > 0
    assert statuses["locker"]["logic"]["implausible_body"] > 0


def test_the_payloads_cover_every_key_and_kind(payloads):
    assert len(payloads) >= 100_000
    for topic in INPUT_KEYS:
        mine = [msg is None for t, _, msg in payloads if t == topic]
        assert any(mine) and not all(mine), topic  # refused ones and schema-valid hostile ones


def test_the_fuzz_covers_every_node_and_key_of_the_topology():
    """The keys come from the topology: a new node (the mapper) or key (mapper/grid) is in."""
    nodes = [s.name for s in TOPO.services.values() if s.inputs and s.name != "referee"]
    assert sorted(nodes) == sorted(FUZZED)
    assert set(INPUT_KEYS) == {k for n in nodes for k in TOPO.services[n].inputs}
    assert "mapper/grid" in TOPO.services["statemachine"].inputs
    assert set(TOPO.services["mapper"].inputs) <= set(INPUT_KEYS)
    assert "mapper/grid" in INPUT_KEYS


# ---------------------------------------------------------------- each logic in-process


def checked_outputs(name: str, outputs: dict) -> list[str]:
    """What is wrong with a step's outputs: one its schema refuses (a non-finite number, a
    value beyond a bound), a command beyond the robot's limits."""
    problems = []
    for topic, body in outputs.items():
        schema = TOPO.schema_of(topic)
        try:
            codec.decode(codec.encode(schema, body, **HDR), schema)
        except (codec.MessageError, ValueError, TypeError) as e:
            problems.append(f"{name} -> {topic}: {e}")
    check = {"cmd/drive": check_drive, "cmd/turntable": check_head}
    for topic, body in outputs.items():
        problem = check.get(topic, lambda _: None)(body)
        if problem:
            problems.append(problem)
    return problems


def run_in_process(payloads) -> dict:
    """Each payload the codec accepts, handed to every logic it is an input of, as a shell
    in real time does: the newest of each input, a step on each message of the first; a
    step that raised is undone. Per service: steps, raises by type and reason, problems."""
    logics = {n: make(n) for n in FUZZED}
    newest: dict[str, dict] = {n: {} for n in FUZZED}
    runs = {n: {"steps": 0, "raised": {}, "problems": []} for n in FUZZED}
    readers = {t: [n for n in FUZZED if t in TOPO.services[n].inputs] for t in INPUT_KEYS}
    for topic, _, msg in payloads:
        if msg is None:
            continue  # refused by the codec: never reaches a logic
        for name in readers[topic]:
            spec, run = TOPO.services[name], runs[name]
            newest[name][topic] = msg
            if topic != spec.inputs[0]:
                continue
            inputs = {t: newest[name].get(t) for t in spec.inputs}
            out = shell_step(logics[name], inputs, msg["header"]["stamp_ns"] / 1e9)
            if isinstance(out, Exception):
                why = f"{type(out).__name__}: {re.sub(r'[0-9]+', '#', str(out))}"
                run["raised"][why] = run["raised"].get(why, 0) + 1
                continue
            run["steps"] += 1
            run["problems"] += checked_outputs(name, out)
    return runs


def test_every_logic_in_process_runs_its_real_path_and_raises_only_size_refusals(payloads):
    runs = run_in_process(payloads)
    print({n: (r["steps"], r["raised"]) for n, r in runs.items()})
    for name, run in runs.items():
        assert run["problems"] == [], (name, run["problems"][:3])
        allowed = SIZE_REFUSALS.get(name)
        wrong = [w for w in run["raised"] if not (allowed and allowed in w)]
        assert wrong == [], (name, wrong)
        assert run["steps"] > sum(run["raised"].values()), name  # the real path, mostly
    assert runs["statemachine"]["raised"] == {}


# ---------------------------------------------------------------- no poisoned state


HDR = {"stamp_ns": 10**9, "tick": -1, "seq": 0, "sender": "f"}


def valid_inputs(name: str) -> dict:
    """Valid decoded inputs of the fuzz's sizes for a service."""
    out = {}
    for topic in TOPO.services[name].inputs:
        schema = TOPO.schema_of(topic)
        body = SMALL.get(schema) or vectors.samples()[schema]
        out[topic] = codec.decode(codec.encode(schema, body, **HDR), schema)
    return out


def shell_step(logic, inputs, t):
    """As ServiceShell._step: the outputs, or the exception (the step undone) when it raised."""
    saved = logic.snapshot() if hasattr(logic, "snapshot") else None
    try:
        return logic.step(inputs, t)
    except Exception as e:
        if saved is not None:
            logic.restore(saved)
        return e


def same(a, b) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def hostile_inputs(name: str, rng: random.Random, trials: int):
    """(topic, decoded hostile message) the codec accepts, for inputs of `name`."""
    for _ in range(trials):
        topic = rng.choice(TOPO.services[name].inputs)
        schema = TOPO.schema_of(topic)
        try:
            yield topic, codec.decode(mutate(schema, rng), schema)
        except codec.MessageError:
            continue  # refused: never reaches a logic


AFTER = 3  # valid steps checked after each hostile one


@pytest.mark.parametrize("name", FUZZED)
def test_a_hostile_input_leaves_no_poisoned_state(name):
    """After each schema-valid hostile input: when the step raised, the next valid inputs
    give what a logic that never saw it gives; when it did not, they still give outputs
    every receiver accepts (finite, within the schemas' bounds and the robot's limits).
    Both kinds must occur where they can: a service that cannot raise on them is held
    to the second, on every one of its hostile inputs."""
    rng = random.Random(SEED)
    good = valid_inputs(name)
    raised = accepted = 0
    for trial, (topic, hostile) in enumerate(hostile_inputs(name, rng, 300)):
        fresh, fed = make(name), make(name)
        fresh.step(copy.deepcopy(good), 1.0)
        fed.step(copy.deepcopy(good), 1.0)
        out = shell_step(fed, {**copy.deepcopy(good), topic: hostile}, 1.05)
        if isinstance(out, Exception):
            raised += 1
            assert name in SIZE_REFUSALS, (name, topic, trial, out)
        else:
            accepted += 1
            assert checked_outputs(name, out) == [], (name, topic, trial)
        for k in range(2, 2 + AFTER):
            t = 1.0 + 0.1 * k
            b = fed.step(copy.deepcopy(good), t)
            assert checked_outputs(name, b) == [], (name, topic, trial, k)
            if isinstance(out, Exception):
                assert same(fresh.step(copy.deepcopy(good), t), b), (name, topic, trial)
    print(name, "raised on", raised, "accepted", accepted, "hostile inputs")
    assert accepted >= 30  # of 300 trials: the others are refused by the codec
    assert raised >= 3 if name in SIZE_REFUSALS else raised == 0


def raise_at_the_end(logic, monkeypatch):
    """Make each step raise after it made all its changes (the worst place to raise)."""
    real = logic.step

    def step(inputs, t):
        real(inputs, t)
        raise RuntimeError("late")

    monkeypatch.setattr(logic, "step", step)
    return lambda: monkeypatch.setattr(logic, "step", real)


@pytest.mark.parametrize("name", FUZZED)
def test_a_step_that_raised_late_is_undone(name, monkeypatch):
    """Every logic with state undoes a step that raised after it changed everything: the
    next outputs equal those of a logic that never made that step."""
    good = valid_inputs(name)
    moved = {**good}
    if "state/odometry" in good:  # a step that moves the robot changes the most
        moved["state/odometry"] = {**good["state/odometry"], "x": 2.3, "yaw": 0.4}
    fresh, fed = make(name), make(name)
    for t in (1.0, 1.1):
        fresh.step(copy.deepcopy(good), t)
        fed.step(copy.deepcopy(good), t)
    back = raise_at_the_end(fed, monkeypatch)
    assert isinstance(shell_step(fed, copy.deepcopy(moved), 1.2), RuntimeError)
    back()
    for t in (1.2, 1.3, 1.4):
        assert same(fresh.step(copy.deepcopy(good), t), fed.step(copy.deepcopy(good), t)), name


def test_a_statemachine_step_that_raised_late_is_undone(monkeypatch):
    """The statemachine raising inside its step, after it changed its memory."""
    from services.statemachine import logic as sm

    good = valid_inputs("statemachine")
    fresh, fed = make("statemachine"), make("statemachine")
    for t in (1.0, 1.1):
        fresh.step(copy.deepcopy(good), t)
        fed.step(copy.deepcopy(good), t)
    real = sm.encounter_on
    monkeypatch.setattr(sm, "encounter_on", lambda *a: 1 / 0)  # in remember(), last
    assert isinstance(shell_step(fed, copy.deepcopy(good), 1.2), ZeroDivisionError)
    monkeypatch.setattr(sm, "encounter_on", real)
    for t in (1.2, 1.3, 1.4):
        assert same(fresh.step(copy.deepcopy(good), t), fed.step(copy.deepcopy(good), t))


# ---------------------------------------------------------------- hostile grids


def hostile_grid(rng: random.Random, pose) -> dict:
    """A schema-valid mapper/grid: any size and resolution, placed anywhere (also right on
    the robot, full of lethal cells), extreme finite numbers everywhere."""
    width, height = rng.choice([1, 2, 7, 40]), rng.choice([1, 3, 40])
    resolution = rng.choice([0.001, 0.05, 0.1, 1.0, 9.0, 1e6, 1e300])
    place = rng.choice(["robot", "far", "extreme"])
    if place == "robot":
        origin = [pose[0] - width * resolution / 2, pose[1] - height * resolution / 2]
    elif place == "far":
        origin = [rng.uniform(-1e6, 1e6), rng.uniform(-1e6, 1e6)]
    else:
        origin = [rng.choice(EXTREME_NUMBERS + [1e308, -1e308]) for _ in range(2)]
    robot = list(pose) if rng.random() < 0.7 else [rng.choice([1e308, -1e300, 5e-324, 0.0])] * 3
    fill = rng.choice([254, 255, 0, None])
    cells = np.full((height, width), fill, np.uint8) if fill is not None else None
    if cells is None:
        cells = np.array(
            [rng.choice([0, 1, 128, 253, 254, 255]) for _ in range(width * height)], np.uint8
        ).reshape(height, width)
    body = {"origin": origin, "resolution": resolution, "frame": "odom", "width": width}
    body.update({"height": height, "robot": robot, "cells": cells})
    body["top"] = np.array(
        [rng.choice([0, 1, 80, 254, 255]) for _ in range(width * height)], np.uint8
    ).reshape(height, width)
    return body


def test_a_hostile_grid_never_gives_a_bad_command():
    """500 x 4 schema-valid hostile grids (through the codec) into a state machine that is
    approaching her, turning and reversing: it never raises and every command is finite
    and within the limits; a grid can only ever stop it."""
    rng = random.Random(SEED)
    good = valid_inputs("statemachine")
    for k in range(500):
        logic = make("statemachine")
        inputs = copy.deepcopy(good)
        subject = inputs["locker/subject"]
        subject["range_m"] = rng.choice([0.3, 2.5, 5.0])  # too near, in the zone, far
        subject["bearing"] = rng.choice([0.0, 0.6, -1.2])
        pose = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3))
        inputs["state/odometry"] = {**inputs["state/odometry"], "x": pose[0], "y": pose[1]}
        inputs["state/odometry"]["yaw"] = pose[2]
        free = []
        for step in range(4):
            grid = hostile_grid(rng, pose)
            msg = codec.encode("mapper.grid", grid, **HDR)
            inputs["mapper/grid"] = codec.decode(msg, "mapper.grid")
            out = logic.step(inputs, 1.0 + 0.1 * step)
            assert checked_outputs("statemachine", out) == [], (k, step, grid)
            free.append(out["cmd/drive"])
        # the same tick with a grid that knows nothing in the way moves at least as fast: a
        # grid only takes speed away (without any grid the base does not move at all)
        bare = make("statemachine")
        for step in range(4):
            clear = {**inputs, "mapper/grid": free_grid_at(pose)}
            without = bare.step(clear, 1.0 + 0.1 * step)["cmd/drive"]
            assert abs(free[step]["v"]) <= abs(without["v"]) + 1e-12, (k, step)


def free_grid_at(pose) -> dict:
    """10 x 10 m of free 5 cm cells round `pose`."""
    return {**uniform_grid(FREE, centre=pose[:2]), "robot": list(pose)}


def test_a_silent_input_gives_stop_commands_within_the_stale_limit():
    """Driving at 10 Hz, then every input goes silent: the statemachine's own clock gives
    v = w = 0 within stale_s (plus one clock period), and the head goes back to scanning."""
    robot = "silent"
    spec = TOPO.services["statemachine"]
    body = {
        "locker/subject": {
            "locked": True,
            "id": 4,
            "pixel": [256.0, 200.0],
            "offset": [0.0, 0.0],
            "bearing": 0.0,
            "range_m": 5.0,
            "distance_px": 1.0,
            "how": "marker",
            "marker_visible": True,
            "cell": 256.0,
            "chest_state": "tracked",
            "suspects": [],
        },
        "decider/verdict": valid_body("decider.verdict"),
        "mapper/grid": vectors.grid_sample(),
        "ultrasonic/ranges": {
            "ranges_m": np.array([1.2, np.nan, 4.0, 0.5, 3.5, 0.8, np.nan, 0.5]),
            "bearings": np.deg2rad(np.arange(8) * 45.0),
            "head_angle": 0.25,
            "perimeter_m": np.full(512, 1.2),
            "repulsion": np.full(512, -0.01),
        },
        "state/turntable": {"angle": 0.0, "rate": 0.0},
        "state/odometry": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v": 0.0, "w": 0.0},
        "kinect/bodies": {"bodies": []},
    }
    seen = []
    with bus.open_session(bus.isolated_config()) as session:
        logic = make_logic("statemachine", {"lost_s": 0.5})
        shell = ServiceShell(session, "statemachine", logic, robot=robot, realtime=True)

        def on(sample):
            msg = codec.decode(sample.payload.to_bytes())
            seen.append((time.monotonic(), msg))

        subs = [
            session.declare_subscriber(key(robot, t), on)
            for t in ("cmd/drive", "statemachine/state")
        ]
        pubs = {t: session.declare_publisher(key(robot, t)) for t in spec.inputs}
        try:
            t0 = time.monotonic()
            for k in range(10):
                stamp = int((t0 + 0.1 * k) * 1e9)
                for topic in reversed(spec.inputs):  # the first input last: it steps
                    schema = TOPO.schema_of(topic)
                    pubs[topic].put(codec.encode(schema, body[topic], **{**HDR, "stamp_ns": stamp}))
                time.sleep(0.1)
            silent_at = time.monotonic()
            time.sleep(1.5)
        finally:
            for s in subs:
                s.undeclare()
            for p in pubs.values():
                p.undeclare()
            shell.close()
    drives = [(at, m) for at, m in seen if m["header"]["schema"] == "cmd.drive"]
    before = [m["v"] for at, m in drives if at < silent_at]
    assert max(before) > 0.1  # it was driving
    stop = next(at for at, m in drives if at > silent_at and m["v"] == 0.0 and m["w"] == 0.0)
    assert stop - silent_at <= spec.stale_s + 1.0 / spec.clock_hz + 0.1
    after = [m for at, m in drives if at > stop]
    assert len(after) >= 5 and all(m["v"] == 0.0 and m["w"] == 0.0 for m in after)
    heads = [m["head"] for at, m in seen if m["header"]["schema"] == "statemachine.state"]
    assert heads[-1] == "scan"
