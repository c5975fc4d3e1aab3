"""The referee as a service on the bus: `carmi/<robot>/referee/run` runs scenarios on request.

The query carries MessagePack `{"scenario": NAME or "toml": TEXT, "trials", "seed",
"alternate", "decider_mode"}`; the reply is the JSON result document (docs/scenarios.md). While
it runs, each finished trial goes out on `referee/progress` and every tick's truth on
`referee/truth`. Runs are served one at a time, in order.
"""

import json
import logging
import queue
import threading
from pathlib import Path

import msgpack
import zenoh

from services.common.bus import key
from services.referee import runner
from services.referee.engine import Engine, TrialError
from services.referee.scenario import ScenarioError, load_scenario, parse_scenario

log = logging.getLogger("carmi.referee")
SCENARIO_DIR = Path(__file__).parent / "scenarios"
_STOP = object()


def find_scenario(name: str) -> Path:
    """A shipped scenario by name (the paper's suite, then extra/)."""
    for path in sorted(SCENARIO_DIR.rglob(f"{name}.toml")):
        return path
    raise ScenarioError(name, "scenario", "no shipped scenario of that name")


def scenario_of(request: dict):
    if "toml" in request:
        return parse_scenario(request["toml"], request.get("file", "<query>"))
    if "scenario" in request:
        return load_scenario(find_scenario(request["scenario"]))
    raise ScenarioError("<query>", "scenario", "give 'scenario' (a name) or 'toml' (the text)")


class RefereeService:
    def __init__(self, session: zenoh.Session, robot: str = "carmi", timeout_s: float = 10.0):
        self.session, self.robot = session, robot
        self.engine = Engine(session, robot, timeout_s)
        self.done = threading.Event()
        self._progress = session.declare_publisher(key(robot, "referee/progress"))
        self._jobs: queue.Queue = queue.Queue()
        self._queryable = session.declare_queryable(key(robot, "referee/run"), self._on_run)
        self._token = session.liveliness().declare_token(key(robot, "referee/alive"))
        self._worker = threading.Thread(target=self._work, name="carmi-referee", daemon=True)
        self._worker.start()

    def _on_run(self, query: zenoh.Query) -> None:
        finished = threading.Event()
        self._jobs.put((query, finished))
        finished.wait()  # keep the query open until its reply is sent

    def _work(self) -> None:
        while (job := self._jobs.get()) is not _STOP:
            query, finished = job
            try:
                query.reply(query.key_expr, json.dumps(self.run(query)).encode())
            except (ScenarioError, TrialError, ValueError) as e:
                query.reply_err(json.dumps({"error": str(e)}).encode())
            finally:
                query.drop()  # the client's get ends only when the query is finalised
                finished.set()
            del query, job

    def run(self, query: zenoh.Query) -> dict:
        request = msgpack.unpackb(query.payload.to_bytes()) if query.payload else {}
        scenario = scenario_of(request)
        options = runner.RunOptions(
            request.get("trials"),
            request.get("seed"),
            bool(request.get("alternate", True)),
            request.get("decider_mode"),
        )
        self.engine.wait_ready(scenario)
        doc, _ = runner.run_suite(self.engine, [scenario], options, self._report_progress)
        return doc

    def _report_progress(self, line: str) -> None:
        log.info("%s", line)
        self._progress.put(line.encode())

    def close(self) -> None:
        self._jobs.put(_STOP)
        self._worker.join(5.0)
        self._queryable.undeclare()
        self._token.undeclare()
        self._progress.undeclare()
        self.engine.close()


def make_shell(session, args=None, *, robot: str = "carmi", **_ignored) -> RefereeService:
    """The launcher's hook: the referee has its own shell, not a ServiceShell."""
    return RefereeService(session, robot)
