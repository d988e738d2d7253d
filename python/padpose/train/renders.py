"""Training and test frames of the default quadrant pad from the simulator (``padpose.sim``).

Poses are drawn so the pad's size in a 640x480 frame is log-uniform over ``pad_px`` (the paper's
heights for a 1.42 m pad run from about 2 m to 70 m), anywhere in view, with roll and pitch up to
``tilt_deg`` and any heading; the optics and sensor effects (blur, motion blur, noise, JPEG,
exposure, white balance, vignetting, shadows) are drawn per frame. Grounds are procedural or real
photos of floors and tables from ``../shared/data`` (split so test frames never share a photo with
training frames); a fraction of the frames hold no pad at all.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FULL_CAMERA = "rpi_v2_640x480"


def data_dir() -> Path | None:
    """The shared real-image folder: $PADPOSE_DATA, else the first ``shared/data`` above this file."""
    env = os.environ.get("PADPOSE_DATA")
    if env:
        return Path(env) if Path(env).is_dir() else None
    for p in Path(__file__).resolve().parents:
        if (p / "shared" / "data").is_dir():
            return p / "shared" / "data"
    return None


def ground_photo_paths(split: str) -> list[Path]:
    """Real ground photos for "train" or "test" renders (empty where the data folder is absent).

    train: helipad-photos img_001-160 and video 20190926_125848 of helipad-frames;
    test: helipad-photos img_161-229, video _125935, the Pi camera frames and the chessboards.
    """
    d = data_dir()
    if d is None:
        return []
    photos = sorted((d / "helipad-photos" / "images").glob("img_*.jpg"))
    frames = sorted((d / "helipad-frames" / "images").glob("*.jpg"))

    def num(p: Path) -> int:
        try:
            return int(p.stem.split("_")[1])
        except (IndexError, ValueError):
            return 0

    if split == "train":
        return [p for p in photos if num(p) <= 160] + [p for p in frames if "_125848_" in p.name]
    if split == "test":
        return ([p for p in photos if num(p) > 160] + [p for p in frames if "_125935_" in p.name]
                + sorted((d / "helipad-picam").glob("*.jpg")) + sorted((d / "chessboard-left").glob("*.jpg")))
    raise ValueError(f"split must be 'train' or 'test', not {split!r}")


@dataclass
class RenderSpec:
    pad_px: tuple[float, float] = (9.0, 320.0)  # pad width range in a 640x480 frame (log-uniform)
    tilt_deg: float = 25.0        # roll and pitch drawn in +-tilt_deg
    empty: float = 0.12           # fraction of frames without a pad
    photo_ground: float = 0.7     # fraction of frames on a real photo (when there are photos)
    scale: float = 0.5            # render at this fraction of 640x480 (the network sees half-size anyway)
    small_supersample_px: float = 40.0  # pads smaller than this (640x480 px) get 2x2 supersampling


def _ground(rng, photos: list[Path], spec: RenderSpec, cache: dict, footprint_m: float):
    import padpose
    from padpose.sim import Ground

    if photos and rng.random() < spec.photo_ground:
        p = photos[int(rng.integers(len(photos)))]
        if p not in cache:
            cache[p] = np.asarray(padpose.imread(str(p)))
        # The photo spans 0.3 to 1.5 times the camera's footprint, so few mirror tiles show.
        texels = cache[p].shape[1]
        return Ground(kind="photo", photo=cache[p],
                      metres_per_texel=float(footprint_m / texels * math.exp(rng.uniform(math.log(0.3), math.log(1.5)))))
    return Ground(kind="procedural", seed=int(rng.integers(1 << 30)))


def draw_frame(rng: np.random.Generator, camera, pad, photos: list[Path], spec: RenderSpec, cache: dict,
               supersample: int | None = None, full_width: int = 640):
    """One random frame: (image, truth dict or None when the frame has no pad)."""
    from padpose.sim import pose_from_attitude, render_frame

    fx_full = camera.fx * full_width / camera.width
    has_pad = rng.random() >= spec.empty
    for _ in range(50):
        lo, hi = math.log(spec.pad_px[0]), math.log(spec.pad_px[1])
        px = math.exp(rng.uniform(lo, hi))
        h = fx_full * pad.width_m / px  # height giving that width at nadir
        t = math.radians(spec.tilt_deg)
        roll, pitch, yaw = rng.uniform(-t, t), rng.uniform(-t, t), rng.uniform(-math.pi, math.pi)
        # Offsets within the view: up to the half field of view at that height.
        half_w = h * (camera.width / 2) / camera.fx
        half_h = h * (camera.height / 2) / camera.fy
        x, y = rng.uniform(-half_w, half_w), rng.uniform(-half_h, half_h)
        if not has_pad:
            x, y = x + rng.choice([-1, 1]) * 4 * half_w, y + rng.choice([-1, 1]) * 4 * half_h
        R, C = pose_from_attitude(h, x, y, yaw, pitch, roll)
        from padpose.sim import pad_truth

        tr = pad_truth(camera, pad, R, C)
        if has_pad and not tr["visible"]:
            continue
        if not has_pad and tr["bbox"] is not None and tr["bbox"][0] < camera.width and tr["bbox"][1] < camera.height \
                and tr["bbox"][0] + tr["bbox"][2] > 0 and tr["bbox"][1] + tr["bbox"][3] > 0:
            continue
        break
    else:
        has_pad, R, C = False, *pose_from_attitude(10.0, 100.0, 100.0)
    ss = supersample or (2 if tr["pad_px"] * full_width / camera.width < spec.small_supersample_px else 1)
    eff = {
        "blur_sigma": float(rng.uniform(0, 1.2)) if rng.random() < 0.4 else 0.0,
        "motion_blur_px": float(rng.uniform(1, 6)) if rng.random() < 0.2 else 0.0,
        "motion_angle_deg": float(rng.uniform(0, 180)),
        "noise_sigma": float(rng.uniform(0, 6)),
        "jpeg_quality": int(rng.integers(50, 96)) if rng.random() < 0.5 else None,
        "exposure": float(math.exp(rng.uniform(-0.5, 0.4))),
        "white_balance": tuple(float(v) for v in rng.uniform(0.85, 1.15, 3)),
        "vignette": float(rng.uniform(0, 0.3)),
        "shadow": (float(rng.uniform(0.2, 0.6)), float(rng.uniform(-0.5, 0.5)), float(rng.uniform(0, 360)))
        if rng.random() < 0.15 else None,
    }
    footprint_m = C[2] * camera.width / camera.fx  # ground width seen at nadir
    img, truth = render_frame(camera, pad, R, C, ground=_ground(rng, photos, spec, cache, footprint_m), supersample=ss,
                              seed=int(rng.integers(1 << 30)), draw_pad=has_pad, **eff)
    return img, (truth if has_pad else None)


def render_frames(n: int, seed: int, split: str = "train", spec: RenderSpec | None = None,
                  full_size: bool = False, progress: bool = False):
    """n frames: list of (image, box xywh or None, corners 4 x 2 or None), project pixel convention.

    full_size: render at 640x480 (evaluation) instead of spec.scale of it (training)."""
    import padpose

    from .progress import Progress

    spec = spec or RenderSpec()
    base = padpose.camera_preset(FULL_CAMERA)
    camera = base if full_size else base.scaled(spec.scale)
    pad = padpose.pad_preset("paper")
    photos = ground_photo_paths(split)
    rng = np.random.default_rng(seed)
    cache: dict = {}
    bar = Progress(n, f"render {split}") if progress else None
    out = []
    for _ in range(n):
        img, truth = draw_frame(rng, camera, pad, photos, spec, cache, supersample=1 if full_size else None)
        if truth is None:
            out.append((img, None, None))
        else:
            out.append((img, np.array(truth["bbox"], float), np.array(truth["corners_px"], float)))
        if bar:
            bar.update(1)
    if bar:
        bar.close()
    return out


def render_items(n: int, size: tuple[int, int], seed: int, split: str = "train", spec: RenderSpec | None = None,
                 progress: bool = True):
    """Training items (letterboxed to the network size) from n renders."""
    from .loop import item_from_image

    items = []
    for k, (img, box, corners) in enumerate(render_frames(n, seed, split, spec, progress=progress)):
        if box is None:
            items.append(item_from_image(img, np.zeros((0, 4)), size, None, f"render{k}"))
        else:
            items.append(item_from_image(img, box[None], size, corners[None], f"render{k}"))
    return items
