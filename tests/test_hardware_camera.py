"""Camera backends: file (video and image folder), V4L2 logic, mock and faults."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from edge.errors import HardwareError, InputDataError
from edge.hardware.base import Camera, CameraInfo, Frame
from edge.hardware.camera_file import FileCamera
from edge.hardware.camera_mock import FaultyCamera, MockCamera
from edge.hardware.camera_v4l2 import DropCounter, V4L2Camera
from edge.hardware.clock import ManualClock

pytestmark = pytest.mark.device


def _jpeg(seq, w=64, h=48):
    img = MockCamera(width=w, height=h).image(seq)
    ok, buf = cv2.imencode(".jpg", img[..., ::-1])
    return buf.tobytes()


def test_folder_with_timestamps_keeps_jpeg_bytes_and_times(tmp_path):
    times = [0.0, 0.031, 0.070, 0.101]
    for i in range(4):
        (tmp_path / f"{i + 1:05d}.jpg").write_bytes(_jpeg(i))
    (tmp_path / "timestamps.csv").write_text(
        "filename,t_ms\n" + "".join(f"{i + 1:05d}.jpg,{1000 + t * 1000}\n" for i, t in enumerate(times)))
    clock = ManualClock(start=50.0)
    with FileCamera(tmp_path, clock=clock, pace=True) as cam:
        frames = [cam.read() for _ in range(5)]
    assert frames[-1] is None
    assert [f.t_mono for f in frames[:4]] == pytest.approx([50.0 + t for t in times])
    assert frames[2].jpeg == (tmp_path / "00003.jpg").read_bytes()
    assert clock.monotonic() == pytest.approx(50.101)  # paced: the clock followed the frames
    assert frames[1].t_wall - frames[1].t_mono == pytest.approx(clock.wall_offset)


def test_folder_timestamps_must_cover_every_image(tmp_path):
    for i in range(2):
        (tmp_path / f"{i:05d}.jpg").write_bytes(_jpeg(i))
    (tmp_path / "timestamps.csv").write_text("filename,t\n00000.jpg,0.0\n")
    with pytest.raises(InputDataError, match="00001.jpg"):
        FileCamera(tmp_path).open()


@pytest.mark.parametrize("fourcc, suffix", [("MJPG", ".avi"), ("mp4v", ".mp4")])
def test_video_file_frames_and_times(tmp_path, fourcc, suffix):
    path = tmp_path / f"walk{suffix}"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 25.0, (64, 48))
    if not writer.isOpened():
        pytest.skip(f"this OpenCV cannot write {fourcc}")
    for i in range(10):
        writer.write(MockCamera(width=64, height=48).image(i)[..., ::-1].copy())
    writer.release()
    clock = ManualClock(start=10.0)
    cam = FileCamera(path, clock=clock, pace=False)
    info = cam.open()
    assert (info.width, info.height, info.fps) == (64, 48, 25.0)
    frames = []
    while (f := cam.read()) is not None:
        frames.append(f)
    cam.close()
    assert len(frames) == 10
    assert np.diff([f.t_mono for f in frames]) == pytest.approx(np.full(9, 0.04), abs=1e-6)
    if fourcc == "MJPG":  # JPEG packets pass through undecoded
        assert all(f.jpeg is not None and f.jpeg[:2] == b"\xff\xd8" for f in frames)
    else:
        assert all(f.image is not None for f in frames)
    ref = MockCamera(width=64, height=48).image(3)
    assert np.abs(frames[3].rgb().astype(int) - ref.astype(int))[4:-4, 4:-4, 1].mean() < 8


def test_missing_source_names_it(tmp_path):
    with pytest.raises(HardwareError, match="nothing-here"):
        FileCamera(tmp_path / "nothing-here").open()


class FakeCapture:
    """Stands in for cv2.VideoCapture on a V4L2 device: MJPG buffers with kernel timestamps."""

    def __init__(self, frames, opened=True):
        self.frames, self.opened, self.props, self.pos = list(frames), opened, {}, 0.0

    def isOpened(self):
        return self.opened

    def set(self, prop, value):
        self.props[prop] = value
        return True

    def get(self, prop):
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.pos
        return {cv2.CAP_PROP_FRAME_WIDTH: 64, cv2.CAP_PROP_FRAME_HEIGHT: 48, cv2.CAP_PROP_FPS: 30.0}.get(prop, 0)

    def read(self):
        if not self.frames:
            return False, None
        t, data = self.frames.pop(0)
        self.pos = t * 1000.0
        return True, np.frombuffer(data, np.uint8).reshape(1, -1)

    def release(self):
        self.opened = False


def test_v4l2_keeps_jpeg_uses_kernel_times_counts_drops():
    clock = ManualClock(start=100.0)
    period = 1 / 30
    times = [100.0 + k * period for k in (0, 1, 2, 5, 6, 10)]  # 2 + 3 frames lost
    cap = FakeCapture([(t, _jpeg(i)) for i, t in enumerate(times)])
    cam = V4L2Camera("/dev/video0", 64, 48, 30, clock=clock, capture_factory=lambda dev, api: cap)
    info = cam.open()
    assert cap.props[cv2.CAP_PROP_BUFFERSIZE] == 2 and cap.props[cv2.CAP_PROP_CONVERT_RGB] == 0
    assert info.backend == "v4l2"
    frames = [cam.read() for _ in times]
    assert [f.t_mono for f in frames] == pytest.approx(times)
    assert all(f.jpeg is not None and f.image is None for f in frames)
    assert cam.dropped == 5 and [f.seq for f in frames] == [0, 1, 2, 5, 6, 10]
    assert cam.timestamps == "kernel"
    with pytest.raises(HardwareError, match="/dev/video0.*no frame"):
        cam.read()
    cam.close()


def test_v4l2_falls_back_to_host_times_when_kernel_times_are_off():
    clock = ManualClock(start=100.0)
    cap = FakeCapture([(0.0, _jpeg(0)), (0.033, _jpeg(1))])
    cam = V4L2Camera(0, clock=clock, capture_factory=lambda dev, api: cap)
    cam.open()
    assert cam.read().t_mono == 100.0 and cam.timestamps == "host"


def test_v4l2_open_failure_is_clear():
    cam = V4L2Camera("/dev/video7", capture_factory=lambda dev, api: FakeCapture([], opened=False))
    with pytest.raises(HardwareError, match="/dev/video7.*group video"):
        cam.open()


def test_drop_counter():
    d = DropCounter(10.0)
    for t in (0.0, 0.1, 0.2, 0.45, 0.5, 0.9):
        d.observe(t)
    assert d.dropped == 1 + 3


def test_mock_camera_advances_manual_clock_and_faults():
    clock = ManualClock(start=0.0)
    cam = FaultyCamera(MockCamera(frames=20, fps=10, clock=clock), stall_after=5, stall_s=3.0,
                       vanish_after=12, drop_every=4)
    cam.open()
    frames = []
    with pytest.raises(HardwareError, match="no frame"):
        while True:
            frames.append(cam.read())
    t = [f.t_mono for f in frames]
    assert all(b > a for a, b in zip(t, t[1:], strict=False))
    assert max(np.diff(t)) >= 3.0
    assert cam.dropped == 3
    seqs = [int.from_bytes(f.image[0, :8, 0].tobytes(), "little") for f in frames]
    assert seqs == [f.seq for f in frames]


def test_v4l2_missing_device_path_is_clear(tmp_path):
    with pytest.raises(HardwareError, match="edge-camera.*does not exist"):
        V4L2Camera(str(tmp_path / "edge-camera")).open()


class _FakeRequest:
    def __init__(self, img, ts):
        self.img, self.ts, self.released = img, ts, False

    def make_array(self, name):
        assert name == "main"
        return self.img

    def get_metadata(self):
        return {"SensorTimestamp": self.ts}

    def release(self):
        self.released = True


def _fake_picamera2(times_s):
    import types

    class Picamera2:
        def __init__(self, index):
            self.index, self.queue, self.config = index, list(times_s), None

        def create_video_configuration(self, main, controls, buffer_count):
            return {"main": main, "controls": controls, "buffer_count": buffer_count}

        def configure(self, config):
            self.config = config

        def start(self):
            pass

        def capture_request(self):
            t = self.queue.pop(0)
            w, h = self.config["main"]["size"]
            bgr = np.zeros((h, w, 3), np.uint8)
            bgr[..., 0] = 200  # blue, as libcamera's "RGB888" lays it out
            return _FakeRequest(bgr, int(t * 1e9))

        def stop(self):
            pass

        def close(self):
            pass

    return types.SimpleNamespace(Picamera2=Picamera2)


def test_picamera2_backend_logic(monkeypatch):
    import sys
    import time as _time

    from edge.hardware.camera_picamera2 import Picamera2Camera
    from edge.hardware.clock import SystemClock

    now = _time.clock_gettime(_time.CLOCK_MONOTONIC)
    times = [now + k / 30 for k in (0, 1, 2, 4)]
    monkeypatch.setitem(sys.modules, "picamera2", _fake_picamera2(times))
    cam = Picamera2Camera(0, 64, 48, 30, clock=SystemClock())
    info = cam.open()
    assert info.backend == "picamera2"
    frames = [cam.read() for _ in times]
    assert [f.t_mono for f in frames] == pytest.approx(times, abs=1e-6)
    assert frames[0].image[0, 0].tolist() == [0, 0, 200]  # channels reversed to RGB
    assert cam.dropped == 1
    cam.close()


def test_picamera2_missing_says_how_to_install(monkeypatch):
    import sys

    from edge.hardware.camera_picamera2 import Picamera2Camera

    monkeypatch.setitem(sys.modules, "picamera2", None)
    with pytest.raises(HardwareError, match="apt install python3-picamera2"):
        Picamera2Camera().open()


class _ListCamera(Camera):
    def __init__(self, n, fail_at=None):
        self.n, self.fail_at, self.i, self.closed = n, fail_at, 0, False

    def open(self):
        return CameraInfo(8, 8, 30.0, "list")

    def read(self):
        if self.fail_at is not None and self.i == self.fail_at:
            raise HardwareError("camera 'list' delivered no frame")
        if self.i >= self.n:
            return None
        self.i += 1
        return Frame(self.i - 1, float(self.i), 1e9 + self.i, image=np.zeros((8, 8, 3), np.uint8))

    def close(self):
        self.closed = True


def _wait(cond, timeout=10.0):
    import time

    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.005)  # waiting for the reader thread, not timing it
    assert cond()


def test_threaded_camera_delivers_in_order_then_ends():
    from edge.hardware.camera_thread import ThreadedCamera

    cam = ThreadedCamera(_ListCamera(200), max_queue=300)
    cam.open()
    seqs = []
    while (f := cam.read()) is not None:
        seqs.append(f.seq)
    assert seqs == list(range(200)) and cam.read() is None and cam.dropped == 0
    cam.close()
    assert cam.camera.closed


def test_threaded_camera_full_queue_discards_oldest_and_counts():
    from edge.hardware.camera_thread import ThreadedCamera

    cam = ThreadedCamera(_ListCamera(100), max_queue=10)
    cam.open()
    _wait(lambda: cam.dropped == 90)  # nobody read while 100 frames came
    seqs = []
    while (f := cam.read()) is not None:
        seqs.append(f.seq)
    assert seqs == list(range(90, 100))
    cam.close()


def test_threaded_camera_raises_after_queued_frames():
    from edge.hardware.camera_thread import ThreadedCamera

    cam = ThreadedCamera(_ListCamera(100, fail_at=5), max_queue=50)
    cam.open()
    got = [cam.read().seq for _ in range(5)]
    with pytest.raises(HardwareError, match="no frame"):
        cam.read()
    assert got == [0, 1, 2, 3, 4]
    cam.close()


class _Hangs(_ListCamera):
    """Delivers ``n`` frames, then hangs inside read (a driver that never returns)."""

    def __init__(self, n, clock):
        super().__init__(n)
        self.clock, self.release = clock, __import__("threading").Event()

    def read(self):
        if self.i >= self.n:
            self.clock.advance(10.0)  # time passes while the driver hangs
            self.release.wait(timeout=10)  # bounded, so a failing test ends
            return None
        return super().read()


def test_threaded_camera_stalled_driver_is_a_clear_error():
    from edge.hardware.camera_thread import ThreadedCamera

    clock = ManualClock()
    inner = _Hangs(3, clock)
    cam = ThreadedCamera(inner, timeout_s=3.0, clock=clock, name="camera '/dev/video0'")
    cam.open()
    assert [cam.read().seq for _ in range(3)] == [0, 1, 2]
    with pytest.raises(HardwareError, match=r"camera '/dev/video0' delivered no frame for 1\d\.\d s"):
        cam.read()
    inner.release.set()
    cam.close()
