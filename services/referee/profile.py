"""Robot profiles: the body, drive, head and sensor figures the referee simulates.

A profile is a TOML file in ``services/referee/profiles/<name>.toml``; every key names its
unit (``_m``, ``_deg``, ``_dps``, ``_px`` ...). ``load_profile`` returns it as a nested dict.
"""

import importlib.resources
import re
import tomllib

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
    return tomllib.loads(folder.joinpath(f"{name}.toml").read_text())
