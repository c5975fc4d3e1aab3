"""`carmi results DIR`: docs/results.md made from the result JSON kept in DIR.

DIR holds the JSON documents of the runs worth keeping (a suite's `--json`, `carmi compare
--json`, a bench's stdout) and `manifest.toml`, which says for each what it is, when and at
which commit it ran, and the command that reruns it:

    [[run]]
    file = "paper-suite.json"
    kind = "suite"            # suite, compare, bench or chaos
    title = "make run: the paper's scenarios, every service its own process"
    date = "2026-12-18"
    commit = "1d6f129"
    command = "make run"
    note = "optional text under the table"

So the figures in the docs are regenerated from what was measured, never retyped; a test
checks that docs/results.md is what this command makes of docs/results/.
"""

import json
import sys
import tomllib
from pathlib import Path

from services.referee.report import PAPER

KINDS = ("suite", "compare", "bench", "chaos")
RUN_FIELDS = {"file", "kind", "title", "date", "commit", "command", "note"}


class ResultsError(Exception):
    """A manifest or result file that cannot be rendered: 'FILE: FIELD: PROBLEM'."""


def load_manifest(folder: Path) -> list[dict]:
    path = folder / "manifest.toml"
    try:
        runs = tomllib.loads(path.read_text(encoding="utf-8")).get("run", [])
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ResultsError(f"{path}: <file>: {e}") from None
    for i, run in enumerate(runs):
        unknown = set(run) - RUN_FIELDS
        missing = {"file", "kind", "title", "date", "commit", "command"} - set(run)
        if unknown or missing:
            raise ResultsError(
                f"{path}: run[{i}]: unknown {sorted(unknown)} missing {sorted(missing)}"
            )
        if run["kind"] not in KINDS:
            raise ResultsError(f"{path}: run[{i}].kind: {run['kind']!r} is not one of {KINDS}")
    return runs


def load_result(folder: Path, run: dict) -> dict:
    path = folder / run["file"]
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ResultsError(f"{path}: <file>: {e}") from None


def cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}".rstrip("0").rstrip(".") if abs(value) < 1e6 else f"{value:.3g}"
    return str(value)


def table(header: list[str], rows: list[list]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]


def side_counts(trials: list[dict]) -> str:
    sides = [t["first_verdict"] for t in trials if t["first_verdict"]]
    if not sides:
        return "-"
    return ", ".join(f"{s} ({sides.count(s)}/{len(trials)})" for s in sorted(set(sides)))


def median(values: list[float]) -> float | None:
    values = sorted(v for v in values if v is not None)
    if not values:
        return None
    mid = len(values) // 2
    return values[mid] if len(values) % 2 else (values[mid - 1] + values[mid]) / 2


def suite_rows(doc: dict) -> list[list]:
    rows = []
    for sc in doc["scenarios"]:
        trials = sc["trials"]
        alts = [t["alternate"]["distance_m"] for t in trials if t.get("alternate")]
        paper = PAPER.get(sc["name"], ("", None, None, None, None))
        ok = sum(t["outcome"] == "success" for t in trials)
        rows.append(
            [
                sc["name"],
                f"{ok}/{len(trials)}",
                side_counts(trials),
                paper[0] or "-",
                median([t["distance_m"] for t in trials]),
                paper[1],
                median(alts),
                paper[2],
                median([t["oracle_m"] for t in trials]),
            ]
        )
    return rows


def render_suite(doc: dict) -> list[str]:
    header = [
        "scenario",
        "success",
        "first verdict",
        "paper's side",
        "distance (m)",
        "paper",
        "alternate (m)",
        "paper's alternate",
        "oracle (m)",
    ]
    s = doc["summary"]
    speed = s["sim_s"] / s["wall_s"] if s.get("wall_s") else None
    lines = table(header, suite_rows(doc))
    lines += [
        "",
        *table(
            [
                "trials",
                "success",
                "collision",
                "timeout",
                "error",
                "shorter side",
                "improvement %",
                "route / oracle",
                "sim s / wall s",
            ],
            [
                [
                    s["trials"],
                    s["success"],
                    s["collision"],
                    s["timeout"],
                    s["error"],
                    s["shorter_side_rate"],
                    s["mean_improvement_pct"],
                    s["mean_oracle_ratio"],
                    speed,
                ]
            ],
        ),
    ]
    return lines


def render_compare(doc: dict) -> list[str]:
    """The scalars, flat tables (weights), then one row per decider's summary and per head
    to head (a compare document's nested parts)."""
    scalars = {k: v for k, v in doc.items() if not isinstance(v, (dict, list))}
    lines = table(list(scalars), [list(scalars.values())])
    for key, value in doc.items():
        if isinstance(value, dict) and all(not isinstance(v, (dict, list)) for v in value.values()):
            lines += ["", f"`{key}`:", "", *table(list(value), [list(value.values())])]
    summary = doc.get("summary") or {}
    if summary:
        keys = list(next(iter(summary.values())))
        rows = [[name, *(s.get(k) for k in keys)] for name, s in summary.items()]
        lines += ["", "`summary`:", "", *table(["decider", *keys], rows)]
    duels = doc.get("head_to_head") or []
    if duels:
        rows = [[d["a"], d["b"], d["rooms"], d["wins"][d["a"]], d["wins"][d["b"]], d["p_value"]]
                for d in duels]  # fmt: skip
        lines += ["", "`head_to_head`:", ""]
        lines += table(["a", "b", "rooms", "wins a", "wins b", "p (a better)"], rows)
    return lines


def flatten(prefix: str, value, out: dict) -> dict:
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}" if prefix else k, v, out)
    elif not isinstance(value, list):
        out[prefix] = value
    return out


def render_bench(doc: dict) -> list[str]:
    return table(["figure", "value"], [[k, v] for k, v in flatten("", doc, {}).items()])


def render_chaos(doc: dict) -> list[str]:
    rows = [
        [
            p["fault"],
            p["service"],
            p["rest_s"],
            p["back_s"],
            p["resume_s"],
            p["outcome"],
            p["collisions"],
        ]
        for p in doc["pairs"]
    ]
    header = [
        "fault",
        "service",
        "base at rest (s)",
        "back (s)",
        "loop resumed (s)",
        "outcome",
        "collisions",
    ]
    return table(header, rows) + ["", *render_bench(doc["summary"])]


RENDER = {
    "suite": render_suite,
    "compare": render_compare,
    "bench": render_bench,
    "chaos": render_chaos,
}


def render(folder: Path) -> str:
    lines = [
        "# Results",
        "",
        "Made by `carmi results docs/results` from the JSON in [results/](results/); do not",
        "edit by hand. Each section names the command that reruns it, the date and the",
        "commit it ran at. Timed figures are from a 2-core machine: read them as medians of",
        "noisy runs.",
    ]
    for run in load_manifest(folder):
        doc = load_result(folder, run)
        lines += ["", f"## {run['title']}", ""]
        source = f"([JSON](results/{run['file']}))"
        lines += [f"`{run['command']}` at `{run['commit']}`, {run['date']} {source}.", ""]
        lines += RENDER[run["kind"]](doc)
        if run.get("note"):
            lines += ["", run["note"].strip()]
    return "\n".join(lines) + "\n"


def add_parser(sub) -> None:
    p = sub.add_parser("results", help="write docs/results.md from the result JSON it keeps")
    p.add_argument("folder", nargs="?", default="docs/results")
    p.add_argument("--out", default=None, help="default: results.md beside the folder")
    p.add_argument("--check", action="store_true", help="exit 1 if the file is not current")
    p.set_defaults(func=results_command)


def results_command(args) -> int:
    folder = Path(args.folder)
    out = Path(args.out) if args.out else folder.parent / "results.md"
    try:
        text = render(folder)
    except ResultsError as e:
        print(f"carmi results: {e}", file=sys.stderr)
        return 2
    if args.check:
        current = out.exists() and out.read_text() == text
        print(f"{out}: {'current' if current else 'stale: run carmi results'}", file=sys.stderr)
        return 0 if current else 1
    out.write_text(text)
    print(f"wrote {out}", file=sys.stderr)
    return 0
