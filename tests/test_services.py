"""Each real service: clean exit on SIGTERM, bad messages dropped and counted on every input."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import zenoh

from services.common import bus
from services.common.launch import free_ports
from services.common.topology import SERVICE_ORDER, load_topology
from services.referee import runner
from services.referee.engine import Engine
from services.referee.local import services_up
from services.referee.scenario import load_scenario
from tests.busutil import wait_until
from tests.test_e2e import SCENARIOS


def alive_names(session) -> set[str]:
    replies = session.liveliness().get("carmi/carmi/*/alive")
    return {str(r.ok.key_expr).split("/")[-2] for r in replies if r.ok}


def test_every_service_exits_0_on_sigterm():
    ports = free_ports(len(SERVICE_ORDER) + 1)
    procs = {
        name: subprocess.Popen(
            [sys.executable, "-m", f"services.{name}", "--connect", f"tcp/127.0.0.1:{ports[-1]}"],
            stderr=subprocess.PIPE,
        )
        for name in SERVICE_ORDER
    }
    with bus.open_session(listen=[f"tcp/127.0.0.1:{ports[-1]}"]) as session:
        assert wait_until(lambda: alive_names(session) >= set(SERVICE_ORDER), timeout=30)
        for p in procs.values():
            p.send_signal(signal.SIGTERM)
        logs = {name: p.communicate(timeout=20)[1][-500:] for name, p in procs.items()}
    codes = {name: p.returncode for name, p in procs.items()}
    assert codes == dict.fromkeys(SERVICE_ORDER, 0), logs


LAUNCHER = """
import sys, time
from services.common.launch import free_ports, spawn_processes
procs = spawn_processes(["locker", "decider"], free_ports(2))
print(" ".join(str(p.pid) for p in procs), flush=True)
time.sleep(120)
"""


def pid_alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_services_stop_when_their_launcher_is_killed():
    with subprocess.Popen([sys.executable, "-c", LAUNCHER], stdout=subprocess.PIPE, text=True) as p:
        pids = [int(x) for x in p.stdout.readline().split()]
        try:
            time.sleep(2.0)  # both up, past their imports
            assert len(pids) == 2 and all(map(pid_alive, pids))
            p.kill()  # SIGKILL: no chance to stop its children
            p.wait()
            assert wait_until(lambda: not any(map(pid_alive, pids)), timeout=15), pids
        finally:
            for pid in filter(pid_alive, pids):
                os.kill(pid, signal.SIGKILL)


def statuses(session) -> dict:
    replies = session.get(
        "carmi/carmi/*/status",
        target=zenoh.QueryTarget.ALL,
        consolidation=zenoh.ConsolidationMode.NONE,
        timeout=5,
    )
    out = {}
    for r in replies:
        status = msgpack.unpackb(r.ok.payload.to_bytes())
        out[status["service"]] = status
    return out


def test_malformed_message_on_every_input_key_is_counted_and_services_keep_working():
    topology = load_topology()
    scenario = load_scenario(SCENARIOS / "empty.toml")
    with services_up(processes=False) as (session, _):
        engine = Engine(session)
        engine.wait_ready(scenario)
        inputs = sorted({t for s in SERVICE_ORDER for t in topology.services[s].inputs})
        for topic in inputs:
            session.put(bus.key("carmi", topic), b"\x93\x01\x02")  # a MessagePack array, not a map
        expected = {s: dict.fromkeys(topology.services[s].inputs, 1) for s in SERVICE_ORDER}
        assert wait_until(
            lambda: {n: s["dropped"] for n, s in statuses(session).items()} == expected
        )
        run = runner.run_scenario(engine, scenario, runner.RunOptions(trials=1, alternate=False))
        engine.close()
    assert run.result["trials"][0]["outcome"] == "success"


def test_no_service_subscribes_to_referee_truth():
    topology = load_topology()
    for name in SERVICE_ORDER:
        assert not [t for t in topology.services[name].inputs if t.startswith("referee/")]
    for name in SERVICE_ORDER:  # what runs as the service (commands like calibrate may read truth)
        for path in (SCENARIOS.parents[1] / name).glob("*.py"):
            if path.name in ("logic.py", "service.py", "__main__.py", "config.toml"):
                assert "referee/" not in path.read_text(), f"{path} mentions referee/ keys"
