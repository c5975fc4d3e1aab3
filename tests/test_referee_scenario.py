"""Scenario loader: defaults, the example of docs/scenarios.md, every refusal by file and field."""

import re
from pathlib import Path

import pytest

from services.referee.scenario import ScenarioError, load_scenario, parse_scenario

BASE = """
name = "t-room"
time_limit_s = 60
[room]
polygon = [[0, 0], [6, 0], [6, 4], [0, 4]]
[robot]
pose = [1.0, 2.0, 0.0]
[[person]]
id = "child"
role = "subject"
pose = [5.0, 2.0, 3.1416]
"""

SPEC = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"


def refused(text: str, field: str, problem: str = ""):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(text, file="f.toml")
    assert err.value.file == "f.toml"
    assert err.value.field == field, str(err.value)
    assert problem in err.value.problem
    assert str(err.value).startswith(f"f.toml: {field}: ")
    return err.value


def test_defaults_are_the_documented_ones():
    sc = parse_scenario(BASE)
    assert (sc.trials, sc.seed, sc.robot_profile, sc.wall_height) == (5, 0, "carmi", 2.4)
    assert sc.robot_head == 0.0 and sc.ir_strays == 0 and sc.file == "<text>"
    assert sc.expect_first_verdict is None and sc.expect_outcome is None
    p = sc.subject
    assert (p.id, p.radius, p.height, p.speed, p.start_s, p.path) == (
        "child",
        0.15,
        1.1,
        0.4,
        0.0,
        (),
    )
    assert sc.obstacles == ()


def test_the_documented_example_loads(tmp_path):
    text = re.search(r"```toml\n(.*?)```", SPEC.read_text(), re.S).group(1)
    f = tmp_path / "ex.toml"
    f.write_text(text)
    sc = load_scenario(f)
    assert sc.name == "uniform-scatter-left" and sc.seed == 11 and sc.time_limit_s == 240.0
    assert sc.subject.path == ((6.8, 3.5), (6.8, 5.0))
    box = sc.obstacles[0]
    assert box.kind == "box" and box.size == (0.8, 0.8) and box.z == (0.0, 0.8)
    assert box.radius is None
    cylinder = sc.obstacles[1]
    assert cylinder.kind == "cylinder" and cylinder.radius == 0.3 and cylinder.z == (0.0, 1.0)
    assert sc.ir_strays == 0 and sc.robot_head == 0.0 and sc.wall_height == 2.4
    assert sc.expect_first_verdict == "right" and sc.expect_outcome == "success"
    assert sc.file == str(f)


def test_obstacle_defaults_and_ir_extension():
    sc = parse_scenario(
        BASE
        + """
[[obstacle]]
kind = "cylinder"
center = [3.0, 1.0]
radius = 0.2
[ir]
strays = 3
"""
    )
    cyl = sc.obstacles[0]
    assert (cyl.radius, cyl.size, cyl.yaw, cyl.z) == (0.2, None, 0.0, (0.0, 1.0))
    assert sc.ir_strays == 3


@pytest.mark.parametrize(
    "extra, field, problem",
    [
        ("colour = 1", "colour", "unknown field"),
        ("[expect]\nfirst = 'left'", "expect.first", "unknown field"),
        ("[ir]\nstrays = -1", "ir.strays", ">= 0"),
        ("[ir]\nstrays = 1.5", "ir.strays", "integer"),
        ("trials = 0", "trials", ">= 1"),
        ("trials = true", "trials", "integer"),
        ("seed = 'x'", "seed", "integer"),
        ("robot_profile = 'r2d2'", "robot_profile", "unknown robot profile"),
        ("[expect]\nfirst_verdict = 'up'", "expect.first_verdict", "not one of"),
        ("[expect]\noutcome = 'win'", "expect.outcome", "not one of"),
    ],
)
def test_top_level_refusals(extra, field, problem):
    head, rest = BASE.split("[room]", 1)
    if extra.startswith("["):
        refused(BASE + extra, field, problem)
    else:
        refused(head + extra + "\n[room]" + rest, field, problem)


@pytest.mark.parametrize(
    "old, new, field, problem",
    [
        ('name = "t-room"', 'name = "T room"', "name", "[a-z0-9-]+"),
        ('name = "t-room"\n', "", "name", "required"),
        ("time_limit_s = 60", "time_limit_s = '60'", "time_limit_s", "number"),
        ("time_limit_s = 60", "time_limit_s = -1", "time_limit_s", "> 0"),
        (
            "[[0, 0], [6, 0], [6, 4], [0, 4]]",
            "[[0, 0], [0, 4], [6, 4], [6, 0]]",
            "room.polygon",
            "counter-clockwise",
        ),
        ("[[0, 0], [6, 0], [6, 4], [0, 4]]", "[[0, 0], [6, 0]]", "room.polygon", "at least 3"),
        (
            "[[0, 0], [6, 0], [6, 4], [0, 4]]",
            "[[0, 0], [6, 4], [6, 0], [0, 4]]",
            "room.polygon",
            "simple",
        ),
        (
            "[[0, 0], [6, 0], [6, 4], [0, 4]]",
            "[[0, 0], [6, 0], [6, 4], [0, 'a']]",
            "room.polygon[3]",
            "numbers",
        ),
        ("pose = [1.0, 2.0, 0.0]", "pose = [1.0, 2.0]", "robot.pose", "3 numbers"),
        ("pose = [1.0, 2.0, 0.0]", "head = 0.1", "robot.pose", "required"),
        ("pose = [1.0, 2.0, 0.0]", "pose = [1.0, 2.0, 0.0]\nhead = 4.0", "robot.head", "limit"),
        ("pose = [1.0, 2.0, 0.0]", "pose = [0.1, 2.0, 0.0]", "robot.pose", "wall"),
        ("pose = [1.0, 2.0, 0.0]", "pose = [9.0, 2.0, 0.0]", "robot.pose", "outside"),
        ('role = "subject"', 'role = "decoy"', "person", "exactly one subject"),
        ('role = "subject"', 'role = "boss"', "person[0].role", "not one of"),
        ("pose = [5.0, 2.0, 3.1416]", "pose = [1.3, 2.0, 0.0]", "person[0].pose", "robot.pose"),
        ('id = "child"\n', "", "person[0].id", "required"),
    ],
)
def test_field_refusals(old, new, field, problem):
    assert old in BASE
    refused(BASE.replace(old, new, 1), field, problem)


def person(pid, role="decoy", pose="[5.0, 3.0, 0.0]", more=""):
    return f'\n[[person]]\nid = "{pid}"\nrole = "{role}"\npose = {pose}\n{more}'


def obstacle(body):
    return "\n[[obstacle]]\n" + body + "\n"


@pytest.mark.parametrize(
    "extra, field, problem",
    [
        (person("child"), "person[1].id", "duplicate"),
        (person("kid", role="subject"), "person[1].role", "exactly one subject"),
        (person("d", pose="[5.0, 2.2, 0.0]"), "person[1].pose", "person[0].pose"),
        (person("d", more="radius = -0.1"), "person[1].radius", "> 0"),
        (person("d", more="speed = -1"), "person[1].speed", ">= 0"),
        (person("d", more="path = [[5, 3], [7, 3]]"), "person[1].path[1]", "outside"),
        (person("d", more="hat = 1"), "person[1].hat", "unknown"),
        (obstacle('kind = "cone"\ncenter = [3, 2]'), "obstacle[0].kind", "not one of"),
        (obstacle('kind = "box"\ncenter = [3, 2]'), "obstacle[0].size", "required"),
        (obstacle('kind = "box"\ncenter = [3, 2]\nsize = [1, -1]'), "obstacle[0].size", "> 0"),
        (obstacle('kind = "cylinder"\ncenter = [3, 2]'), "obstacle[0].radius", "required"),
        (obstacle('kind = "cylinder"\ncenter = [3, 2]\nradius = 0'), "obstacle[0].radius", "> 0"),
        (
            obstacle('kind = "box"\ncenter = [3, 2]\nsize = [1, 1]\nz = [1, 1]'),
            "obstacle[0].z",
            "below top",
        ),
        (
            obstacle('kind = "box"\ncenter = [3, 2]\nsize = [1, 1]\nz = [-1, 1]'),
            "obstacle[0].z",
            ">= 0",
        ),
        (obstacle('kind = "box"\ncenter = [1.5, 2]\nsize = [1, 1]'), "robot.pose", "obstacle[0]"),
        (
            obstacle('kind = "cylinder"\ncenter = [5.3, 2]\nradius = 0.2'),
            "person[0].pose",
            "obstacle[0]",
        ),
        (
            obstacle('kind = "box"\ncenter = [3, 2]\nsize = [1, 1]\nspin = 2'),
            "obstacle[0].spin",
            "unknown",
        ),
    ],
)
def test_people_and_obstacle_refusals(extra, field, problem):
    refused(BASE + extra, field, problem)


def test_a_shelf_above_the_robot_is_not_an_overlap():
    sc = parse_scenario(
        BASE + obstacle('kind = "box"\ncenter = [1.2, 2]\nsize = [1, 1]\nz = [1.5, 1.8]')
    )
    assert sc.obstacles[0].z == (1.5, 1.8)


def test_bad_toml_and_missing_file(tmp_path):
    refused("name = ", "<toml>")
    with pytest.raises(ScenarioError) as err:
        load_scenario(tmp_path / "none.toml")
    assert err.value.field == "<file>"


def test_no_person_and_wrong_table_types():
    no_people = BASE.split("[[person]]")[0]
    refused(no_people, "person", "at least one")
    no_robot = BASE.replace("[robot]\npose = [1.0, 2.0, 0.0]\n", "")
    refused("robot = 3\n" + no_robot, "robot", "table")
    refused("obstacle = 3\n" + BASE, "obstacle", "array of tables")
