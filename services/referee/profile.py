"""Robot profiles: the body, drive, head and sensor figures the referee simulates.

A profile is a TOML file in ``services/referee/profiles/<name>.toml``; every key names its
unit (``_m``, ``_deg``, ``_dps``, ``_px`` ...). ``load_profile`` returns it as a nested dict.
"""

import importlib.resources
import re
import tomllib

from services.common.robot import robot

# (section, key) of the profile that the robot description gives: written once, there
FROM_DESCRIPTION = {
    ("body", "radius_m"): "radius_m",
    ("body", "height_m"): "height_m",
    ("depth", "mount_height_m"): "eye_height_m",
    ("depth", "chest_height_ratio"): "chest_height_ratio",
    ("ultrasonic", "mount_radius_m"): "ring_radius_m",
    ("drive", "max_speed_mps"): "max_speed_mps",
    ("drive", "max_turn_radps"): "max_turn_radps",
    ("drive", "max_accel_mps2"): "max_accel_mps2",
    ("drive", "max_turn_accel_radps2"): "max_turn_accel_radps2",
}

_NAME = re.compile(r"[a-z0-9-]+")


def profile_names() -> list[str]:
    """Names of the profiles shipped with the referee."""
    folder = importlib.resources.files("services.referee").joinpath("profiles")
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_profile(name: str = "carmi") -> dict:
    """The profile called `name` as a nested dict {section: {key: value}}; KeyError if unknown."""
    if not _NAME.fullmatch(name) or name not in profile_names():
        raise KeyError(f"unknown robot profile {name!r} (known: {', '.join(profile_names())})")
    folder = importlib.resources.files("services.referee").joinpath("profiles")
    profile = tomllib.loads(folder.joinpath(f"{name}.toml").read_text())
    return with_description(profile)


def with_description(profile: dict) -> dict:
    """The profile with the robot description's body, eye height, ring and chest ratio."""
    desc = robot()
    for (section, key), field in FROM_DESCRIPTION.items():
        if key in profile.get(section, {}):
            raise ValueError(f"profile [{section}] {key}: given by the robot description")
        profile.setdefault(section, {})[key] = getattr(desc, field)
    return profile
