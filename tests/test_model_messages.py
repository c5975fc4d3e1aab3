"""Every body the model's Logic classes publish passes its schema through the codec."""

import math

import numpy as np
import pytest

from services.airmt.logic import Logic as Airmt
from services.common.codec import decode, encode
from services.decider.logic import Logic as Decider
from services.kinect.logic import Logic as Kinect
from services.locker.logic import Logic as Locker
from services.tools.bench.stages import bodies_message, room_scene, synthetic_ir
from services.ultrasonic.logic import Logic as Ultrasonic

SCHEMA = {
    "airmt/marker": "airmt.marker",
    "kinect/depth_array": "kinect.depth_array",
    "ultrasonic/ranges": "ultrasonic.ranges",
    "locker/subject": "locker.subject",
    "decider/verdict": "decider.verdict",
}


def round_trip(outputs: dict) -> dict:
    """Encode and decode each body as the runtime would; returns the decoded messages."""
    decoded = {}
    for topic, body in outputs.items():
        payload = encode(SCHEMA[topic], body, stamp_ns=0, tick=0, seq=0, sender="test")
        decoded[topic] = decode(payload, SCHEMA[topic])
    return decoded


def pipeline(ir_image, head_angle: float, ranges_mm, bodies: dict) -> dict:
    """One tick through all five stages, every output round-tripped."""
    rng = np.random.default_rng(0)
    out = round_trip(Airmt().step({"airmt/frame": {"image": ir_image}}, 0.0))
    out |= round_trip(Kinect().step({"kinect/depth": {"image": room_scene(rng, "left")}}, 0.0))
    raw = {"ranges_mm": ranges_mm, "board_ms": 0}
    turntable = {"angle": head_angle, "rate": 0.0}
    out |= round_trip(Ultrasonic().step({"ultrasonic/raw": raw, "state/turntable": turntable}, 0.0))
    lock_in = {"airmt/marker": out["airmt/marker"], "kinect/bodies": bodies}
    out |= round_trip(Locker().step(lock_in, 0.0))
    decide_in = {k: out[k] for k in ("kinect/depth_array", "ultrasonic/ranges", "locker/subject")}
    out |= round_trip(Decider().step(decide_in, 0.0))
    return out


def test_a_locked_tick_passes_every_schema():
    rng = np.random.default_rng(1)
    image = synthetic_ir(rng, centre=(320.0, 240.0))
    bodies = bodies_message(rng)
    out = pipeline(image, 0.0, [600, 0, 3250, 2200, 1700, 2200, 3250, 0], bodies)
    assert out["locker/subject"]["how"] == "marker"
    assert out["decider/verdict"]["verdict"] in ("left", "right")
    assert out["decider/verdict"]["total"].shape == (512,)


def test_an_empty_tick_with_a_trimmed_perimeter_passes_every_schema():
    image = np.full((480, 640), 10, dtype=np.uint8)
    out = pipeline(image, math.radians(100), [0] * 8, {"bodies": []})
    assert out["airmt/marker"]["centroid"] is None
    assert out["locker/subject"]["how"] == "none"
    assert out["decider/verdict"]["verdict"] is None
    assert np.isnan(out["ultrasonic/ranges"]["perimeter_m"]).any()


@pytest.mark.parametrize("mode", ["paper", "always-left", "always-right", "target-only"])
def test_every_mode_passes_the_schema(mode):
    decider = Decider({"mode": mode})
    subject = {"locked": True, "cell": 511}
    out = round_trip(decider.step({"locker/subject": subject}, 0.0))
    assert out["decider/verdict"]["mode"] == mode
