"""No Zenoh config the project ships or builds enables multicast or gossip scouting."""

import json
from pathlib import Path

import pytest
import zenoh

from services.common import bus

REPO = Path(__file__).resolve().parents[1]
SHIPPED = sorted(
    p for p in REPO.rglob("*.json5") if ".venv" not in p.parts and "build" not in p.parts
)


def scouting_of(conf: zenoh.Config) -> tuple:
    return (
        json.loads(conf.get_json("scouting/multicast/enabled")),
        json.loads(conf.get_json("scouting/gossip/enabled")),
    )


def test_configs_are_shipped():
    assert len(SHIPPED) >= 2


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(REPO)))
def test_shipped_config_has_scouting_off(path):
    conf = zenoh.Config.from_file(str(path))
    assert scouting_of(conf) == (False, False)


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"mode": "client", "connect": ["tcp/127.0.0.1:7447"]},
        {"listen": ["tcp/127.0.0.1:0"]},
        {"cfg": ["scouting/multicast/enabled:true", "scouting/gossip/enabled:true"]},
    ],
)
def test_built_config_has_scouting_off_whatever_the_overrides(overrides):
    assert scouting_of(bus.build_config(**overrides)) == (False, False)
    assert scouting_of(bus.isolated_config()) == (False, False)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(REPO)))
def test_built_from_shipped_file_has_scouting_off(path):
    assert scouting_of(bus.build_config(path)) == (False, False)
