"""CPU scheduling of a service process: `--sched other | fifo:PRIO | rr:PRIO`.

On the robot's 2-core PC every tick wakes six service processes at once. Under the normal
scheduler (SCHED_OTHER) a service woken by its input waits for the one running to use up
its slice, and each hop of the chain pays for it. Under SCHED_FIFO a woken thread runs as
soon as a core is free and keeps it until it blocks: `carmi bench pipeline`, 3 interleaved
pairs of 1000 samples, medians p50 6.57 -> 5.15 ms, p99 8.85 -> 7.03 ms (README). The services block
between ticks, so a real-time priority does not starve the machine; the kernel's real-time
throttling (sched_rt_runtime_us) keeps a share for everything else regardless.

Each service's unit gives it a tier from its `sched` in the topology (router fifo:20, the
reflex chain fifo:15, other perception fifo:10, the mapper fifo:5, the preview other), so the
frame -> drive chain never queues behind bulk work (docs/realtime.md, "Scheduling tiers").

The policy is set on the process before its Zenoh session opens, so every thread Zenoh
starts inherits it. Refused (no CAP_SYS_NICE, no RLIMIT_RTPRIO): one warning, and the
service runs under the normal scheduler.
"""

import logging
import os
from dataclasses import dataclass

log = logging.getLogger("carmi")

POLICIES = {"other": "SCHED_OTHER", "fifo": "SCHED_FIFO", "rr": "SCHED_RR"}


@dataclass(frozen=True)
class Sched:
    policy: str  # a key of POLICIES
    priority: int = 0

    def __str__(self) -> str:
        return self.policy if self.policy == "other" else f"{self.policy}:{self.priority}"


def parse_sched(text: str) -> Sched:
    """`other`, `fifo:PRIO` or `rr:PRIO` (PRIO 1-99) -> Sched; ValueError naming the fault."""
    name, _, prio = text.strip().lower().partition(":")
    if name not in POLICIES:
        raise ValueError(f"scheduling {text!r}: policy must be one of {', '.join(POLICIES)}")
    if name == "other":
        if prio:
            raise ValueError(f"scheduling {text!r}: 'other' takes no priority")
        return Sched("other")
    if not prio.isdigit() or not 1 <= int(prio) <= 99:
        raise ValueError(f"scheduling {text!r}: {name} needs a priority 1-99, as {name}:10")
    return Sched(name, int(prio))


def apply_sched(sched: Sched, pid: int = 0) -> bool:
    """Set `sched` on a process (0: this one); False, with one warning, when refused."""
    policy = getattr(os, POLICIES[sched.policy])
    try:
        os.sched_setscheduler(pid, policy, os.sched_param(sched.priority))
    except PermissionError as e:
        log.warning("scheduling %s refused (%s): running under the normal scheduler", sched, e)
        return False
    return True


def current_sched(pid: int = 0) -> Sched:
    """The policy and priority a process (0: this one) runs under."""
    policy = os.sched_getscheduler(pid)
    names = {getattr(os, v): k for k, v in POLICIES.items()}
    name = names.get(policy, "other")
    return Sched(name, 0 if name == "other" else os.sched_getparam(pid).sched_priority)
