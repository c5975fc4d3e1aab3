"""The transition-table machine itself, its Mermaid rendering, and the generated doc."""

import pytest

from services.statemachine import diagram
from services.statemachine.loops import BASE_TABLE, HEAD_TABLE
from services.statemachine.tables import InvalidEvent, Machine, Transition, mermaid, states_of


def is_hot(ctx):
    return ctx["temp"] > 30


def cool(ctx):
    ctx["log"].append("cool")


TOY = (
    Transition("off", "tick", "on", is_hot, cool),
    Transition("off", "tick", "off"),
    Transition("on", "tick", "off"),
)


def test_first_holding_guard_fires_in_table_order():
    m = Machine("toy", TOY, "off")
    ctx = {"temp": 20, "log": []}
    assert m.fire("tick", ctx).after == "off" and ctx["log"] == []
    ctx["temp"] = 35
    fired = m.fire("tick", ctx)
    assert (fired.before, fired.after, fired.reason, fired.changed) == ("off", "on", "is_hot", True)
    assert ctx["log"] == ["cool"]
    assert m.fire("tick", ctx).reason == "tick"  # a row without a guard is named by its event


def test_invalid_event_and_missing_default_raise():
    m = Machine("toy", TOY, "off")
    with pytest.raises(InvalidEvent, match="toy: event 'boom' is not valid in state 'off'"):
        m.fire("boom", {})
    strict = Machine("strict", TOY[:1] + TOY[2:], "off")
    with pytest.raises(InvalidEvent, match="needs a default"):
        strict.fire("tick", {"temp": 0, "log": []})
    with pytest.raises(ValueError, match="initial state 'nowhere'"):
        Machine("toy", TOY, "nowhere")


def test_mermaid_has_one_edge_per_row():
    text = mermaid(TOY, "off")
    assert text.splitlines()[:3] == [
        "stateDiagram-v2",
        "    [*] --> off",
        "    off --> on : tick [is_hot] / cool",
    ]
    assert text.count("-->") == len(TOY) + 1


def test_every_state_of_both_tables_has_a_default_for_each_of_its_events():
    for table in (HEAD_TABLE, BASE_TABLE):
        for state in states_of(table):
            events = {r.event for r in table if r.state == state}
            for event in events:
                group = [r for r in table if r.state == state and r.event == event]
                assert group[-1].guard is None, (state, event)
                assert all(r.guard is not None for r in group[:-1]), (state, event)


def test_committed_doc_is_up_to_date():
    assert diagram.DOC.read_text() == diagram.render_markdown(), (
        "docs/statemachine.md is stale: run python -m services.statemachine.diagram"
    )
    assert diagram.main(["--check"]) == 0
