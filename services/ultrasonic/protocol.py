"""Codec of the sensor board's serial protocol (COBS frames, CRC-16/CCITT-FALSE).

Everything about the messages (type ids, fields, sizes) comes from
schemas/serial_protocol.json, loaded at import: this module holds no second copy.
Pure functions, no I/O beyond reading that file.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

SPEC_PATH = Path(__file__).resolve().parents[2] / "schemas" / "serial_protocol.json"
SPEC: dict = json.loads(SPEC_PATH.read_text())

DELIMITER = SPEC["framing"]["delimiter"]
MAX_ENCODED = SPEC["framing"]["max_encoded_bytes"]
DROP_REASONS: tuple[str, ...] = tuple(SPEC["drop_reasons"])
HEADER_BYTES = 2  # type, seq
CRC_BYTES = 2
FAULT_BITS: dict[str, int] = {k: 1 << v["bit"] for k, v in SPEC["fault_bits"].items()}
RESET_CAUSES: dict[str, int] = {k: 1 << v for k, v in SPEC["reset_causes"]["bits"].items()}


class FrameError(ValueError):
    """A frame refused; `reason` is one of DROP_REASONS."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class MessageSpec:
    name: str
    type: int
    dir: str
    names: tuple[str, ...]
    counts: tuple[int, ...]  # 0 = scalar, n = array of n
    fmt: struct.Struct


@dataclass
class Message:
    name: str
    seq: int
    fields: dict = field(default_factory=dict)


def _field_format(f: dict) -> str:
    code = SPEC["types"][f["type"]]["struct"]
    count = f.get("count", 0)
    return f"{count}{code}" if count else code


def _build_spec(name: str, m: dict) -> MessageSpec:
    fmt = "<" + "".join(_field_format(f) for f in m["fields"])
    return MessageSpec(
        name=name,
        type=m["type"],
        dir=m["dir"],
        names=tuple(f["name"] for f in m["fields"]),
        counts=tuple(f.get("count", 0) for f in m["fields"]),
        fmt=struct.Struct(fmt),
    )


MESSAGES: dict[str, MessageSpec] = {n: _build_spec(n, m) for n, m in SPEC["messages"].items()}
BY_TYPE: dict[int, MessageSpec] = {m.type: m for m in MESSAGES.values()}


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode `data` (no trailing delimiter): the result holds no zero byte."""
    out = bytearray([0])
    code_at, code = 0, 1
    for i, byte in enumerate(data):
        if byte == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
            continue
        out.append(byte)
        code += 1
        if code == 0xFF and i + 1 < len(data):  # full block; a new one only if data follows
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of cobs_encode; raises FrameError('cobs') on malformed input."""
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        if code == 0 or i + code > len(data):
            raise FrameError("cobs", f"code {code} at {i} of {len(data)}")
        block = data[i + 1 : i + code]
        if 0 in block:
            raise FrameError("cobs", "zero byte inside frame")
        out += block
        i += code
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


def pack_payload(name: str, values: dict) -> bytes:
    spec = MESSAGES[name]
    flat: list[int] = []
    for fname, count in zip(spec.names, spec.counts, strict=True):
        v = values[fname]
        if count:
            if len(v) != count:
                raise ValueError(f"{name}.{fname} needs {count} values, got {len(v)}")
            flat.extend(int(x) for x in v)
        else:
            flat.append(int(v))
    return spec.fmt.pack(*flat)


def unpack_payload(spec: MessageSpec, payload: bytes) -> dict:
    if len(payload) != spec.fmt.size:
        raise FrameError("length", f"{spec.name} needs {spec.fmt.size} bytes, got {len(payload)}")
    flat = spec.fmt.unpack(payload)
    values, i = {}, 0
    for fname, count in zip(spec.names, spec.counts, strict=True):
        if count:
            values[fname] = list(flat[i : i + count])
            i += count
        else:
            values[fname] = flat[i]
            i += 1
    return values


def encode_frame(name: str, seq: int, values: dict | None = None) -> bytes:
    """One complete frame on the wire: COBS(type|seq|payload|crc) + delimiter."""
    body = bytes([MESSAGES[name].type, seq & 0xFF]) + pack_payload(name, values or {})
    crc = crc16_ccitt_false(body)
    return cobs_encode(body + struct.pack("<H", crc)) + bytes([DELIMITER])


def decode_frame(encoded: bytes, accept_dir: str | None = None) -> Message:
    """Decode one frame body (between delimiters). Raises FrameError with a reason.

    accept_dir: if given ("board_to_pc" or "pc_to_board"), types of the other direction
    are refused as unknown, so a receiver never acts on a message not meant for it.
    """
    if len(encoded) > MAX_ENCODED:
        raise FrameError("oversize", f"{len(encoded)} bytes")
    raw = cobs_decode(encoded)
    if len(raw) < HEADER_BYTES + CRC_BYTES:
        raise FrameError("short", f"{len(raw)} bytes")
    body, (crc,) = raw[:-CRC_BYTES], struct.unpack("<H", raw[-CRC_BYTES:])
    if crc16_ccitt_false(body) != crc:
        raise FrameError("crc")
    spec = BY_TYPE.get(body[0])
    if spec is None or (accept_dir is not None and spec.dir != accept_dir):
        raise FrameError("type", f"type {body[0]}")
    return Message(spec.name, body[1], unpack_payload(spec, body[HEADER_BYTES:]))


class Decoder:
    """Stream decoder: feed bytes, get whole valid messages; refused frames are counted."""

    def __init__(self, accept_dir: str | None = None):
        self.accept_dir = accept_dir
        self.dropped: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)
        self.accepted = 0
        self._buf = bytearray()
        self._overflow = False

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect); the counters stay."""
        self._buf.clear()
        self._overflow = False

    def feed(self, data: bytes) -> list[Message]:
        out: list[Message] = []
        for byte in data:
            if byte != DELIMITER:
                self._push(byte)
                continue
            msg = self._end_frame()
            if msg is not None:
                out.append(msg)
        return out

    def _push(self, byte: int) -> None:
        if len(self._buf) >= MAX_ENCODED:
            self._overflow = True  # keep discarding until the delimiter
            return
        self._buf.append(byte)

    def _end_frame(self) -> Message | None:
        frame, overflow = bytes(self._buf), self._overflow
        self.reset()
        if overflow:
            self.dropped["oversize"] += 1
            return None
        if not frame:
            return None  # empty frame: a resync delimiter
        try:
            msg = decode_frame(frame, self.accept_dir)
        except FrameError as err:
            self.dropped[err.reason] += 1
            return None
        self.accepted += 1
        return msg


def seq_gap(previous: int, current: int) -> int:
    """Frames missing between two received sequence numbers (mod 256)."""
    return (current - previous - 1) & 0xFF
