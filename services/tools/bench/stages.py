"""`carmi bench stages`: time each navigation stage's Logic.step on synthetic inputs.

Prints {"stages": {"kinect.depth_array": {"median_ms", "p99_ms", "n"},
"kinect.bodies_from_depth": ... (services/people on the same frames), "airmt.marker": ...,
"ultrasonic.perimeter": ..., "locker.subject": ..., "decider.verdict": ...,
"mapper.update": ..., "mapper.update_turning": ..., "decider.plan": ...}}. mapper.update is
one 512 x 424 depth frame, the ring, the head angle, odometry and three bodies into the grid,
the cost image included, the robot creeping ahead. mapper.update_turning is the same frames
with the robot turning in place at 0.5 rad/s and `align` on: each frame is also laid against
the keyframe (services/mapper/align.py), and the grid, its frame corrected, is published
turned into the odometry frame. decider.plan is one map-mode decider step (both sides planned, the
paper's sums beside them) on a 200 x 200 grid of a furnished room (`furnished_grid`).

The synthetic inputs are made here with plain numpy and OpenCV (no referee needed): a
depth frame of a room with a back wall, the floor and a few boxes, with noise growing with
distance and a few invalid pixels; an IR frame with a vest cluster, background noise and a
stray spot. The same builders serve the tests that check the decider's weights.
"""

from __future__ import annotations

import json
import math
import time

import cv2
import numpy as np

from services.airmt.logic import Logic as Airmt
from services.decider.logic import Logic as Decider
from services.kinect.logic import Logic as Kinect
from services.locker.logic import Logic as Locker
from services.mapper.logic import Logic as Mapper
from services.people.logic import Logic as People
from services.ultrasonic.logic import Logic as Ultrasonic

DEPTH_SIZE = (512, 424)
DEPTH_FOV = (math.radians(70.6), math.radians(60.0))


def ray_slopes(width: int, height: int, hfov: float, vfov: float):
    """Per-pixel x/z (+ right) and y/z (+ up) slopes of the pinhole rays, shapes (1, W), (H, 1)."""
    fx, fy = (width / 2) / math.tan(hfov / 2), (height / 2) / math.tan(vfov / 2)
    a = ((np.arange(width) + 0.5) - width / 2) / fx
    b = (height / 2 - (np.arange(height) + 0.5)) / fy
    return a[None, :], b[:, None]


def synthetic_depth(
    rng: np.random.Generator,
    boxes=(),
    camera_height_m: float = 0.9,
    noise: float = 0.0015,
    invalid: float = 0.01,
    limits=(0.5, 4.5),
) -> np.ndarray:
    """Depth frame (uint16 mm, 424 x 512) of the floor and boxes; beyond 4.5 m nothing returns.

    `boxes`: (x_left, x_right, z_near, z_far, top) m in the camera frame (x right, z
    forward): a box from the floor to `top`, its front face and its top surface seen.
    Noise: sigma = noise * z^2 m; a share `invalid` of the pixels reads 0.
    """
    a, b = ray_slopes(*DEPTH_SIZE, *DEPTH_FOV)
    shape = (DEPTH_SIZE[1], DEPTH_SIZE[0])
    with np.errstate(divide="ignore"):
        depth = np.where(b < 0, camera_height_m / -b, np.inf) * np.ones(shape)  # the floor
        for x0, x1, z0, z1, top in boxes:
            y = camera_height_m + b * z0
            face = (a * z0 >= x0) & (a * z0 <= x1) & (y >= 0) & (y <= top)
            depth = np.where(face & (z0 < depth), z0, depth)
            z_top = np.where(b < 0, (camera_height_m - top) / -b, np.inf)
            lid = (z_top >= z0) & (z_top <= z1) & (a * z_top >= x0) & (a * z_top <= x1)
            depth = np.where(lid & (z_top < depth), z_top, depth)
    finite = np.where(np.isfinite(depth), depth, 0.0)
    depth = finite + rng.normal(0.0, 1.0, shape) * noise * finite**2
    valid = (depth >= limits[0]) & (depth <= limits[1]) & (rng.random(shape) >= invalid)
    return np.where(valid, np.round(depth * 1000), 0).astype(np.uint16)


def synthetic_ir(
    rng: np.random.Generator,
    centre=(330.0, 250.0),
    leds: int = 8,
    spacing_px: float = 28.0,
    radius_px: float = 3.0,
    strays=((580.0, 60.0),),
    size=(640, 480),
) -> np.ndarray:
    """IR frame (uint8 480 x 640): noisy dark background, a 2-row vest cluster, stray spots.

    The rows are 28 px apart: a vest 2.85 m away (f_y = 539 px, rings 0.15 m apart), in
    front of the middle body of `bodies_message`, so the locker's range gate lets it lock."""
    image = rng.integers(0, 40, (size[1], size[0]), dtype=np.uint8)
    columns = (leds + 1) // 2
    spots = [
        (
            centre[0] + (i % columns - (columns - 1) / 2) * spacing_px,
            centre[1] + (i // columns - 0.5) * spacing_px,
        )
        for i in range(leds)
    ]
    for u, v in [*spots, *strays]:
        draw_blob(image, u, v, radius_px)
    return image


def draw_blob(image: np.ndarray, u: float, v: float, radius: float) -> None:
    """A saturated disc with a soft rim at continuous pixel (u, v), drawn as a small patch."""
    r = int(math.ceil(radius * 2))
    y0, y1 = max(0, int(v) - r), min(image.shape[0], int(v) + r + 1)
    x0, x1 = max(0, int(u) - r), min(image.shape[1], int(u) + r + 1)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    gap = np.hypot(xx + 0.5 - u, yy + 0.5 - v)
    level = np.clip(255 * (1.5 - gap / radius), 0, 255)
    patch = image[y0:y1, x0:x1]
    image[y0:y1, x0:x1] = np.maximum(patch, level.astype(np.uint8))


# A pathfinding moment like the referee's uniform-scatter-left scenario, in the camera frame
# (x right, z forward, m): (x_left, x_right, z_near, z_far, top)
BLOCK = (-0.5, 0.5, 0.85, 1.85, 0.6)  # the 0.6 m high block, 0.6 m ahead of the ring
SCATTER = (
    (-1.45, -0.95, 1.25, 1.85, 0.8),
    (-2.2, -1.6, 2.25, 2.85, 1.0),
    (-1.35, -0.85, 2.9, 3.4, 0.8),
)
# the three children: the subject ahead and a decoy on the left at the range limit, a decoy
# on the right 0.4 m nearer
PEOPLE = ((-0.15, 0.15, 4.4, 4.7, 1.1), (-0.85, -0.55, 4.4, 4.7, 1.1), (0.55, 0.85, 4.0, 4.3, 1.1))


def mirrored(box):
    """The same box on the other side of the camera's axis."""
    x0, x1, z0, z1, top = box
    return (-x1, -x0, z0, z1, top)


def room_scene(rng: np.random.Generator, clutter: str | None = None) -> np.ndarray:
    """The reference pathfinding moment: block ahead, three children, optional scatter
    (three boxes at 1.3-3.4 m) on the `clutter` side ("left", "right" or None)."""
    scatter = {"left": SCATTER, "right": tuple(mirrored(b) for b in SCATTER)}.get(clutter, ())
    return synthetic_depth(rng, (BLOCK, *scatter, *PEOPLE))


def timing(samples_ns) -> dict:
    """{"median_ms", "p99_ms", "n"} of per-call times in nanoseconds."""
    ms = np.asarray(samples_ns, dtype=float) / 1e6
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)), "n": len(ms)}


def time_steps(logic, inputs_list, n: int) -> dict:
    """Time `logic.step` n times, cycling through `inputs_list`."""
    samples = []
    for k in range(n):
        inputs = inputs_list[k % len(inputs_list)]
        start = time.perf_counter_ns()
        logic.step(inputs, k * 0.1)
        samples.append(time.perf_counter_ns() - start)
    return timing(samples)


def stage_inputs(rng: np.random.Generator, frames: int = 8) -> dict:
    """Per-stage lists of realistic inputs, `frames` of each."""
    clutters = [None, "left", "right"]
    depth = [{"kinect/depth": {"image": room_scene(rng, clutters[k % 3])}} for k in range(frames)]
    ir = [
        {"airmt/frame": {"image": synthetic_ir(rng, centre=(330.0 + 2 * k, 250.0 - k))}}
        for k in range(frames)
    ]
    raw = [
        {
            "ultrasonic/raw": {"ranges_mm": rng.integers(0, 4000, 8).tolist(), "board_ms": k},
            "state/turntable": {"angle": float(rng.uniform(-1.0, 1.0)), "rate": 0.0},
        }
        for k in range(frames)
    ]
    return {"depth": depth, "ir": ir, "raw": raw}


def bodies_message(rng: np.random.Generator) -> dict:
    """Three bodies side by side at about 3 m."""
    bodies = []
    for j, x in enumerate((-0.6, 0.0, 0.6)):
        z = 3.0 + float(rng.uniform(-0.2, 0.2))
        u = 256 - (256 / math.tan(DEPTH_FOV[0] / 2)) * (-x / z)
        bodies.append(
            {"id": j + 1, "pixel": [u, 212.0], "position": [x, 0.0, z], "chest_state": "tracked"}
        )
    return {"bodies": bodies}


def mapper_inputs(depth, ranges, raw, rng: np.random.Generator) -> list[dict]:
    """The mapper's inputs of each frame: the robot 5 cm further along x each frame (so the
    grid recentres now and then), the head as the ring's."""
    return [
        {
            **d,
            "ultrasonic/ranges": r,
            "state/turntable": x["state/turntable"],
            "state/odometry": {"x": 0.05 * k, "y": 0.0, "yaw": 0.0, "v": 0.5, "w": 0.0},
            "kinect/bodies": bodies_message(rng),
        }
        for k, (d, r, x) in enumerate(zip(depth, ranges, raw, strict=True))
    ]


def turning_inputs(inputs: list[dict]) -> list[dict]:
    """The mapper's inputs, the robot turning in place at 0.5 rad/s instead (10 Hz)."""
    return [
        {**x, "state/odometry": {"x": 0.0, "y": 0.0, "yaw": 0.05 * k, "v": 0.0, "w": 0.5}}
        for k, x in enumerate(inputs)
    ]


def furnished_grid(rng: np.random.Generator) -> dict:
    """A `mapper/grid` (200 x 200 cells of 5 cm, the robot at the origin facing +x) of a
    7 x 5 m room: walls, a block 0.8 m ahead, five boxes and a table top, unknown outside
    the walls and in patches inside (the band the camera has not cleared)."""
    res, origin = 0.05, (-5.0, -5.0)
    cells = np.full((200, 200), 255, np.uint8)

    def fill(x0, x1, y0, y1, value):
        i0, i1 = int((x0 - origin[0]) / res), int((x1 - origin[0]) / res)
        j0, j1 = int((y0 - origin[1]) / res), int((y1 - origin[1]) / res)
        cells[j0:j1, i0:i1] = value

    fill(-1.5, 5.5 - 0.1, -2.5, 2.5, 0)
    for x0, x1, y0, y1 in ((-1.6, -1.5, -2.6, 2.6), (5.4, 5.5, -2.6, 2.6)):
        fill(x0, x1, y0, y1, 254)
    for y0, y1 in ((-2.6, -2.5), (2.5, 2.6)):
        fill(-1.6, 5.5, y0, y1, 254)
    fill(0.8, 1.2, -0.4 + float(rng.uniform(-0.2, 0.2)), 0.7, 254)  # the block ahead
    for _ in range(5):
        x, y = rng.uniform(1.5, 5.0), rng.uniform(-2.2, 2.2)
        fill(x, x + rng.uniform(0.2, 0.6), y, y + rng.uniform(0.2, 0.6), 254)
    fill(2.5, 3.3, 1.2, 1.8, 254)  # a table top
    patches = rng.random((200, 200)) < 0.05
    cells[patches & (cells == 0)] = 255
    cells[(rng.random((200, 200)) < 0.02) & (cells == 0)] = 120
    return {
        "origin": list(origin),
        "resolution": res,
        "frame": "odom",
        "width": 200,
        "height": 200,
        "robot": [0.0, 0.0, 0.0],
        "cells": cells,
    }


def plan_inputs(decide_inputs: list[dict], rng: np.random.Generator) -> list[dict]:
    """Map-mode decider inputs: each frame's arrays, a furnished room, her 4-4.5 m ahead."""
    out = []
    for x in decide_inputs:
        subject = {**x["locker/subject"], "locked": True, "bearing": float(rng.uniform(-0.3, 0.3))}
        subject["range_m"] = float(rng.uniform(4.0, 4.5))
        out.append(
            {
                **x,
                "locker/subject": subject,
                "mapper/grid": furnished_grid(rng),
                "state/odometry": {"x": 0.0, "y": 0.0, "yaw": 0.0, "v": 0.0, "w": 0.0},
                "state/turntable": {"angle": 0.0, "rate": 0.0},
            }
        )
    return out


def bench_stages(n: int = 2000, seed: int = 0) -> dict:
    """Median and p99 of each stage's Logic.step over n calls."""
    rng = np.random.default_rng(seed)
    cv2.setRNGSeed(seed)
    inputs = stage_inputs(rng)
    kinect, airmt, ultrasonic = Kinect(), Airmt(), Ultrasonic()
    arrays = [kinect.step(x, 0.0)["kinect/depth_array"] for x in inputs["depth"]]
    markers = [airmt.step(x, 0.0)["airmt/marker"] for x in inputs["ir"]]
    ranges = [ultrasonic.step(x, 0.0)["ultrasonic/ranges"] for x in inputs["raw"]]
    lock_inputs = [{"airmt/marker": m, "kinect/bodies": bodies_message(rng)} for m in markers]
    locker = Locker()
    subjects = [locker.step(x, 0.0)["locker/subject"] for x in lock_inputs]
    decide_inputs = [
        {"kinect/depth_array": a, "ultrasonic/ranges": r, "locker/subject": s}
        for a, r, s in zip(arrays, ranges, subjects, strict=True)
    ]
    map_inputs = mapper_inputs(inputs["depth"], ranges, inputs["raw"], rng)
    stages = {
        "kinect.depth_array": time_steps(Kinect(), inputs["depth"], n),
        "kinect.bodies_from_depth": time_steps(People(), inputs["depth"], n),
        "airmt.marker": time_steps(Airmt(), inputs["ir"], n),
        "ultrasonic.perimeter": time_steps(Ultrasonic(), inputs["raw"], n),
        "locker.subject": time_steps(Locker(), lock_inputs, n),
        "decider.verdict": time_steps(Decider(), decide_inputs, n),
        "mapper.update": time_steps(Mapper(), map_inputs, n),
        "mapper.update_turning": time_steps(Mapper({"align": True}), turning_inputs(map_inputs), n),
        "decider.plan": time_steps(Decider({"mode": "map"}), plan_inputs(decide_inputs, rng), n),
    }
    return {"stages": stages}


def main(argv=None) -> int:
    """Print bench_stages() as JSON (options: --n N --seed S)."""
    import argparse

    parser = argparse.ArgumentParser(prog="carmi bench stages")
    parser.add_argument("--n", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(json.dumps(bench_stages(args.n, args.seed)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
