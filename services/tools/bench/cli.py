"""`carmi bench bus|render|stages|pipeline|monitor`: each prints one JSON object.

What each prints: docs/benchmarks.md.
"""

import importlib
import json

BENCHES = {
    "bus": (
        "services.tools.bench.bus",
        "a message through 1 and 4 service shells vs a raw Zenoh hop",
    ),
    "render": (
        "services.tools.bench.render",
        "each simulated sensor's render time, 50 obstacles",
    ),
    "stages": ("services.tools.bench.stages", "each service's logic step on realistic inputs"),
    "people": (
        "services.tools.bench.people",
        "depth-only people detector and tracker vs the referee's bodies (CLEAR-MOT)",
    ),
    "pipeline": (
        "services.tools.bench.pipeline",
        "sensor frame -> drive command through every service process",
    ),
    "monitor": (
        "services.tools.bench.monitor",
        "bytes a default monitor pulls with 30 Hz cameras, and carmi record's size a minute",
    ),
}


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks that print JSON")
    bsub = p.add_subparsers(dest="bench", required=True)
    for name, (_, help_text) in BENCHES.items():
        b = bsub.add_parser(name, help=help_text)
        b.add_argument("-n", type=int, default=None, help="samples (default: the benchmark's)")
        if name == "people":
            b.add_argument("--rooms", type=int, default=20, help="generated rooms (default 20)")
            b.add_argument("--seconds", type=float, default=30.0, help="sim time per room")
            b.add_argument("--seed", type=int, default=2000, help="the room generator's seed")
            b.add_argument(
                "--set", action="append", default=[], metavar="PARAM=JSON", help="people param"
            )
        if name == "pipeline":
            b.add_argument(
                "--breakdown",
                metavar="FILE",
                help="also write each service output's arrival, per key, as JSON",
            )
            b.add_argument(
                "--sched",
                metavar="POLICY",
                help="CPU scheduling of the services and the bench: other, fifo:PRIO, rr:PRIO"
                " (default: units, each service its unit's tier, the bench fifo:10)",
            )
        b.set_defaults(func=bench_command)


def bench_command(args) -> int:
    module = importlib.import_module(BENCHES[args.bench][0])
    fn = getattr(module, f"bench_{args.bench}")
    kwargs = {} if args.n is None else {"n": args.n}
    if getattr(args, "breakdown", None):
        kwargs["breakdown"] = args.breakdown
    if getattr(args, "sched", None):
        kwargs["sched"] = args.sched
    if args.bench == "people":
        kwargs = {
            "rooms": args.rooms,
            "seconds": args.seconds,
            "seed": args.seed,
            "params": dict(module.parse_sets(args.set)),
        }
    result = fn(**kwargs)
    print(json.dumps(result))
    return 0
