"""The Python codec against schemas/serial_vectors.json and hand-made frames."""

import json
import random
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from services.ultrasonic import protocol as p

ROOT = Path(__file__).resolve().parents[1]
VECTORS = json.loads((ROOT / "schemas" / "serial_vectors.json").read_text())


def test_crc_check_values():
    # The published check value of CRC-16/CCITT-FALSE over "123456789" is 0x29B1.
    assert p.crc16_ccitt_false(b"123456789") == 0x29B1
    assert p.SPEC["framing"]["crc"]["check_value"] == 0x29B1
    for v in VECTORS["crc"]:
        assert p.crc16_ccitt_false(v["ascii"].encode()) == v["crc"]


def test_cobs_published_examples():
    # Examples from the COBS description (Cheshire & Baker; the Wikipedia table).
    assert p.cobs_encode(bytes.fromhex("00")) == bytes.fromhex("0101")
    assert p.cobs_encode(bytes.fromhex("11220033")) == bytes.fromhex("0311220233")
    assert p.cobs_encode(bytes.fromhex("11000000")) == bytes.fromhex("0211010101")
    assert p.cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255))
    assert p.cobs_encode(bytes(range(1, 256))) == b"\xff" + bytes(range(1, 255)) + b"\x02\xff"


@pytest.mark.parametrize("v", VECTORS["cobs"], ids=lambda v: v["raw"][:12])
def test_cobs_vectors_roundtrip(v):
    raw, enc = bytes.fromhex(v["raw"]), bytes.fromhex(v["encoded"])
    assert p.cobs_encode(raw) == enc
    assert 0 not in enc
    assert p.cobs_decode(enc) == raw


def test_hello_frame_by_hand():
    # body: type 1, seq 0, proto 1, fw 1.0, board 1, reset 1, board_ms 12 (LE u32)
    body = bytes([1, 0, 1, 1, 0, 1, 1, 12, 0, 0, 0])
    assert p.crc16_ccitt_false(body) == 0x0075  # LE on the wire: 75 00
    # COBS by hand: each zero replaced by the distance to the next one, 01 for the last.
    expect = bytes([2, 1, 3, 1, 1, 4, 1, 1, 12, 1, 1, 2, 0x75, 1, 0])
    got = p.encode_frame(
        "HELLO",
        0,
        dict(proto_version=1, fw_major=1, fw_minor=0, board_kind=1, reset_cause=1, board_ms=12),
    )
    assert got == expect
    assert got.hex() == VECTORS["frames"][0]["hex"]


def test_payload_sizes_from_schema():
    sizes = {n: m.fmt.size for n, m in p.MESSAGES.items()}
    assert sizes["RANGES"] == 8 * 2 + 4
    assert sizes["HELLO"] == 5 + 4
    assert sizes["HEAD"] == 3 * 2 + 4
    assert sizes["ODOM"] == 2 * 4 + 2 * 2 + 4
    assert sizes["DRIVE"] == 4
    assert sizes["STOP"] == 0
    longest = max(sizes.values()) + 4
    # COBS adds one byte per 254; every legal frame fits the receiver's buffer.
    assert longest + 1 <= p.MAX_ENCODED


def test_every_type_has_a_vector():
    assert {f["message"] for f in VECTORS["frames"]} == set(p.MESSAGES)


@pytest.mark.parametrize("v", VECTORS["frames"], ids=lambda v: f"{v['message']}-{v['seq']}")
def test_frame_vectors(v):
    wire = bytes.fromhex(v["hex"])
    assert p.encode_frame(v["message"], v["seq"], v["fields"]) == wire
    assert wire[-1] == 0 and 0 not in wire[:-1]
    msg = p.decode_frame(wire[:-1])
    assert (msg.name, msg.seq, msg.fields) == (v["message"], v["seq"], v["fields"])


@pytest.mark.parametrize("v", VECTORS["streams"], ids=lambda v: v["name"])
def test_stream_vectors(v):
    dec = p.Decoder(v["accept_dir"])
    msgs = dec.feed(bytes.fromhex(v["hex"]))
    got = [dict(message=m.name, seq=m.seq, fields=m.fields) for m in msgs]
    assert got == v["messages"]
    assert {k: n for k, n in dec.dropped.items() if n} == v["dropped"]


def test_refused_streams_cover_every_reason():
    seen = set()
    for v in VECTORS["streams"]:
        seen |= set(v["dropped"])
    assert seen == set(p.DROP_REASONS)


def test_stream_fed_byte_by_byte_equals_whole():
    data = b"".join(bytes.fromhex(v["hex"]) for v in VECTORS["streams"])
    a, b = p.Decoder(), p.Decoder()
    whole = a.feed(data)
    single = [m for i in range(len(data)) for m in b.feed(data[i : i + 1])]
    assert [(m.name, m.fields) for m in whole] == [(m.name, m.fields) for m in single]
    assert a.dropped == b.dropped


def test_random_corruption_never_yields_a_wrong_range():
    # 2000 RANGES frames, 1 % of bytes get one flipped bit; a decoded frame must be exact.
    rng = random.Random(7)
    frames = [
        p.encode_frame(
            "RANGES", i & 0xFF, dict(ranges_mm=[(i * 7 + k) % 4001 for k in range(8)], board_ms=i)
        )
        for i in range(2000)
    ]
    data = bytearray(b"".join(frames))
    flipped = 0
    for i in range(len(data)):
        if rng.random() < 0.01:
            data[i] ^= 1 << rng.randrange(8)
            flipped += 1
    dec = p.Decoder("board_to_pc")
    msgs = dec.feed(bytes(data))
    for m in msgs:
        i = m.fields["board_ms"]
        assert m.fields["ranges_mm"] == [(i * 7 + k) % 4001 for k in range(8)]
        assert m.seq == i & 0xFF
    lost = 2000 - len(msgs)
    assert flipped > 400
    assert 0 < sum(dec.dropped.values()) <= lost <= flipped


def test_seq_gap():
    assert p.seq_gap(5, 6) == 0
    assert p.seq_gap(5, 8) == 2
    assert p.seq_gap(255, 0) == 0
    assert p.seq_gap(254, 1) == 2


def test_pack_rejects_wrong_array_length():
    with pytest.raises(ValueError):
        p.pack_payload("RANGES", dict(ranges_mm=[1, 2, 3], board_ms=0))
    with pytest.raises(struct.error):
        p.pack_payload("DRIVE", dict(left_mm_s=40000, right_mm_s=0))


def test_vectors_file_is_up_to_date(tmp_path):
    # Regenerating the vectors must give the committed file (no hand edits drift).
    out = tmp_path / "v.json"
    tool = ROOT / "firmware/tools/make_vectors.py"
    subprocess.run([sys.executable, str(tool), str(out)], check=True, capture_output=True)
    assert out.read_text() == (ROOT / "schemas" / "serial_vectors.json").read_text()
