"""`carmi tune` (the decider's weights) and `carmi compare` (deciders side by side)."""

import functools
import json
import os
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
    c = sub.add_parser(
        "compare", help="paper decider vs always-left vs target-only on generated rooms"
    )
    c.add_argument("--count", type=int, default=100)
    c.add_argument(
        "--seed", type=int, default=2026, help="generator seed (one you did not tune on)"
    )
    c.add_argument("--json", metavar="OUT")
    c.add_argument("--processes", action="store_true")
    c.add_argument("--jobs", type=int, default=default_jobs(), help=JOBS_HELP)
    c.set_defaults(func=compare_command)


def drive_rooms(count: int, seed: int, processes: bool, jobs: int = 1) -> list:
    """Generate `count` rooms and drive each both ways, on `jobs` workers; the rooms in order.

    Each worker brings up its own services (own loopback ports) and takes the next room
    free; a trial depends only on its room and seed, so the result is the same for any
    `jobs` (tests/test_tune.py checks 1 against 2).
    """
    from services.common.files import read_text
    from services.referee.engine import SERVICE_TIMEOUT_S
    from services.referee.generate import generate_rooms
    from services.referee.runner import crew_up
    from services.referee.scenario import parse_scenario
    from services.referee.workers import map_on_workers

    with tempfile.TemporaryDirectory() as tmp:
        paths = generate_rooms(Path(tmp), count, seed)
        scenarios = [parse_scenario(read_text(p), file=p.name) for p in paths]
    rooms = [(k, count, sc) for k, sc in enumerate(scenarios)]
    setup = functools.partial(crew_up, processes, "carmi", SERVICE_TIMEOUT_S, rooms[0][2])
    return map_on_workers(drive_one_room, rooms, jobs, setup)[0]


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


def paper_outcomes(rooms, weights) -> dict:
    from services.tools.tune import side_of_mode

    outcomes = []
    for r in rooms:
        side = side_of_mode(r.arrays, "paper", weights) if r.arrays else "left"
        outcomes.append(r.outcome[side])
    return {k: outcomes.count(k) for k in ("success", "collision", "timeout", "error")}


def per_room(room, weights) -> dict:
    """One room's routes and each decider's side, for the record."""
    from services.tools.tune import side_of_mode

    modes = ("paper", "always-left", "target-only")
    sides = {m: side_of_mode(room.arrays, m, weights) for m in modes} if room.arrays else None
    distance = {s: round(d, 3) for s, d in room.distance.items()}
    return {"name": room.name, "outcome": room.outcome, "distance_m": distance, "sides": sides}


def compare_command(args) -> int:
    from services.tools import tune

    weights = tune.current_weights()
    rooms = drive_rooms(args.count, args.seed, args.processes, args.jobs)
    result = {
        "seed": args.seed,
        "weights": weights,
        **tune.rooms_summary(rooms, weights),
        "paper_outcomes": paper_outcomes(rooms, weights),
    }
    result["success_rate"] = result["paper_outcomes"]["success"] / len(rooms)
    result["per_room"] = [per_room(r, weights) for r in rooms]
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))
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
