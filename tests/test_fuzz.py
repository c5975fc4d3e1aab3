"""Hostile input: every service free-running (--realtime shells on one isolated session) fed
>= 100,000 hostile payloads on every input key of the topology. No crash, no non-finite or
out-of-limit command on cmd/drive or cmd/turntable, every refusal counted in the status.

Payloads are built before the clock starts (a seeded generator) and sent in bursts.
"""

import copy
import functools
import math
import random
import time

import msgpack
import numpy as np
import pytest

from services.common import bus, codec, vectors
from services.common.bus import key
from services.common.launch import make_logic
from services.common.runtime import ServiceShell
from services.common.topology import SERVICE_ORDER, load_topology

TOPO = load_topology()
INPUT_KEYS = sorted({k for name in SERVICE_ORDER for k in TOPO.services[name].inputs})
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


@functools.cache
def _samples() -> dict:
    return vectors.samples()


def valid_body(schema: str) -> dict:
    """The vectors' sample body with its arrays packed (a fresh copy each call)."""
    body = copy.deepcopy(_samples()[schema])
    return {k: (codec.pack_array(v) if isinstance(v, np.ndarray) else v) for k, v in body.items()}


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
    """[(key, payload, refused by the codec?)] round-robin over every input key."""
    rng = random.Random(seed)
    out = []
    for i in range(total):
        topic = INPUT_KEYS[i % len(INPUT_KEYS)]
        schema = TOPO.schema_of(topic)
        payload = mutate(schema, rng)
        try:
            codec.decode(payload, schema)
            refused = False
        except codec.MessageError:
            refused = True
        out.append((topic, payload, refused))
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


def test_hostile_payloads_free_running(payloads):
    robot = "fuzz"
    with bus.open_session(bus.isolated_config()) as session:
        shells = [
            ServiceShell(session, name, make_logic(name), robot=robot, realtime=True)
            for name in SERVICE_ORDER
        ]
        commands = Commands(session, robot)
        pubs = {t: session.declare_publisher(key(robot, t)) for t in INPUT_KEYS}
        try:
            for i in range(0, len(payloads), 500):  # bursts of 500, a breath between
                for topic, payload, _ in payloads[i : i + 500]:
                    pubs[topic].put(payload)
                time.sleep(0.001)
            time.sleep(0.5)  # the statemachine's clock steps on: still commands
            statuses = {name: status_of(session, robot, name) for name in SERVICE_ORDER}
            alive = [s._worker.is_alive() for s in shells]
        finally:
            for p in pubs.values():
                p.undeclare()
            commands.close()
            for s in shells:
                s.close()
    assert all(alive)
    assert commands.bad == [], commands.bad[:5]
    assert commands.count["cmd/drive"] > 1000 and commands.count["cmd/turntable"] > 1000
    sent: dict[str, int] = {}
    refused: dict[str, int] = {}
    for topic, _, bad in payloads:
        sent[topic] = sent.get(topic, 0) + 1
        refused[topic] = refused.get(topic, 0) + bad
    for name in SERVICE_ORDER:
        st = statuses[name]
        for topic in TOPO.services[name].inputs:
            # every refusal counted: ours, and none of the services' own messages
            assert st["dropped"].get(topic, 0) == refused[topic], (name, topic)
            own = sum(
                1 for s in TOPO.services.values() if topic in s.outputs and s.name != "referee"
            )
            assert st["received"].get(topic, 0) >= sent[topic] - refused[topic], (name, topic)
            if not own:
                assert st["received"].get(topic, 0) == sent[topic] - refused[topic]
    assert statuses["statemachine"]["clock_steps"] >= 1
    print({n: (s["steps"], s["faults"], s["logic"]) for n, s in statuses.items()})


def test_the_payloads_cover_every_key_and_kind(payloads):
    assert len(payloads) >= 100_000
    for topic in INPUT_KEYS:
        mine = [bad for t, _, bad in payloads if t == topic]
        assert any(mine) and not all(mine), topic  # refused ones and schema-valid hostile ones


# ---------------------------------------------------------------- no poisoned state


# the sensors' frames at the size the services are made for (the vectors' are tiny)
FULL_SIZE = {
    "kinect/depth": {"image": np.full((424, 512), 2000, np.uint16)},
    "airmt/frame": {"image": np.zeros((480, 640), np.uint8)},
    "kinect/depth_array": {"means_m": np.full(512, 2.0), "repulsion": np.full(512, -0.0625)},
    "ultrasonic/ranges": {
        "ranges_m": np.array([1.2, np.nan, 4.0, 0.5, 3.5, 0.8, np.nan, 0.5]),
        "bearings": np.deg2rad(np.arange(8) * 45.0),
        "head_angle": 0.25,
        "perimeter_m": np.full(512, 1.2),
        "repulsion": np.full(512, -0.01),
    },
}


def valid_inputs(name: str) -> dict:
    spec = TOPO.services[name]
    out = {}
    for topic in spec.inputs:
        schema = TOPO.schema_of(topic)
        body = FULL_SIZE.get(topic) or valid_body(schema)
        out[topic] = codec.decode(codec.encode(schema, body, **HDR), schema)
    return out


HDR = {"stamp_ns": 10**9, "tick": -1, "seq": 0, "sender": "f"}


def shell_step(logic, inputs, t):
    """As ServiceShell._step: undo the step when it raised."""
    saved = logic.snapshot() if hasattr(logic, "snapshot") else None
    try:
        return logic.step(inputs, t)
    except Exception:
        if saved is not None:
            logic.restore(saved)
        return None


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


@pytest.mark.parametrize("name", SERVICE_ORDER)
def test_a_step_that_raised_leaves_no_poisoned_state(name):
    """For each schema-valid hostile input that makes the logic raise: the next valid inputs
    give what a logic that never saw it gives."""
    rng = random.Random(SEED)
    good = valid_inputs(name)
    raised = 0
    for trial in range(300):
        topic = rng.choice(TOPO.services[name].inputs)
        schema = TOPO.schema_of(topic)
        try:
            hostile = codec.decode(mutate(schema, rng), schema)
        except codec.MessageError:
            continue  # refused: never reaches a logic
        fresh, fed = make_logic(name), make_logic(name)
        fresh.step(copy.deepcopy(good), 1.0)
        fed.step(copy.deepcopy(good), 1.0)
        if shell_step(fed, {**copy.deepcopy(good), topic: hostile}, 1.05) is None:
            raised += 1
            for k in range(2, 5):
                t = 1.0 + 0.1 * k
                a = fresh.step(copy.deepcopy(good), t)
                b = fed.step(copy.deepcopy(good), t)
                assert same(a, b), (name, topic, trial)
    print(name, "raised on", raised, "of 300 hostile inputs")


def test_a_statemachine_step_that_raised_late_is_undone(monkeypatch):
    """The statemachine never raised above: make it raise after it changed its memory."""
    from services.statemachine import loops

    good = valid_inputs("statemachine")
    fresh, fed = make_logic("statemachine"), make_logic("statemachine")
    for t in (1.0, 1.1):
        fresh.step(copy.deepcopy(good), t)
        fed.step(copy.deepcopy(good), t)
    real = loops.encounter_on
    monkeypatch.setattr(loops, "encounter_on", lambda *a: 1 / 0)  # in remember(), last
    assert shell_step(fed, copy.deepcopy(good), 1.2) is None
    monkeypatch.setattr(loops, "encounter_on", real)
    for t in (1.2, 1.3, 1.4):
        assert same(fresh.step(copy.deepcopy(good), t), fed.step(copy.deepcopy(good), t))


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
        },
        "decider/verdict": valid_body("decider.verdict"),
        "ultrasonic/ranges": FULL_SIZE["ultrasonic/ranges"],
        "state/turntable": {"angle": 0.0, "rate": 0.0},
        "state/odometry": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v": 0.0, "w": 0.0},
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
