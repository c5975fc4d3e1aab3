"""The topology file (services/topology.toml): which service subscribes and publishes what."""

import importlib.resources
import tomllib
from dataclasses import dataclass
from functools import cache

from services.common.sched import parse_sched

SERVICE_ORDER = ("airmt", "kinect", "ultrasonic", "mapper", "locker", "decider", "statemachine")
# robot nodes no lock-step run waits for (nothing the referee judges depends on them): the
# robot and `carmi up` run them, a referee run does not start them
ROBOT_EXTRAS = ("preview",)
ALL_SERVICES = (*SERVICE_ORDER, *ROBOT_EXTRAS, "referee")
# The robot's device sources (`source = true` in the topology): they stand in for the referee
# on the robot and never run in simulation.
SOURCES = ("ircam", "depthcam")
ROBOT_SERVICES = (*SOURCES, *SERVICE_ORDER, *ROBOT_EXTRAS)
DEFAULT_SCHED = "fifo:10"  # a service without `sched` in the topology


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    description: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    stale_s: float
    # real-time mode only: the logic also steps this often when no input arrived (0: off)
    clock_hz: float = 0.0
    # a service that can front a device instead (the ultrasonic service and its board)
    board_inputs: tuple[str, ...] = ()
    board_outputs: tuple[str, ...] = ()
    # a device source on the robot (a camera): no inputs, free-running; in simulation the
    # referee publishes its outputs instead, so lock-step runs never start it
    source: bool = False
    # an optional service: started only with this option (e.g. "--bodies depth"), never by
    # default, and left out of the default graph's picture and the robot's systemd target
    only_with: str = ""
    # CPU scheduling of its process on the robot (its unit) and in the real-time stack
    sched: str = DEFAULT_SCHED


@dataclass(frozen=True)
class Topology:
    keys: dict[str, str]  # topic -> schema name
    services: dict[str, ServiceSpec]

    def schema_of(self, topic: str) -> str:
        return self.keys[topic]

    def sources(self) -> list[str]:
        """The robot's device sources (`source = true`), in topology order."""
        return [s.name for s in self.services.values() if s.source]

    def publishers_of(self, topic: str) -> list[str]:
        return [s.name for s in self.services.values() if topic in s.outputs]

    def subscribers_of(self, topic: str) -> list[str]:
        return [s.name for s in self.services.values() if topic in s.inputs]

    def edges(self, optional: bool = False) -> list[tuple[str, str, str]]:
        """(publisher, topic, subscriber) for every wire of the graph (the default graph:
        optional services left out unless `optional`)."""
        left_out = set() if optional else {s.name for s in self.services.values() if s.only_with}
        return [
            (pub, topic, sub)
            for topic in self.keys
            for pub in self.publishers_of(topic)
            for sub in self.subscribers_of(topic)
            if pub not in left_out and sub not in left_out
        ]


def parse_topology(text: str) -> Topology:
    raw = tomllib.loads(text)
    keys = dict(raw["keys"])
    services = {}
    for name, spec in raw["service"].items():
        board_inputs = tuple(spec.get("board_inputs", ()))
        board_outputs = tuple(spec.get("board_outputs", ()))
        for topic in (*spec["inputs"], *spec["outputs"], *board_inputs, *board_outputs):
            if topic not in keys:
                raise ValueError(f"topology: service {name}: key {topic!r} has no schema in [keys]")
        source = bool(spec.get("source", False))
        if source and spec["inputs"]:
            raise ValueError(f"topology: service {name}: a source takes no inputs")
        services[name] = ServiceSpec(
            name=name,
            description=spec.get("description", ""),
            inputs=tuple(spec["inputs"]),
            outputs=tuple(spec["outputs"]),
            stale_s=float(spec.get("stale_s", 0.3)),
            clock_hz=float(spec.get("clock_hz", 0.0)),
            board_inputs=board_inputs,
            board_outputs=board_outputs,
            source=source,
            only_with=str(spec.get("only_with", "")),
            sched=service_sched(name, spec),
        )
    return Topology(keys=keys, services=services)


def service_sched(name: str, spec: dict) -> str:
    """The service's `sched`, checked (other, fifo:PRIO or rr:PRIO)."""
    text = str(spec.get("sched", DEFAULT_SCHED))
    try:
        return str(parse_sched(text))
    except ValueError as e:
        raise ValueError(f"topology: service {name}: {e}") from None


@cache
def load_topology() -> Topology:
    return parse_topology(
        importlib.resources.files("services").joinpath("topology.toml").read_text()
    )


def mermaid(topology: Topology | None = None, sources: bool = False) -> str:
    """The service graph as a Mermaid flowchart (for the README): the simulation's wiring,
    or with `sources` also the robot's device sources that stand in for the referee."""
    topology = topology or load_topology()
    skip = set() if sources else set(topology.sources())
    lines = ["flowchart LR"]
    for pub, topic, sub in topology.edges():
        if pub not in skip:
            lines.append(f"  {pub} -- {topic} --> {sub}")
    return "\n".join(lines)
