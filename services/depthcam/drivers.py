"""Depth camera drivers: one small interface, three implementations.

A driver's `read()` gives the next frame {"depth": uint16 mm (rows, cols), "ir": uint16 or
None, "bodies": [kinect.bodies items] or None (the SDK gives none)}, or None when there is
none this time (`finished` says whether there will be more). `describe()`, `status()` and
`close()` complete it. A driver that cannot start raises SourceUnavailable with one line
naming what to install or plug in.

- kinect2: a Kinect v2 through libfreenect2 (pip extra `kinect2`: pylibfreenect2). No bodies:
  libfreenect2 has no skeleton tracking (that is the Windows SDK's).
- openni2: any OpenNI2 camera (pip extra `openni2`: the `openni` binding; libOpenNI2 from
  Debian's libopenni2-0 or a vendor SDK), with NiTE2 users as bodies where NiTE2 is installed.
- replay: recorded frames, a folder of .npz / .npy files or 16-bit PNGs (or one .npy stack),
  so the service runs and is tested without a camera.
"""

from __future__ import annotations

import logging
import sysconfig
import time
from pathlib import Path

import cv2
import numpy as np

from services.common.source import SourceUnavailable
from services.depthcam.logic import (
    body_item,
    chest_mm,
    depth_problem,
    depth_to_mm,
    nite_pixel,
)

log = logging.getLogger("carmi.depthcam")
INSTALL_KINECT2 = (
    "build and install libfreenect2 (github.com/OpenKinect/libfreenect2, not packaged in"
    " Debian), then pip install 'carmi[kinect2]' in carmi's venv"
)
INSTALL_OPENNI2 = "pip install 'carmi[openni2]' in carmi's venv"


class NoFrameTimer:
    """Raises once a live camera gave no frame for `limit_s` (the service then exits 1)."""

    def __init__(self, limit_s: float, clock=time.monotonic):
        self.limit_s, self.clock = float(limit_s), clock
        self.last = clock()

    def frame(self) -> None:
        self.last = self.clock()

    def check(self) -> None:
        if self.clock() - self.last > self.limit_s:
            raise RuntimeError(f"no depth frame for {self.limit_s:g} s")


# ---------------------------------------------------------------- Kinect v2 (libfreenect2)


class Kinect2Driver:
    name = "kinect2"

    def __init__(self, p: dict):
        try:
            import pylibfreenect2 as fn2
        except ImportError as e:
            raise SourceUnavailable(
                f"kinect2: no pylibfreenect2 ({e}): {INSTALL_KINECT2}"
            ) from None
        self.finished, self.p, self.fn2 = False, p, fn2
        self.freenect = fn2.Freenect2()
        if self.freenect.enumerateDevices() == 0:
            raise SourceUnavailable(
                "kinect2: libfreenect2 finds no Kinect v2 on USB (plug it into a USB 3 port;"
                " deploy/udev/99-carmi-cameras.rules lets the carmi user open it)"
            )
        serial = p["kinect2_serial"] or self.freenect.getDeviceSerialNumber(0)
        self.device = self.freenect.openDevice(
            serial, pipeline=self._pipeline(p["kinect2_pipeline"])
        )
        self.listener = fn2.SyncMultiFrameListener(fn2.FrameType.Ir | fn2.FrameType.Depth)
        self.device.setIrAndDepthFrameListener(self.listener)
        self.device.startStreams(rgb=False, depth=True)
        self.serial = serial
        self.timer = NoFrameTimer(p["frame_timeout_s"])

    def _pipeline(self, name: str):
        classes = {
            "cpu": "CpuPacketPipeline",
            "opengl": "OpenGLPacketPipeline",
            "opencl": "OpenCLPacketPipeline",
            "cuda": "CudaPacketPipeline",
        }
        if name not in classes:
            raise SourceUnavailable(f"kinect2_pipeline {name!r}: one of {', '.join(classes)}")
        cls = getattr(self.fn2, classes[name], None)
        if cls is None:
            raise SourceUnavailable(
                f"kinect2: this libfreenect2 was built without the {name} pipeline"
            )
        return cls()

    def read(self):
        if not self.listener.hasNewFrame():
            self.timer.check()
            time.sleep(0.002)
            return None
        frames = self.listener.waitForNewFrame()
        try:
            depth = depth_to_mm(frames["depth"].asarray(np.float32))
            ir = np.clip(frames["ir"].asarray(np.float32), 0, 65535).astype(np.uint16)
        finally:
            self.listener.release(frames)
        self.timer.frame()
        return {"depth": depth, "ir": ir, "bodies": None}

    def describe(self) -> str:
        return f"kinect2 {getattr(self, 'serial', '?')}"

    def status(self) -> dict:
        return {"driver": self.name, "serial": self.serial, "bodies": False}

    def close(self) -> None:
        self.device.stop()
        self.device.close()


# ---------------------------------------------------------------- OpenNI2 (+ NiTE2)


class OpenNI2Driver:
    name = "openni2"

    def __init__(self, p: dict):
        try:
            from openni import openni2
        except ImportError as e:
            raise SourceUnavailable(
                f"openni2: no openni binding ({e}): {INSTALL_OPENNI2}"
            ) from None
        self.finished, self.p, self.openni2 = False, p, openni2
        folders = openni2_folders(p["openni2_redist"], openni2._default_dll_directories)
        try:
            openni2.initialize(folders)
        except Exception as e:
            raise SourceUnavailable(
                f"openni2: libOpenNI2.so not loaded from {', '.join(folders)} ({first_line(e)}):"
                " apt-get install libopenni2-dev, or set openni2_redist to a vendor SDK's Redist"
                " folder"
            ) from None
        try:
            self.device = openni2.Device.open_any()
        except Exception as e:
            openni2.unload()
            raise SourceUnavailable(
                f"openni2: no depth camera ({first_line(e)}): plug it in; deploy/udev/"
                "99-carmi-cameras.rules lets the carmi user open it"
            ) from None
        self.stream = self.device.create_depth_stream()
        self._video_mode(p)
        self.stream.start()
        self.tracker, self.nite2 = self._user_tracker(p)
        self.timer = NoFrameTimer(p["frame_timeout_s"])

    def _video_mode(self, p: dict) -> None:
        if not (p["width"] and p["height"] and p["fps"]):
            return
        c_api = self.openni2.c_api
        mode = c_api.OniVideoMode(
            pixelFormat=c_api.OniPixelFormat.ONI_PIXEL_FORMAT_DEPTH_1_MM,
            resolutionX=int(p["width"]),
            resolutionY=int(p["height"]),
            fps=int(p["fps"]),
        )
        try:
            self.stream.set_video_mode(mode)
        except Exception as e:
            log.warning(
                "depthcam: openni2: no %dx%d at %d fps: %s",
                p["width"],
                p["height"],
                p["fps"],
                first_line(e),
            )

    def _user_tracker(self, p: dict):
        if not p["nite2"]:
            return None, None
        try:
            from openni import nite2

            redist = p["nite2_redist"] or None
            nite2.initialize(redist) if redist else nite2.initialize()
            return nite2.UserTracker(self.device), nite2
        except Exception as e:
            log.warning(
                "depthcam: openni2: no NiTE2 (%s): depth only, no bodies (install NiTE2 and set"
                " nite2_redist to its Redist folder)",
                first_line(e),
            )
            return None, None

    def read(self):
        if self.tracker is None:
            frame = self.stream.read_frame()
            depth, bodies = self._depth_of(frame), None
        else:
            utf = self.tracker.read_frame()
            depth, bodies = self._depth_of(utf.get_depth_frame()), self._bodies(utf.users)
        if depth is None:
            self.timer.check()
            return None
        self.timer.frame()
        return {"depth": depth, "ir": None, "bodies": bodies}

    @staticmethod
    def _depth_of(frame):
        if frame is None or not frame.dataSize:
            return None
        buffer = np.frombuffer(frame.get_buffer_as_uint16(), dtype=np.uint16)
        return buffer.reshape(frame.height, frame.width).copy()

    def _bodies(self, users) -> list[dict]:
        joint, state = self.nite2.JointType, self.nite2.SkeletonState
        bodies = []
        for user in users:
            if user.is_new():
                self.tracker.start_skeleton_tracking(user.id)
            skeleton = user.skeleton
            if skeleton.state != state.NITE_SKELETON_TRACKED:
                continue
            neck = skeleton.joints[joint.NITE_JOINT_NECK]
            torso = skeleton.joints[joint.NITE_JOINT_TORSO]
            chest = chest_mm(xyz(neck.position), xyz(torso.position))
            pixel = nite_pixel(self.tracker.convert_joint_coordinates_to_depth(*chest))
            seen = min(neck.positionConfidence, torso.positionConfidence) >= 0.5
            bodies.append(body_item(user.id, pixel, chest, seen))
        return bodies

    def describe(self) -> str:
        return "openni2 " + ("with NiTE2 bodies" if self.tracker is not None else "depth only")

    def status(self) -> dict:
        return {"driver": self.name, "bodies": self.tracker is not None}

    def close(self) -> None:
        self.stream.stop()
        self.device.close()
        if self.nite2 is not None:
            self.nite2.unload()
        self.openni2.unload()


def openni2_folders(redist: str, defaults) -> list[str]:
    """Where to look for libOpenNI2.so: the config's folder, else the binding's own defaults
    and Debian's multiarch library folder (libopenni2-dev puts it there, where the binding
    does not look)."""
    if redist:
        return [redist]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    debian = [f"/usr/lib/{multiarch}"] if multiarch else []
    return [*defaults, *debian]


def xyz(point) -> tuple[float, float, float]:
    return (point.x, point.y, point.z)


def first_line(error: Exception) -> str:
    lines = str(error).strip().splitlines()
    return lines[0] if lines else type(error).__name__


# ---------------------------------------------------------------- recorded frames

REPLAY_SUFFIXES = (".npz", ".npy", ".png")


def replay_files(path: Path) -> list[Path]:
    """The frames of a recording: the folder's .npz/.npy/.png files in name order, or one file."""
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise SourceUnavailable(f"replay: no such file or folder {path} (set replay_path)")
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in REPLAY_SUFFIXES)
    if not files:
        raise SourceUnavailable(f"replay: {path} holds no {'/'.join(REPLAY_SUFFIXES)} frames")
    return files


def load_frames(path: Path) -> list[dict]:
    """The frames in one file: a .npz (depth, optional ir and bodies), a .npy (one depth image,
    or a stack of them), a 16-bit PNG. Raises ValueError naming the file and field."""
    suffix = path.suffix.lower()
    if suffix == ".png":
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ValueError(f"{path}: not a readable PNG")
        return [checked(path, {"depth": image, "ir": None, "bodies": None})]
    if suffix == ".npy":
        stack = np.load(path, allow_pickle=False)
        images = stack if stack.ndim == 3 else [stack]
        return [checked(path, {"depth": d, "ir": None, "bodies": None}) for d in images]
    with np.load(path, allow_pickle=False) as z:
        if "depth" not in z:
            raise ValueError(f"{path}: field depth: missing")
        frame = {"depth": z["depth"], "ir": z["ir"] if "ir" in z else None, "bodies": None}
        if "bodies" in z:
            frame["bodies"] = bodies_from_rows(path, z["bodies"])
    return [checked(path, frame)]


def bodies_from_rows(path: Path, rows: np.ndarray) -> list[dict]:
    """A recording's bodies, one row [id, u, v, x_m, y_m, z_m, tracked 1/0] each."""
    rows = np.asarray(rows, dtype=float)
    if rows.ndim != 2 or rows.shape[1] != 7 or not np.isfinite(rows).all():
        raise ValueError(f"{path}: field bodies: expected finite rows of 7, got {rows.shape}")
    return [body_item(int(r[0]), r[1:3], r[3:6] * 1000.0, bool(r[6])) for r in rows]


def checked(path: Path, frame: dict) -> dict:
    problem = depth_problem(frame["depth"])
    if problem:
        raise ValueError(f"{path}: field {problem}")
    return frame


class ReplayDriver:
    """Recorded frames at `replay_fps` (0 = as fast as they load), once or in a loop."""

    name = "replay"

    def __init__(self, p: dict, clock=time.monotonic, sleep=time.sleep):
        if not p["replay_path"]:
            raise SourceUnavailable("replay: set replay_path (a folder of frames, or one file)")
        self.path = Path(p["replay_path"])
        self.files = replay_files(self.path)
        try:
            load_frames(self.files[0])  # a recording that cannot start is refused at once
        except (ValueError, OSError) as e:
            raise SourceUnavailable(f"replay: {e}") from None
        self.p, self.clock, self.sleep = p, clock, sleep
        self.fps, self.loop = float(p["replay_fps"]), bool(p["loop"])
        self.finished, self.loops, self.dropped = False, 0, 0
        self._queue: list[dict] = []
        self._next_file, self._index, self._start = 0, 0, clock()

    def read(self):
        frame = self._next_frame()
        if frame is None:
            return None
        if self.fps > 0:
            wait = self._start + self._index / self.fps - self.clock()
            if wait > 0:
                self.sleep(wait)
        self._index += 1
        return frame

    def _next_frame(self):
        while not self._queue:
            if self._next_file == len(self.files):
                if not self.loop:
                    self.finished = True
                    return None
                self._next_file, self._index, self._start = 0, 0, self.clock()
                self.loops += 1
            path = self.files[self._next_file]
            self._next_file += 1
            try:
                self._queue = load_frames(path)
            except (ValueError, OSError) as e:  # a corrupted frame is dropped, never half-used
                self.dropped += 1
                log.warning("depthcam: replay: dropped %s", e)
        return self._queue.pop(0)

    def describe(self) -> str:
        return f"replay {self.path} ({len(self.files)} files)"

    def status(self) -> dict:
        return {"driver": self.name, "loops": self.loops, "dropped": self.dropped}

    def close(self) -> None:
        self._queue = []


DRIVERS = {"kinect2": Kinect2Driver, "openni2": OpenNI2Driver, "replay": ReplayDriver}


def make_driver(p: dict):
    driver = DRIVERS.get(p["driver"])
    if driver is None:
        raise SourceUnavailable(f"driver {p['driver']!r}: one of {', '.join(DRIVERS)}")
    return driver(p)
