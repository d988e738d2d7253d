"""Frame sources behind one interface: iterate a source, get :class:`Frame` objects stamped at capture.

* ``picam``: the Raspberry Pi camera through picamera2 (imported only when used; Raspberry Pi OS only);
  the capture time is the sensor timestamp of the request (``SensorTimestamp``, CLOCK_BOOTTIME ns)
  moved to Unix time.
* a V4L2 device (``/dev/video0`` or ``0``) or a GStreamer pipeline ending in ``appsink`` (any string
  with ``!``, e.g. ``libcamerasrc ! video/x-raw,width=640,height=480 ! videoconvert ! appsink``): the
  core's ``VideoReader`` (cv::VideoCapture; Debian's OpenCV has the GStreamer backend, the elements
  need their plugin packages); capture time = Unix wall clock when the grab returned. A missing
  device or a pipeline that does not start raises ValueError saying what to check.
* a video file: ``VideoReader`` too; capture time = ``start_time`` + the frame's presentation time.
  It plays at its own frame rate (as a camera would) unless ``fast=True``; a ``start_time`` in the
  future makes the first frame wait for it.
* an image folder: files sorted by name; a number of at least 9 digits with a fraction in the name
  (``image0001_1594965131.785864.jpg``) is the Unix capture time, otherwise frames are spaced by
  ``1/fps`` from ``start_time``. Paced like a file unless ``fast=True``.
A frame that cannot be read or decoded is counted (``stats.corrupt``), skipped, and reported to the
``on_bad_frame`` callback; a source never raises on one bad frame.
A paced file or folder plays as a camera does when its reader falls behind: it holds at most
``QUEUE_FRAMES`` frames waiting, as a camera's buffer queue does, and drops the oldest beyond them (counted
in ``stats.missing`` and reported to the ``on_dropped`` callback with how late it was), so a reader that
falls behind never works through a backlog of old frames.
"""
from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

QUEUE_FRAMES = 3   # a paced file's frames kept waiting for a reader behind it (a camera's buffer queue)
IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
_TIME_IN_NAME = re.compile(r"(\d{9,11}\.\d+)")


@dataclass
class Frame:
    image: np.ndarray        #: HxWx3 BGR uint8 (or HxW grey)
    t_capture: float         #: capture time, seconds (Unix time for live sources and stamped folders)
    index: int               #: 0-based position in the source (counts bad frames too)
    name: str = ""           #: file name, or "" for live sources


@dataclass
class SourceStats:
    frames: int = 0          #: frames delivered
    corrupt: int = 0         #: frames that could not be decoded (skipped)
    missing: int = 0         #: gaps: frames the source should have had (skipped indices / dropped)
    bad: list = field(default_factory=list)  #: (index, name, reason) of the first 100 bad frames

    def note_bad(self, index: int, name: str, reason: str) -> None:
        self.corrupt += 1
        if len(self.bad) < 100:
            self.bad.append((index, name, reason))


class FrameSource:
    """Base: subclasses implement ``_frames()``; iterate the source to get frames."""

    kind = "base"

    def __init__(self, on_bad_frame: Callable[[int, str, str], None] | None = None):
        self.stats = SourceStats()
        self.on_bad_frame = on_bad_frame
        #: called as ``on_dropped(index, name, t_capture, late_s)`` for a frame dropped because its reader was
        #: behind (a paced file or folder; ``FlightLoop`` sets it to record the frame)
        self.on_dropped: Callable[[int, str, float, float], None] | None = None
        self.fps = 0.0

    def _bad(self, index: int, name: str, reason: str) -> None:
        self.stats.note_bad(index, name, reason)
        if self.on_bad_frame is not None:
            self.on_bad_frame(index, name, reason)

    def _drop(self, index: int, name: str, t_capture: float, late_s: float) -> None:
        self.stats.missing += 1
        if self.on_dropped is not None:
            self.on_dropped(index, name, t_capture, late_s)

    def _frames(self) -> Iterator[Frame]:  # pragma: no cover - abstract
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        for f in self._frames():
            self.stats.frames += 1
            yield f

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Pacer:
    """Sleeps so that frame times t (seconds of media time) are delivered at wall time start + t.

    ``start_at``: a Unix time, when the first frame is due; when it lies in the future, the first frame waits
    for it (so a replay can be lined up with a simulated autopilot); the rest follow at the source's rate,
    each due at ``start_at`` + its media time (so, started late, the frames already past are late)."""

    def __init__(self, fast: bool, start_at: float | None = None):
        self.fast = fast
        self.start_at = start_at
        self.wall0: float | None = None
        self.media0 = 0.0

    def wait(self, media_t: float) -> None:
        lag = 0.0  # how long ago start_at was (the first frame's due time), when it is in the past
        if self.wall0 is None and self.start_at is not None:
            delay = self.start_at - time.time()
            if 0 < delay < 3600:
                time.sleep(delay)
            elif -3600 < delay <= 0:
                lag = -delay
        if self.fast:
            return
        now = time.monotonic()
        if self.wall0 is None:
            self.wall0, self.media0 = now - lag, media_t
            return
        delay = (media_t - self.media0) - (now - self.wall0)
        if delay > 0:
            time.sleep(delay)

    def late_s(self, media_t: float) -> float:
        """How long ago media time ``media_t`` was due (<= 0: not yet; 0 when not paced or not started)."""
        if self.fast or self.wall0 is None:
            return 0.0
        return (time.monotonic() - self.wall0) - (media_t - self.media0)


def capture_time_from_name(name: str) -> float | None:
    """The Unix capture time carried by a file name, or None."""
    m = _TIME_IN_NAME.findall(Path(name).stem)
    return float(m[-1]) if m else None


class FolderSource(FrameSource):
    kind = "folder"

    def __init__(self, folder: str | os.PathLike, fps: float = 10.0, fast: bool = False,
                 start_time: float | None = None, on_bad_frame=None, loop_forever: bool = False):
        super().__init__(on_bad_frame)
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise ValueError(f"image folder {self.folder} does not exist")
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_EXTS)
        if not self.files:
            raise ValueError(f"image folder {self.folder} holds no images ({', '.join(IMAGE_EXTS)})")
        if not fps > 0:
            raise ValueError("fps must be > 0")
        self.fps = float(fps)
        self.fast = fast
        self.start_time = time.time() if start_time is None else float(start_time)
        self._start_at = None if start_time is None else float(start_time)
        self.times = [capture_time_from_name(p.name) for p in self.files]
        self.stamped = all(t is not None for t in self.times)
        if not self.stamped:
            self.times = [self.start_time + i / self.fps for i in range(len(self.files))]
        else:
            span = self.times[-1] - self.times[0]
            if span > 0 and len(self.files) > 1:
                self.fps = (len(self.files) - 1) / span

    def _frames(self) -> Iterator[Frame]:
        import padpose

        pacer = _Pacer(self.fast, None if self.stamped else self._start_at)
        for i, (path, t) in enumerate(zip(self.files, self.times)):
            newest = min(i + QUEUE_FRAMES, len(self.times) - 1)
            if newest > i and pacer.late_s(self.times[newest]) > 0:  # the queue behind it is full: a camera drops it
                self._drop(i, path.name, float(t), pacer.late_s(t))
                continue
            pacer.wait(t)
            try:
                img = padpose.imread(str(path))
            except (ValueError, RuntimeError, OSError) as exc:
                self._bad(i, path.name, f"unreadable image: {exc}")
                continue
            yield Frame(img, float(t), i, path.name)


class VideoSource(FrameSource):
    """Device, GStreamer pipeline or video file through the core's VideoReader."""

    def __init__(self, source: str, fast: bool = False, start_time: float | None = None,
                 width: int = 0, height: int = 0, fps: float = 0.0, on_bad_frame=None,
                 max_bad_in_row: int = 50):
        super().__init__(on_bad_frame)
        from padpose import _core

        # ffmpeg's own log lines (a corrupt frame, a file it cannot demux) would repeat on stderr, in its words,
        # what the source reports itself; OPENCV_FFMPEG_LOGLEVEL=16 (errors) brings them back.
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        self.source = str(source)
        kind = _core.video_source_kind(self.source) if hasattr(_core, "video_source_kind") else ""
        try:
            self.reader = _core.VideoReader(self.source, int(width), int(height), float(fps))
        except ValueError as exc:
            if kind == "gstreamer":
                raise ValueError(
                    f"GStreamer pipeline {self.source!r} could not be started ({exc}). Try it with "
                    "`gst-launch-1.0 ... ! fakesink`; it must end in appsink, and its elements need their "
                    "plugins (gstreamer1.0-plugins-base/-good, gstreamer1.0-libcamera for libcamerasrc)") from exc
            if kind == "device":
                raise ValueError(f"V4L2 device {self.source!r} exists but could not be opened ({exc}): "
                                 "is another program using it, or does it lack a video capture node?") from exc
            raise
        self.kind = self.reader.kind
        self.fast = fast
        self.fps = self.reader.fps() if self.reader.fps() > 0 else float(fps)
        self.start_time = time.time() if start_time is None else float(start_time)
        self._start_at = None if start_time is None else float(start_time)
        self.max_bad_in_row = max_bad_in_row

    def _frames(self) -> Iterator[Frame]:
        pacer = _Pacer(self.fast or self.kind != "file", self._start_at if self.kind == "file" else None)
        bad_in_row = 0
        while True:
            r = self.reader.read()
            if r is None:
                return
            img, t, index = r
            if img is None or img.size == 0:
                self._bad(index, "", "frame grabbed but not decoded")
                bad_in_row += 1
                if bad_in_row >= self.max_bad_in_row:
                    return
                continue
            bad_in_row = 0
            if self.kind == "file":
                if self.fps > 0 and pacer.late_s(t + QUEUE_FRAMES / self.fps) > 0:
                    self._drop(int(index), "", self.start_time + t, pacer.late_s(t))
                    continue
                pacer.wait(t)
                t = self.start_time + t
            yield Frame(img, float(t), int(index), "")

    def close(self) -> None:
        self.reader.release()


def sensor_time_to_unix(sensor_ns: int, boottime_now_s: float | None = None, unix_now_s: float | None = None) -> float:
    """A libcamera ``SensorTimestamp`` (ns on CLOCK_BOOTTIME: start of the exposure of the first row)
    as Unix time: now on the Unix clock minus how long ago it was on the boot clock."""
    b = time.clock_gettime(time.CLOCK_BOOTTIME) if boottime_now_s is None else boottime_now_s
    u = time.time() if unix_now_s is None else unix_now_s
    return u - (b - sensor_ns * 1e-9)


def _import_picamera2():
    try:
        from picamera2 import Picamera2  # noqa: PLC0415 - optional, Raspberry Pi OS only
    except ImportError as exc:
        raise ValueError(
            "the picam source needs picamera2, which ships with Raspberry Pi OS only: `sudo apt install "
            "python3-picamera2` and create the venv with --system-site-packages (it is not on PyPI for "
            f"other systems; elsewhere use a V4L2 device or a GStreamer pipeline): {exc}") from exc
    return Picamera2


class PicamSource(FrameSource):
    """Raspberry Pi camera through picamera2 (libcamera), BGR frames with sensor timestamps.

    Each frame comes from one ``capture_request()``: its image (``make_array("main")``) and its metadata
    (``get_metadata()``) belong to the same exposure, which separate ``capture_array()`` and
    ``capture_metadata()`` calls do not guarantee."""

    kind = "picam"

    def __init__(self, width: int = 640, height: int = 480, fps: float = 30.0, on_bad_frame=None,
                 max_failures_in_row: int = 100):
        super().__init__(on_bad_frame)
        Picamera2 = _import_picamera2()
        if not fps > 0:
            raise ValueError("picam: fps must be > 0")
        self.fps = float(fps)
        self.max_failures_in_row = int(max_failures_in_row)
        self.cam = Picamera2()
        # "RGB888" in libcamera's naming is B, G, R byte order in memory: what OpenCV calls BGR.
        frame_us = int(round(1e6 / fps))
        cfg = self.cam.create_video_configuration(
            main={"size": (int(width), int(height)), "format": "RGB888"},
            controls={"FrameDurationLimits": (frame_us, frame_us)})
        self.cam.configure(cfg)
        self.cam.start()

    def _frames(self) -> Iterator[Frame]:
        index = 0
        failures = 0
        while True:
            try:
                req = self.cam.capture_request()
            except Exception as exc:  # noqa: BLE001 - the camera stack raises many kinds
                self._bad(index, "", f"capture failed: {exc}")
                index += 1
                failures += 1
                if failures >= self.max_failures_in_row:
                    return
                time.sleep(0.05)
                continue
            try:
                img = np.ascontiguousarray(req.make_array("main"))
                meta = req.get_metadata() or {}
            except Exception as exc:  # noqa: BLE001
                self._bad(index, "", f"frame unreadable: {exc}")
                index += 1
                continue
            finally:
                req.release()
            failures = 0
            if img.ndim == 3 and img.shape[2] == 4:  # XBGR8888 / XRGB8888 layouts: drop the padding byte
                img = np.ascontiguousarray(img[:, :, :3])
            ts = meta.get("SensorTimestamp")
            t = sensor_time_to_unix(int(ts)) if ts is not None else time.time()
            yield Frame(img, t, index, "")
            index += 1

    def close(self) -> None:
        try:
            self.cam.stop()
        finally:
            self.cam.close()


def open_source(spec: str, fast: bool = False, start_time: float | None = None, fps: float = 0.0,
                width: int = 0, height: int = 0, on_bad_frame=None) -> FrameSource:
    """A frame source from a string: ``picam``, ``/dev/video0`` or ``0``, a GStreamer pipeline
    (contains ``!``), a video file, or an image folder. Raises ValueError with a clear reason."""
    spec = str(spec)
    if spec == "picam":
        return PicamSource(width or 640, height or 480, fps or 30.0, on_bad_frame=on_bad_frame)
    if os.path.isdir(spec):
        return FolderSource(spec, fps=fps or 10.0, fast=fast, start_time=start_time, on_bad_frame=on_bad_frame)
    if spec.isdigit() or spec.startswith("/dev/video"):
        dev = f"/dev/video{spec}" if spec.isdigit() else spec
        if not os.path.exists(dev):
            present = sorted(str(p) for p in Path("/dev").glob("video*"))
            raise ValueError(f"V4L2 device {dev} does not exist (video devices here: "
                             f"{', '.join(present) if present else 'none'}); is the camera connected and its "
                             "driver loaded? A Pi camera on libcamera is --source picam")
    is_live = spec.isdigit() or spec.startswith("/dev/video") or "!" in spec
    if not is_live and not os.path.exists(spec):
        raise ValueError(f"source {spec!r}: no such file or folder (and not picam, a device or a pipeline)")
    if not is_live and Path(spec).suffix.lower() in IMAGE_EXTS:
        import padpose

        try:  # one image file: say so here rather than let the video backend fail on it in its own words
            padpose.imread(spec)
        except ValueError as exc:
            raise ValueError(f"source {spec!r}: {exc}") from None
    return VideoSource(spec, fast=fast, start_time=start_time, width=width, height=height, fps=fps,
                       on_bad_frame=on_bad_frame)
