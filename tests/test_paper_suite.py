"""The paper's scenario suite in the paper's mode, one trial each, every service its own process,
judged in CI."""

import json
import subprocess
import sys

import pytest

from services.referee.runner import OTHER_SIDE
from tests.test_e2e import SCENARIOS


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    out = tmp_path_factory.mktemp("suite") / "result.json"
    cmd = [
        sys.executable,
        "-m",
        "services.cli",
        "referee",
        "suite",
        str(SCENARIOS),
        "--trials",
        "1",
        "--processes",
        "--decider-mode",
        "paper",
        "--json",
        str(out),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    sys.stderr.write(done.stderr)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(out.read_text())


def scenario_names():
    return sorted(p.stem for p in SCENARIOS.glob("*.toml"))


@pytest.mark.parametrize("name", scenario_names())
def test_paper_scenario_meets_its_expectation(suite, name):
    (sc,) = [sc for sc in suite["scenarios"] if sc["name"] == name]
    assert sc["expect_met"], [(t["outcome"], t["first_verdict"]) for t in sc["trials"]]


def test_no_collision_anywhere_in_the_paper_suite(suite):
    assert suite["summary"]["collision"] == 0
    for sc in suite["scenarios"]:
        for t in sc["trials"]:
            assert t["collisions"] == 0, sc["name"]
            if t["alternate"]:
                assert t["alternate"]["outcome"] != "collision", sc["name"]


def test_each_alternate_names_its_side_and_an_oracle_no_shorter_than_the_trials(suite):
    within = []
    for sc in suite["scenarios"]:
        for t in sc["trials"]:
            alt = t["alternate"]
            if not alt:
                continue
            assert alt["side"] == OTHER_SIDE[t["first_verdict"]]
            assert alt["oracle_m"] >= t["oracle_m"] - 1e-3, sc["name"]
            within.append(alt["outcome"] == "success" and alt["distance_m"] <= 2 * alt["oracle_m"])
    assert within
    assert suite["summary"]["alternate_within_2x_rate"] == round(sum(within) / len(within), 3)


def test_the_locker_never_locks_a_decoy_in_the_paper_suite(suite):
    for sc in suite["scenarios"]:
        for t in sc["trials"]:
            assert t["lock"]["wrong"] == 0, sc["name"]
