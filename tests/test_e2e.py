"""End to end: the referee drives every service in lock-step, in one process and as processes."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from services.common.topology import SERVICE_ORDER
from services.referee import runner
from services.referee.engine import Engine
from services.referee.local import services_up
from services.referee.scenario import load_scenario
from tests.busutil import run_once

SCENARIOS = Path(__file__).resolve().parents[1] / "services" / "referee" / "scenarios"


def run_empty(processes: bool):
    return run_once(load_scenario(SCENARIOS / "empty.toml"), processes)


def trajectory(run) -> list[str]:
    """Every tick's pose and command, to the last digit."""
    return [repr((r["t"], *r["robot"], r["head"], *r["cmd"])) for r in run.records[0]]


def test_one_process_and_processes_give_the_same_trajectory():
    single, _ = run_empty(processes=False)
    multi, codes = run_empty(processes=True)
    assert single.result["trials"][0]["outcome"] == "success"
    assert len(trajectory(single)) > 20
    assert trajectory(single) == trajectory(multi)
    assert codes == [0] * len(SERVICE_ORDER)  # every service process exited cleanly on SIGTERM


def run_empty_cmd(out, *extra) -> list[str]:
    """`carmi referee run empty.toml --trials 1 --json OUT [extra]` as argv."""
    empty = str(SCENARIOS / "empty.toml")
    return [sys.executable, "-m", "services.cli", "referee", "run", empty, "--trials", "1",
            "--json", str(out), *extra]  # fmt: skip


def test_referee_run_cli_writes_the_result_document(tmp_path):
    out = tmp_path / "r.json"
    done = subprocess.run(run_empty_cmd(out), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert doc["version"] == 1 and doc["summary"]["trials"] == 1
    trial = doc["scenarios"][0]["trials"][0]
    assert set(trial) >= {
        "trial",
        "seed",
        "outcome",
        "first_verdict",
        "verdicts",
        "distance_m",
        "elapsed_s",
        "collisions",
        "min_clearance_m",
        "final_range_m",
        "line_of_sight",
        "lock",
        "alternate",
        "oracle_m",
        "wall_s",
    }
    assert "empty trial 0" in done.stderr  # each trial is printed as it ends


@pytest.mark.parametrize("field,text", [("time_limit_s", '"long"'), ("speling", "1")])
def test_bad_scenario_is_refused_with_exit_2_naming_file_and_field(tmp_path, field, text):
    src = (SCENARIOS / "empty.toml").read_text()
    bad = tmp_path / "bad.toml"
    if field == "time_limit_s":
        src = "\n".join(
            f"time_limit_s = {text}" if line.startswith("time_limit_s") else line
            for line in src.splitlines()
        )
    else:
        src = f"{field} = {text}\n" + src
    bad.write_text(src)
    cmd = [sys.executable, "-m", "services.cli", "referee", "run", str(bad)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert str(bad) in done.stderr and field in done.stderr


def test_referee_service_answers_a_run_query_from_another_process(tmp_path):
    from services.common.launch import free_ports

    (port,) = free_ports(1)
    up = subprocess.Popen(
        [sys.executable, "-m", "services.cli", "up", "--listen", f"tcp/127.0.0.1:{port}"],
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out = tmp_path / "r.json"
        cmd = run_empty_cmd(out, "--connect", f"tcp/127.0.0.1:{port}")
        for _ in range(3):  # the first attempt may come before `carmi up` listens
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
            if done.returncode == 0:
                break
        assert done.returncode == 0, done.stderr
        doc = json.loads(out.read_text())
        assert doc["scenarios"][0]["trials"][0]["outcome"] == "success"
        assert "empty trial 0" in done.stderr  # progress came over referee/progress
    finally:
        up.terminate()
        _, err = up.communicate(timeout=30)
    assert up.returncode == 0, err[-2000:]


class Silent:
    """A decider that stops answering after a few ticks (a hung service)."""

    def __init__(self, after: int):
        from services.decider.logic import Logic

        self.inner, self.after, self.steps = Logic(), after, 0

    def reset(self, seed=0, overrides=None):
        self.inner.reset(seed, overrides)

    def step(self, inputs, t):
        self.steps += 1
        return {} if self.steps > self.after else self.inner.step(inputs, t)


def test_a_service_that_stops_answering_ends_the_trial_as_error_naming_it():
    from services.common import bus
    from services.common.launch import run_all_in_process
    from services.common.runtime import ServiceShell

    scenario = load_scenario(SCENARIOS / "empty.toml")
    with bus.open_session(bus.isolated_config()) as session:
        names = tuple(n for n in SERVICE_ORDER if n != "decider")
        shells = run_all_in_process(session, "carmi", names)
        shells.append(ServiceShell(session, "decider", Silent(after=30)))
        engine = Engine(session, service_timeout_s=1.0)
        engine.wait_ready(scenario)
        run = engine.run_trial(scenario, 1)
        engine.close()
        for shell in shells:
            shell.close()
    assert run.outcome == "error"
    assert run.error.startswith("service decider did not answer tick")
    assert len(run.records) >= 20  # it ran until the decider went quiet


def test_each_trial_end_goes_out_on_referee_event():
    import msgpack

    from tests.busutil import Collector

    scenario = load_scenario(SCENARIOS / "empty.toml")
    with services_up(processes=False) as (session, _):
        events = Collector(session, "carmi/carmi/referee/event")
        engine = Engine(session)
        engine.wait_ready(scenario)
        run = engine.run_trial(scenario, 1, trial=0)
        event = msgpack.unpackb(events.get())
        events.close()
        engine.close()
    assert event == {"scenario": "empty", "trial": 0, "seed": 1, "outcome": run.outcome,
                     "error": None, "ticks": len(run.records)}  # fmt: skip


def test_suite_on_two_workers_gives_the_same_document_as_one():
    scenarios = [load_scenario(SCENARIOS / f"{n}.toml") for n in ("empty", "uniform-clear")]
    options = runner.RunOptions(trials=1, alternate=True)
    up = {"processes": False, "robot": "carmi", "timeout": 10.0}
    two, runs, codes = runner.run_suite_parallel(scenarios, options, 2, up)
    with services_up(False) as (session, _):
        engine = Engine(session)
        engine.wait_ready(scenarios[0])
        one, _ = runner.run_suite(engine, scenarios, options)
        engine.close()
    assert [r.scenario.name for r in runs] == ["empty", "uniform-clear"]
    assert codes == [] or all(c == 0 for c in codes)
    assert without_wall_times(two) == without_wall_times(one)


def without_wall_times(doc: dict) -> dict:
    doc = json.loads(json.dumps(doc))
    for sc in doc["scenarios"]:
        for t in sc["trials"]:
            t.pop("wall_s")
            if t["alternate"]:
                t["alternate"].pop("wall_s", None)  # not every alternate keeps one
    doc["summary"].pop("wall_s")
    return doc


def test_a_service_that_does_not_answer_its_status_either_is_named_first():
    from services.common import bus

    with bus.open_session(bus.isolated_config()) as session:
        engine = Engine(session, service_timeout_s=1.0)
        why = engine._who_is_late(5)
        engine.close()
    assert why == "service airmt did not answer tick 5 (nor its status)"


def test_an_engine_told_its_answers_completes_a_tick_on_those_alone():
    from services.common import bus
    from services.common.runtime import Outbox
    from services.referee.engine import TrialError

    commands = {"cmd/drive": {"v": 0.1, "w": 0.0}, "cmd/turntable": {"angle": 0.0, "rate": 0.0}}
    with bus.open_session(bus.isolated_config()) as session:
        judged = Engine(session, service_timeout_s=0.3)
        drivers = Engine(session, service_timeout_s=0.3, answers=tuple(commands))
        out = Outbox(session, "carmi", commands, judged.topology, "statemachine")
        for topic, body in commands.items():
            out.put(topic, body, stamp_ns=0, tick=7)
        answers = drivers.wait_answers(7)
        with pytest.raises(TrialError):  # the judged keys never came
            judged.wait_answers(7)
        out.close()
        drivers.close()
        judged.close()
    assert set(answers) == set(commands) and answers["cmd/drive"]["v"] == 0.1
