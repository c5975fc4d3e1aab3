"""Scenario and suite runs: trials, their alternates, the oracle, the result document."""

import contextlib
import functools
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from services.referee import judge
from services.referee.engine import Engine
from services.referee.oracle import oracle_length, side_oracle_length
from services.referee.scenario import Scenario
from services.referee.workers import map_on_workers

OTHER_SIDE = {"left": "right", "right": "left"}


@dataclass
class RunOptions:
    trials: int | None = None  # None: the scenario's own count
    seed: int | None = None  # None: the scenario's own seed
    alternate: bool = True
    decider_mode: str | None = None  # None: the decider's configured mode
    overrides: dict = field(default_factory=dict)  # service -> {param: value}, every trial


@dataclass
class ScenarioRun:
    """What a report needs besides the result document: the scenario and every tick."""

    scenario: Scenario
    result: dict
    records: list[list[dict]] = field(default_factory=list)
    alternates: list[list[dict] | None] = field(default_factory=list)


def forced_side(overrides: dict, side: str) -> dict:
    """Overrides that force a run to `side`: the state machine's first verdict, and the map
    decider's plans (map mode plans only that side, so the path it hands the state machine
    goes round that way; other modes ignore `force_side`)."""
    overrides.setdefault("statemachine", {})["force_first_verdict"] = side
    overrides.setdefault("decider", {})["force_side"] = side
    return overrides


def _overrides(options: RunOptions, force: str | None = None) -> dict:
    overrides = {name: dict(params) for name, params in options.overrides.items()}
    if force is not None:  # else a --set statemachine.force_first_verdict stands
        forced_side(overrides, force)
    if options.decider_mode:
        overrides.setdefault("decider", {})["mode"] = options.decider_mode
    return overrides


def run_scenario(
    engine: Engine,
    scenario: Scenario,
    options: RunOptions,
    progress: Callable[[str], None] | None = None,
) -> ScenarioRun:
    """Every trial of a scenario (and its alternate), judged as docs/scenarios.md says."""
    trials = options.trials if options.trials is not None else scenario.trials
    base_seed = options.seed if options.seed is not None else scenario.seed
    oracle_m = oracle_length(scenario)
    run = ScenarioRun(scenario, {})
    results = []
    for k in range(trials):
        seed = base_seed + k
        main = engine.run_trial(scenario, seed, k, _overrides(options))
        first = judge.decisions(main.records)
        alt_records, alternate = None, None
        if options.alternate and first and main.outcome != "error":
            forced = OTHER_SIDE[first[0]["verdict"]]
            alt = engine.run_trial(scenario, seed, k, _overrides(options, forced))
            alt_records = alt.records
            alternate = judge.trial_result(
                alt.records, k, seed, alt.outcome, None, oracle_m, alt.wall_s
            )
            alternate.update(side=forced, side_oracle_m=side_oracle(scenario, forced))
        result = judge.trial_result(
            main.records, k, seed, main.outcome, alternate, oracle_m, main.wall_s, main.error
        )
        result.update(main.extra)  # real time: latency_ms, stale_stops, late_frames
        results.append(result)
        run.records.append(main.records)
        run.alternates.append(alt_records)
        if progress:
            progress(trial_line(scenario.name, result))
    run.result = judge.scenario_result(scenario, results)
    return run


@functools.lru_cache(maxsize=64)
def side_oracle(scenario: Scenario, side: str) -> float:
    """The alternate's own oracle: the shortest route round the first blocking obstacle on
    ``side`` (the trials of a scenario share it)."""
    return float(side_oracle_length(scenario, side))


def trial_line(name: str, r: dict) -> str:
    alt = r["alternate"]
    alt_text = f" alt {alt['outcome']} {alt['distance_m']} m" if alt else ""
    err = f" ({r['message']})" if r.get("message") else ""
    return (
        f"{name} trial {r['trial']} seed {r['seed']}: {r['outcome']}{err}, "
        f"first verdict {r['first_verdict']}, {r['distance_m']} m in {r['elapsed_s']} s,"
        f"{alt_text} oracle {r['oracle_m']} m, wall {r['wall_s']} s"
    )


def run_suite(engine: Engine, scenarios: list[Scenario], options: RunOptions, progress=None):
    """Every scenario in turn: (result document, runs)."""
    started = time.perf_counter()
    runs = [run_scenario(engine, sc, options, progress) for sc in scenarios]
    return suite_document(runs, time.perf_counter() - started), runs


def suite_document(runs: list[ScenarioRun], wall_s: float) -> dict:
    """The result document of a suite's runs (docs/scenarios.md)."""
    return judge.result_document([r.result for r in runs], sim_s=simulated_s(runs), wall_s=wall_s)


def run_suite_parallel(scenarios: list[Scenario], options: RunOptions, jobs: int, up: dict):
    """run_suite on `jobs` workers, each with its own services (`up`: services_up's
    arguments, plus the engine's robot and timeout); scenarios go to whichever worker is
    free. A trial depends only on its scenario and seed, so the document is the same as
    run_suite's but for the wall times. Returns (document, runs, service exit codes).
    A worker that fails raises WorkerError (the others are stopped)."""
    started = time.perf_counter()
    setup = functools.partial(
        crew_up,
        up["processes"],
        up["robot"],
        up["timeout"],
        scenarios[0],
        up.get("bodies", "referee"),
    )
    work = functools.partial(_run_on_crew, options)
    runs, codes = map_on_workers(work, scenarios, jobs, setup)
    return suite_document(runs, time.perf_counter() - started), runs, codes


@dataclass
class Crew:
    """A worker's engine, and the exit codes its services leave once they are stopped."""

    engine: Engine
    codes: list[int]


@contextlib.contextmanager
def crew_up(processes: bool, robot: str, timeout: float, first: Scenario, bodies: str = "referee"):
    """Services up (processes or in this process) and an engine that has seen them answer."""
    from services.referee.engine import services_for
    from services.referee.local import services_up

    with services_up(processes, robot, names=services_for(bodies)) as (session, codes):
        engine = Engine(session, robot, timeout, bodies=bodies)
        try:
            engine.wait_ready(first)
            yield Crew(engine, codes)
        finally:
            engine.close()


def _run_on_crew(options: RunOptions, crew: Crew, scenario: Scenario) -> ScenarioRun:
    return run_scenario(crew.engine, scenario, options, print_progress)


def simulated_s(runs: list[ScenarioRun]) -> float:
    """Sim time of every trial run, alternates included (the wall time includes them too)."""
    all_records = [r for run in runs for r in (*run.records, *run.alternates) if r]
    return sum(records[-1]["t"] for records in all_records)


def print_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
