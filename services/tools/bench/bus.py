"""`carmi bench bus`: the cost of a service shell hop against a raw Zenoh hop.

Every sample is sent alone and timed to its arrival (latency, not throughput). The raw
hop is put -> subscriber callback between two sessions; each shell hop adds a session whose
shell decodes and checks the message, runs a pass-through logic, re-encodes and publishes.
"""

import statistics
import sys
import threading
import time

from services.common import bus, codec
from services.common.launch import free_ports
from services.common.runtime import ServiceShell
from services.common.topology import parse_topology

SCHEMA = "cmd.drive"


def chain_topology(hops: int):
    keys = "\n".join(f'"bench/{i}" = "{SCHEMA}"' for i in range(hops + 1))
    services = "\n".join(
        f'[service.relay{i}]\ninputs = ["bench/{i}"]\noutputs = ["bench/{i + 1}"]'
        for i in range(hops)
    )
    return parse_topology(f"[keys]\n{keys}\n{services}\n")


class PassThrough:
    def reset(self, seed=0, overrides=None):
        pass

    def __init__(self, topic_in: str, topic_out: str):
        self.topic_in, self.topic_out = topic_in, topic_out

    def step(self, inputs, t):
        body = {k: v for k, v in inputs[self.topic_in].items() if k != "header"}
        return {self.topic_out: body}


def percentiles(samples_ns: list[int]) -> dict:
    us = sorted(s / 1000.0 for s in samples_ns)
    return {
        "p50_us": round(statistics.median(us), 1),
        "p99_us": round(us[min(len(us) - 1, int(0.99 * len(us)))], 1),
        "n": len(us),
    }


def sessions_in_line(count: int):
    """`count` sessions, each linked to the next on loopback (a line, so hops are real links)."""
    ports = free_ports(count)
    out = []
    for i in range(count):
        connect = [f"tcp/127.0.0.1:{ports[i - 1]}"] if i else []
        out.append(bus.open_session(listen=[f"tcp/127.0.0.1:{ports[i]}"], connect=connect))
    return out


def measure(hops: int, n: int) -> dict:
    """Latency from the first put to the last hop's arrival, through `hops` shells."""
    sessions = sessions_in_line(hops + 2)
    topo = chain_topology(max(hops, 1))
    shells = [
        ServiceShell(
            sessions[i + 1], f"relay{i}", PassThrough(f"bench/{i}", f"bench/{i + 1}"), topology=topo
        )
        for i in range(hops)
    ]
    arrived = threading.Event()
    stamp = [0]
    sink = sessions[-1].declare_subscriber(
        bus.key("carmi", f"bench/{hops}"),
        lambda s: (stamp.__setitem__(0, time.perf_counter_ns()), arrived.set()),
    )
    pub = sessions[0].declare_publisher(bus.key("carmi", "bench/0"))
    time.sleep(0.5)  # let the routes settle before timing
    samples = []
    for i in range(n + 50):
        payload = codec.encode(
            SCHEMA, {"v": 0.1, "w": 0.0}, stamp_ns=i, tick=i, seq=i, sender="bench"
        )
        arrived.clear()
        sent = time.perf_counter_ns()
        pub.put(payload)
        if not arrived.wait(2.0):
            raise RuntimeError(f"bench bus: sample {i} lost at {hops} hops")
        if i >= 50:  # warm-up samples are not counted
            samples.append(stamp[0] - sent)
    for shell in shells:
        shell.close()
    sink.undeclare()
    pub.undeclare()
    for s in reversed(sessions):
        s.close()
    return percentiles(samples)


def bench_bus(n: int = 2000) -> dict:
    result = {}
    for name, hops in (("raw", 0), ("hops_1", 1), ("hops_4", 4)):
        print(f"bench bus: {name}", file=sys.stderr)
        result[name] = measure(hops, n)
    return result
