"""`carmi tune` (the decider's weights) and `carmi compare` (deciders side by side)."""

import functools
import json
import os
import sys
import tempfile
from pathlib import Path

JOBS_HELP = "rooms driven at once, each worker with its own services (default: the cores)"


def default_jobs() -> int:
    return len(os.sched_getaffinity(0))


def add_parser(sub) -> None:
    t = sub.add_parser(
        "tune", help="search the decider's weights on generated rooms, check on others"
    )
    t.add_argument("--count", type=int, default=30, help="rooms in each of the two sets")
    t.add_argument("--train-seed", type=int, default=7)
    t.add_argument("--check-seed", type=int, default=8)
    t.add_argument(
        "--out",
        default="decider-weights.toml",
        help="weights file, written only if the check set improves",
    )
    t.add_argument("--processes", action="store_true")
    t.add_argument("--jobs", type=int, default=default_jobs(), help=JOBS_HELP)
    t.set_defaults(func=tune_command)
    c = sub.add_parser("compare", help="deciders side by side on generated rooms (docs/compare.md)")
    c.add_argument(
        "--deciders",
        default="paper,always-left,target-only",
        help="comma-separated: paper, always-left, always-right, target-only, map "
        "(map drives each room three more times, in map mode)",
    )
    c.add_argument("--category", help="generated room category (carmi referee generate's)")
    c.add_argument("--count", type=int, default=100)
    c.add_argument(
        "--seed", type=int, default=2026, help="generator seed (one you did not tune on)"
    )
    c.add_argument("--json", metavar="OUT")
    c.add_argument(
        "--pool",
        nargs="+",
        metavar="JSON",
        help="drive nothing: one document over the rooms of these compare documents",
    )
    c.add_argument("--processes", action="store_true")
    c.add_argument("--jobs", type=int, default=default_jobs(), help=JOBS_HELP)
    c.set_defaults(func=compare_command)


def generated_scenarios(count: int, seed: int, category: str | None = None) -> list:
    """`count` generated rooms (of `category`, when the generator knows categories)."""
    import inspect

    from services.common.files import read_text
    from services.referee.generate import generate_rooms
    from services.referee.scenario import parse_scenario

    kwargs = {}
    if category is not None:
        if "category" not in inspect.signature(generate_rooms).parameters:
            raise SystemExit("carmi compare: --category needs a generator with categories")
        kwargs["category"] = category
    with tempfile.TemporaryDirectory() as tmp:
        paths = generate_rooms(Path(tmp), count, seed, **kwargs)
        return [parse_scenario(read_text(p), file=p.name) for p in paths]


def drive_rooms(count: int, seed: int, processes: bool, jobs: int = 1, work=None, category=None):
    """Generate `count` rooms and drive each both ways, on `jobs` workers; the rooms in order.

    Each worker brings up its own services (own loopback ports) and takes the next room
    free; a trial depends only on its room and seed, so the result is the same for any
    `jobs` (tests/test_tune.py checks 1 against 2). `work(crew, (k, count, scenario))` drives
    one room (default: both ways in paper mode, tune.Room).
    """
    from services.referee.engine import SERVICE_TIMEOUT_S
    from services.referee.runner import crew_up
    from services.referee.workers import map_on_workers

    scenarios = generated_scenarios(count, seed, category)
    rooms = [(k, count, sc) for k, sc in enumerate(scenarios)]
    setup = functools.partial(crew_up, processes, "carmi", SERVICE_TIMEOUT_S, rooms[0][2])
    return map_on_workers(work or drive_one_room, rooms, jobs, setup)[0]


def drive_one_room(crew, item):
    """One room driven both ways (tune.Room), logged as it ends."""
    from services.tools import tune

    k, count, sc = item
    room = tune.drive_room(crew.engine, sc, sc.seed)
    sides = ", ".join(f"{s} {room.outcome[s]} {room.distance[s]:.2f} m" for s in tune.SIDES)
    tune.log(
        f"room {k + 1}/{count} {sc.name}: {sides}, {'decided' if room.arrays else 'no decision'}"
    )
    return room


def drive_compare_room(with_map: bool, crew, item):
    """One room for `carmi compare` (compare.CompareRoom), logged as it ends."""
    from services.tools import compare, tune

    k, count, sc = item
    room = compare.drive_compare_room(crew.engine, sc, sc.seed, with_map)
    p = room.paper
    sides = ", ".join(f"{s} {p.outcome[s]} {p.distance[s]:.2f} m" for s in tune.SIDES)
    maps = ", ".join(
        f"{s} {r.outcome} {r.distance_m:.2f} m" + (f" ({r.first_side})" if s == "own" else "")
        for s, r in room.map_runs.items()
    )
    tune.log(
        f"room {k + 1}/{count} {sc.name}: paper {sides}"
        + (f"; map {maps}" if maps else "")
        + f"; oracle {room.oracle_m:.2f} m"
    )
    return room


def compare_command(args) -> int:
    from services.tools import compare, tune

    try:
        deciders = compare.parse_deciders(args.deciders)
    except ValueError as e:
        print(f"carmi compare: {e}", file=sys.stderr)
        return 2
    if args.pool:
        try:
            result = compare.pool([json.loads(Path(f).read_text()) for f in args.pool])
        except (OSError, ValueError, KeyError) as e:
            print(f"carmi compare: --pool: {e}", file=sys.stderr)
            return 2
    else:
        weights = tune.current_weights()
        work = functools.partial(drive_compare_room, "map" in deciders)
        rooms = drive_rooms(args.count, args.seed, args.processes, args.jobs, work, args.category)
        meta = {"seed": args.seed, "count": args.count, "category": args.category}
        result = compare.document(rooms, deciders, weights, meta)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "per_room"}))
    return 0


def tune_command(args) -> int:
    from services.tools import tune

    current = tune.current_weights()
    train = drive_rooms(args.count, args.train_seed, args.processes, args.jobs)
    check = drive_rooms(args.count, args.check_seed, args.processes, args.jobs)
    report = tune.tune(train, check, current)
    improved = (report["best"]["check"] or 0.0) > (report["current"]["check"] or 0.0)
    report["written"] = str(Path(args.out).resolve()) if improved else None
    if improved:
        tune.write_weights(Path(args.out), report["best"]["weights"], report)
    print(json.dumps(report))
    return 0
