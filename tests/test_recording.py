"""carmi record / replay: the MCAP layout, refusals, interrupted recorders, and a referee
trial replayed into fresh services giving the same outputs byte for byte."""

import io
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from services import cli
from services.common import bus, codec
from services.common.launch import free_ports
from services.common.topology import SERVICE_ORDER, load_topology
from services.ops import recording
from services.ops.bag import BusRecorder, Replayer, reset_for_replay
from tests.busutil import wait_until

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "services" / "referee" / "scenarios"


def ranges_msg(tick: int, seq: int, stamp_ns: int | None = None) -> bytes:
    body = {"ranges_mm": [1000 + tick] * 8, "board_ms": tick}
    stamp = tick * 100_000_000 if stamp_ns is None else stamp_ns
    return codec.encode("ultrasonic.raw", body, stamp_ns=stamp, tick=tick, seq=seq, sender="t")


def depth_msg(tick: int) -> bytes:
    image = np.full((4, 6), 1000 + tick, dtype=np.uint16)
    return codec.encode(
        "kinect.depth", {"image": image}, stamp_ns=tick * 10**8, tick=tick, seq=tick, sender="t"
    )


def write_small(path: Path, n: int = 5) -> None:
    topics = {"ultrasonic/raw": "ultrasonic.raw", "kinect/depth": "kinect.depth"}
    with open(path, "wb") as f:
        rec = recording.McapRecorder(f, topics, "carmi")
        for t in range(n):
            rec.add("ultrasonic/raw", ranges_msg(t, t), log_time_ns=10**9 + t * 10**8)
            rec.add("kinect/depth", depth_msg(t), log_time_ns=10**9 + t * 10**8 + 5)
        rec.finish()


# ---------------------------------------------------------------- layout


def test_bundled_schema_inlines_the_header_and_array_files():
    doc = json.loads(recording.bundled_schema("kinect.depth"))
    assert doc["properties"]["header"]["$ref"] == "#/$defs/header.schema.json"
    assert doc["properties"]["image"]["$ref"] == "#/$defs/ndarray.schema.json"
    assert doc["properties"]["image"]["x-dtype"] == "uint16"  # the siblings stay
    assert set(doc["$defs"]) == {"header.schema.json", "ndarray.schema.json"}
    assert "stamp_ns" in doc["$defs"]["header.schema.json"]["properties"]


def test_the_file_opens_with_mcap_one_channel_per_key_with_its_schema(tmp_path):
    path = tmp_path / "small.mcap"
    write_small(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "carmi"
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {"ultrasonic/raw", "kinect/depth"}
        for topic, channel in channels.items():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "msgpack"
            assert schema.name == load_topology().schema_of(topic)
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["$id"] == f"{schema.name}.schema.json"
        messages = list(reader.iter_messages())
    assert len(messages) == 10
    _, channel, first = messages[0]
    assert first.data == ranges_msg(0, 0)  # exactly as it travelled
    assert (first.log_time, first.publish_time, first.sequence) == (10**9, 0, 0)
    assert messages[2][2].publish_time == 100_000_000  # the header's stamp_ns


def test_a_source_reads_back_ticks_topics_and_the_robot(tmp_path):
    path = tmp_path / "small.mcap"
    write_small(path, n=3)
    source = recording.McapReplaySource(path)
    found = source.contents
    assert found.complete and found.lockstep and found.robot == "carmi"
    assert found.counts == {"ultrasonic/raw": 3, "kinect/depth": 3}
    assert [(m.topic, m.tick) for m in source.messages()][:3] == [
        ("ultrasonic/raw", 0),
        ("kinect/depth", 0),
        ("ultrasonic/raw", 1),
    ]


def test_a_malformed_message_is_not_written(tmp_path):
    rec = recording.McapRecorder(io.BytesIO(), {"ultrasonic/raw": "ultrasonic.raw"}, "carmi")
    with pytest.raises(codec.MessageError):
        rec.add("ultrasonic/raw", depth_msg(0), log_time_ns=1)  # a depth frame on this key
    assert rec.stats.written == {}


def test_ticks_are_grouped_even_when_a_late_message_comes_after_the_next_tick():
    def m(topic, tick):
        return recording.Recorded(topic, 0, 0, tick, b"")

    msgs = [m("a", 0), m("a", 1), m("b", 0), m("b", 1), m("a", 2), m("b", 2)]
    grouped = [(t, [x.topic for x in ms]) for t, ms in recording.group_ticks(msgs, window=2)]
    assert grouped == [(0, ["a", "b"]), (1, ["a", "b"]), (2, ["a", "b"])]


def test_a_tick_waits_for_what_was_recorded_and_not_replayed():
    def m(topic):
        return recording.Recorded(topic, 0, 0, 3, b"")

    msgs = [m("kinect/depth"), m("kinect/depth_array"), m("decider/verdict")]
    out, wait = recording.split_tick(msgs, {"kinect/depth"}, ("cmd/drive",))
    assert [x.topic for x in out] == ["kinect/depth"]
    assert wait == ["decider/verdict", "kinect/depth_array"]
    assert recording.split_tick(msgs[:1], {"kinect/depth"}, ("cmd/drive",))[1] == ["cmd/drive"]
    assert recording.due_at(3_500_000_000, 1_500_000_000, 2.0) == 1.0


# ---------------------------------------------------------------- refusals


def foreign_mcap(path: Path, profile: str = "ros2", encoding: str = "cdr") -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile=profile)
        sid = w.register_schema("std_msgs/String", "ros2msg", b"string data")
        cid = w.register_channel("/chatter", encoding, sid)
        w.add_message(cid, log_time=1, data=b"\0\1", publish_time=1)
        w.finish()


def refusal(capsys, path: Path) -> str:
    code = cli.main(["replay", str(path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert str(path) in err[0]
    return err[0]


def test_a_foreign_or_broken_file_is_refused_naming_it(tmp_path, capsys):
    text = tmp_path / "notes.mcap"
    text.write_text("not a recording\n")
    assert "not an MCAP file" in refusal(capsys, text)
    ros = tmp_path / "ros.mcap"
    foreign_mcap(ros)
    assert "profile 'ros2'" in refusal(capsys, ros)
    other = tmp_path / "cdr.mcap"
    foreign_mcap(other, profile="carmi")
    assert "message encoding 'cdr'" in refusal(capsys, other)
    whole = tmp_path / "whole.mcap"
    write_small(whole)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    assert "truncated" in refusal(capsys, cut)
    assert "no such file" in refusal(capsys, tmp_path / "missing.mcap")


# ---------------------------------------------------------------- interrupted recorders


def start_recorder(path: Path, port: int, *extra: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "services.cli", "record", str(path), "--keys", "ultrasonic/raw"]
    argv += ["--listen", f"tcp/127.0.0.1:{port}", "--cfg", "connect/endpoints:[]", *extra]
    return subprocess.Popen(argv, cwd=REPO, stderr=subprocess.PIPE, text=True)


def publish_to(port: int, n: int) -> None:
    """n messages to the recorder, once it is subscribed."""
    with bus.open_session(connect=[f"tcp/127.0.0.1:{port}"], cfg=["listen/endpoints:[]"]) as s:
        pub = s.declare_publisher(bus.key("carmi", "ultrasonic/raw"))
        assert wait_until(lambda: pub.matching_status.matching, timeout=30)
        for t in range(n):
            pub.put(ranges_msg(t, t))
            time.sleep(0.002)
        time.sleep(1.0)  # delivered, and one --flush-s past
        pub.undeclare()


def test_sigint_finishes_the_file_with_everything_received(tmp_path):
    (port,) = free_ports(1)
    path = tmp_path / "int.mcap"
    proc = start_recorder(path, port)
    try:
        publish_to(port, 200)
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    with open(path, "rb") as f:
        reader = make_reader(f)
        stats = reader.get_summary().statistics  # the footer's summary: a finished file
        payloads = [m.data for _, _, m in reader.iter_messages()]
    assert stats.message_count == 200
    assert payloads == [ranges_msg(t, t) for t in range(200)]


def test_a_killed_recorder_leaves_a_readable_prefix(tmp_path):
    (port,) = free_ports(1)
    path = tmp_path / "kill.mcap"
    proc = start_recorder(path, port, "--flush-s", "0.2")
    try:
        publish_to(port, 100)
    finally:
        proc.kill()
        proc.communicate(timeout=30)
    with pytest.raises(recording.RecordingError, match="truncated"):
        recording.McapReplaySource(path)
    source = recording.McapReplaySource(path, accept_truncated=True)
    assert not source.contents.complete
    assert [m.payload for m in source.messages()] == [ranges_msg(t, t) for t in range(100)]


# ---------------------------------------------------------------- a referee trial replayed

SENSORS = load_topology().services["referee"].outputs
OUTPUTS = tuple(t for s in SERVICE_ORDER for t in load_topology().services[s].outputs)


def record_trial(path: Path, seed: int) -> str:
    from services.referee.engine import Engine
    from services.referee.local import services_up
    from services.referee.scenario import load_scenario

    scenario = load_scenario(SCENARIOS / "empty.toml")
    topics = {t: load_topology().schema_of(t) for t in (*SENSORS, *OUTPUTS)}
    with services_up(processes=False) as (session, _), open(path, "wb") as f:
        engine = Engine(session)
        engine.wait_ready(scenario)  # probe ticks: before the recording starts
        recorder = BusRecorder(session, "carmi", f, topics)
        run = engine.run_trial(scenario, seed, trial=0)
        expected = len(run.records) * len(topics)
        wait_until(lambda: sum(recorder.stats.written.values()) >= expected, timeout=10)
        recorder.close()
        engine.close()
    return run.outcome


def replay_trial(source_path: Path, out_path: Path, seed: int) -> int:
    from services.referee.local import services_up

    topics = {t: load_topology().schema_of(t) for t in OUTPUTS}
    source = recording.McapReplaySource(source_path)
    with services_up(processes=False) as (session, _), open(out_path, "wb") as f:
        recorder = BusRecorder(session, "carmi", f, topics)
        reset_for_replay(session, "carmi", seed, 0, SENSORS, timeout=10.0)
        replayer = Replayer(session, "carmi", source)  # default keys: the sensors
        assert sorted(replayer.keys) == sorted(SENSORS)
        ticks = replayer.run_lockstep(stop=NeverStop(), timeout_s=10.0)
        # the last tick's outputs may still be on their way to the recorder (a tick is
        # answered when the replayer has what it waits for, not every output)
        expected = sum(source.contents.counts.get(t, 0) for t in OUTPUTS)
        wait_until(lambda: sum(recorder.stats.written.values()) >= expected, timeout=10)
        replayer.close()
        recorder.close()
    return ticks


class NeverStop:
    def is_set(self) -> bool:
        return False


def without_seq(payload: bytes) -> bytes:
    """The payload with header.seq zeroed, re-packed (checked to re-pack byte-identically)."""
    msg = msgpack.unpackb(payload, raw=False)
    assert msgpack.packb(msg, use_bin_type=True) == payload
    msg["header"]["seq"] = 0
    return msgpack.packb(msg, use_bin_type=True)


def outputs_by_tick(path: Path) -> dict[tuple[str, int], bytes]:
    source = recording.McapReplaySource(path)
    return {(m.topic, m.tick): m.payload for m in source.messages() if m.topic in OUTPUTS}


def test_a_replayed_trial_gives_the_recorded_outputs_byte_for_byte(tmp_path):
    recorded, replayed = tmp_path / "trial.mcap", tmp_path / "replay.mcap"
    assert record_trial(recorded, seed=3) == "success"
    contents = recording.McapReplaySource(recorded).contents
    assert contents.lockstep and set(contents.topics) == {*SENSORS, *OUTPUTS}
    ticks = replay_trial(recorded, replayed, seed=3)
    before, after = outputs_by_tick(recorded), outputs_by_tick(replayed)
    assert ticks == contents.counts["cmd/drive"] > 20
    assert before.keys() == after.keys()
    differ = [k for k in before if without_seq(before[k]) != without_seq(after[k])]
    assert differ == []
    # seq is each sender's own count: the recorded services had answered probe ticks first
    assert any(before[k] != after[k] for k in before)
