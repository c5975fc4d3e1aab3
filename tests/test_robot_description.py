"""One robot description (services/common/robot.toml), read by everyone who needs it."""

import shutil
from pathlib import Path

import pytest

from services.common.files import FileRefused
from services.common.launch import params_file
from services.common.params import load_params
from services.common.robot import resolve, robot, robot_value
from services.referee import judge, oracle
from services.referee.profile import load_profile, with_description

REPO = Path(__file__).resolve().parents[1]


def test_the_description_gives_the_body_and_the_zone():
    r = robot()
    assert (r.radius_m, r.height_m, r.eye_height_m) == (0.25, 1.2, 0.9)
    assert r.follow_zone_m == (2.0, 3.0) and r.chest_height_ratio == 0.72
    assert robot_value("body.radius_m") == 0.25


def test_a_reference_resolves_and_a_wrong_one_names_its_path():
    assert resolve("robot:follow.zone_max_m") == 3.0
    assert resolve("not a reference") == "not a reference" and resolve(1.5) == 1.5
    with pytest.raises(KeyError, match="follow.nowhere"):
        resolve("robot:follow.nowhere")


def test_every_reader_takes_its_numbers_from_the_description():
    r = robot()
    profile = load_profile("carmi")
    assert profile["body"]["radius_m"] == r.radius_m
    assert profile["depth"]["mount_height_m"] == r.eye_height_m
    assert profile["ultrasonic"]["mount_radius_m"] == r.ring_radius_m
    assert (oracle.ROBOT_RADIUS_M, oracle.FOLLOW_ZONE_M) == (r.radius_m, r.follow_zone_m)
    assert judge.FOLLOW_ZONE_M == r.follow_zone_m
    p = load_params("statemachine")
    assert (p["follow_min_m"], p["follow_max_m"], p["ring_radius_m"]) == (2.0, 3.0, 0.25)


def test_a_profile_may_not_write_a_described_number_again():
    with pytest.raises(ValueError, match=r"\[body\] radius_m"):
        with_description({"body": {"radius_m": 0.3}})


def test_a_copied_config_file_with_references_loads_as_the_shipped_one(tmp_path):
    copy = tmp_path / "statemachine.toml"
    shutil.copy(REPO / "services" / "statemachine" / "config.toml", copy)
    assert params_file(str(copy), "statemachine") == load_params("statemachine")
    copy.write_text('[params]\nfollow_min_m = "robot:follow.nowhere"\n')
    with pytest.raises(FileRefused, match="follow.nowhere"):
        params_file(str(copy), "statemachine")


def test_the_drive_limits_are_the_descriptions_everywhere():
    import json

    r = robot()
    drive = load_profile("carmi")["drive"]
    assert (drive["max_speed_mps"], drive["max_turn_radps"]) == (r.max_speed_mps, r.max_turn_radps)
    p = load_params("statemachine")
    assert (p["limit_v_mps"], p["limit_accel_mps2"]) == (r.max_speed_mps, r.max_accel_mps2)
    schema = json.loads((REPO / "schemas" / "cmd.drive.schema.json").read_text())
    assert schema["properties"]["v"]["maximum"] == r.max_speed_mps
    assert schema["properties"]["w"]["maximum"] == r.max_turn_radps
