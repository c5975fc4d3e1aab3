"""`python -m services.tools.mapper_figure SCENARIO OUT.png`: the mapper's grid, drawn.

The robot of the scenario drives straight ahead at `--v` m/s (no services: the world, its
sensors and the mapper's Logic in this process) until it is `--stop` s in; the grid is then
drawn one pixel per cell (x right, y up): free white, costs grey, lethal black, unknown
blue-grey; the robot's disc red; the scenario's obstacles outlined green (truth, in the odom
frame only as far as odometry has not drifted). Prints the lethal cells' count as JSON.
"""

import argparse
import json
import math

import cv2
import numpy as np

from services.mapper.logic import LETHAL, UNKNOWN, Logic
from services.referee import sensors
from services.referee.profile import load_profile
from services.referee.scenario import load_scenario
from services.referee.world import World


def drive(scenario_path: str, v: float, stop_s: float, seed: int):
    scenario = load_scenario(scenario_path)
    profile = load_profile(scenario.robot_profile)
    world, rng = World(scenario, profile, seed), np.random.default_rng(seed)
    tracker, mapper = sensors.BodyTracker(profile), Logic()
    dt = profile["control"]["tick_s"]
    grid = None
    while world.t < stop_s:
        x, y, yaw, _, _ = world.odometry()
        r = np.array(sensors.render_ultrasonic(world, rng), float) / 1000.0
        inputs = {
            "kinect/depth": {"image": sensors.render_depth(world, rng)},
            "ultrasonic/ranges": {
                "ranges_m": np.where(r > 0, r, np.nan),
                "bearings": np.radians(np.arange(8) * 45.0),
            },
            "state/turntable": {"angle": world.head, "rate": 0.0},
            "state/odometry": {"x": x, "y": y, "yaw": yaw, "v": v, "w": 0.0},
            "kinect/bodies": {"bodies": tracker.frame(world)},
        }
        grid = mapper.step(inputs, world.t)["mapper/grid"]
        world.step(v, 0.0, world.head, 0.0, dt)
    return scenario, grid


def draw(scenario, grid, scale: int = 3) -> np.ndarray:
    cells = grid["cells"]
    img = np.where(cells[..., None] == UNKNOWN, np.array([150, 130, 120], np.uint8), 0)
    grey = (255 - cells.astype(np.int32)).clip(0, 255).astype(np.uint8)
    known = cells != UNKNOWN
    img[known] = np.stack([grey, grey, grey], axis=-1)[known]
    img[cells == LETHAL] = 0
    img = np.ascontiguousarray(img[::-1].repeat(scale, 0).repeat(scale, 1))
    ox, oy = grid["origin"]
    res, n = grid["resolution"], cells.shape[0]

    def px(x, y):
        return int((x - ox) / res * scale), int((n - (y - oy) / res) * scale)

    def odom_px(x, y):
        """A world point in the odom frame (the start pose), then in pixels."""
        sx, sy, syaw = scenario.robot_pose
        c, s = math.cos(-syaw), math.sin(-syaw)
        return px(c * (x - sx) - s * (y - sy), s * (x - sx) + c * (y - sy))

    for o in scenario.obstacles:
        if o.kind == "box" and o.yaw == 0.0:
            (cx, cy), (sx, sy) = o.center, o.size
            a = odom_px(cx - sx / 2, cy - sy / 2)
            b = odom_px(cx + sx / 2, cy + sy / 2)
            cv2.rectangle(img, a, b, (0, 160, 0), 1)
    rx, ry, _ = grid["robot"]
    cv2.circle(img, px(rx, ry), int(0.25 / res * scale), (0, 0, 220), 1)
    return img


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.tools.mapper_figure")
    p.add_argument("scenario")
    p.add_argument("out")
    p.add_argument("--v", type=float, default=0.3, help="m/s straight ahead")
    p.add_argument("--stop", type=float, default=4.0, help="s of driving")
    p.add_argument("--seed", type=int, default=20)
    args = p.parse_args(argv)
    scenario, grid = drive(args.scenario, args.v, args.stop, args.seed)
    cv2.imwrite(args.out, draw(scenario, grid))
    cells = grid["cells"]
    print(json.dumps({"lethal": int((cells == LETHAL).sum()), "free": int((cells == 0).sum())}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
