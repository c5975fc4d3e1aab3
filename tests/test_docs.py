"""The contracts in docs/ say what the code does: every documented field is produced, and
every produced field is documented. Nothing in the repository names a path outside it."""

import re
import subprocess
from pathlib import Path

from services.referee import judge

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"


def table_fields(doc: Path, heading: str) -> set[str]:
    """The backticked names in the first column of the table under `## heading`."""
    text = doc.read_text()
    section = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert section, f"{doc.name}: no section {heading!r}"
    return set(re.findall(r"^\| `([a-z_0-9]+)` \|", section.group(1), re.M))


def sample_trial(**extra) -> dict:
    record = {
        "t": 0.1,
        "robot": [0.0, 0.0, 0.0],
        "collision": False,
        "clearance_m": 0.5,
        "range_m": 2.5,
        "line_of_sight": True,
        "subject_visible": True,
        "locked_is_subject": True,
    }
    return judge.trial_result([record], 0, 1, "success", None, 2.0, 0.5, **extra)


def test_result_json_documents_every_field_the_judge_writes():
    doc = DOCS / "result-json.md"
    trial = sample_trial(message="broke")
    scenario = {"name": "x", "file": "x.toml", "expect_met": True, "trials": [trial]}
    document = judge.result_document([scenario])
    assert table_fields(doc, "Document fields") == set(document)
    assert table_fields(doc, "Scenario fields") == set(scenario)
    assert table_fields(doc, "Trial fields") == set(trial)
    assert table_fields(doc, "Summary fields") == set(document["summary"])


def tracked_text_files() -> list[Path]:
    names = subprocess.run(
        ["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout.split()
    out = []
    for name in names:
        path = REPO / name
        if path.is_file() and path.suffix not in {".png", ".jpg", ".mcap", ".rrd", ".hex"}:
            out.append(path)
    return out


OUTSIDE = re.compile(
    r"\.\./shared|/work/|shared/design|\b(?:SCENARIOS|MODEL|BENCHMARKS|ARCHITECTURE|FIRMWARE)\.md"
)


def test_no_file_names_a_path_outside_the_repository():
    offenders = []
    for path in tracked_text_files():
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if OUTSIDE.search(line) and path.name != "test_docs.py":
                offenders.append(f"{path.relative_to(REPO)}:{n}: {line.strip()[:80]}")
    assert offenders == []


def markdown_links(path: Path) -> list[str]:
    text = path.read_text()
    return [t for t in re.findall(r"\]\(([^)\s]+)\)", text) if "://" not in t and t[0] != "#"]


def test_every_link_in_the_readme_and_docs_resolves_inside_the_repository():
    broken = []
    for doc in [REPO / "README.md", *sorted(DOCS.glob("*.md"))]:
        for target in markdown_links(doc):
            resolved = (doc.parent / target.split("#")[0]).resolve()
            if not resolved.is_relative_to(REPO) or not resolved.exists():
                broken.append(f"{doc.relative_to(REPO)} -> {target}")
    assert broken == []


def test_benchmarks_md_lists_every_bench_and_its_stages():
    from services.tools.bench.cli import BENCHES
    from services.tools.bench.stages import bench_stages

    doc = DOCS / "benchmarks.md"
    assert table_fields(doc, "Benchmarks") == set(BENCHES)
    text = doc.read_text()
    for stage in bench_stages(2, 0)["stages"]:
        assert f'"{stage}"' in text, f"benchmarks.md does not name the stage {stage}"


def model_rows() -> dict[int, str]:
    text = (DOCS / "model.md").read_text()
    return {int(n): rest for n, rest in re.findall(r"^\| (\d+) \|(.*)$", text, re.M)}


def test_model_md_names_the_function_of_every_equation():
    import importlib

    rows = model_rows()
    assert sorted(rows) == list(range(1, 23))
    for n, row in rows.items():
        implemented = row.rsplit("|", 2)[-2].strip()
        if implemented.startswith("none:"):
            continue
        path, name = re.match(r"`services/([\w/]+)\.py:(\w+)`", implemented).groups()
        fn = getattr(importlib.import_module("services." + path.replace("/", ".")), name)
        assert re.search(rf"\bEq {n}\b|\beq {n}\b", fn.__doc__ or ""), f"eq {n}: {name}"


def test_results_md_is_what_carmi_results_makes_of_the_kept_json():
    from services.tools.results import render

    assert (DOCS / "results.md").read_text() == render(DOCS / "results")


def test_carmi_results_refuses_a_bad_manifest_naming_file_and_field(tmp_path, capsys):
    from services.cli import main

    (tmp_path / "manifest.toml").write_text(
        '[[run]]\nfile = "x.json"\nkind = "poem"\n'
        'title = "t"\ndate = "d"\ncommit = "c"\ncommand = "c"\n'
    )
    assert main(["results", str(tmp_path)]) == 2
    assert "manifest.toml: run[0].kind: 'poem'" in capsys.readouterr().err


def test_carmi_results_tables_a_compare_documents_summary_and_duels():
    from services.tools.results import render_compare

    doc = {
        "seed": 9401,
        "rooms": 2,
        "summary": {
            "map": {"runs": "map", "successes": 2, "shorter_side_rate": 1.0},
            "paper": {"runs": "paper", "successes": 1, "shorter_side_rate": None},
        },
        "head_to_head": [
            {"a": "map", "b": "paper", "rooms": 1, "wins": {"map": 1, "paper": 0}, "p_value": 0.5}
        ],  # fmt: skip
        "per_room": [{"name": "room-9401-0"}],
    }
    lines = render_compare(doc)
    assert "| map | map | 2 | 1 |" in lines and "| paper | paper | 1 | - |" in lines
    assert "| map | paper | 1 | 1 | 0 | 0.5 |" in lines
    assert not any("room-9401-0" in line for line in lines)


def test_every_document_is_in_the_docs_index():
    linked = {Path(t).name for t in markdown_links(DOCS / "README.md")}
    unlinked = {p.name for p in DOCS.glob("*.md")} - linked - {"README.md"}
    assert unlinked == set(), "add them to docs/README.md"


def test_result_json_documents_the_real_time_fields():
    from services.referee import realtime

    documented = table_fields(DOCS / "result-json.md", "Real-time trial fields")
    source = Path(realtime.__file__).read_text()
    assert documented == {"latency_ms", "stale_stops", "late_frames"}
    assert all(f'"{name}"' in source for name in documented)
