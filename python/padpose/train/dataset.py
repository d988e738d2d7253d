"""Labelled images in the YOLO layout (darknet, Yolo_mark, CVAT, Roboflow, ultralytics).

A data set folder holds ``images/`` beside ``labels/``; each image ``images/NAME.jpg`` has
``labels/NAME.txt`` with one line per object, ``class cx cy w h`` as fractions of the image size
(pixel-edge coordinates: 0 is the left edge of the first pixel). An image without a label file,
or with an empty one, has no objects. ``DATA.yaml`` names the ``train`` and ``val`` folders (or
image-list .txt files), relative to its own folder or to its ``path:`` key, as darknet/ultralytics do;
optional keys: ``test`` (what ``padpose train --evaluate`` reports; val when absent) and ``negatives``
(pad-free images for training: folders, lists or images without labels). Keep the splits by video
or scene, never by frame: neighbouring frames of one video are nearly the same image.

Corner labels from ``tools/label_corners.py`` sit in ``corners/NAME.txt`` beside ``labels/``, in
ultralytics' oriented-box format: ``class x1 y1 x2 y2 x3 y3 x4 y4`` as fractions, corners in the
pad's order TL, TR, BR, BL.

In memory, boxes are ``(x, y, w, h)`` in the project's pixel convention (origin at the centre of
the top-left pixel, ``x, y`` the top-left corner of the box).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

IMAGE_EXTENSIONS = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass
class Sample:
    """One labelled image: its path and boxes (N x 4, x y w h pixels) with class ids."""

    image_path: Path
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    corners: np.ndarray | None = None  # N x 4 x 2 pixels (TL, TR, BR, BL) when known


def yolo_to_box(cx: float, cy: float, w: float, h: float, width: int, height: int) -> tuple[float, float, float, float]:
    """A YOLO fraction box to a pixel box (x, y, w, h) in the project's pixel convention."""
    bw, bh = w * width, h * height
    return (cx * width - bw / 2 - 0.5, cy * height - bh / 2 - 0.5, bw, bh)


def box_to_yolo(x: float, y: float, w: float, h: float, width: int, height: int) -> tuple[float, float, float, float]:
    """Inverse of :func:`yolo_to_box`."""
    return ((x + 0.5 + w / 2) / width, (y + 0.5 + h / 2) / height, w / width, h / height)


def read_yolo_labels(path: str | os.PathLike) -> np.ndarray:
    """``class cx cy w h`` rows as an N x 5 float array (empty when the file is absent or empty)."""
    p = Path(path)
    if not p.is_file():
        return np.zeros((0, 5))
    rows = []
    for n, line in enumerate(p.read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) < 5:
            raise ValueError(f"{p}:{n}: expected 'class cx cy w h', got {line!r}")
        rows.append([float(v) for v in parts[:5]])
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


def write_yolo_labels(path: str | os.PathLike, rows) -> None:
    """Writes ``class cx cy w h`` rows (fractions, 6 decimals)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"{int(r[0])} {r[1]:.6f} {r[2]:.6f} {r[3]:.6f} {r[4]:.6f}" for r in np.asarray(rows).reshape(-1, 5)]
    p.write_text("".join(line + "\n" for line in lines))


def read_corner_labels(path: str | os.PathLike, width: int, height: int) -> np.ndarray:
    """Corner labels (see module doc) as N x 4 x 2 pixels in the project convention."""
    p = Path(path)
    if not p.is_file():
        return np.zeros((0, 4, 2))
    out = []
    for n, line in enumerate(p.read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 9:
            raise ValueError(f"{p}:{n}: expected 'class x1 y1 x2 y2 x3 y3 x4 y4', got {line!r}")
        xy = np.array([float(v) for v in parts[1:]]).reshape(4, 2)
        out.append(xy * [width, height] - 0.5)
    return np.array(out).reshape(-1, 4, 2)


def write_corner_labels(path: str | os.PathLike, corners, width: int, height: int, class_id: int = 0) -> None:
    """Writes N x 4 x 2 pixel corners (TL, TR, BR, BL) in the format :func:`read_corner_labels` reads."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    lines = []
    for quad in np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2):
        f = (quad + 0.5) / [width, height]
        lines.append(f"{class_id} " + " ".join(f"{v:.6f}" for v in f.reshape(-1)))
    p.write_text("".join(line + "\n" for line in lines))


def label_path_for(image_path: str | os.PathLike, kind: str = "labels") -> Path:
    """``.../images/NAME.jpg`` -> ``.../labels/NAME.txt`` (darknet's rule); else beside the image."""
    p = Path(image_path)
    parts = list(p.parts)
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == "images":
            parts[i] = kind
            return Path(*parts).with_suffix(".txt")
    if kind == "labels":
        return p.with_suffix(".txt")
    return p.parent / kind / (p.stem + ".txt")


def list_images(source: str | os.PathLike) -> list[Path]:
    """Images of a data set folder (its ``images/`` when present), an image-list .txt, or one image."""
    p = Path(source)
    if p.is_file() and p.suffix.lower() == ".txt":
        base = p.parent
        out = []
        for line in p.read_text().splitlines():
            line = line.strip()
            if line:
                q = Path(line)
                out.append(q if q.is_absolute() else base / q)
        return out
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise FileNotFoundError(f"{p}: no such image folder or list")
    folder = p / "images" if (p / "images").is_dir() else p
    return sorted(q for q in folder.rglob("*") if q.suffix.lower() in IMAGE_EXTENSIONS)


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of an image file (decodes it with the core)."""
    import padpose

    img = padpose.imread(str(path))
    return img.shape[1], img.shape[0]


def load_samples(source, images: list[Path] | None = None, with_corners: bool = True) -> list[Sample]:
    """Samples (paths + pixel boxes) of a folder or list; images are decoded only for their size."""
    import padpose

    out = []
    for ip in images if images is not None else list_images(source):
        rows = read_yolo_labels(label_path_for(ip))
        cpath = label_path_for(ip, "corners")
        need_size = rows.size or (with_corners and cpath.is_file())
        W = H = 0
        if need_size:
            img = padpose.imread(str(ip))
            H, W = img.shape[:2]
        boxes = np.array([yolo_to_box(*r[1:5], W, H) for r in rows]).reshape(-1, 4)
        corners = read_corner_labels(cpath, W, H) if with_corners and cpath.is_file() else None
        out.append(Sample(Path(ip), boxes, rows[:, 0].astype(np.int64), corners))
    return out


def load_data_yaml(path: str | os.PathLike) -> dict:
    """The data file: returns ``{"train": [...], "val": [...], "names": [...]}`` with resolved paths.

    ``train``/``val`` (and the optional ``test`` and ``negatives``) may each be a folder, an image-list
    .txt, or a list of those; a missing key gives an empty list.
    """
    import yaml

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: data file not found")
    try:
        d = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{p}: not valid YAML ({exc})") from exc
    if not isinstance(d, dict):
        raise ValueError(f"{p}: expected a mapping with 'train' and 'val'")
    root = Path(d.get("path", "")) if d.get("path") else Path()
    if not root.is_absolute():
        root = p.parent / root
    out: dict = {"names": d.get("names", ["pad"])}
    for key in ("train", "val", "test", "negatives"):
        v = d.get(key)
        if v is None:
            out[key] = []
            continue
        items = v if isinstance(v, list) else [v]
        out[key] = [Path(i) if Path(i).is_absolute() else root / i for i in items]
    return out


def scene_split(paths: list[Path], key, test_keys) -> tuple[list[Path], list[Path]]:
    """Split image paths by a scene/video key function, never by frame: (train, test)."""
    test_keys = set(test_keys)
    train = [p for p in paths if key(p) not in test_keys]
    test = [p for p in paths if key(p) in test_keys]
    return train, test


def group_key(path: str | os.PathLike) -> str:
    """The video or folder an image belongs to, for per-video figures and splits: the data set folder
    (the one holding ``images/``, else the image's own) and the file name without its trailing frame
    number, e.g. ``helipad-frames/20190926_125935`` for ``.../helipad-frames/images/20190926_125935_00000030.jpg``."""
    p = Path(path)
    folder = p.parent.parent.name if p.parent.name == "images" else p.parent.name
    stem = p.stem.rstrip("0123456789").rstrip("_-. ") or p.stem
    return f"{folder}/{stem}"
