"""`carmi monitor`: watch a robot (or a simulation) live in Rerun, or record it to a file.

    carmi monitor --zenoh-config deploy/zenoh/monitor.json5 --serve
    carmi monitor --connect tcp/127.0.0.1:7447 --save run.rrd --duration 30

It subscribes to the keys it draws under carmi/<robot>/ and turns each message into Rerun
archetypes: the room from above (referee truth, and the dead-reckoned pose), the depth and
IR images with the blobs, centroid and locked subject drawn on them, the decider's arrays,
L, R and verdicts, and both state machines' states. The cameras come as the robot's
compressed previews (services/preview: preview/ir, preview/depth) unless `--raw` asks for
the raw frames. Each message's time is its header stamp, on one timeline.
The viewer is never spawned: `--save` writes an .rrd, `--serve` starts the rerun CLI's gRPC
server bound to loopback (by default) for a viewer to connect to.
"""

import argparse
import importlib.util
import logging
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import msgpack
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from services.common import bus, codec
from services.common.robot import robot
from services.common.stopping import SignalStop
from services.ops.monitor_args import add_arguments  # noqa: F401  (re-exported)

log = logging.getLogger("carmi.monitor")
TIMELINE = "stamp"
APP_ID = "carmi"
SUBJECT_COLOR = (40, 200, 80)
BYSTANDER_COLOR = (160, 160, 160)
ROBOT_COLOR = (60, 120, 230)
ODOMETRY_COLOR = (230, 150, 40)
ROBOT_RADIUS_M = robot().radius_m
PERSON_RADIUS_M = 0.2
ARROW_M = 0.5  # length of heading arrows in the room view
VERDICT_CODE = {"left": 1.0, "right": -1.0, None: 0.0}  # + = left, as bearings
HEAD_STATES = ("scan", "locked", "explore")
ARRAYS = ("depth", "perimeter", "target", "total")  # decider tendency arrays and T
BASE_STATES = ("halted", "idle", "approach", "pathfinding", "maneuver", "reset", "follow_path")


# ---------------------------------------------------------------- pure conversions


def stamp_of(topic: str, msg: dict) -> int | None:
    """Nanoseconds of a message's data: its header stamp; truth carries sim seconds `t`."""
    header = msg.get("header")
    if isinstance(header, dict) and "stamp_ns" in header:
        return int(header["stamp_ns"])
    if "t" in msg:
        return int(round(float(msg["t"]) * 1e9))
    return None


def heading(x: float, y: float, yaw: float, length: float = ARROW_M):
    """An arrow from (x, y, 0) along yaw, for the room view."""
    return [[x, y, 0.0]], [[length * np.cos(yaw), length * np.sin(yaw), 0.0]]


def midpoint_to_pixel(point, width: float, height: float) -> list[float]:
    """Midpoint frame (eq 2: p' = p - O, O = (W/2, H/2)) back to raw pixels."""
    return [point[0] + width / 2.0, point[1] + height / 2.0]


def view_truth(msg: dict) -> list[tuple[str, object]]:
    robot = msg["robot"]
    persons = msg.get("persons", [])
    origins, vectors = heading(robot["x"], robot["y"], robot["yaw"])
    head_o, head_v = heading(robot["x"], robot["y"], robot["yaw"] + robot.get("head", 0.0))
    colors = [SUBJECT_COLOR if p.get("role") == "subject" else BYSTANDER_COLOR for p in persons]
    return [
        (
            "world/truth/robot",
            rr.Points3D([[robot["x"], robot["y"], 0.0]], radii=ROBOT_RADIUS_M, colors=ROBOT_COLOR),
        ),
        ("world/truth/robot/heading", rr.Arrows3D(origins=origins, vectors=vectors)),
        ("world/truth/robot/head", rr.Arrows3D(origins=head_o, vectors=head_v, colors=(255, 0, 0))),
        (
            "world/truth/persons",
            rr.Points3D(
                [[p["x"], p["y"], 0.0] for p in persons],
                radii=PERSON_RADIUS_M,
                colors=colors,
                labels=[f"{p.get('role', '')} {p.get('id', '')}".strip() for p in persons],
            ),
        ),
    ]


def view_odometry(msg: dict) -> list[tuple[str, object]]:
    origins, vectors = heading(msg["x"], msg["y"], msg["yaw"])
    return [
        (
            "world/odometry/robot",
            rr.Points3D([[msg["x"], msg["y"], 0.0]], radii=ROBOT_RADIUS_M, colors=ODOMETRY_COLOR),
        ),
        ("world/odometry/robot/heading", rr.Arrows3D(origins=origins, vectors=vectors)),
        ("plots/base/v", rr.Scalars([msg["v"]])),
        ("plots/base/w", rr.Scalars([msg["w"]])),
    ]


def view_depth(msg: dict) -> list[tuple[str, object]]:
    return [("camera/depth/image", rr.DepthImage(msg["image"], meter=1000.0))]


def view_ir_frame(msg: dict) -> list[tuple[str, object]]:
    return [("camera/ir/image", rr.Image(msg["image"]))]


def view_preview_ir(msg: dict) -> list[tuple[str, object]]:
    return [("camera/ir/image", rr.EncodedImage(contents=msg["data"], media_type="image/jpeg"))]


def decode_png16(data: bytes) -> np.ndarray:
    """A 16-bit PNG depth preview back to millimetres (a bad file raises ValueError)."""
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint16:
        raise ValueError("preview/depth: not a 16-bit PNG")
    return image


def view_preview_depth(msg: dict) -> list[tuple[str, object]]:
    """A 16-bit PNG is the millimetres themselves (a depth image); a JPEG, a picture."""
    if msg["encoding"] == "mono16":
        return [("camera/depth/image", rr.DepthImage(decode_png16(msg["data"]), meter=1000.0))]
    return [("camera/depth/image", rr.EncodedImage(contents=msg["data"], media_type="image/jpeg"))]


def view_marker(msg: dict) -> list[tuple[str, object]]:
    blobs = np.asarray(msg["blobs"], dtype=float).reshape(-1, 2)
    views = [("camera/ir/blobs", rr.Points2D(blobs, radii=4.0, colors=(255, 200, 0)))]
    if msg.get("centroid") is not None:
        pixel = midpoint_to_pixel(msg["centroid"], msg["width"], msg["height"])
        views.append(("camera/ir/centroid", rr.Points2D([pixel], radii=8.0, colors=(255, 0, 0))))
    else:
        views.append(("camera/ir/centroid", rr.Clear(recursive=False)))
    views.append(("plots/airmt/count", rr.Scalars([msg["count"]])))
    return views


def view_subject(msg: dict) -> list[tuple[str, object]]:
    if msg.get("pixel") is None:
        return [("camera/depth/subject", rr.Clear(recursive=False))]
    label = f"{msg['how']} {msg['id']}"
    return [("camera/depth/subject", rr.Points2D([msg["pixel"]], radii=10.0, labels=[label]))]


def view_verdict(msg: dict) -> list[tuple[str, object]]:
    views = [(f"decider/{name}", rr.BarChart(np.asarray(msg[name]))) for name in ARRAYS]
    views += [
        ("plots/decider/L", rr.Scalars([msg["left"]])),
        ("plots/decider/R", rr.Scalars([msg["right"]])),
        ("plots/decider/verdict", rr.Scalars([VERDICT_CODE[msg["verdict"]]])),
    ]
    return views


def state_index(value: str, states: tuple[str, ...]) -> float:
    """A state as a number for plotting; -1 for a state this monitor does not know."""
    return float(states.index(value)) if value in states else -1.0


def view_state(msg: dict) -> list[tuple[str, object]]:
    text = f"head={msg['head']} base={msg['base']} side={msg.get('side')}"
    if msg.get("safety"):
        text += f" safety={msg['safety']}"
    views = [
        ("statemachine/state", rr.TextLog(text)),
        ("plots/statemachine/head", rr.Scalars([state_index(msg["head"], HEAD_STATES)])),
        ("plots/statemachine/base", rr.Scalars([state_index(msg["base"], BASE_STATES)])),
    ]
    for change in msg.get("transitions", []):
        line = f"{change['loop']}: {change['from']} -> {change['to']} ({change['reason']})"
        views.append(("statemachine/transitions", rr.TextLog(line)))
    return views


def view_depth_array(msg: dict) -> list[tuple[str, object]]:
    return [("kinect/repulsion", rr.BarChart(np.asarray(msg["repulsion"])))]


def view_drive(msg: dict) -> list[tuple[str, object]]:
    return [("plots/cmd/v", rr.Scalars([msg["v"]])), ("plots/cmd/w", rr.Scalars([msg["w"]]))]


VIEWS = {
    "referee/truth": view_truth,
    "state/odometry": view_odometry,
    "kinect/depth": view_depth,
    "airmt/frame": view_ir_frame,
    "preview/ir": view_preview_ir,
    "preview/depth": view_preview_depth,
    "airmt/marker": view_marker,
    "locker/subject": view_subject,
    "decider/verdict": view_verdict,
    "statemachine/state": view_state,
    "kinect/depth_array": view_depth_array,
    "cmd/drive": view_drive,
}
RAW_TOPICS = ("referee/truth",)  # plain MessagePack from the referee, no header or schema
RAW_FRAMES = ("airmt/frame", "kinect/depth")  # about 740 KB a tick: only with --raw
PREVIEWS = ("preview/ir", "preview/depth")


def watched_topics(raw: bool = False) -> list[str]:
    """The keys a monitor subscribes to: every key it draws, with the compressed previews
    (default) or the raw camera frames (--raw) for the cameras. Subscribing key by key,
    not to `**`, is what keeps the frames on the robot's side of a router."""
    skip = PREVIEWS if raw else RAW_FRAMES
    return [t for t in VIEWS if t not in skip]


def decode(topic: str, payload: bytes) -> dict:
    if topic in RAW_TOPICS:
        return msgpack.unpackb(payload, raw=False)
    return codec.decode(payload)


def static_views() -> list[tuple[str, object]]:
    """Logged once: the room's axes (z up, x forward as REP 103)."""
    return [("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)]


def box_corners(center, size, yaw: float) -> np.ndarray:
    """The 4 floor corners (counter-clockwise) of a box of `size` turned by `yaw` about `center`."""
    half = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.asarray(size) / 2.0
    c, s = np.cos(yaw), np.sin(yaw)
    return half @ np.array([[c, s], [-s, c]]) + np.asarray(center)


def circle_points(center, radius: float, n: int = 24) -> np.ndarray:
    angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.asarray(center) + radius * np.column_stack([np.cos(angles), np.sin(angles)])


def closed_strip(points_xy) -> np.ndarray:
    """A floor polygon as a closed 3-D line strip at z = 0."""
    xy = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    xy = np.vstack([xy, xy[:1]])
    return np.column_stack([xy, np.zeros(len(xy))])


def obstacle_outline(obstacle) -> np.ndarray:
    if obstacle.kind == "box":
        return closed_strip(box_corners(obstacle.center, obstacle.size, obstacle.yaw))
    return closed_strip(circle_points(obstacle.center, obstacle.radius))


def room_views(scenario) -> list[tuple[str, object]]:
    """The scenario's walls and obstacles from above, logged once (they do not move)."""
    outlines = [obstacle_outline(o) for o in scenario.obstacles]
    views = [("world/room/walls", rr.LineStrips3D([closed_strip(scenario.room)]))]
    if outlines:
        views.append(("world/room/obstacles", rr.LineStrips3D(outlines, colors=(200, 80, 60))))
    return views


def blueprint() -> rrb.Blueprint:
    """The layout a viewer opens with: room, cameras, the decider's arrays, plots, states."""
    arrays = [rrb.BarChartView(origin=f"decider/{name}", name=name) for name in ARRAYS]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="room from above"),
                rrb.TextLogView(origin="statemachine", name="state machines"),
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin="camera/depth", name="depth"),
                rrb.Spatial2DView(origin="camera/ir", name="IR"),
            ),
            rrb.Vertical(
                rrb.Tabs(*arrays, name="tendency arrays"),
                rrb.TimeSeriesView(origin="plots/decider", name="L, R, verdict"),
                rrb.TimeSeriesView(origin="plots/statemachine", name="states"),
            ),
        ),
        collapse_panels=False,
    )


# ---------------------------------------------------------------- the shell


class Monitor:
    """Turns bus samples into Rerun logs on one recording; counts what it drops."""

    def __init__(
        self, recording: rr.RecordingStream, robot: str = bus.DEFAULT_ROBOT, scenario=None
    ):
        self.recording = recording
        self.robot = robot
        self.lock = threading.Lock()
        self.logged = 0
        self.dropped = 0
        static = static_views() + (room_views(scenario) if scenario is not None else [])
        for path, archetype in static:
            recording.log(path, archetype, static=True)

    def on_sample(self, sample) -> None:
        self.handle(str(sample.key_expr), bytes(sample.payload.to_bytes()))

    def on_status(self, query) -> None:
        """What it logged and dropped so far: an operator (or a test) can tell that the
        messages it sent have been drawn before stopping the monitor. The key sits among
        the services' `<robot>/*/status`, whose readers (referee, launcher) key replies by
        `service`, so the reply names itself too."""
        status = {"service": "monitor", "logged": self.logged, "dropped": self.dropped}
        query.reply(str(query.key_expr), msgpack.packb(status))

    def handle(self, key_expr: str, payload: bytes) -> bool:
        topic = bus.topic_of(key_expr, self.robot)
        view = VIEWS.get(topic)
        if view is None:
            return False
        try:
            msg = decode(topic, payload)
            stamp = stamp_of(topic, msg)
            views = view(msg)
        except (codec.MessageError, KeyError, TypeError, ValueError) as e:
            self.dropped += 1
            log.warning("%s: dropped: %s", key_expr, e)
            return False
        with self.lock:  # set_time and its logs must not interleave with another message's
            if stamp is not None:
                self.recording.set_time(TIMELINE, duration=np.timedelta64(stamp, "ns"))
            for path, archetype in views:
                self.recording.log(path, archetype)
            self.logged += 1
        return True


def rerun_cli() -> str:
    """The rerun binary itself: the `rerun` script of the venv is a Python wrapper that
    would leave the real server running when it is terminated."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        binary = Path(spec.origin).with_name("rerun")
        if binary.exists():
            return str(binary)
    return shutil.which("rerun") or "rerun"


def start_server(bind: str, port: int) -> subprocess.Popen:
    """The rerun CLI's gRPC server, bound where asked (rr.serve_grpc binds every address)."""
    argv = [rerun_cli(), "--serve-grpc", "--bind", bind, "--port", str(port)]
    return subprocess.Popen(argv, stdin=subprocess.DEVNULL)


def wait_port(host: str, port: int, timeout_s: float = 15.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as sock:
            if sock.connect_ex((host, port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"rerun server not listening on {host}:{port}")


def open_sink(args, recording: rr.RecordingStream):
    """Attach the sink; the server process (if any) is returned for the caller to stop."""
    if args.save:
        recording.save(args.save, default_blueprint=blueprint())
        return None
    server = start_server(args.bind, args.port)
    wait_port(args.bind, args.port)
    host = "127.0.0.1" if args.bind in ("0.0.0.0", "::") else args.bind
    recording.connect_grpc(f"rerun+http://{host}:{args.port}/proxy", default_blueprint=blueprint())
    print(f"carmi monitor: viewers connect with `rerun rerun+http://{host}:{args.port}/proxy`")
    return server


def load_room(path: str | None):
    if path is None:
        return None
    from services.referee.scenario import load_scenario

    return load_scenario(path)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, args.log_level.upper(), logging.INFO))
    stop = SignalStop()
    recording = rr.RecordingStream(APP_ID, recording_id=args.recording_id)
    server = open_sink(args, recording)
    try:
        monitor = Monitor(recording, args.robot, load_room(args.scenario))
        with bus.open_session(bus.config_from_args(args)) as session:
            topics = watched_topics(args.raw)
            for topic in topics:
                session.declare_subscriber(bus.key(args.robot, topic), monitor.on_sample)
            session.declare_queryable(f"carmi/{args.robot}/monitor/status", monitor.on_status)
            print(f"carmi monitor: watching carmi/{args.robot}/: {', '.join(topics)}", flush=True)
            stop.wait(args.duration)
        recording.flush(timeout_sec=10.0)
        log.info("logged %d messages, dropped %d", monitor.logged, monitor.dropped)
    finally:
        recording.disconnect()
        if server is not None:
            server.terminate()
            server.wait(10)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="carmi monitor", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
