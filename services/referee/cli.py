"""`carmi referee run|suite|generate`: the referee's commands (docs/scenarios.md)."""

import contextlib
import json
import sys
from pathlib import Path

from services.common.launch import sched_arg
from services.referee.scenario import ScenarioError, load_scenario


def add_parser(sub) -> None:
    p = sub.add_parser("referee", help="run scripted scenarios against the services and judge them")
    rsub = p.add_subparsers(dest="referee_cmd", required=True)
    for name, target, help_text in (
        ("run", "file", "run one scenario file"),
        ("suite", "dir", "run every *.toml in a folder"),
    ):
        r = rsub.add_parser(name, help=help_text)
        r.add_argument(target)
        r.add_argument("--trials", type=int, help="trials per scenario (default: the file's)")
        r.add_argument("--seed", type=int, help="base seed (default: the file's)")
        r.add_argument("--json", metavar="OUT", help="write the JSON result here")
        r.add_argument("--report", metavar="DIR", help="write Markdown, PNG and CSV here")
        r.add_argument(
            "--beside",
            metavar="LABEL=JSON",
            help="--report: table another run's result document (e.g. map=out/map.json, the"
            " same scenarios in decider mode map) beside this run's",
        )
        r.add_argument(
            "--no-alternate", action="store_true", help="do not drive the alternate route"
        )
        r.add_argument("--processes", action="store_true", help="every service its own process")
        r.add_argument(
            "--realtime",
            action="store_true",
            help="free-running on the wall clock: the services as the systemd units start them,"
            " clients of a carmi router (docs/realtime.md)",
        )
        r.add_argument(
            "--decider-mode",
            choices=["paper", "always-left", "always-right", "target-only", "map"],
            help="default: services/decider/config.toml's mode (map; the paper's method: paper)",
        )
        r.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="SERVICE.PARAM=JSON",
            help="a service parameter for every trial, e.g. locker.calibration='\"cal.json\"'",
        )
        r.add_argument(
            "--board",
            choices=["sim", "simavr", "micropython"],
            default="sim",
            help="sensor board: simulated (default), or its firmware emulated in the loop",
        )
        r.add_argument(
            "--jobs",
            type=int,
            default=1,
            help="scenarios run at once, each worker with its own services (not with --board)",
        )
        r.add_argument(
            "--sched",
            type=sched_arg,
            metavar="POLICY",
            help="--realtime: CPU scheduling of the router, the services and the world alike"
            " (default: each unit's tier, the world fifo:10; other, fifo:PRIO, rr:PRIO)",
        )
        r.add_argument(
            "--bodies",
            choices=["referee", "depth"],
            default="referee",
            help="who gives kinect/bodies: the referee's body tracker (a body SDK's part,"
            " default), or the people service detecting them in the depth image",
        )
        r.add_argument("--robot", default="carmi")
        r.add_argument(
            "--timeout", type=float, help="service answer limit, s (default: the engine's, 10)"
        )
        r.add_argument(
            "--connect",
            action="append",
            default=[],
            metavar="ENDPOINT",
            help="ask a running referee service there instead of starting one",
        )
        r.set_defaults(func=run_command)
    g = rsub.add_parser("generate", help="write random rooms in the scenario format")
    g.add_argument("outdir")
    g.add_argument("--count", type=int, default=10)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument(
        "--category",
        choices=("default", "table", "passage", "hidden-start", "mixed"),  # generate.CATEGORIES
        default="default",
        help="what the rooms test (docs/rooms.md); mixed: all four in turn",
    )
    g.set_defaults(func=generate_command)


def parse_sets(items: list[str]) -> dict:
    """["locker.gate_px=80", ...] -> {"locker": {"gate_px": 80}} (values are JSON, else text)."""
    out: dict = {}
    for item in items:
        name, sep, value = item.partition("=")
        service, dot, param = name.partition(".")
        if not sep or not dot:
            raise ValueError(f"{item!r}: expected SERVICE.PARAM=VALUE")
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        out.setdefault(service, {})[param] = parsed
    return out


def beside_document(text: str | None) -> tuple[str, dict] | None:
    """--beside LABEL=JSON: (label, the result document), read before the run so a wrong
    path fails at once, not after it; None without the option."""
    if not text:
        return None
    label, sep, path = text.partition("=")
    if not sep or not label or not path:
        raise ValueError(f"{text!r}: expected LABEL=JSON")
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: {e}") from None
    if not isinstance(doc, dict) or "scenarios" not in doc or "summary" not in doc:
        raise ValueError(f"{path}: not a result document (no scenarios and summary)")
    return label, doc


def scenario_files(args) -> list[Path]:
    if args.referee_cmd == "run":
        return [Path(args.file)]
    files = sorted(Path(args.dir).glob("*.toml"))
    if not files:
        raise ScenarioError(args.dir, "<dir>", "no *.toml scenario files")
    return files


def run_command(args) -> int:
    from services.referee import runner
    from services.referee.engine import SERVICE_TIMEOUT_S, Engine, TrialError, services_for
    from services.referee.local import services_up

    if args.timeout is None:
        args.timeout = SERVICE_TIMEOUT_S
    try:
        scenarios = [load_scenario(f) for f in scenario_files(args)]
    except ScenarioError as e:
        print(f"carmi referee: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"carmi referee: {e}", file=sys.stderr)
        return 2
    try:
        args.beside_doc = beside_document(args.beside)
    except ValueError as e:
        print(f"carmi referee: --beside: {e}", file=sys.stderr)
        return 2
    if args.beside and not args.report:
        print("carmi referee: --beside is a part of the report: give --report", file=sys.stderr)
        return 2
    if args.connect and args.board != "sim":
        print("carmi referee: --board runs the services here: not with --connect", file=sys.stderr)
        return 2
    if args.realtime and (args.connect or args.board != "sim" or args.jobs > 1):
        print(
            "carmi referee: --realtime starts its own stack: not with --connect, --board or --jobs",
            file=sys.stderr,
        )
        return 2
    if args.realtime and args.bodies != "referee":
        print("carmi referee: --bodies depth is lock-step only for now", file=sys.stderr)
        return 2
    if args.connect and args.bodies != "referee":
        print("carmi referee: --bodies runs the services here: not with --connect", file=sys.stderr)
        return 2
    if args.connect:
        return ask_running_referee(args, scenarios)
    if args.jobs > 1 and args.board != "sim":
        print("carmi referee: --jobs runs workers of its own: not with --board", file=sys.stderr)
        return 2
    try:
        overrides = parse_sets(args.set)
    except ValueError as e:
        print(f"carmi referee: --set: {e}", file=sys.stderr)
        return 2
    options = runner.RunOptions(
        args.trials, args.seed, not args.no_alternate, args.decider_mode, overrides
    )
    if args.realtime:
        return run_realtime(args, scenarios, options)
    if args.jobs > 1:
        return run_parallel(args, scenarios, options)
    with contextlib.ExitStack() as stack:
        board = board_for(args, stack)  # --board: the emulated board, closed at the end
        port = board.port if board is not None else None
        session, codes = stack.enter_context(
            services_up(args.processes, args.robot, services_for(args.bodies), board_port=port)
        )
        if board is None:
            engine = Engine(session, args.robot, args.timeout, bodies=args.bodies)
        else:
            from services.referee.board import BoardEngine

            engine = BoardEngine(session, board, args.robot, args.timeout, bodies=args.bodies)
        try:
            engine.wait_ready(scenarios[0])
        except TrialError as e:
            print(f"carmi referee: {e}", file=sys.stderr)
            return 1
        doc, runs = runner.run_suite(engine, scenarios, options, runner.print_progress)
        engine.close()
    return finish(doc, runs, codes, args)


def run_realtime(args, scenarios, options) -> int:
    """The suite on the wall clock against the robot's stack (services/referee/realtime.py)."""
    from services.referee import runner
    from services.referee.engine import TrialError
    from services.referee.realtime import RealtimeCrew

    try:
        crew = RealtimeCrew(args.robot, args.timeout, sched=args.sched)
    except (TrialError, RuntimeError) as e:
        print(f"carmi referee: {e}", file=sys.stderr)
        return 1
    try:
        crew.engine.wait_ready(scenarios[0])
        doc, runs = runner.run_suite(crew.engine, scenarios, options, runner.print_progress)
    except TrialError as e:
        print(f"carmi referee: {e}", file=sys.stderr)
        crew.close()
        return 1
    codes = crew.close()
    return finish(doc, runs, list(codes.values()), args)


def finish(doc: dict, runs, codes: list[int], args) -> int:
    """Outputs written, summary printed; 1 when a service exited badly or a trial erred."""
    write_outputs(doc, runs, args)
    print(json.dumps(doc["summary"]))
    if any(c != 0 for c in codes):
        print(f"carmi referee: a service exited with {codes}", file=sys.stderr)
        return 1
    return 1 if doc["summary"]["error"] else 0


def run_parallel(args, scenarios, options) -> int:
    from services.referee import runner
    from services.referee.workers import WorkerError

    up = {
        "processes": args.processes,
        "robot": args.robot,
        "timeout": args.timeout,
        "bodies": args.bodies,
    }
    jobs = min(args.jobs, len(scenarios))
    try:
        doc, runs, codes = runner.run_suite_parallel(scenarios, options, jobs, up)
    except WorkerError as e:
        print(f"carmi referee: {e}", file=sys.stderr)
        return 1
    return finish(doc, runs, codes, args)


def board_for(args, stack):
    """--board simavr|micropython: the started emulated board (closed by stack), else None."""
    if args.board == "sim":
        return None
    from services.referee.board import open_board

    try:
        board = open_board(args.board)
    except RuntimeError as e:
        print(f"carmi referee: {e}", file=sys.stderr)
        raise SystemExit(2) from e
    stack.callback(board.close)
    return board


def write_outputs(doc: dict, runs, args) -> None:
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=1) + "\n")
    if args.report:
        from services.referee.report import write_report

        write_report(doc, runs, Path(args.report), getattr(args, "beside_doc", None))
        print(f"report: {Path(args.report).resolve()}", file=sys.stderr)


def generate_command(args) -> int:
    from services.referee.generate import generate_rooms

    for path in generate_rooms(Path(args.outdir), args.count, args.seed, args.category):
        print(path)
    return 0


def ask_running_referee(args, scenarios) -> int:
    """Client mode: each scenario as a query to `referee/run`; progress printed as it comes."""
    import msgpack

    from services.common import bus
    from services.referee import judge

    if args.report:
        print(
            "carmi referee: --report needs the per-tick logs: run without --connect",
            file=sys.stderr,
        )
        return 2
    docs = []
    with bus.open_session(connect=args.connect, cfg=["listen/endpoints:[]"]) as session:
        progress = session.declare_subscriber(
            bus.key(args.robot, "referee/progress"),
            lambda s: print(s.payload.to_bytes().decode(), file=sys.stderr, flush=True),
        )
        for sc in scenarios:
            request = {
                "toml": Path(sc.file).read_text(),
                "file": str(sc.file),
                "alternate": not args.no_alternate,
            }
            for name in ("trials", "seed", "decider_mode"):
                if getattr(args, name) is not None:
                    request[name] = getattr(args, name)
            replies = list(
                session.get(
                    bus.key(args.robot, "referee/run"),
                    payload=msgpack.packb(request),
                    timeout=24 * 3600,
                )
            )
            if not replies or replies[0].ok is None:
                why = (
                    replies[0].err.payload.to_bytes().decode() if replies else "no referee answered"
                )
                print(f"carmi referee: {why}", file=sys.stderr)
                return 1
            docs.append(json.loads(replies[0].ok.payload.to_bytes()))
        progress.undeclare()
    scenario_results = [sc for d in docs for sc in d["scenarios"]]
    doc = judge.result_document(
        scenario_results,
        sim_s=sum(d["summary"]["sim_s"] for d in docs),
        wall_s=sum(d["summary"]["wall_s"] for d in docs),
    )
    write_outputs(doc, None, args)
    print(json.dumps(doc["summary"]))
    return 1 if doc["summary"]["error"] else 0
