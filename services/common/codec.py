"""MessagePack codec for every carmi bus message, checked against `schemas/`.

The schema files (a JSON Schema subset) are the source of truth. They are compiled once
into small checking closures, because a generic validator walking every message would cost
more than the services' own work. Arrays travel as `{"shape", "dtype", "data": bin}` and
come out of `decode` as numpy arrays.

Numbers are finite: a "number" field, and every element of a float array, that is NaN or
infinite is refused naming the field (and the element), unless its schema says
`"x-allow-nan": true` (NaN means something there, e.g. "no echo"; infinities stay refused).
`minimum` and `maximum` bound numbers as in JSON Schema.
"""

import json
import math
import os
from functools import cache
from pathlib import Path

import msgpack
import numpy as np

SCHEMA_DIR = Path(os.environ.get("CARMI_SCHEMAS", Path(__file__).resolve().parents[2] / "schemas"))
HEADER_FIELDS = ("schema", "version", "stamp_ns", "tick", "seq", "sender")


class MessageError(ValueError):
    """A message that does not fit its schema: `field` is a dotted path."""

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


# ---------------------------------------------------------------- schema compilation
#
# Each field's dotted path is known when a schema is compiled, so it is baked into that
# field's check instead of being formatted for every message (the formatting cost more than
# the checks). Array items are compiled once with the path `a[#]`; the index is put in
# only when an item is refused.

_TYPES = {
    "object": (dict,),
    "array": (list, tuple),
    "string": (str,),
    "integer": (int,),
    "number": (int, float),
    "boolean": (bool,),
    "null": (type(None),),
}
_ITEM = "[#]"


def _load(name: str) -> dict:
    return json.loads((SCHEMA_DIR / name).read_text())


def _child(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def _compile(s: dict, path: str = ""):
    """A function value -> value (possibly converted) that raises MessageError(path, ...)."""
    if "$ref" in s:
        if s["$ref"] == "ndarray.schema.json":
            return _compile_ndarray(s, path)
        return _compile({**_load(s["$ref"]), **{k: v for k, v in s.items() if k != "$ref"}}, path)
    if "anyOf" in s:
        return _compile_any_of([_compile(x, path) for x in s["anyOf"]], path)
    checks = []
    if "type" in s:
        checks.append(_check_type(s["type"], path))
        if "number" in ([s["type"]] if isinstance(s["type"], str) else s["type"]):
            checks.append(_check_finite(path, s.get("x-allow-nan", False)))
    if "enum" in s:
        checks.append(_check_enum(s["enum"], path))
    if "minimum" in s or "maximum" in s:
        checks.append(_check_range(s.get("minimum"), s.get("maximum"), path))
    if s.get("x-msgpack") == "bin":
        checks.append(_check_bin(path))
    if "properties" in s or "required" in s:
        checks.append(_compile_object(s, path))
    if "x-shape-of" in s:
        checks.append(_check_shape_of(s["x-shape-of"], path))
    if "items" in s or "minItems" in s or "maxItems" in s:
        checks.append(_compile_array(s, path))
    if len(checks) == 1:
        return checks[0]

    def check(value):
        for c in checks:
            value = c(value)
        return value

    return check


def _check_type(types, path: str):
    types = [types] if isinstance(types, str) else types
    classes = tuple(c for t in types for c in _TYPES[t])
    # bool is an int in Python; it passes only where "boolean" is allowed
    bool_ok = "boolean" in types

    def check(value):
        if not isinstance(value, classes) or (not bool_ok and isinstance(value, bool)):
            raise MessageError(path, f"expected {'/'.join(types)}, got {type(value).__name__}")
        return value

    return check


def _check_finite(path: str, nan_ok: bool):
    isfinite, isnan = math.isfinite, math.isnan

    def check(value):
        # ints are finite; a float that is not refuses here, before any bound compares it
        if isinstance(value, float) and not isfinite(value) and not (nan_ok and isnan(value)):
            raise MessageError(path, f"{value} is not finite")
        return value

    return check


def _check_enum(allowed, path: str):
    def check(value):
        if value not in allowed:
            raise MessageError(path, f"{value!r} not one of {allowed}")
        return value

    return check


def _check_range(lo, hi, path: str):
    def check(value):
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise MessageError(path, f"{value} outside [{lo}, {hi}]")
        return value

    return check


def _check_shape_of(shape_of: dict, path: str):
    """x-shape-of {array: [size fields]}: the array's shape is those fields' values."""

    def check(value):
        for name, fields in shape_of.items():
            want = [value[f] for f in fields]
            got = list(np.shape(value[name]))
            if got != want:
                where = ", ".join(fields)
                raise MessageError(_child(path, name), f"shape {got} is not [{where}] = {want}")
        return value

    return check


def _check_bin(path: str):
    def check(value):
        if not isinstance(value, bytes | bytearray | memoryview):
            raise MessageError(path, "expected bin")
        return value

    return check


def _compile_any_of(options, path: str):
    def check(value):
        reasons = []
        for option in options:
            try:
                return option(value)
            except MessageError as e:
                reasons.append(e.reason)
        raise MessageError(path, " and ".join(reasons))

    return check


def _compile_object(s, path: str):
    props = {
        name: _compile(sub, _child(path, name)) for name, sub in s.get("properties", {}).items()
    }
    required = s.get("required", [])
    closed = s.get("additionalProperties", True) is False

    def check(value):
        if not isinstance(value, dict):
            return value  # the type check let a null through
        for name in required:
            if name not in value:
                raise MessageError(_child(path, name), "missing")
        if closed and not value.keys() <= props.keys():
            name = sorted(map(str, set(value) - props.keys()))[0]
            raise MessageError(_child(path, name), "unknown field")
        for name, sub in props.items():
            if name in value:
                value[name] = sub(value[name])
        return value

    return check


def _compile_array(s, path: str):
    item = _compile(s["items"], path + _ITEM) if "items" in s else None
    lo, hi = s.get("minItems"), s.get("maxItems")

    def check(value):
        if not isinstance(value, list | tuple):
            return value  # the type check let a null through
        if (lo is not None and len(value) < lo) or (hi is not None and len(value) > hi):
            raise MessageError(path, f"length {len(value)} outside [{lo}, {hi}]")
        if item is None:
            return value
        out = []
        for i, v in enumerate(value):
            try:
                out.append(item(v))
            except MessageError as e:
                raise MessageError(
                    e.field.replace(path + _ITEM, f"{path}[{i}]", 1), e.reason
                ) from None
        return out

    return check


@cache
def _little_endian(dtype: str) -> np.dtype:
    return np.dtype(dtype).newbyteorder("<")


def _compile_ndarray(s, path: str):
    dtypes = set(_load("ndarray.schema.json")["properties"]["dtype"]["enum"])
    want_dtype, want_shape, want_ndim = s.get("x-dtype"), s.get("x-shape"), s.get("x-ndim")
    nan_ok = s.get("x-allow-nan", False)

    def check(value):
        if isinstance(value, np.ndarray):
            value = pack_array(value)
        if not isinstance(value, dict) or value.keys() != {"shape", "dtype", "data"}:
            raise MessageError(path, "expected an array {shape, dtype, data}")
        dtype, shape, data = value["dtype"], value["shape"], value["data"]
        if dtype not in dtypes or (want_dtype and dtype != want_dtype):
            raise MessageError(f"{path}.dtype", f"{dtype!r} where {want_dtype or dtypes} expected")
        if not isinstance(shape, list) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape
        ):
            raise MessageError(f"{path}.shape", "expected a list of sizes")
        if (want_shape and shape != want_shape) or (want_ndim and len(shape) != want_ndim):
            raise MessageError(f"{path}.shape", f"{shape} does not fit {want_shape or want_ndim}")
        if not isinstance(data, bytes):
            raise MessageError(f"{path}.data", "expected bin")
        dt = _little_endian(dtype)
        expected = math.prod(shape) * dt.itemsize
        if len(data) != expected:
            raise MessageError(f"{path}.data", f"{len(data)} bytes where {expected} expected")
        array = np.frombuffer(data, dtype=dt).reshape(shape)
        if dt.kind in "fc":
            _refuse_non_finite(array, path, nan_ok)
        return array

    return check


def _refuse_non_finite(array: np.ndarray, path: str, nan_ok: bool) -> None:
    """MessageError naming the first element that is infinite (or NaN unless nan_ok)."""
    bad = np.isinf(array) if nan_ok else ~np.isfinite(array)
    if bad.any():
        where = np.unravel_index(int(np.argmax(bad)), array.shape)
        index = "".join(f"[{i}]" for i in where)
        raise MessageError(f"{path}{index}", f"{array[where]} is not finite")


@cache
def validator(schema: str):
    """The compiled check of one schema (by name, e.g. 'kinect.depth')."""
    return _compile(_load(f"{schema}.schema.json"))


@cache
def schema_version(schema: str) -> int:
    return _load(f"{schema}.schema.json").get("x-version", 1)


@cache
def schema_names() -> tuple[str, ...]:
    return tuple(
        sorted(
            p.name.removesuffix(".schema.json")
            for p in SCHEMA_DIR.glob("*.schema.json")
            if p.name not in ("header.schema.json", "ndarray.schema.json")
        )
    )


# ---------------------------------------------------------------- encode / decode


def pack_array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    return {"shape": list(a.shape), "dtype": a.dtype.name, "data": a.tobytes()}


def _default(obj):
    if isinstance(obj, np.ndarray):
        return pack_array(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot encode {type(obj).__name__}")


def make_header(schema: str, *, stamp_ns: int, tick: int, seq: int, sender: str) -> dict:
    return {
        "schema": schema,
        "version": schema_version(schema),
        "stamp_ns": int(stamp_ns),
        "tick": int(tick),
        "seq": int(seq),
        "sender": sender,
    }


def encode(schema: str, body: dict, *, stamp_ns: int, tick: int, seq: int, sender: str) -> bytes:
    """One message as MessagePack bytes: the header first, then the body's fields."""
    msg = {"header": make_header(schema, stamp_ns=stamp_ns, tick=tick, seq=seq, sender=sender)}
    msg.update(body)
    return msgpack.packb(msg, default=_default, use_bin_type=True)


def encode_message(msg: dict) -> bytes:
    """Re-encode a decoded message (header included)."""
    return msgpack.packb(msg, default=_default, use_bin_type=True)


def decode(payload: bytes, schema: str | None = None) -> dict:
    """Bytes -> checked message (arrays as numpy). Raises MessageError naming the field.

    With `schema` given, the header must name that schema; otherwise the header's own
    schema is used (for monitors that listen to everything).
    """
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several unrelated types on garbage
        raise MessageError("<payload>", f"not MessagePack: {e}") from None
    if not isinstance(msg, dict):
        raise MessageError("<payload>", "not a map")
    header = msg.get("header")
    if not isinstance(header, dict):
        raise MessageError("header", "missing")
    name = header.get("schema")
    if schema is not None and name != schema:
        raise MessageError("header.schema", f"{name!r} where {schema!r} expected")
    if name not in schema_names():
        raise MessageError("header.schema", f"unknown schema {name!r}")
    if header.get("version") != schema_version(name):
        raise MessageError(
            "header.version", f"{header.get('version')!r} where {schema_version(name)} expected"
        )
    return validator(name)(msg)
