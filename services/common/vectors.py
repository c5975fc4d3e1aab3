"""Golden test vectors for the bus schemas: `python -m services.common.vectors` rewrites them.

Each vector is the hex of an encoded message and its decoded value in JSON form (arrays as
{shape, dtype, data_hex}), so any language can check its own codec against them. Refused
vectors name the field that must be reported.
"""

import json
import sys

import numpy as np

from services.common import codec

VECTORS_FILE = codec.SCHEMA_DIR / "vectors.json"


def _h(schema: str, tick: int = 7) -> dict:
    return {"stamp_ns": 700_000_000, "tick": tick, "seq": 3, "sender": "vectors"}


def samples() -> dict[str, dict]:
    """One representative body per schema (small arrays keep the file readable)."""
    cells = np.array([-0.25, -0.5, -1.0, -0.0625])
    return {
        "airmt.frame": {"image": np.arange(12, dtype=np.uint8).reshape(3, 4)},
        "airmt.marker": {
            "visible": True,
            "blobs": [[310.0, 200.0], [330.0, 204.0]],
            "points": [[-10.0, -40.0], [10.0, -36.0]],
            "centroid": [0.0, -38.0],
            "count": 2,
            "rejected": 1,
            "width": 640,
            "height": 480,
        },
        "kinect.depth": {"image": np.array([[0, 500, 2000], [4500, 65535, 1]], dtype=np.uint16)},
        "kinect.bodies": {
            "bodies": [
                {
                    "id": 4,
                    "pixel": [256.5, 180.0],
                    "position": [0.0, -0.18, 2.5],
                    "chest_state": "inferred",
                }
            ]
        },
        "kinect.depth_array": {"means_m": np.array([1.0, 0.5, 2.0, 4.5]), "repulsion": cells},
        "ultrasonic.raw": {"ranges_mm": [1200, 0, 4000, 20, 3500, 800, 65535, 1], "board_ms": 4242},
        "ultrasonic.ranges": {
            "ranges_m": np.array([1.2, np.nan, 4.0, 0.02, 3.5, 0.8, np.nan, 0.5]),
            "bearings": np.deg2rad(np.arange(8) * 45.0),
            "head_angle": 0.25,
            "perimeter_m": np.array([1.2, 1.2, np.nan, np.nan]),
            "repulsion": np.array([-0.01, -0.01, 0.0, 0.0]),
        },
        "locker.subject": {
            "locked": True,
            "id": 4,
            "pixel": [256.5, 180.0],
            "offset": [0.5, -32.0],
            "bearing": -0.0017,
            "range_m": 2.5,
            "distance_px": 3.2,
            "how": "marker",
            "marker_visible": True,
            "cell": 256.0,
            "chest_state": "tracked",
            "suspects": [{"id": 5, "bearing": 0.25, "range_m": 3.5}],
        },
        "decider.verdict": {
            "depth": cells,
            "perimeter": cells * 0.5,
            "target": np.array([0.25, 1.0, 0.25, 0.111]),
            "total": cells * 1.5 + np.array([0.25, 1.0, 0.25, 0.111]),
            "left": -0.125,
            "right": -1.483,
            "verdict": "left",
            "target_cell": 1.0,
            "mode": "map",
            "plan": {
                "left_m": 2.897,
                "right_m": 2.081,
                "chosen": "right",
                "reason": "shorter",
                "goal": [1.65, -0.85],
            },
            "path": np.array([[0.0, 0.0], [0.1, -0.11], [0.2, -0.22]]),
        },
        "statemachine.state": {
            "head": "locked",
            "base": "pathfinding",
            "side": "left",
            "transitions": [
                {
                    "loop": "base",
                    "from": "approach",
                    "to": "pathfinding",
                    "reason": "obstacle at 0.70 m",
                }
            ],
            "decision": {"left": -126.899, "right": -110.434, "verdict": "right"},
            "safety": None,
        },
        "cmd.drive": {"v": 0.25, "w": -0.1},
        "cmd.turntable": {"angle": 0.5, "rate": 2.0943951},
        "state.turntable": {"angle": 0.48, "rate": 0.0},
        "state.odometry": {"x": 1.5, "y": 3.5, "yaw": 0.0, "v": 0.0, "w": 0.0},
        "preview.image": {
            "format": "jpeg",
            "encoding": "bgr8",
            "width": 512,
            "height": 424,
            "data": bytes.fromhex("ffd8ffd9"),  # a JPEG's first and last marker: bytes as bin
            "depth_max_mm": 4500.0,
        },
        "mapper.grid": grid_sample(),
    }


def grid_sample() -> dict:
    """A 3 x 4 grid: free, a cost, lethal and unknown cells; of the lethal ones one 0.62 m
    high, one of unknown height."""
    cells = np.array([[0, 0, 254, 255], [0, 128, 254, 255], [255, 255, 255, 255]], np.uint8)
    return {
        "origin": [-3.5, -1.5],
        "resolution": 0.05,
        "frame": "odom",
        "width": 4,
        "height": 3,
        "robot": [1.5, 3.5, 0.0],
        "cells": cells,
        "top": np.array([[0, 0, 62, 0], [0, 0, 255, 0], [0, 0, 0, 0]], np.uint8),
    }


def _with(body: dict, field: str, index: int, value: float = np.nan) -> dict:
    """A copy of body whose array `field` has `value` at `index`."""
    array = np.array(body[field], dtype=float)
    array[index] = value
    return {**body, field: array}


def _nan_body() -> dict:
    body = samples()["kinect.bodies"]
    body["bodies"][0]["position"][2] = float("nan")
    return body


def refused() -> list[dict]:
    """Encoded messages every decoder must refuse, with the field it must name."""
    good = {"v": 0.25, "w": -0.1}
    ranges = samples()["ultrasonic.ranges"]
    cases = [
        ("wrong type", "cmd.drive", {**good, "v": "fast"}, "v"),
        ("missing field", "cmd.drive", {"v": 0.25}, "w"),
        ("unknown field", "cmd.drive", {**good, "x": 1}, "x"),
        ("enum", "locker.subject", {**samples()["locker.subject"], "how": "guess"}, "how"),
        ("array length", "ultrasonic.raw", {"ranges_mm": [1, 2, 3], "board_ms": 0}, "ranges_mm"),
        (
            "array bytes",
            "kinect.depth",
            {"image": {"shape": [2, 2], "dtype": "uint16", "data": b"\0" * 6}},
            "image.data",
        ),
        ("array dtype", "kinect.depth", {"image": np.zeros((2, 2), np.float32)}, "image.dtype"),
        ("enum", "preview.image", {**samples()["preview.image"], "format": "gif"}, "format"),
        (
            "path not (k, 2)",
            "decider.verdict",
            {**samples()["decider.verdict"], "path": np.zeros(4)},
            "path.shape",
        ),
        ("grid shape", "mapper.grid", {**grid_sample(), "width": 5}, "cells"),
        ("top shape", "mapper.grid", {**grid_sample(), "top": np.zeros((3, 5), np.uint8)}, "top"),
        (
            "non-finite origin",
            "mapper.grid",
            {**grid_sample(), "origin": [np.nan, 0.0]},
            "origin[0]",
        ),
        ("nan number", "cmd.drive", {**good, "v": float("nan")}, "v"),
        ("infinite number", "cmd.turntable", {"angle": float("inf"), "rate": 1.0}, "angle"),
        ("above maximum", "cmd.drive", {**good, "v": 5.0}, "v"),
        ("below minimum", "cmd.drive", {**good, "w": -1.6}, "w"),
        ("nan in a finite array", "ultrasonic.ranges", _with(ranges, "bearings", 3), "bearings[3]"),
        (
            "inf where only nan is allowed",
            "ultrasonic.ranges",
            _with(ranges, "ranges_m", 2, np.inf),
            "ranges_m[2]",
        ),
        ("nan nested", "kinect.bodies", _nan_body(), "bodies[0].position[2]"),
    ]
    out = []
    for name, schema, body, field in cases:
        payload = codec.encode(schema, body, **_h(schema))
        out.append({"name": name, "schema": schema, "hex": payload.hex(), "field": field})
    wrong = codec.encode("cmd.drive", good, **_h("cmd.drive"))
    out.append(
        {
            "name": "not msgpack",
            "schema": "cmd.drive",
            "hex": "c1" + wrong.hex(),
            "field": "<payload>",
        }
    )
    return out


def to_json(value):
    """A decoded value in the vectors' JSON form."""
    if isinstance(value, np.ndarray):
        return {
            "shape": list(value.shape),
            "dtype": value.dtype.name,
            "data_hex": value.tobytes().hex(),
        }
    if isinstance(value, bytes):  # a bin field that is not an array (preview.image's data)
        return {"bin_hex": value.hex()}
    if isinstance(value, dict):
        return {k: to_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json(v) for v in value]
    return value


def build() -> dict:
    valid = []
    for schema, body in samples().items():
        payload = codec.encode(schema, body, **_h(schema))
        valid.append(
            {
                "schema": schema,
                "hex": payload.hex(),
                "value": to_json(codec.decode(payload, schema)),
            }
        )
    return {"valid": valid, "refused": refused()}


def main() -> int:
    VECTORS_FILE.write_text(json.dumps(build(), indent=1, allow_nan=True) + "\n")
    print(f"wrote {VECTORS_FILE}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
