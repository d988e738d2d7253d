"""A faster render for long sequences (trajectories, benchmarks): the ground at one sample per pixel
(``render.render_frame`` with ``supersample=1, draw_pad=False``), then the target -- the pad, or any
planar marker such as an AprilTag -- supersampled only inside its box and blended over the ground by
its exact sub-pixel coverage. Rays, distortion and truth are ``padpose.sim.render``'s, so the target's
edges land exactly where ``pad_truth`` says; only the ground texture loses its anti-aliasing.

A target is a function ``colour_at(X, Y) -> (inside bool array, BGR float array)`` over pad-frame
coordinates (metres) plus its half extents, e.g. ``pad_target(pad)`` or ``tag_target(...)``; the colours
are linear-light reflectances (1.0 = white), blended as light is. The camera (``sensor.expose``) comes last.
"""
from __future__ import annotations

import numpy as np

from .. import _core
from .render import Ground, _effects_model, ground_hits, project_points, rays_for, render_radiance, shadow_factor
from .sensor import SensorModel, expose, srgb_to_linear


def pad_target(pad, colour_jitter=12.0, seed=0):
    """The quadrant pad (or a plain white rectangle) as a target; colour_jitter in sRGB levels."""
    W, H = pad.width_m / 2, pad.height_m / 2
    rng = np.random.default_rng(seed)
    if pad.has_quadrants():
        refs = np.array([np.asarray(_core.colour_bgr(c)) for c in pad.quadrants], float)
        refs = srgb_to_linear(np.clip(refs + rng.uniform(-colour_jitter, colour_jitter, refs.shape), 0, 255))
    else:
        refs = None
    white = float(srgb_to_linear(235.0))

    def colour_at(X, Y):
        inside = (np.abs(X) <= W) & (np.abs(Y) <= H)
        if refs is None:
            return inside, np.full(X.shape + (3,), white)
        q = np.where(Y > 0, 0, 2) + np.where(X > 0, 1, 0)  # TL TR BL BR
        return inside, refs[q]

    return colour_at, (W, H)


def tag_target(bits, cell_m, dark=30.0, light=230.0):
    """A square binary marker: ``bits`` is an N x N bool grid (True = light), row 0 at the top (+y),
    column 0 at the left (-x); each cell ``cell_m`` metres; dark and light in sRGB levels."""
    bits = np.asarray(bits, bool)
    dark, light = float(srgb_to_linear(dark)), float(srgb_to_linear(light))
    n = bits.shape[0]
    half = n * cell_m / 2

    def colour_at(X, Y):
        inside = (np.abs(X) <= half) & (np.abs(Y) <= half)
        col = np.clip(np.floor((X + half) / cell_m).astype(np.int64), 0, n - 1)
        row = np.clip(np.floor((half - Y) / cell_m).astype(np.int64), 0, n - 1)
        v = np.where(bits[row, col], light, dark)
        return inside, np.repeat(v[..., None], 3, axis=-1)

    return colour_at, (half, half)


def target_box(camera, R_pad_cam, position_m, half, margin=2):
    """Integer pixel window (x0, y0, x1, y1) covering the target's distorted outline, or None."""
    W, H = half
    s = np.linspace(-1, 1, 101)
    outline = np.concatenate([np.stack([s * W, np.full_like(s, H)], 1), np.stack([s * W, np.full_like(s, -H)], 1),
                              np.stack([np.full_like(s, W), s * H], 1), np.stack([np.full_like(s, -W), s * H], 1)])
    px = project_points(camera, R_pad_cam, position_m, np.c_[outline, np.zeros(len(outline))])
    if not np.isfinite(px).all():
        return (0, 0, camera.width, camera.height)  # part of it behind the camera: search everywhere
    x0 = int(np.floor(px[:, 0].min())) - margin
    y0 = int(np.floor(px[:, 1].min())) - margin
    x1 = int(np.ceil(px[:, 0].max())) + margin + 1
    y1 = int(np.ceil(px[:, 1].max())) + margin + 1
    x0, y0 = max(0, x0), max(0, y0)
    x1, y1 = min(camera.width, x1), min(camera.height, y1)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def render_composite(camera, R_pad_cam, position_m, target, *, ground: Ground | None = None, supersample=3, seed=0,
                     blur_sigma=0.0, motion_blur_px=0.0, motion_angle_deg=0.0, noise_sigma=0.0, jpeg_quality=None,
                     exposure=1.0, white_balance=(1.0, 1.0, 1.0), vignette=0.0, shadow=None,
                     sensor: SensorModel | None = None):
    """Renders the ground plus ``target`` (a ``(colour_at, half)`` pair) through the camera: ``sensor``, or
    the effect keywords as in ``render.render_frame``. Returns the BGR image; get the truth from
    ``render.pad_truth`` (the pad) or ``project_points`` (any target's corners)."""
    model = _effects_model(sensor, dict(blur_sigma=blur_sigma, motion_blur_px=motion_blur_px,
                                        motion_angle_deg=motion_angle_deg, noise_sigma=noise_sigma,
                                        jpeg_quality=jpeg_quality, exposure=exposure, white_balance=white_balance,
                                        vignette=vignette))
    return expose(composite_radiance(camera, R_pad_cam, position_m, target, ground=ground, supersample=supersample,
                                     seed=seed, shadow=shadow), model, seed + 1)


def composite_radiance(camera, R_pad_cam, position_m, target, *, ground: Ground | None = None, supersample=3, seed=0,
                       shadow=None):
    """The linear-light radiance (H x W x 3 float32 BGR) of the ground plus ``target``, before the camera."""
    colour_at, half = target
    R = np.asarray(R_pad_cam, float)
    C = np.asarray(position_m, float)
    base, _ = render_radiance(camera, _core.pad_preset("paper"), R, C, ground=ground or Ground(seed=seed), supersample=1,
                              seed=seed, draw_pad=False, shadow=shadow)
    img = base.astype(np.float64)
    win = target_box(camera, R, C, half)
    if win is not None:
        x0, y0, x1, y1 = win
        rays = rays_for(camera, supersample)[y0:y1, x0:x1]  # h, w, ss, ss, 3
        X, Y, hit = ground_hits(rays, R, C)
        inside, col = colour_at(X, Y)
        inside &= hit
        if shadow is not None:  # the same shadow render_radiance casts, over the target too
            col = col * shadow_factor(shadow, X, Y)[..., None]
        cover = inside.mean(axis=(2, 3))
        tcol = (col * inside[..., None]).sum(axis=(2, 3)) / np.maximum(inside.sum(axis=(2, 3)), 1)[..., None]
        patch = img[y0:y1, x0:x1]
        img[y0:y1, x0:x1] = patch * (1 - cover[..., None]) + tcol * cover[..., None]
    return np.ascontiguousarray(img, dtype=np.float32)


__all__ = ["pad_target", "tag_target", "target_box", "render_composite", "composite_radiance"]
