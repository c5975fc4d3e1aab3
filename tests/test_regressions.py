"""Generated rooms where an earlier build failed, run whole in lock-step (one process).

Each room is drawn again from its seed and index (the generator keeps old rooms byte for
byte), so the test runs what the measurement ran. docs/search.md tells each room's story.
"""

import dataclasses

import pytest

from services.referee import generate
from services.referee.scenario import parse_scenario
from tests.busutil import run_once

# (seed, index, category): exploring past a decoy the side sensor had read 0.15-0.22 m off,
# the body met another point of her at 68.4 s (-113) and 174.2 s (-187) with a 0.1 m margin
DECOY_GRAZES = [(9110, 113, "hidden-start"), (9110, 187, "hidden-start")]


@pytest.mark.parametrize(("seed", "index", "category"), DECOY_GRAZES)
def test_exploring_past_a_decoy_does_not_touch_her(seed, index, category):
    scenario = parse_scenario(generate.draw_room(seed, index, category))
    run, _ = run_once(scenario)
    trial = run.result["trials"][0]
    assert trial["outcome"] in ("success", "timeout"), trial["outcome"]
    assert trial["collisions"] == 0 and trial["min_clearance_m"] > 0.0


# (seed, index, category, found by): she stood behind a block in the half of the room the
# rolling map did not yet hold; viewpoints near the map's edge counted none of the unknown
# past it, and the robot drove to a corner it had nearly seen first (found at 70.2 s)
FOUND_LATE = [(9117, 46, "hidden-start", 60.0)]


@pytest.mark.parametrize(("seed", "index", "category", "found_by"), FOUND_LATE)
def test_the_search_looks_where_the_map_ends(seed, index, category, found_by):
    scenario = parse_scenario(generate.draw_room(seed, index, category))
    scenario = dataclasses.replace(scenario, time_limit_s=found_by)  # no need to run on
    run, _ = run_once(scenario)
    trial = run.result["trials"][0]
    assert trial["collisions"] == 0
    assert trial["found_s"] is not None and trial["found_s"] < found_by, trial["found_s"]
