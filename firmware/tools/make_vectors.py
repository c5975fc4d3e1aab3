"""Write schemas/serial_vectors.json: frames of every type and refused streams.

Run: .venv/bin/python firmware/tools/make_vectors.py
The frame hex is made by services/ultrasonic/protocol.py; tests/test_serial_protocol.py
checks one frame byte by byte by hand and the CRC / COBS primitives against published
check values, so the file is anchored outside this codec.
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from services.ultrasonic import protocol as p  # noqa: E402

OUT = ROOT / "schemas" / "serial_vectors.json"

FRAMES = [
    (
        "HELLO",
        0,
        dict(proto_version=1, fw_major=1, fw_minor=0, board_kind=1, reset_cause=1, board_ms=12),
    ),
    (
        "HELLO",
        0,
        dict(proto_version=1, fw_major=1, fw_minor=2, board_kind=2, reset_cause=8, board_ms=0),
    ),
    ("RANGES", 7, dict(ranges_mm=[1000, 0, 250, 4000, 65535, 1, 256, 512], board_ms=123456)),
    ("RANGES", 255, dict(ranges_mm=[0] * 8, board_ms=0xFFFFFFFF)),
    ("HEAD", 3, dict(angle_cdeg=-4500, target_cdeg=17000, rate_cdeg_s=-3000, board_ms=1000)),
    ("HEAD", 4, dict(angle_cdeg=0, target_cdeg=0, rate_cdeg_s=0, board_ms=256)),
    (
        "ODOM",
        9,
        dict(
            left_ticks=-123456, right_ticks=2147483647, left_mm_s=-300, right_mm_s=300, board_ms=77
        ),
    ),
    ("FAULT", 10, dict(raised=1, active=3, board_ms=5000)),
    ("HEARTBEAT", 11, dict(active=0, rx_ok=65535, rx_dropped=2, board_ms=500)),
    ("DRIVE", 0, dict(left_mm_s=200, right_mm_s=-200)),
    ("DRIVE", 1, dict(left_mm_s=0, right_mm_s=0)),
    ("TURNTABLE", 2, dict(target_cdeg=-9000, rate_cdeg_s=6000)),
    (
        "CONFIG",
        3,
        dict(
            deadman_ms=250,
            slot_ms=25,
            max_range_mm=4000,
            state_ms=50,
            heartbeat_ms=500,
            max_wheel_mm_s=1000,
        ),
    ),
    ("STOP", 4, {}),
]

COBS = [
    "00",
    "0000",
    "11220033",
    "11223344",
    "11000000",
    bytes(range(1, 255)).hex(),
    bytes(range(0, 255)).hex(),
    bytes(range(1, 256)).hex(),
]


def raw_frame(body: bytes) -> bytes:
    """Frame an arbitrary body with a correct CRC (for unknown type / bad length)."""
    crc = struct.pack("<H", p.crc16_ccitt_false(body))
    return p.cobs_encode(body + crc) + b"\x00"


def frame_vectors() -> list[dict]:
    out = []
    for name, seq, fields in FRAMES:
        out.append(
            dict(
                message=name,
                type=p.MESSAGES[name].type,
                seq=seq,
                fields=fields,
                hex=p.encode_frame(name, seq, fields).hex(),
            )
        )
    return out


def flip(frame: bytes, index: int, bit: int) -> bytes:
    b = bytearray(frame)
    b[index] ^= 1 << bit
    return bytes(b)


def stream_cases() -> list[tuple[str, bytes, str | None]]:
    ranges = p.encode_frame("RANGES", 7, FRAMES[2][2])
    drive = p.encode_frame("DRIVE", 0, FRAMES[9][2])
    hello = p.encode_frame("HELLO", 0, FRAMES[0][2])
    bad_crc_body = bytearray(p.cobs_decode(ranges[:-1]))
    bad_crc_body[-1] ^= 0x5A
    return [
        ("two frames back to back", ranges + drive, None),
        ("leading delimiter resynchronises", b"\x00\x00" + hello, None),
        ("garbage then delimiter then frame", bytes([7, 9, 200, 3]) + b"\x00" + hello, None),
        ("flipped bit in payload", flip(ranges, 5, 3) + hello, None),
        ("flipped bit in COBS code byte", flip(ranges, 0, 6) + hello, None),
        ("truncated frame", ranges[:-4] + b"\x00" + hello, None),
        ("wrong CRC", p.cobs_encode(bytes(bad_crc_body)) + b"\x00" + hello, None),
        ("unknown type", raw_frame(bytes([0x7F, 1, 1, 2, 3])) + hello, None),
        ("bad length", raw_frame(bytes([2, 1]) + bytes(range(1, 20))) + hello, None),
        ("oversize", bytes([0x55]) * (p.MAX_ENCODED + 5) + b"\x00" + hello, None),
        ("too short", p.cobs_encode(b"\x02\x01") + b"\x00" + hello, None),
        ("lost delimiter merges two frames", ranges[:-1] + hello, None),
        ("command refused by the PC side", drive + hello, "board_to_pc"),
        ("report refused by the board side", hello + drive, "pc_to_board"),
    ]


def stream_vectors() -> list[dict]:
    out = []
    for name, data, accept_dir in stream_cases():
        dec = p.Decoder(accept_dir)
        msgs = dec.feed(data)
        dropped = {k: v for k, v in dec.dropped.items() if v}
        out.append(
            dict(
                name=name,
                accept_dir=accept_dir,
                hex=data.hex(),
                messages=[dict(message=m.name, seq=m.seq, fields=m.fields) for m in msgs],
                dropped=dropped,
            )
        )
    return out


def main() -> None:
    doc = dict(
        description="Test vectors of schemas/serial_protocol.json, made by "
        "firmware/tools/make_vectors.py. frames: one complete frame (with its 0x00) per "
        "entry. streams: bytes fed to a fresh decoder, with the messages it must yield and "
        "the drops it must count by reason (accept_dir: direction the receiver accepts).",
        crc=[dict(ascii="123456789", crc=0x29B1), dict(ascii="", crc=0xFFFF)],
        cobs=[dict(raw=r, encoded=p.cobs_encode(bytes.fromhex(r)).hex()) for r in COBS],
        frames=frame_vectors(),
        streams=stream_vectors(),
    )
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else OUT
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out}: {len(doc['frames'])} frames, {len(doc['streams'])} streams")


if __name__ == "__main__":
    main()
