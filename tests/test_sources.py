"""Frame sources: the real Pi frames (folder with capture times in the names) and their IMU attitude
matched at capture time; a video file written and read back at its own rate; corrupt frames."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

import padpose
from padpose import _core
from padpose.mavlink import History
from padpose.sources import FolderSource, VideoSource, capture_time_from_name, open_source

PICAM = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "helipad-picam"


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
