# Serial protocol of the carmi sensor board for MicroPython (and CPython): COBS frames,
# CRC-16/CCITT-FALSE, a stream decoder that refuses and counts bad frames.
# Tables come from proto_spec.py, generated from schemas/serial_protocol.json.
import struct

from proto_spec import DIRS, DROP_REASONS, MAX_ENCODED, MESSAGES

BY_TYPE = {}
for _name, _m in MESSAGES.items():
    BY_TYPE[_m[0]] = (_name, _m)


def crc16(data, crc=0xFFFF):
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def cobs_encode(data):
    out = bytearray(b"\x00")
    code_at = 0
    code = 1
    n = len(data)
    for i in range(n):
        byte = data[i]
        if byte == 0:
            out[code_at] = code
            code_at = len(out)
            code = 1
            out.append(0)
            continue
        out.append(byte)
        code += 1
        if code == 0xFF and i + 1 < n:
            out[code_at] = code
            code_at = len(out)
            code = 1
            out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data):
    """Decoded bytes, or None if malformed."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0 or i + code > n:
            return None
        for k in range(i + 1, i + code):
            if data[k] == 0:
                return None
            out.append(data[k])
        i += code
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def pack_payload(name, values):
    m = MESSAGES[name]
    flat = []
    for fname, count in zip(m[3], m[4]):
        v = values[fname]
        if count:
            if len(v) != count:
                raise ValueError("wrong array length")
            flat.extend(v)
        else:
            flat.append(v)
    return struct.pack(m[2], *flat)


def unpack_payload(m, payload):
    flat = struct.unpack(m[2], payload)
    values = {}
    i = 0
    for fname, count in zip(m[3], m[4]):
        if count:
            values[fname] = list(flat[i:i + count])
            i += count
        else:
            values[fname] = flat[i]
            i += 1
    return values


def encode_frame(name, seq, values=None):
    body = bytes([MESSAGES[name][0], seq & 0xFF]) + pack_payload(name, values or {})
    return cobs_encode(body + struct.pack("<H", crc16(body))) + b"\x00"


def payload_size(m):
    return struct.calcsize(m[2])


class Decoder:
    """feed(bytes) -> list of (name, seq, fields); refused frames counted in dropped."""

    def __init__(self, accept_dir=None):
        self.accept = DIRS[accept_dir] if accept_dir else 0
        self.dropped = {}
        for r in DROP_REASONS:
            self.dropped[r] = 0
        self.accepted = 0
        self.buf = bytearray()
        self.overflow = False

    def total_dropped(self):
        return sum(self.dropped.values())

    def feed(self, data):
        out = []
        for byte in data:
            if byte != 0:
                if len(self.buf) < MAX_ENCODED:
                    self.buf.append(byte)
                else:
                    self.overflow = True
                continue
            msg = self._end()
            if msg is not None:
                out.append(msg)
        return out

    def _end(self):
        frame = bytes(self.buf)
        overflow = self.overflow
        self.buf = bytearray()
        self.overflow = False
        if overflow:
            self.dropped["oversize"] += 1
            return None
        if not frame:
            return None
        reason, msg = self._check(frame)
        if reason:
            self.dropped[reason] += 1
            return None
        self.accepted += 1
        return msg

    def _check(self, frame):
        raw = cobs_decode(frame)
        if raw is None:
            return "cobs", None
        if len(raw) < 4:
            return "short", None
        body = raw[:-2]
        if crc16(body) != raw[-2] | (raw[-1] << 8):
            return "crc", None
        entry = BY_TYPE.get(body[0])
        if entry is None or (self.accept and entry[1][1] != self.accept):
            return "type", None
        if len(body) - 2 != payload_size(entry[1]):
            return "length", None
        return None, (entry[0], body[1], unpack_payload(entry[1], body[2:]))
