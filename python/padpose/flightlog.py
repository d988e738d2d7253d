"""The flight log: one folder per run.

``meta.json``     the run's settings (camera, pad, source, autopilot, config), written at start.
``frames.jsonl``  one JSON record per frame (capture time, attitude used, detection, corners, pose,
                  gate decisions, what was sent), buffered and flushed with ``fsync`` at least once a
                  second, so a power cut loses at most the last second.
``events.jsonl``  link lost / reconnected, source errors, start and stop (flushed at once).
``frames/``       optional: each frame as JPEG or PNG (lossless: replay reproduces the flight exactly), named ``frame<index>_<unix capture time>.jpg|png`` (the
                  image-folder source reads them back with their capture times), or ``frames.avi``
                  (MJPG) when video is asked for.
A truncated last line (power cut mid-write) is skipped by :func:`read_records`.
"""
from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np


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


class FlightLog:
    """Writes one run's log folder (see the module docstring)."""

    def __init__(self, folder: str | os.PathLike, meta: dict | None = None, save_frames: str = "none",
                 flush_interval_s: float = 1.0, jpeg_quality: int = 90, video_fps: float = 20.0):
        if save_frames not in ("none", "jpg", "png", "video"):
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
        self._buf: list[str] = []
        self._last_flush = time.monotonic()
        self.n_records = 0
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
        """Appends one frame record; saves the frame when asked; flushes when a second has passed."""
        if image is not None and self.save_frames != "none":
            self._save_image(rec, image)
        self._buf.append(json.dumps(_clean(rec), separators=(",", ":")))
        self.n_records += 1
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def event(self, what: str, **fields) -> None:
        rec = {"t": time.time(), "event": what}
        rec.update(fields)
        self._events.write(json.dumps(_clean(rec)) + "\n")
        self._events.flush()
        os.fsync(self._events.fileno())

    def flush(self) -> None:
        if self._buf:
            self._frames.write("\n".join(self._buf) + "\n")
            self._buf.clear()
        self._frames.flush()
        os.fsync(self._frames.fileno())
        self._last_flush = time.monotonic()

    def _write_frames(self) -> None:
        import padpose

        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                padpose.imwrite(item[0], item[1], self.jpeg_quality)
            except (ValueError, OSError):
                self.frame_write_errors += 1

    def _save_image(self, rec: dict, image) -> None:
        if self.save_frames in ("jpg", "png"):
            name = (f"frame{int(rec.get('index', self.n_records)):06d}_{float(rec.get('t_capture', 0.0)):.6f}"
                    f".{self.save_frames}")
            self._queue.put((str(self.folder / "frames" / name), image))
            rec["frame_file"] = f"frames/{name}"
        else:
            from padpose import _core

            if self._video is None:
                h, w = image.shape[:2]
                self._video = _core.VideoWriter(str(self.folder / "frames.avi"), self.video_fps, w, h, "MJPG")
            self._video.write(image)
            rec["video_frame"] = int(self._video.frames_written) - 1

    def close(self) -> None:
        if self._frames.closed:
            return
        if self._writer is not None:
            self._queue.put(None)
            self._writer.join()
            self._writer = None
        self.flush()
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
