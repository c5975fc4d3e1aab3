"""One way to load a service's parameters: its shipped config.toml, then overrides."""

import importlib.resources
import tomllib
from pathlib import Path

from services.common.files import FileRefused, check_like, read_toml
from services.common.robot import resolve


def load_params(
    package: str, overrides: dict | None = None, path: str | Path | None = None
) -> dict:
    """Defaults from `services/<package>/config.toml` [params], then a file, then overrides.

    A default written `"robot:<section>.<key>"` is the robot description's value (robot.toml).
    A key that the defaults do not know is refused: a typo must not pass silently. A file
    that is not UTF-8 TOML, or whose values are not of their defaults' kind (a number for a
    number, finite), is refused naming the file and field (FileRefused).
    """
    text = importlib.resources.files(f"services.{package}").joinpath("config.toml").read_text()
    params = {k: resolve(v) for k, v in tomllib.loads(text).get("params", {}).items()}
    layers = []
    if path is not None:
        layers.append((str(path), file_params(path, params)))
    if overrides:
        layers.append(("overrides", overrides))
    for origin, layer in layers:
        unknown = sorted(set(layer) - set(params))
        if unknown:
            raise KeyError(f"{origin}: unknown parameter(s) for {package}: {', '.join(unknown)}")
        params.update(layer)
    return params


def file_params(path: str | Path, defaults: dict | None = None) -> dict:
    """The [params] table of a config file, checked against the defaults when given."""
    table = read_toml(path).get("params", {})
    if not isinstance(table, dict):
        raise FileRefused(str(path), "params", "not a table")
    if defaults is not None:
        check_like(str(path), "params", table, defaults)
    return table


class ParamLogic:
    """A service Logic whose parameters are its defaults, its constructor's params, then each
    trial's overrides (`reset(overrides=...)`), in that order."""

    name: str

    def __init__(self, params: dict | None = None):
        self._base = dict(params or {})
        self.reset()

    def reset(self, seed: int = 0, overrides: dict | None = None) -> None:
        self.trial_params(overrides)

    def trial_params(self, overrides: dict | None) -> dict:
        """Set and return `self.p` for a new trial."""
        self.p = load_params(self.name, {**self._base, **(overrides or {})})
        return self.p
