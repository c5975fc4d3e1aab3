"""Recordings of the bus in MCAP: what `carmi record` writes and `carmi replay` reads.

Pure helpers, no Zenoh: the layout (docs/recording.md) is

- the file's profile is `carmi`; one channel per key, its topic the key relative to
  carmi/<robot>/ (`kinect/depth`), its message encoding `msgpack`: each message's data is
  the payload exactly as it travelled;
- each channel's schema is the key's JSON Schema from schemas/ (encoding `jsonschema`,
  named after the schema, e.g. `kinect.depth`), with the files it refers to bundled under
  `$defs`, so that the file explains itself;
- log_time is when the recorder received the message, publish_time the header's stamp_ns
  and sequence the header's seq (mod 2^32);
- a metadata record `carmi` names the robot the recording was made on.

Messages go into zstd-compressed chunks, and the recorder closes a chunk at least every
`flush_s`: a recorder killed without warning leaves a file whose chunks up to the last one
it closed can be read (MCAP's footer and index are missing, so only a streaming read works).
"""

import json
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.writer import CompressionType, Writer

from services.common import codec

PROFILE = "carmi"
MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
MAGIC = b"\x89MCAP0\r\n"
CHUNK_BYTES = 1024 * 1024  # a chunk closes past this size (mcap's default)
FLUSH_S = 1.0  # ... or this long after the last one closed: what a kill can lose
COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


class RecordingError(ValueError):
    """A file that is not a carmi recording, or a broken one: the message names the file."""

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = str(path), reason


# ---------------------------------------------------------------- schemas


def _bundle(node, defs: dict):
    """`node` with every `$ref` to a schema file turned into `#/$defs/<file>`."""
    if isinstance(node, list):
        return [_bundle(x, defs) for x in node]
    if not isinstance(node, dict):
        return node
    out = {k: _bundle(v, defs) for k, v in node.items()}
    ref = node.get("$ref")
    if isinstance(ref, str) and not ref.startswith("#"):
        if ref not in defs:
            defs[ref] = None  # a cycle stops here
            referred = json.loads((codec.SCHEMA_DIR / ref).read_text())
            referred.pop("$schema", None)
            defs[ref] = _bundle(referred, defs)
        out["$ref"] = f"#/$defs/{ref}"
    return out


def bundled_schema(schema: str) -> bytes:
    """The JSON Schema of `schema` with the files it refers to under `$defs` (UTF-8 JSON)."""
    raw = json.loads((codec.SCHEMA_DIR / f"{schema}.schema.json").read_text())
    defs: dict = {}
    doc = _bundle(raw, defs)
    if defs:
        doc["$defs"] = defs
    return json.dumps(doc, indent=1, sort_keys=False).encode()


# ---------------------------------------------------------------- writing


@dataclass
class RecordStats:
    written: dict[str, int] = field(default_factory=dict)  # topic -> messages
    dropped: dict[str, int] = field(default_factory=dict)  # topic -> malformed messages
    bytes: int = 0  # payload bytes written


class McapRecorder:
    """Writes bus messages to an MCAP stream: one channel per topic, registered up front.

    Not thread-safe: one thread calls `add`, `tick` and `finish`.
    """

    def __init__(
        self,
        stream,
        topics: dict[str, str],
        robot: str,
        *,
        chunk_bytes: int = CHUNK_BYTES,
        flush_s: float = FLUSH_S,
        compression: str = "zstd",
    ):
        self.stream, self.flush_s = stream, flush_s
        self.stats = RecordStats()
        self.writer = Writer(stream, chunk_size=chunk_bytes, compression=COMPRESSION[compression])
        self.writer.start(profile=PROFILE, library="carmi record (mcap python)")
        self.writer.add_metadata("carmi", {"robot": robot})
        schema_ids: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.schemas = dict(topics)
        for topic, schema in topics.items():
            if schema not in schema_ids:
                schema_ids[schema] = self.writer.register_schema(
                    schema, SCHEMA_ENCODING, bundled_schema(schema)
                )
            self.channels[topic] = self.writer.register_channel(
                topic, MESSAGE_ENCODING, schema_ids[schema]
            )
        self._flushed = time.monotonic()
        self.writer.flush()  # the schemas and channels reach the file before any message

    def add(self, topic: str, payload: bytes, log_time_ns: int) -> dict:
        """Write one message as it travelled; returns its header. A payload that does not fit
        its key's schema raises codec.MessageError and is not written."""
        header = codec.decode(payload, self.schemas[topic])["header"]
        self.writer.add_message(
            self.channels[topic],
            log_time=log_time_ns,
            data=payload,
            publish_time=max(0, header["stamp_ns"]),
            sequence=header["seq"] & 0xFFFFFFFF,
        )
        self.stats.written[topic] = self.stats.written.get(topic, 0) + 1
        self.stats.bytes += len(payload)
        return header

    def tick(self, now: float | None = None) -> None:
        """Close the chunk in progress when it is `flush_s` old (bounded loss on a kill)."""
        now = time.monotonic() if now is None else now
        if now - self._flushed >= self.flush_s:
            self.writer.flush()
            self._flushed = now

    def finish(self) -> None:
        """The last chunk, the index and the footer: a complete, seekable file."""
        self.writer.finish()
        self.stream.flush()


# ---------------------------------------------------------------- reading


@dataclass(frozen=True)
class Recorded:
    topic: str
    log_time: int
    publish_time: int
    tick: int
    payload: bytes


@dataclass
class Contents:
    """What a first pass over a recording found."""

    topics: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    counts: dict[str, int] = field(default_factory=dict)  # topic -> messages
    robot: str | None = None
    lockstep: bool = False  # every message carries a tick (>= 0)
    complete: bool = False  # the footer was reached
    messages: int = 0


def check_magic(path: Path) -> None:
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise RecordingError(path, "not an MCAP file (no MCAP magic at the start)")


def _records(path: Path, stream) -> Iterator:
    """The records of a file, a broken stream ending in RecordingError('truncated ...')."""
    reader = StreamReader(stream, validate_crcs=True)
    try:
        yield from reader.records
    except CRCValidationError as e:
        raise RecordingError(path, f"corrupted: {e}") from None
    except (McapError, struct.error, EOFError, ValueError) as e:
        raise RecordingError(path, f"truncated or corrupted at byte {stream.tell()}: {e}") from None


class McapReplaySource:
    """A carmi recording, checked as it is read: `scan` once, then `messages` any number of
    times. A broken file raises RecordingError naming it and what is wrong."""

    def __init__(self, path, accept_truncated: bool = False):
        self.path = Path(path)
        self.accept_truncated = accept_truncated
        if not self.path.is_file():
            raise RecordingError(self.path, "no such file")
        check_magic(self.path)
        self.contents = self.scan()

    def _iter(self) -> Iterator[tuple[Recorded | None, Contents]]:
        """Every message (and, at the end, None) with what was found so far."""
        found = Contents()
        channels: dict[int, str] = {}
        schemas: dict[int, Schema] = {}
        ticks_seen = untimed = 0
        with open(self.path, "rb") as stream:
            try:
                for record in _records(self.path, stream):
                    if isinstance(record, Header):
                        if record.profile != PROFILE:
                            raise RecordingError(
                                self.path, f"profile {record.profile!r} where {PROFILE!r} expected"
                            )
                    elif isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = self._channel(record, schemas, found)
                    elif isinstance(record, Message):
                        msg = self._message(record, channels, found)
                        found.messages += 1
                        found.counts[msg.topic] = found.counts.get(msg.topic, 0) + 1
                        if msg.tick >= 0:
                            ticks_seen += 1
                        else:
                            untimed += 1
                        yield msg, found
                    elif isinstance(record, Footer):
                        found.complete = True
                    elif isinstance(record, Metadata) and record.name == "carmi":
                        found.robot = record.metadata.get("robot")
            except RecordingError as e:
                if not (self.accept_truncated and e.reason.startswith("truncated")):
                    raise RecordingError(
                        self.path, f"{e.reason} (after {found.messages} messages)"
                    ) from None
        if found.messages == 0 and not found.topics:
            raise RecordingError(self.path, "no carmi channels")
        found.lockstep = ticks_seen > 0 and untimed == 0
        yield None, found

    def _channel(self, record: Channel, schemas: dict, found: Contents) -> str:
        where = f"channel {record.topic!r}"
        if record.message_encoding != MESSAGE_ENCODING:
            raise RecordingError(
                self.path,
                f"{where}: message encoding {record.message_encoding!r}"
                f" where {MESSAGE_ENCODING!r} expected",
            )
        schema = schemas.get(record.schema_id)
        if schema is None or schema.encoding != SCHEMA_ENCODING:
            got = None if schema is None else schema.encoding
            raise RecordingError(
                self.path, f"{where}: schema encoding {got!r} where {SCHEMA_ENCODING!r} expected"
            )
        if schema.name not in codec.schema_names():
            raise RecordingError(self.path, f"{where}: unknown schema {schema.name!r}")
        found.topics[record.topic] = schema.name
        return record.topic

    def _message(self, record: Message, channels: dict, found: Contents) -> Recorded:
        topic = channels.get(record.channel_id)
        if topic is None:
            raise RecordingError(self.path, f"message on unknown channel {record.channel_id}")
        try:
            header = codec.decode(record.data, found.topics[topic])["header"]
        except codec.MessageError as e:
            raise RecordingError(
                self.path, f"message {found.messages} on {topic}: field {e.field}: {e.reason}"
            ) from None
        return Recorded(topic, record.log_time, record.publish_time, header["tick"], record.data)

    def scan(self) -> Contents:
        for msg, found in self._iter():
            if msg is None:
                return found
        raise AssertionError("unreachable")

    def messages(self) -> Iterator[Recorded]:
        for msg, _ in self._iter():
            if msg is not None:
                yield msg


# ---------------------------------------------------------------- replay plans


def group_ticks(messages, window: int = 4) -> Iterator[tuple[int, list[Recorded]]]:
    """(tick, its messages in file order), ticks ascending.

    A recorder's callbacks run on several threads, so a tick's last message may be written
    after the next tick's first: a tick is handed out once a message `window` ticks later
    has been read (or at the end).
    """
    pending: dict[int, list[Recorded]] = {}
    for msg in messages:
        pending.setdefault(msg.tick, []).append(msg)
        for tick in sorted(k for k in pending if k <= msg.tick - window):
            yield tick, pending.pop(tick)
    for tick in sorted(pending):
        yield tick, pending.pop(tick)


def split_tick(
    messages: list[Recorded], publish: set[str], wait_default: tuple[str, ...]
) -> tuple[list[Recorded], list[str]]:
    """A tick's messages to publish, and the keys to wait for before the next tick: the
    recorded keys that are not replayed (what the services answered then), else
    `wait_default`."""
    out = [m for m in messages if m.topic in publish]
    answers = sorted({m.topic for m in messages if m.topic not in publish})
    return out, answers or list(wait_default)


def due_at(log_time: int, first_log_time: int, rate: float) -> float:
    """Seconds after the replay's start at which a message recorded at log_time goes out."""
    return (log_time - first_log_time) / 1e9 / rate
