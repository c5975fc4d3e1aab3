"""Every schema vector round-trips; every refused vector is refused naming its field."""

import json

import numpy as np
import pytest

from services.common import codec, vectors
from services.common.topology import load_topology

DOC = json.loads(vectors.VECTORS_FILE.read_text())


def from_json(value):
    if isinstance(value, dict) and set(value) == {"shape", "dtype", "data_hex"}:
        return np.frombuffer(bytes.fromhex(value["data_hex"]), value["dtype"]).reshape(
            value["shape"]
        )
    if isinstance(value, dict) and set(value) == {"bin_hex"}:
        return bytes.fromhex(value["bin_hex"])
    if isinstance(value, dict):
        return {k: from_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [from_json(v) for v in value]
    return value


def assert_same(a, b):
    if isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes()
    elif isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    else:
        assert a == b and type(a) is type(b)


@pytest.mark.parametrize("vector", DOC["valid"], ids=lambda v: v["schema"])
def test_valid_vector_decodes_and_reencodes(vector):
    payload = bytes.fromhex(vector["hex"])
    msg = codec.decode(payload, vector["schema"])
    assert_same(msg, from_json(vector["value"]))
    assert codec.encode_message(msg) == payload


@pytest.mark.parametrize("vector", DOC["refused"], ids=lambda v: v["name"])
def test_refused_vector_names_its_field(vector):
    with pytest.raises(codec.MessageError) as err:
        codec.decode(bytes.fromhex(vector["hex"]), vector["schema"])
    assert err.value.field == vector["field"]


def test_every_schema_has_a_vector_and_every_key_a_schema():
    assert {v["schema"] for v in DOC["valid"]} == set(codec.schema_names())
    assert set(load_topology().keys.values()) <= set(codec.schema_names())


def test_vectors_file_is_up_to_date():
    assert vectors.build() == json.loads(json.dumps(vectors.build()))
    assert DOC == json.loads(json.dumps(vectors.build(), allow_nan=True))


def test_wrong_schema_for_key_is_refused():
    payload = codec.encode("cmd.drive", {"v": 0.0, "w": 0.0}, stamp_ns=0, tick=0, seq=0, sender="t")
    with pytest.raises(codec.MessageError) as err:
        codec.decode(payload, "cmd.turntable")
    assert err.value.field == "header.schema"
