"""The runner's per-trial overrides: what a trial and its alternate are told."""

from services.referee.runner import RunOptions, _overrides


def test_a_set_first_verdict_stands_unless_the_alternate_forces_the_other_side():
    options = RunOptions(overrides={"statemachine": {"force_first_verdict": "right"}})
    assert _overrides(options)["statemachine"]["force_first_verdict"] == "right"
    assert _overrides(options, "left")["statemachine"]["force_first_verdict"] == "left"
    assert options.overrides["statemachine"]["force_first_verdict"] == "right"  # not mutated


def test_without_a_set_the_main_trial_is_not_forced():
    assert "force_first_verdict" not in _overrides(RunOptions()).get("statemachine", {})
    mode = _overrides(RunOptions(decider_mode="target-only"))
    assert mode["decider"] == {"mode": "target-only"}
