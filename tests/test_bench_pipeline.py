"""bench pipeline: the contract's shape and the breakdown along the chain (timings are read
by people; only what causality fixes is asserted)."""

import json

import pytest

from services.tools.bench.pipeline import (
    PUBLISHED,
    bench_pipeline,
    cpu_per_tick,
    stage_breakdown,
)

SERVICES = {"airmt", "kinect", "ultrasonic", "locker", "decider", "statemachine"}


def test_stage_breakdown_is_per_key_from_each_ticks_first_put_in_arrival_order():
    sent = {5: 1_000_000, 6: 2_000_000}
    marks = {
        5: {"cmd/drive": 5_000_000, "airmt/marker": 2_000_000},
        6: {"cmd/drive": 6_000_000, "airmt/marker": 3_000_000},
        7: {"cmd/drive": 9_000_000},  # a warm-up tick: not counted
    }
    out = stage_breakdown(sent, marks)
    assert list(out) == ["airmt/marker", "cmd/drive"]
    assert out["airmt/marker"] == {"p50_us": 1000.0, "p99_us": 1000.0, "n": 2}
    assert out["cmd/drive"]["n"] == 2 and out["cmd/drive"]["p50_us"] == 4000.0


def test_bench_pipeline_prints_the_contract_and_breaks_the_chain_down(tmp_path):
    path = tmp_path / "breakdown.json"
    # "other": a real-time policy would stay with this process's Zenoh threads, and with
    # every process the rest of the suite starts (the services' own is test_sched's)
    out = bench_pipeline(n=30, breakdown=str(path), sched="other")
    assert set(out) == {"pipeline", "raw_hop", "hops"} and out["hops"] == 5
    for figures in (out["pipeline"], out["raw_hop"]):
        assert set(figures) == {"p50_us", "p99_us", "n"} and figures["n"] == 30
        assert 0 < figures["p50_us"] <= figures["p99_us"]
    written = json.loads(path.read_text())
    stages, cpu = written["stages"], written["cpu_ms_per_tick"]
    assert SERVICES < set(cpu) and all(ms > 0 for ms in cpu.values())
    assert {PUBLISHED, "airmt/marker", "locker/subject", "decider/verdict", "cmd/drive"} <= set(
        stages
    )
    assert all(s["n"] == 30 for s in stages.values())
    # the drive command depends on the marker, which depends on the frames being out
    assert stages[PUBLISHED]["p50_us"] < stages["airmt/marker"]["p50_us"]
    assert stages["airmt/marker"]["p50_us"] < stages["cmd/drive"]["p50_us"]


def test_cpu_per_tick_is_the_difference_over_the_ticks_in_ms():
    before = {"airmt": 1.0, "gone": 2.0}
    after = {"airmt": 1.5}
    assert cpu_per_tick(before, after, 250) == {"airmt": 2.0}  # 0.5 s over 250 ticks


def test_the_bench_runs_under_the_policy_asked_and_gives_its_caller_back_its_own(monkeypatch):
    from services.common.sched import Sched, apply_sched, current_sched
    from services.tools.bench import pipeline

    if not apply_sched(Sched("fifo", 1)):
        pytest.skip("this machine refuses SCHED_FIFO to us")
    apply_sched(Sched("other"))
    seen = {}

    def figures(n, breakdown, sched):  # the measuring itself is the test above
        seen["during"], seen["asked"] = current_sched(), sched
        return {}

    monkeypatch.setattr(pipeline, "pipeline_figures", figures)
    try:
        pipeline.bench_pipeline(n=1, sched="fifo:7")
        after = current_sched()
    finally:
        apply_sched(Sched("other"))  # whatever happened, the rest of the suite runs as before
    assert seen == {"during": Sched("fifo", 7), "asked": Sched("fifo", 7)}
    assert after == Sched("other")


def test_by_default_each_service_gets_its_units_tier_and_the_bench_the_default():
    from services.common.launch import sched_args
    from services.common.sched import Sched
    from services.tools.bench import pipeline

    tiers = pipeline.bench_sched("units")
    assert tiers["statemachine"] == Sched("fifo", 15) and tiers["mapper"] == Sched("fifo", 5)
    assert pipeline.bench_sched("other") == Sched("other")
    assert sched_args(tiers, "locker") == ["--sched", "fifo:15"]
    assert sched_args(Sched("rr", 3), "locker") == ["--sched", "rr:3"]
    assert sched_args(None, "locker") == [] and sched_args({}, "locker") == []
