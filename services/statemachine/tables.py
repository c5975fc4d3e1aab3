"""A state machine written as a transition table, and its Mermaid diagram.

Each row is `(state, event) -> (next, guard, action)`. Rows of the same (state, event) are
tried in table order: the first whose guard holds fires (a row without a guard always
holds), so the last row of a group is the default. An event with no row for the current
state raises `InvalidEvent`: a table that forgot a case fails loudly instead of idling.
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

Guard = Callable[[Any], bool]
Action = Callable[[Any], None]


class InvalidEvent(ValueError):
    """An event that the table does not define for the machine's current state."""


@dataclass(frozen=True)
class Transition:
    state: str
    event: str
    next: str
    guard: Guard | None = None
    action: Action | None = None

    @property
    def guard_name(self) -> str:
        return self.guard.__name__ if self.guard is not None else ""

    @property
    def action_name(self) -> str:
        return self.action.__name__ if self.action is not None else ""


@dataclass
class Fired:
    """What one `Machine.fire` did: the row, and the states before and after."""

    row: Transition
    before: str
    after: str

    @property
    def changed(self) -> bool:
        return self.before != self.after

    @property
    def reason(self) -> str:
        return self.row.guard_name or self.row.event


def states_of(table: Sequence[Transition]) -> list[str]:
    """Every state named in the table, in order of first appearance."""
    seen: dict[str, None] = {}
    for row in table:
        seen.setdefault(row.state)
        seen.setdefault(row.next)
    return list(seen)


def events_of(table: Sequence[Transition], state: str) -> list[str]:
    """The events the table defines for `state`."""
    return list(dict.fromkeys(row.event for row in table if row.state == state))


class Machine:
    """One loop: a current state and the table that moves it."""

    def __init__(self, name: str, table: Sequence[Transition], initial: str):
        if initial not in states_of(table):
            raise ValueError(f"{name}: initial state {initial!r} is not in the table")
        self.name = name
        self.table = tuple(table)
        self.initial = initial
        self.state = initial

    def reset(self) -> None:
        self.state = self.initial

    def fire(self, event: str, ctx: Any) -> Fired:
        """Take the first row of (state, event) whose guard holds; run its action."""
        rows = [r for r in self.table if r.state == self.state and r.event == event]
        if not rows:
            raise InvalidEvent(f"{self.name}: event {event!r} is not valid in state {self.state!r}")
        for row in rows:
            if row.guard is None or row.guard(ctx):
                before, self.state = self.state, row.next
                if row.action is not None:
                    row.action(ctx)
                return Fired(row, before, row.next)
        raise InvalidEvent(
            f"{self.name}: no row of ({self.state!r}, {event!r}) holds; the table needs a default"
        )


def mermaid(table: Sequence[Transition], initial: str, title: str = "") -> str:
    """The table as a Mermaid `stateDiagram-v2`: one edge per row, `event [guard] / action`."""
    lines = ["stateDiagram-v2"]
    if title:
        lines.insert(0, f"---\ntitle: {title}\n---")
    lines.append(f"    [*] --> {initial}")
    for row in table:
        label = row.event
        if row.guard is not None:
            label += f" [{row.guard_name}]"
        if row.action is not None:
            label += f" / {row.action_name}"
        lines.append(f"    {row.state} --> {row.next} : {label}")
    return "\n".join(lines) + "\n"
