"""The state machine's behaviours, one module each: its guards, its actions, and the small
memory it owns (a dataclass, held by `memory.Memory` under the behaviour's name).

Guards are named functions of the tick's context (`context.Ctx`) returning bool; actions
write the tick's commands (`ctx.v`, `ctx.w`, `ctx.head_target`, `ctx.head_rate`) and memory.
`loops.py` wires them into the two transition tables; nothing here knows the tables.

Adding a behaviour `x`:
1. `behaviours/x.py`: `XMemory` (only the fields `x` owns, with a `stop()` if an encounter's
   end must clear it), its guards and actions; it may read the shared memory and call the
   basic driving in `approach.py`.
2. `memory.py`: a field `x: XMemory` on `Memory` (and its `stop()` in `end_encounter` if the
   behaviour ends with the encounter).
3. `loops.py`: its rows in HEAD_TABLE or BASE_TABLE (row order is priority), then
   `python -m services.statemachine.diagram` to regenerate docs/statemachine.md.
"""
