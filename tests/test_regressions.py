"""Generated rooms where an earlier build failed, run whole in lock-step (one process).

Each room is drawn again from its seed and index (the generator keeps old rooms byte for
byte), so the test runs what the measurement ran. docs/search.md tells each room's story.
"""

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
