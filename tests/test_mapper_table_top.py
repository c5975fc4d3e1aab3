"""The blind band: a legless table top 0.70-0.75 m high in her way (issue 20).

The ring's beams (0.2 m) pass under it and the depth array's trim leaves it out once it is
near, so the memoryless robot drives into it. The mapper remembers what the depth image saw,
and the statemachine's swept-footprint check stops the base short of it; map mode's plan
then goes round it.
"""

from pathlib import Path

import pytest

from services.referee.engine import Engine
from services.referee.local import services_up
from services.referee.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "services/referee/scenarios/extra/table-top.toml"


@pytest.fixture(scope="module")
def runs():
    scenario = load_scenario(SCENARIO)
    with services_up(False) as (session, _):
        engine = Engine(session)
        engine.wait_ready(scenario)
        off = {"statemachine": {"map_horizon_s": 0.0}}
        out = {
            "with map": engine.run_trial(scenario, scenario.seed),
            "without map": engine.run_trial(scenario, scenario.seed, 1, overrides=off),
        }
        engine.close()
    return out


def test_without_the_map_safety_the_robot_drives_into_the_table_top(runs):
    run = runs["without map"]
    assert run.outcome == "collision"
    assert "obstacle-0" in run.records[-1]["collision"]


def test_with_the_map_safety_it_goes_round_without_touching_it(runs):
    """The map stops the base short of the top and map mode's plan goes round it. Until the
    side was held (addd1ac) the two sides tied, the verdict flipped between them and the
    trial timed out at 40 s after 0.86 m; now it succeeds at 16.3 s."""
    run = runs["with map"]
    assert run.outcome == "success"
    assert not any(r["collision"] for r in run.records)
    assert run.records[-1]["robot"][0] - run.records[0]["robot"][0] > 0.5
    assert min(r["clearance_m"] for r in run.records) > 0.0
