"""Frame sources: the real Pi frames (folder with capture times in the names) and their IMU attitude
matched at capture time; a video file written and read back at its own rate; corrupt frames."""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import padpose
from padpose import _core
from padpose.mavlink import History
from padpose.sources import FolderSource, VideoSource, capture_time_from_name, open_source

# on the wall clock: `make test` runs these alone, after the tests that run in parallel
pytestmark = pytest.mark.realtime

PICAM = Path(os.environ.get("PADPOSE_DATA") or Path(__file__).resolve().parents[1] / ".." / "shared" / "data") / "helipad-picam"


@pytest.fixture(scope="module")
def picam():
    if not (PICAM / "eulang.txt").exists():
        pytest.skip(f"real Pi frames not present at {PICAM} (see ../shared/data/README.md)")
    return PICAM


def test_picam_folder_times_and_attitude_at_capture(picam):
    src = FolderSource(picam, fast=True)
    assert src.stamped and len(src.files) == 180
    frames = []
    for f in src:
        frames.append((f.index, f.t_capture, f.name, f.image.shape))
        if len(frames) == 3:
            break
    assert frames[1][1] == pytest.approx(1594965131.785864, abs=1e-6)
    assert frames[1][2] == "image0001_1594965131.785864.jpg"
    assert frames[0][3] == (480, 640, 3)
    # The frame rate from the name times: 180 frames over their span.
    assert 7.0 < src.fps < 9.0
    # IMU rows (unix_time, yaw, pitch, roll) into the loop's history (roll, pitch, yaw columns).
    rows = np.loadtxt(picam / "eulang.txt", delimiter=",")
    hist = History(maxlen=len(rows), angle_cols=(0, 1, 2))
    for t, yaw, pitch, roll in rows:
        hist.add(float(t), (roll, pitch, yaw))
    v = hist.at(frames[1][1])
    # By hand from the two rows around 1594965131.785864 (.77356219 and .78608155), weight 0.982632:
    assert v[2] == pytest.approx(0.417063141, abs=1e-8)    # yaw
    assert v[1] == pytest.approx(-0.334734098, abs=1e-8)   # pitch
    assert v[0] == pytest.approx(-0.002037024, abs=1e-8)   # roll
    # Not the latest sample before it: the nearest earlier row is 12 ms away and differs by 5e-3 rad.
    assert abs(v[2] - 0.41208445) > 4e-3
    # Outside the history: nothing (the loop then sends nothing).
    assert hist.at(rows[0, 0] - 1.0) is None
    assert hist.at(rows[-1, 0] + 1.0, max_hold_s=0.1) is None


def test_yaw_interpolates_across_pi():
    h = History(angle_cols=(0,))
    h.add(0.0, (np.pi - 0.1,))
    h.add(0.2, (-np.pi + 0.1,))
    assert abs(abs(h.at(0.1)[0]) - np.pi) < 1e-9  # through +-pi, not through 0


def test_capture_time_from_name():
    assert capture_time_from_name("image0001_1594965131.785864.jpg") == pytest.approx(1594965131.785864)
    assert capture_time_from_name("frame0001.jpg") is None


def _write_clip(path, n=10, fps=20.0):
    w = _core.VideoWriter(str(path), fps, 64, 48, "MJPG")
    for i in range(n):
        img = np.zeros((48, 64, 3), np.uint8)
        img[:, :, 1] = 20 * i
        w.write(img)
    w.release()


def test_video_file_plays_at_its_rate(tmp_path):
    clip = tmp_path / "clip.avi"
    _write_clip(clip)
    src = open_source(str(clip), start_time=1000.0)
    assert isinstance(src, VideoSource) and src.kind == "file" and src.fps == pytest.approx(20.0)
    t = time.monotonic()
    got = [(f.index, f.t_capture, int(f.image[10, 10, 1])) for f in src]
    wall = time.monotonic() - t
    assert [g[0] for g in got] == list(range(10))
    assert [g[1] for g in got] == pytest.approx([1000.0 + i / 20.0 for i in range(10)], abs=1e-6)
    assert all(abs(g[2] - 20 * i) <= 4 for i, g in enumerate(got))
    assert wall >= 0.44  # 9 frame intervals of 50 ms, as a camera would deliver them
    t = time.monotonic()
    assert len(list(open_source(str(clip), fast=True))) == 10
    assert time.monotonic() - t < 0.4


def test_folder_counts_and_skips_corrupt_frames(tmp_path):
    img = np.full((40, 60, 3), 128, np.uint8)
    for i in range(6):
        p = tmp_path / f"f{i:02d}.png"
        if i in (2, 4):
            p.write_bytes(b"\x89PNG broken")
        else:
            padpose.imwrite(str(p), img)
    bad = []
    src = FolderSource(tmp_path, fps=25.0, fast=True, start_time=50.0, on_bad_frame=lambda *a: bad.append(a))
    got = [(f.index, f.t_capture) for f in src]
    assert [g[0] for g in got] == [0, 1, 3, 5]
    assert got[2][1] == pytest.approx(50.0 + 3 / 25.0)
    assert src.stats.corrupt == 2 and src.stats.frames == 4
    assert [b[0] for b in bad] == [2, 4]


def test_a_paced_folder_drops_what_a_slow_reader_missed_as_a_camera_does(tmp_path):
    """A reader that takes 0.2 s a frame of a 50 fps folder: at most QUEUE_FRAMES frames wait for it, the older
    ones are dropped and reported with how late they were; the last frame always comes."""
    from padpose.sources import QUEUE_FRAMES

    img = np.full((8, 8, 3), 128, np.uint8)
    for i in range(30):
        padpose.imwrite(str(tmp_path / f"f{i:02d}.png"), img)
    dropped = []
    src = FolderSource(tmp_path, fps=50.0, start_time=100.0)
    src.on_dropped = lambda *a: dropped.append(a)
    got = []
    for f in src:
        got.append(f.index)
        time.sleep(0.2)
    assert got[0] == 0 and got[-1] == 29 and got == sorted(got)
    assert 2 <= len(got) <= 6  # 30 frames in 0.6 s, read one per 0.2 s (fewer on a loaded machine)
    assert all(b - a > QUEUE_FRAMES for a, b in zip(got[:-2], got[1:-1]))  # each read skipped a full queue
    assert sorted(got + [d[0] for d in dropped]) == list(range(30))
    assert src.stats.missing == len(dropped) and src.stats.frames == len(got)
    assert all(late > 0 and t == pytest.approx(100.0 + i / 50.0) and name == f"f{i:02d}.png"
               for i, name, t, late in dropped)
    fast = FolderSource(tmp_path, fps=50.0, fast=True)
    assert [f.index for f in fast] == list(range(30)) and fast.stats.missing == 0


def test_a_folder_started_after_its_start_time_drops_the_frames_already_past(tmp_path):
    img = np.full((8, 8, 3), 128, np.uint8)
    for i in range(20):
        padpose.imwrite(str(tmp_path / f"f{i:02d}.png"), img)
    src = FolderSource(tmp_path, fps=10.0, start_time=time.time() - 1.0)  # frame 0 was due a second ago
    dropped = []
    src.on_dropped = lambda *a: dropped.append(a[0])
    got = [f.index for f in src]
    assert got[0] == 0 and set(range(1, 7)) <= set(dropped) and got[-1] == 19  # 1-6: 3 frames behind were due
    assert sorted(got + dropped) == list(range(20))


def test_bad_sources_raise_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        open_source(str(tmp_path / "missing.mp4"))
    with pytest.raises(ValueError, match="holds no images"):
        FolderSource(tmp_path)
    try:
        import picamera2  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="picamera2"):
            open_source("picam")


# ----------------------------------------------------------------------------- GStreamer, V4L2, picamera2
def _gstreamer_or_skip():
    try:
        r = _core.VideoReader("videotestsrc num-buffers=1 ! videoconvert ! appsink")
    except ValueError as exc:
        pytest.skip(f"OpenCV here cannot run a GStreamer pipeline (Debian's libopencv-videoio links GStreamer; "
                    f"videotestsrc needs `apt install gstreamer1.0-plugins-base`): {exc}")
    r.release()


def test_gstreamer_test_pattern_at_its_rate():
    """videotestsrc through the core's cv::VideoCapture: 30 solid-red frames at 30 Hz, stamped at capture
    on the Unix clock, delivered at the pipeline's rate (appsink syncs to the clock)."""
    _gstreamer_or_skip()
    src = open_source("videotestsrc pattern=red num-buffers=30 ! video/x-raw,width=160,height=120,framerate=30/1 "
                      "! videoconvert ! appsink")
    assert src.kind == "gstreamer" and src.fps == pytest.approx(30.0)
    t_open = time.time()
    frames = list(src)
    src.close()
    assert [f.index for f in frames] == list(range(30))
    assert frames[0].image.shape == (120, 160, 3)
    assert all(np.abs(f.image.reshape(-1, 3).mean(axis=0) - (0, 0, 255)).max() < 2 for f in frames)  # BGR red
    dt = np.diff([f.t_capture for f in frames])
    assert abs(frames[0].t_capture - t_open) < 0.5
    assert np.median(dt) == pytest.approx(1 / 30, abs=0.006) and dt.min() > 0


def test_gstreamer_decodes_a_rendered_video(tmp_path):
    """A rendered descent written as MJPG .avi, read back through `filesrc ! decodebin ! videoconvert !
    appsink`: every frame, the same pixels as the file reader gives, and the pad's position on them
    against the simulator's truth."""
    _gstreamer_or_skip()
    from padpose.pipeline import estimate_frame
    from padpose.sim import render

    cam = padpose.camera_preset("rpi_v2_640x480").scaled(0.5)
    pad = padpose.pad_preset("paper")
    a = np.radians(10.0)  # looking down, tilted 10 degrees about the camera's x (a frontal pad is ambiguous)
    R = np.diag([1.0, -1.0, -1.0]) @ np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    truths = []
    clip = tmp_path / "descent.avi"
    w = _core.VideoWriter(str(clip), 10.0, cam.width, cam.height, "MJPG")
    for i in range(5):
        pos = np.array([0.2 - 0.05 * i, -0.1, 6.0 - 0.4 * i])
        img, truth = render.render_frame(cam, pad, R, pos, supersample=2, seed=i, noise_sigma=1.0)  # area-sampled
        w.write(img)
        truths.append((pos, truth))
    w.release()
    src = open_source(f"filesrc location={clip} ! decodebin ! videoconvert ! appsink")
    assert src.kind == "gstreamer"
    got = list(src)
    src.close()
    ref = list(open_source(str(clip), fast=True))
    assert len(got) == len(ref) == 5
    for g, r, (pos, truth) in zip(got, ref, truths):
        diff = np.abs(g.image.astype(int) - r.image.astype(int))
        # the same JPEG decoded by GStreamer (I420, then videoconvert) and by OpenCV: chroma rounding only
        assert diff.mean() < 3.0, diff.mean()
        res = estimate_frame(g.image, truth["bbox"], cam, pad)
        assert res.found, res.reason
        # the pad in the camera frame (what the loop sends; without an attitude prior the camera's position
        # in the pad frame carries PnP's tilt uncertainty, several % at 6 m)
        t_true = np.asarray(truth["t_cam_pad"], float)
        assert np.linalg.norm(np.asarray(res.pose.t_cam_pad) - t_true) < 0.01 * np.linalg.norm(t_true)


def test_gstreamer_bad_pipeline_is_a_clear_error():
    with pytest.raises(ValueError, match="GStreamer pipeline .* could not be started.*gst-launch-1.0"):
        open_source("videotestsrc num-buffers=1 ! no_such_element_here ! appsink")


def test_v4l2_device():
    """A missing device is a clear error naming it and what is there; a present one delivers stamped frames."""
    import glob

    with pytest.raises(ValueError, match=r"V4L2 device /dev/video97 does not exist \(video devices here: "):
        open_source("97")
    with pytest.raises(ValueError, match="V4L2 device /dev/video98 does not exist"):
        open_source("/dev/video98")
    devs = sorted(glob.glob("/dev/video*"))
    if not devs:
        pytest.skip("no /dev/video* on this machine: only the missing-device error was tested")
    src = open_source(devs[0])
    t0 = time.time()
    frames = []
    for f in src:
        frames.append(f)
        if len(frames) == 5:
            break
    src.close()
    assert len(frames) == 5 and frames[0].image.ndim in (2, 3)
    assert all(t0 - 1.0 < f.t_capture < time.time() + 0.01 for f in frames)
    assert np.all(np.diff([f.t_capture for f in frames]) > 0)


class _FakeRequest:
    def __init__(self, cam, n):
        self.cam, self.n = cam, n

    def make_array(self, name):
        assert name == "main"
        w, h = self.cam.config["main"]["size"]
        img = np.zeros((h, w, 3), np.uint8)
        img[:, :, 0] = self.n  # frame number in the blue channel
        return img[:, ::-1][:, ::-1]  # a non-contiguous view, as a real buffer can be

    def get_metadata(self):
        return {"SensorTimestamp": self.cam.sensor_ns[self.n], "FrameDuration": 33333}

    def release(self):
        self.cam.released += 1


def _fake_picamera2(sensor_ns, fail_at=()):
    """A stand-in `picamera2` module with the calls the adapter makes."""
    import types

    class Picamera2:
        instances = []

        def __init__(self):
            self.config = None
            self.started = self.stopped = self.closed = False
            self.sensor_ns = sensor_ns
            self.released = 0
            self.calls = 0
            Picamera2.instances.append(self)

        def create_video_configuration(self, main, controls):
            return {"main": dict(main), "controls": dict(controls)}

        def configure(self, cfg):
            self.config = cfg

        def start(self):
            self.started = True

        def capture_request(self):
            self.calls += 1
            if self.calls in fail_at:
                raise RuntimeError("Camera frontend has timed out!")
            return _FakeRequest(self, self.calls - 1 - sum(1 for c in fail_at if c < self.calls))

        def stop(self):
            self.stopped = True

        def close(self):
            self.closed = True

    mod = types.ModuleType("picamera2")
    mod.Picamera2 = Picamera2
    return mod


def test_picam_adapter_with_a_fake_picamera2(monkeypatch):
    """The picam source's logic against a fake picamera2: video configuration (BGR "RGB888", size, frame
    duration), one request per frame, contiguous images, SensorTimestamp (CLOCK_BOOTTIME ns) -> Unix capture
    time, a failed capture counted and skipped, the camera stopped and closed."""
    from padpose.sources import PicamSource, sensor_time_to_unix

    boot_now = time.clock_gettime(time.CLOCK_BOOTTIME)
    # exposures 40, 73 and 106 ms before now on the boot clock
    sensor_ns = [int((boot_now - a) * 1e9) for a in (0.106, 0.073, 0.040)]
    mod = _fake_picamera2(sensor_ns, fail_at=(2,))
    monkeypatch.setitem(sys.modules, "picamera2", mod)
    bad = []
    t_before = time.time()
    src = open_source("picam", fps=30.0, width=320, height=240, on_bad_frame=lambda *a: bad.append(a))
    assert isinstance(src, PicamSource)
    cam = mod.Picamera2.instances[-1]
    assert cam.started and cam.config["main"] == {"size": (320, 240), "format": "RGB888"}
    assert cam.config["controls"]["FrameDurationLimits"] == (33333, 33333)
    frames = []
    for f in src:
        frames.append(f)
        if len(frames) == 3:
            break
    src.close()
    assert cam.stopped and cam.closed and cam.released == 3
    assert [f.index for f in frames] == [0, 2, 3] and [b[0] for b in bad] == [1]
    assert "Camera frontend has timed out" in bad[0][2] and src.stats.corrupt == 1
    assert [int(f.image[0, 0, 0]) for f in frames] == [0, 1, 2]
    assert all(f.image.flags["C_CONTIGUOUS"] and f.image.shape == (240, 320, 3) for f in frames)
    for f, ago in zip(frames, (0.106, 0.073, 0.040)):
        assert f.t_capture == pytest.approx(t_before - ago, abs=0.01)
    # The conversion itself, on given clocks: 2.5 s after boot-time 100 s is Unix 1e9 + 2.5.
    assert sensor_time_to_unix(102_500_000_000, boottime_now_s=103.0, unix_now_s=1e9 + 3.0) == pytest.approx(1e9 + 2.5)


def test_picam_without_picamera2_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "picamera2", None)  # import fails as if it were not installed
    with pytest.raises(ValueError, match=r"picamera2, which ships with Raspberry Pi OS only: `sudo apt install "
                                         r"python3-picamera2`"):
        open_source("picam")


def test_start_time_in_the_future_waits(tmp_path):
    """--start-time T ahead of now: the first frame of an unstamped folder is delivered at T, stamped T."""
    img = np.full((20, 30, 3), 90, np.uint8)
    for i in range(3):
        padpose.imwrite(str(tmp_path / f"f{i}.png"), img)
    t_start = time.time() + 0.4
    src = open_source(str(tmp_path), fps=20.0, start_time=t_start)
    got = [(f.t_capture, time.time()) for f in src]
    assert [g[0] for g in got] == pytest.approx([t_start + i / 20 for i in range(3)])
    assert got[0][1] >= t_start - 0.005 and got[2][1] >= t_start + 0.1 - 0.005
