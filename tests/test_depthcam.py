"""The depth camera source: depth in uint16 mm, bodies, recorded frames, and a missing SDK or
camera named in one line with exit 2."""

import subprocess
import sys

import cv2
import numpy as np
import pytest

from services.common import bus
from services.common.launch import free_ports
from services.common.params import load_params
from services.common.source import SourceUnavailable
from services.depthcam import drivers as D
from services.depthcam import logic as L
from tests.busutil import Collector, wait_until


def test_depth_to_mm_marks_no_return_as_zero():
    got = L.depth_to_mm(np.array([[1234.4, 1234.6, np.nan], [-1.0, np.inf, 70000.0]]))
    assert got.dtype == np.uint16
    assert got.tolist() == [[1234, 1235, 0], [0, 0, 0]]
    same = np.array([[5, 6]], dtype=np.uint16)
    assert L.depth_to_mm(same) is not None and L.depth_to_mm(same).tolist() == [[5, 6]]


def test_depth_problem_names_the_field():
    assert L.depth_problem(np.zeros((4, 5), np.uint16)) is None
    assert "dtype float32" in L.depth_problem(np.zeros((4, 5), np.float32))
    assert "shape (4,)" in L.depth_problem(np.zeros(4, np.uint16))
    assert "not an array" in L.depth_problem(None)


def test_nite_chest_pixel_and_state():
    chest = L.chest_mm([100.0, 400.0, 2000.0], [100.0, 0.0, 2100.0])
    assert chest.tolist() == [100.0, 200.0, 2050.0]
    body = L.body_item(3, L.nite_pixel((255.0, 100.0)), chest, tracked=False)
    assert body == {
        "id": 3,
        "pixel": [255.5, 100.5],
        "position": [0.1, 0.2, 2.05],
        "chest_state": "inferred",
    }


def test_bodies_left_to_right_at_most_six_nearest_kept():
    bodies = [L.body_item(i, (500 - 50 * i, 200), (0, 0, 1000 + 100 * i), True) for i in range(8)]
    got = L.order_bodies(bodies)
    assert [b["id"] for b in got] == [5, 4, 3, 2, 1, 0]


def test_logic_publishes_bodies_only_when_the_driver_gives_them_and_mirrors():
    depth = np.arange(6, dtype=np.uint16).reshape(2, 3)
    logic = L.Logic()
    assert set(logic.step({"frame": {"depth": depth, "bodies": None}}, 0.0)) == {"kinect/depth"}
    body = L.body_item(1, (0.5, 1.0), (200.0, 0.0, 1000.0), True)
    mirrored = L.Logic({"mirror": True}).step({"frame": {"depth": depth, "bodies": [body]}}, 0.0)
    assert mirrored["kinect/depth"]["image"].tolist() == [[2, 1, 0], [5, 4, 3]]
    assert mirrored["kinect/bodies"]["bodies"][0]["pixel"] == [2.5, 1.0]
    assert mirrored["kinect/bodies"]["bodies"][0]["position"] == [-0.2, 0.0, 1.0]
    assert logic.step({"frame": {"depth": depth.astype(float)}}, 0.0) == {}
    assert logic.dropped == 1


def replay_params(path, **kw):
    return {**load_params("depthcam"), "driver": "replay", "replay_path": str(path), **kw}


def frames(n: int) -> list[np.ndarray]:
    return [np.full((424, 512), 1000 + 10 * i, dtype=np.uint16) for i in range(n)]


def test_replay_reads_npz_npy_and_png_in_name_order(tmp_path):
    a, b, c, d = frames(4)
    rows = np.array([[7, 256.0, 200.0, 0.1, 0.2, 2.0, 1]])
    np.savez(tmp_path / "000.npz", depth=a, ir=a, bodies=rows)
    np.save(tmp_path / "001.npy", np.stack([b, c]))
    assert cv2.imwrite(str(tmp_path / "002.png"), d)
    (tmp_path / "notes.txt").write_text("not a frame")
    driver = D.ReplayDriver(replay_params(tmp_path, replay_fps=0))
    got = [driver.read() for _ in range(4)]
    assert [int(f["depth"][0, 0]) for f in got] == [1000, 1010, 1020, 1030]
    assert got[0]["bodies"] == [L.body_item(7, (256.0, 200.0), (100.0, 200.0, 2000.0), True)]
    assert got[3]["depth"].dtype == np.uint16  # the PNG's 16 bits kept
    assert driver.read() is None and driver.finished


def test_replay_paces_and_loops(tmp_path):
    np.save(tmp_path / "stack.npy", np.stack(frames(3)))
    now, slept = [0.0], []

    def sleep(s):
        slept.append(s)
        now[0] += s

    driver = D.ReplayDriver(
        replay_params(tmp_path / "stack.npy", replay_fps=10, loop=True),
        clock=lambda: now[0],
        sleep=sleep,
    )
    got = [int(driver.read()["depth"][0, 0]) for _ in range(5)]
    assert got == [1000, 1010, 1020, 1000, 1010] and driver.loops == 1
    assert sum(slept) == pytest.approx(0.2 + 0.1)  # 3 frames at 10/s, then 2 of the next loop


def test_replay_refuses_a_bad_recording_and_drops_a_bad_frame(tmp_path):
    with pytest.raises(SourceUnavailable, match="holds no"):
        D.ReplayDriver(replay_params(tmp_path))
    np.save(tmp_path / "0.npy", np.zeros((4, 4), np.float32))
    with pytest.raises(SourceUnavailable, match=r"0\.npy: field depth: dtype float32"):
        D.ReplayDriver(replay_params(tmp_path))
    np.save(tmp_path / "0.npy", frames(1)[0])
    np.savez(tmp_path / "1.npz", ir=frames(1)[0])  # no depth
    np.save(tmp_path / "2.npy", frames(2)[1])
    driver = D.ReplayDriver(replay_params(tmp_path, replay_fps=0))
    got = [driver.read() for _ in range(2)]
    assert [int(f["depth"][0, 0]) for f in got] == [1000, 1010] and driver.dropped == 1


def test_openni2_looks_in_debians_folder_too():
    folders = D.openni2_folders("", ["/usr/lib"])
    assert folders[0] == "/usr/lib" and len(folders) in (1, 2)
    assert D.openni2_folders("/opt/sdk/Redist", ["/usr/lib"]) == ["/opt/sdk/Redist"]


def test_an_unknown_driver_is_refused():
    with pytest.raises(SourceUnavailable, match="one of kinect2, openni2, replay"):
        D.make_driver({**load_params("depthcam"), "driver": "kinect9"})


def run_depthcam(*args, timeout=60) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "services.depthcam", *args]
    argv += ["--cfg", "listen/endpoints:[]", "--cfg", "connect/endpoints:[]"]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


def sdk_missing(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return True
    return False


@pytest.mark.parametrize("driver", ["kinect2", "openni2"])
def test_no_sdk_or_no_camera_is_one_line_and_exit_2(driver):
    done = run_depthcam("--driver", driver)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1, lines
    if driver == "kinect2" and sdk_missing("pylibfreenect2"):
        assert "no pylibfreenect2" in lines[0] and "carmi[kinect2]" in lines[0]
    elif driver == "openni2" and sdk_missing("openni"):
        assert "no openni binding" in lines[0] and "carmi[openni2]" in lines[0]
    else:  # the binding is there (this machine has no camera): it says what is missing
        assert "no depth camera" in lines[0] or "not loaded" in lines[0] or "finds no" in lines[0]


def test_a_missing_recording_is_exit_2(tmp_path):
    done = run_depthcam("--replay", str(tmp_path / "none"))
    assert done.returncode == 2 and "no such file or folder" in done.stderr


def test_recorded_frames_through_the_depthcam_process(tmp_path):
    recorded = frames(5)
    for i, f in enumerate(recorded):
        np.save(tmp_path / f"{i:03d}.npy", f)
    (port,) = free_ports(1)
    argv = [sys.executable, "-m", "services.depthcam", "--replay", str(tmp_path)]
    config = tmp_path / "depthcam.toml"
    config.write_text("[params]\nloop = true\nreplay_fps = 20\n")
    argv += ["--config", str(config), "--listen", f"tcp/127.0.0.1:{port}"]
    argv += ["--cfg", "connect/endpoints:[]"]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
    try:
        with bus.open_session(
            connect=[f"tcp/127.0.0.1:{port}"], cfg=["listen/endpoints:[]"]
        ) as session:
            depth = Collector(session, bus.key("carmi", "kinect/depth"), "kinect.depth")
            seen = set()

            def collect() -> bool:
                while not depth.items.empty():
                    seen.add(int(depth.get()["image"][0, 0]))
                return len(seen) == 5

            assert wait_until(collect, timeout=30.0), seen
            depth.close()
        assert seen == {int(f[0, 0]) for f in recorded}
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, err
