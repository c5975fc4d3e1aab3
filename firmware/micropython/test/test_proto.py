# The MicroPython protocol code against schemas/serial_vectors.json (MicroPython and CPython).
import json

import carmi_proto as cp

VECTORS_PATH = "serial_vectors.json"
_cache = []


def vectors():
    if not _cache:
        with open(VECTORS_PATH) as f:
            _cache.append(json.load(f))
    return _cache[0]


def unhex(s):
    return bytes(int(s[i:i + 2], 16) for i in range(0, len(s), 2))


def test_crc_check_value():
    assert cp.crc16(b"123456789") == 0x29B1
    for v in vectors()["crc"]:
        assert cp.crc16(v["ascii"].encode()) == v["crc"]


def test_cobs_vectors():
    for v in vectors()["cobs"]:
        raw, enc = unhex(v["raw"]), unhex(v["encoded"])
        assert cp.cobs_encode(raw) == enc, v["raw"]
        assert cp.cobs_decode(enc) == raw


def test_frame_vectors():
    n = 0
    for v in vectors()["frames"]:
        wire = unhex(v["hex"])
        assert cp.encode_frame(v["message"], v["seq"], v["fields"]) == wire, v["message"]
        d = cp.Decoder()
        msgs = d.feed(wire)
        assert msgs == [(v["message"], v["seq"], v["fields"])], v["message"]
        n += 1
    assert n == len(cp.MESSAGES) + 4  # every type, some twice


def test_stream_vectors():
    for v in vectors()["streams"]:
        d = cp.Decoder(v["accept_dir"])
        msgs = d.feed(unhex(v["hex"]))
        assert [(m[0], m[1], m[2]) for m in msgs] == [
            (m["message"], m["seq"], m["fields"]) for m in v["messages"]], v["name"]
        got = {}
        for k, c in d.dropped.items():
            if c:
                got[k] = c
        assert got == v["dropped"], v["name"]


def test_byte_by_byte_feed():
    wire = unhex(vectors()["frames"][2]["hex"])
    d = cp.Decoder()
    msgs = []
    for b in wire:
        msgs += d.feed(bytes([b]))
    assert len(msgs) == 1 and msgs[0][0] == "RANGES"
