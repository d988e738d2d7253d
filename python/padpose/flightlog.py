"""The flight log: one folder per run.

``meta.json``     the run's settings (camera, pad, source, autopilot, config), written at start.
``frames.jsonl``  one JSON record per frame (capture time, attitude used, detection, corners, pose,
                  gate decisions, what was sent), handed to the operating system as it is made (a
                  killed process, ``kill -9``, loses none) and ``fsync``-ed at least every
                  ``flush_interval_s`` (0.5 s), so a power cut loses at most that much.
``events.jsonl``  link lost / reconnected, source errors, start and stop (flushed at once).
``frames/``       optional: each frame as JPEG or PNG (lossless: replay reproduces the flight exactly), named ``frame<index>_<unix capture time>.jpg|png`` (the
                  image-folder source reads them back with their capture times), or ``frames.avi``
                  (MJPG) when video is asked for. A frame's file is written only after its record is
                  on disk (``fsync``), and atomically (written as ``.NAME.part``, then renamed): the
                  folder never holds an image without its record, nor a torn image under a frame's name.
A truncated last line (power cut mid-write) is skipped by :func:`read_records`.
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .options import option


def _clean(obj):
    """JSON-safe: numpy to lists, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating,)):
        obj = float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def new_run_folder(root: str | os.PathLike) -> Path:
    """A fresh folder under root named for the UTC start time (suffix -N if it exists)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    folder = root / stamp
    n = 1
    while folder.exists():
        n += 1
        folder = root / f"{stamp}-{n}"
    folder.mkdir()
    return folder


SAVE_FRAMES = ("none", "jpg", "png", "video")


@dataclass
class LogOptions:
    """The log's settings: :class:`FlightLog`'s defaults and the config's ``log.save_frames`` and
    ``log.flush_s`` (``padpose.config.SCHEMA``)."""

    save_frames: str = option("none", "also keep the frames: none, jpg or png (one file each; png replays exactly) "
                                      "or video (MJPG .avi)", choices=SAVE_FRAMES)
    flush_interval_s: float = option(0.5, "the log is fsync-ed to disk at least this often, s (a power cut loses at "
                                          "most this much; a killed process loses nothing: each record reaches the "
                                          "operating system as it is made)", min=0.05, max=10)


_LOG = LogOptions()


class FlightLog:
    """Writes one run's log folder (see the module docstring)."""

    def __init__(self, folder: str | os.PathLike, meta: dict | None = None, save_frames: str = _LOG.save_frames,
                 flush_interval_s: float = _LOG.flush_interval_s, jpeg_quality: int = 90, video_fps: float = 20.0):
        if save_frames not in SAVE_FRAMES:
            raise ValueError(f"save_frames must be none, jpg, png or video, not {save_frames!r}")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.save_frames = save_frames
        self.flush_interval_s = float(flush_interval_s)
        self.jpeg_quality = int(jpeg_quality)
        self.video_fps = float(video_fps)
        self._video = None
        self._frames = open(self.folder / "frames.jsonl", "a", encoding="utf-8")
        self._events = open(self.folder / "events.jsonl", "a", encoding="utf-8")
        self._pending: list[tuple[str, object]] = []  # frame images whose records are not yet fsync-ed
        self._last_flush = time.monotonic()
        self.n_records = 0
        self.n_synced = 0  # records known to be on disk (fsync-ed)
        self._writer = None
        self.frame_write_errors = 0
        if save_frames in ("jpg", "png"):
            (self.folder / "frames").mkdir(exist_ok=True)
            # Frames are encoded on a writer thread (the core releases the GIL), so a PNG (tens of ms at
            # 640x480) does not hold up the flight loop; a full queue waits rather than lose frames.
            import queue
            import threading

            self._queue: queue.Queue = queue.Queue(maxsize=64)
            self._writer = threading.Thread(target=self._write_frames, name="padpose-log-frames", daemon=True)
            self._writer.start()
        with open(self.folder / "meta.json", "w", encoding="utf-8") as f:
            json.dump(_clean(meta or {}), f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        self.event("start")

    # ------------------------------------------------------------------ records
    def record(self, rec: dict, image=None) -> None:
        """Appends one frame record (at once to the operating system); its frame, when asked, is written
        after the record is on disk; fsync when flush_interval_s has passed."""
        pending = None
        if image is not None and self.save_frames in ("jpg", "png"):
            name = (f"frame{int(rec.get('index', self.n_records)):06d}_{float(rec.get('t_capture', 0.0)):.6f}"
                    f".{self.save_frames}")
            rec["frame_file"] = f"frames/{name}"
            pending = (str(self.folder / "frames" / name), image)
        elif image is not None and self.save_frames == "video":
            rec["video_frame"] = self._video_frames_written()
        self._frames.write(json.dumps(_clean(rec), separators=(",", ":")) + "\n")
        self._frames.flush()
        self.n_records += 1
        if pending is not None:
            self._pending.append(pending)
        elif image is not None and self.save_frames == "video":
            self._write_video(image)
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def event(self, what: str, **fields) -> None:
        rec = {"t": time.time(), "event": what}
        rec.update(fields)
        self._events.write(json.dumps(_clean(rec)) + "\n")
        self._events.flush()
        os.fsync(self._events.fileno())

    def flush(self) -> None:
        """fsync the records; then the frames of the records now on disk go to the writer thread."""
        self._frames.flush()
        os.fsync(self._frames.fileno())
        self.n_synced = self.n_records
        self._last_flush = time.monotonic()
        for item in self._pending:
            self._queue.put(item)
        self._pending.clear()

    def _write_frames(self) -> None:
        from padpose import _core

        while True:
            item = self._queue.get()
            if item is None:
                return
            path, image = item
            part = os.path.join(os.path.dirname(path), "." + os.path.basename(path) + ".part")
            try:  # encoded, written beside, renamed: a frame's name never holds a torn file
                data = _core.imencode(image, os.path.splitext(path)[1], self.jpeg_quality)
                with open(part, "wb") as f:
                    f.write(data)
                os.replace(part, path)
            except (ValueError, OSError):
                self.frame_write_errors += 1

    def _video_frames_written(self) -> int:
        return int(self._video.frames_written) if self._video is not None else 0

    def _write_video(self, image) -> None:
        from padpose import _core

        if self._video is None:
            h, w = image.shape[:2]
            self._video = _core.VideoWriter(str(self.folder / "frames.avi"), self.video_fps, w, h, "MJPG")
        self._video.write(image)

    def close(self) -> None:
        if self._frames.closed:
            return
        self.flush()
        if self._writer is not None:
            self._queue.put(None)
            self._writer.join()
            self._writer = None
        self.event("stop", records=self.n_records)
        self._frames.close()
        self._events.close()
        if self._video is not None:
            self._video.release()
            self._video = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_records(folder: str | os.PathLike, name: str = "frames.jsonl") -> list[dict]:
    """The records of a log folder; a truncated or corrupt line is skipped."""
    out = []
    path = Path(folder) / name
    if not path.exists():
        raise FileNotFoundError(f"no {name} in {folder} (is it a padpose flight log folder?)")
    with open(path, encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def read_meta(folder: str | os.PathLike) -> dict:
    with open(Path(folder) / "meta.json", encoding="utf-8") as f:
        return json.load(f)
