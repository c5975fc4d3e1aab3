"""The robot description (`robot.toml` beside this file): one source for the body's radius
and height, the drive's limits, the depth camera's eye height, the ring radius, the chest
ratio and the follow zone.

Parameter files name a description value as `"robot:<section>.<key>"` (see `robot_value`),
so a service's config.toml takes it from here instead of writing the number again.
"""

import importlib.resources
import tomllib
from dataclasses import dataclass
from functools import cache

REFERENCE = "robot:"


@cache
def description() -> dict:
    """The robot description as a nested dict {section: {key: value}}."""
    text = importlib.resources.files("services.common").joinpath("robot.toml").read_text()
    return tomllib.loads(text)


def robot_value(path: str) -> float:
    """The value at `section.key` of the description; KeyError naming the path if absent."""
    section, _, name = path.partition(".")
    try:
        return description()[section][name]
    except KeyError:
        raise KeyError(f"robot description has no {path!r}") from None


def resolve(value):
    """A parameter value, with a `"robot:section.key"` reference replaced by its value."""
    if isinstance(value, str) and value.startswith(REFERENCE):
        return robot_value(value[len(REFERENCE) :])
    return value


@dataclass(frozen=True)
class Robot:
    radius_m: float
    height_m: float
    eye_height_m: float
    ring_radius_m: float
    chest_height_ratio: float
    follow_zone_m: tuple[float, float]
    max_speed_mps: float
    max_turn_radps: float
    max_accel_mps2: float
    max_turn_accel_radps2: float


@cache
def robot() -> Robot:
    d = description()
    return Robot(
        radius_m=d["body"]["radius_m"],
        height_m=d["body"]["height_m"],
        eye_height_m=d["depth_camera"]["eye_height_m"],
        ring_radius_m=d["ultrasonic"]["ring_radius_m"],
        chest_height_ratio=d["people"]["chest_height_ratio"],
        follow_zone_m=(d["follow"]["zone_min_m"], d["follow"]["zone_max_m"]),
        **d["drive"],
    )
