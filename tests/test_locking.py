"""Subject locking on the referee's rendered sensors: decoys nearer, crossing, marker hidden."""

import numpy as np

from services.airmt.logic import Logic as Airmt
from services.locker import logic as locker_logic
from services.locker.logic import Logic as Locker
from services.referee import sensors
from services.referee.profile import load_profile
from services.referee.scenario import parse_scenario
from services.referee.world import World

ROOM = """
name = "lock"
time_limit_s = 30
[room]
polygon = [[0, 0], [9, 0], [9, 7], [0, 7]]
[robot]
pose = [1.5, 3.5, 0.0]
[[person]]
id = "child"
role = "subject"
pose = [5.5, 3.5, 3.1416]
"""


def locks(text: str, seconds: float, room: str = ROOM) -> list[tuple[str | None, str]]:
    """Per frame: (person locked or None, how), the robot and its head holding still."""
    scenario = parse_scenario(room + text, "<test>")
    profile = load_profile()
    world, rng = World(scenario, profile, 0), np.random.default_rng(0)
    tracker, airmt, locker = sensors.BodyTracker(profile), Airmt(), Locker()
    out = []
    dt = profile["control"]["tick_s"]
    for _ in range(int(seconds / dt)):
        marker = airmt.step({"airmt/frame": {"image": sensors.render_ir(world, rng)}}, world.t)
        bodies = {"bodies": tracker.frame(world)}
        inputs = {"airmt/marker": marker["airmt/marker"], "kinect/bodies": bodies}
        subject = locker.step(inputs, world.t)["locker/subject"]
        who = tracker.person_of(subject["id"]) if subject["locked"] else None
        out.append((who, subject["how"]))
        world.step(0.0, 0.0, 0.0, 0.0, dt)
    return out


def test_picks_the_subject_among_two_decoys_who_stand_nearer():
    frames = locks(
        """
[[person]]
id = "decoy-left"
role = "decoy"
pose = [4.3, 4.1, 3.1416]
[[person]]
id = "decoy-right"
role = "decoy"
pose = [4.3, 2.9, 3.1416]
""",
        3.0,
    )
    assert {who for who, _ in frames} == {"child"}


def test_keeps_her_when_decoys_cross_in_front():
    frames = locks(
        """
[[person]]
id = "decoy-a"
role = "decoy"
pose = [4.0, 5.0, -1.5708]
path = [[4.0, 2.0]]
speed = 0.6
[[person]]
id = "decoy-b"
role = "decoy"
pose = [4.6, 2.0, 1.5708]
path = [[4.6, 5.0]]
speed = 0.6
""",
        6.0,
    )
    assert "child" in {who for who, _ in frames}
    assert {who for who, _ in frames} <= {"child", None}  # hidden a moment at most, never a decoy


def test_does_not_jump_to_a_decoy_while_her_marker_is_hidden():
    # she walks behind a tall cabinet; a decoy stands in plain view the whole time
    frames = locks(
        """
path = [[5.5, 5.4]]
speed = 0.5
start_s = 1.0
[[person]]
id = "decoy"
role = "decoy"
pose = [4.5, 2.6, 3.1416]
[[obstacle]]
kind = "box"
center = [4.6, 5.0]
size = [0.6, 1.2]
z = [0.0, 1.9]
""",
        8.0,
    )
    hows = [how for _, how in frames]
    assert frames[0][0] == "child"
    assert "decoy" not in {who for who, _ in frames}
    assert frames[-1] == (None, frames[-1][1]) and hows[-1] != "marker"


DECOY_IN_FRONT = """
[[person]]
id = "decoy"
role = "decoy"
pose = [3.8, 3.65, 3.1416]
height = 1.1
"""


def test_a_decoy_in_front_hiding_her_body_but_not_her_leds_is_not_locked(monkeypatch):
    # He stands 1.7 m in front of her, 0.15 m aside: her body is hidden from the depth
    # camera, her vest's LEDs are not, and in the image his body is the nearest to them.
    # Only the range read from the LED rings' gap tells him apart.
    assert {who for who, _ in locks(DECOY_IN_FRONT, 1.0)} == {None}
    original = Locker.reset

    def without_range_gate(self, seed=0, overrides=None):
        original(self, seed, {"vest_ring_heights_m": []})

    monkeypatch.setattr(Locker, "reset", without_range_gate)
    assert {who for who, _ in locks(DECOY_IN_FRONT, 1.0)} == {"decoy"}


# Room 25 of hidden-start seed 9123, where the robot stood still 49-240 s locked on a decoy:
# from where the robot stopped, two LEDs of one azimuth show at her vest's edge, and the
# decoy 0.5 m behind her (decoy-1) is nearer the marker in the image (25 px against 31 px).
BEHIND_HER = """
name = "decoy-behind"
time_limit_s = 30
[room]
polygon = [[0, 0], [9.3, 0], [9.3, 5.6], [0, 5.6]]
[robot]
pose = [7.664, 1.995, -2.763]
[[person]]
id = "child"
role = "subject"
pose = [5.925, 1.144, 2.832]
[[person]]
id = "decoy-1"
role = "decoy"
pose = [5.408, 1.108, 2.775]
[[person]]
id = "decoy-2"
role = "decoy"
pose = [6.463, 1.231, 2.889]
[[person]]
id = "decoy-3"
role = "decoy"
pose = [5.340, 1.677, 2.938]
"""


def test_a_decoy_behind_her_nearer_her_vests_edge_is_not_taken_for_her(monkeypatch):
    frames = locks("", 1.0, room=BEHIND_HER)
    assert {who for who, _ in frames} == {"child"}
    # the image alone (eq 8 among the bodies the range gate lets by) takes him
    monkeypatch.setattr(locker_logic, "vest_fit_costs", lambda d, *_: np.asarray(d))
    assert "decoy-1" in {who for who, _ in locks("", 1.0, room=BEHIND_HER)}
