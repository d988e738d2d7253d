"""Ray-cast renderer of the landing pad on a textured ground plane, with exact truth.

Every output pixel is supersampled: each sample's distorted pixel position is undistorted through
the camera model, cast as a ray from the camera centre and intersected with the ground (pad frame
z = 0). Inside the pad the sample takes its quadrant's colour, outside the ground texture's.
Then come the optics and sensor effects (blur, motion blur, exposure, white balance, vignetting,
noise, JPEG), all through the C++ core or numpy (no per-pixel Python loops).

Truth is analytic: corners are the distorted projections of the pad model's corners.
Conventions are the core's (see ``padpose/pose.hpp``): pad frame x right, y top, z up; the camera
centre ``position_m`` in the pad frame; ``R_pad_cam`` takes camera vectors to pad vectors.
"""
from __future__ import annotations

import functools
import glob
import os
from dataclasses import dataclass, field

import numpy as np

from .. import _core

DEFAULT_MOUNT = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


# ----------------------------------------------------------------------------- camera model in numpy
def _distort(cam, x, y):
    k1, k2, p1, p2, k3 = cam.dist
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return cam.fx * xd + cam.cx, cam.fy * yd + cam.cy


def _undistort(cam, u, v, iterations=30):
    """Vectorised inverse of the distortion (fixed point iteration)."""
    k1, k2, p1, p2, k3 = cam.dist
    xd = (u - cam.cx) / cam.fx
    yd = (v - cam.cy) / cam.fy
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x = (xd - dx) / radial
        y = (yd - dy) / radial
    return x, y


@functools.lru_cache(maxsize=8)
def _rays(fx, fy, cx, cy, dist, width, height, ss):
    cam = _core.Camera(fx, fy, cx, cy, list(dist), width, height)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    u = (np.arange(width)[None, :, None, None] + off[None, None, None, :])
    v = (np.arange(height)[:, None, None, None] + off[None, None, :, None])
    u, v = np.broadcast_arrays(u, v)
    x, y = _undistort(cam, u.astype(np.float64), v.astype(np.float64))
    # float32: 1e-7 relative is far below a pixel at any height, and halves the memory traffic.
    rays = np.stack([x, y, np.ones_like(x)], axis=-1).astype(np.float32)  # H, W, ss, ss, 3
    rays.setflags(write=False)
    return rays


def rays_for(camera, ss):
    return _rays(camera.fx, camera.fy, camera.cx, camera.cy, tuple(camera.dist), camera.width, camera.height, ss)


@functools.lru_cache(maxsize=16)
def max_radius2(dist) -> float:
    """The squared normalised radius where the radial distortion stops growing: the first positive
    root of d(r (1 + k1 r^2 + k2 r^4 + k3 r^6))/dr = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 (s = r^2);
    inf where there is none.

    Past it the polynomial folds back: the rpi_v2 calibration (k1 0.17, k2 -0.27, k3 -0.20) peaks
    at r = 0.87, about the image corner, and sends a point at r = 1.2, far outside the view, to
    r = 0.1, near the image centre. No real lens images such a point, so it has no pixel."""
    k1, k2, _, _, k3 = (float(v) for v in dist)
    roots = np.roots([7 * k3, 5 * k2, 3 * k1, 1.0]) if (k1 or k2 or k3) else []
    s = [r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0]
    return float(min(s)) if s else float("inf")


def project_points(camera, R_pad_cam, position_m, pts_pad):
    """Pad-frame points (N x 3) to distorted pixels (N x 2); NaN where behind the camera or beyond
    the radius where the distortion model folds back (``max_radius2``)."""
    R_cam_pad = np.asarray(R_pad_cam).T
    pc = (np.asarray(pts_pad, float) - np.asarray(position_m, float)) @ R_cam_pad.T
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = pc[:, 0] / z, pc[:, 1] / z
    u, v = _distort(camera, x, y)
    out = np.stack([u, v], axis=1)
    with np.errstate(invalid="ignore"):
        out[(z <= 0) | ~(x * x + y * y <= max_radius2(tuple(camera.dist)))] = np.nan
    return out


def pose_from_attitude(height_m, x_m=0.0, y_m=0.0, yaw_rad=0.0, pitch_rad=0.0, roll_rad=0.0, mount=DEFAULT_MOUNT):
    """R_pad_cam, position_m of a camera on a vehicle at (x, y, height) over the pad, heading yaw in the
    pad NED frame (N = pad +y, E = pad +x), with roll and pitch (radians)."""
    R = _core.pad_cam_from_attitude(_core.Attitude(roll_rad, pitch_rad, 0.0), yaw_rad, np.asarray(mount, float))
    return np.asarray(R), np.array([x_m, y_m, height_m], float)


# ----------------------------------------------------------------------------- ground textures
@dataclass
class Ground:
    """Ground texture: ``kind`` is "procedural" (seeded fractal noise) or "photo" (tiles of a real
    photo); ``metres_per_texel`` sets the scale of a photo on the ground."""

    kind: str = "procedural"
    seed: int = 0
    photo: np.ndarray | None = None
    metres_per_texel: float = 0.01
    palette: tuple = ((70, 110, 90), (95, 125, 120), (60, 80, 75))  # BGR
    _grids: list = field(default_factory=list, repr=False)

    def __post_init__(self):
        if self.kind == "procedural":
            rng = np.random.default_rng(self.seed)
            # Octaves: (cell size in metres, amplitude); colour from a seeded palette blend.
            self._grids = [(cell, amp, rng.random((64, 64, 3))) for cell, amp in
                           ((4.0, 0.5), (1.0, 0.3), (0.25, 0.15), (0.06, 0.08))]
            pal = np.array(self.palette, float) * rng.uniform(0.7, 1.4, size=(1, 3))
            self._palette = np.clip(pal, 10, 240)
        elif self.kind == "photo":
            if self.photo is None:
                raise ValueError("Ground(kind='photo') needs a photo array")
            self._tex = np.asarray(self.photo, np.float32)
        else:
            raise ValueError(f"unknown ground kind {self.kind!r} (procedural or photo)")

    @staticmethod
    def _bilinear(grid, gx, gy):
        h, w = grid.shape[:2]
        x0 = np.floor(gx).astype(np.int64)
        y0 = np.floor(gy).astype(np.int64)
        fx = (gx - x0)[..., None]
        fy = (gy - y0)[..., None]
        x0m, x1m, y0m, y1m = x0 % w, (x0 + 1) % w, y0 % h, (y0 + 1) % h
        return ((1 - fy) * ((1 - fx) * grid[y0m, x0m] + fx * grid[y0m, x1m])
                + fy * ((1 - fx) * grid[y1m, x0m] + fx * grid[y1m, x1m]))

    def colour(self, X, Y):
        if self.kind == "photo":
            # Mirror-tiled photo: no seams.
            h, w = self._tex.shape[:2]
            gx = np.abs(((X / self.metres_per_texel) % (2 * w)) - w)
            gy = np.abs(((Y / self.metres_per_texel) % (2 * h)) - h)
            return self._bilinear(self._tex, np.clip(gx, 0, w - 1.001), np.clip(gy, 0, h - 1.001))
        t = np.zeros(X.shape + (3,))
        for cell, amp, grid in self._grids:
            t += amp * self._bilinear(grid, X / cell, Y / cell)
        t = np.clip(t / 1.03, 0, 1)
        # Blend the palette: t channel 0 picks between the first two colours, channel 1 adds the third.
        p = self._palette
        c = p[0] * (1 - t[..., :1]) + p[1] * t[..., :1]
        c = c * (1 - 0.5 * t[..., 1:2]) + p[2] * 0.5 * t[..., 1:2]
        return c * (0.75 + 0.5 * t[..., 2:3])


def find_data_dir():
    """``$PADPOSE_DATA``, else the first ``shared/data`` beside a folder above this file (the source tree
    and a build tree both sit under the project's root, beside ``shared/``), else None."""
    env = os.environ.get("PADPOSE_DATA")
    if env:
        return env
    d = os.path.dirname(os.path.abspath(__file__))
    while True:
        cand = os.path.join(d, "shared", "data")
        if os.path.isdir(cand):
            return cand
        parent = os.path.dirname(d)
        if parent == d:
            return None
        d = parent


def photo_grounds(data_dir=None, limit=None):
    """Ground photos from the shared real-image folder (never copied into the repository).
    Returns a list of BGR arrays; empty where the folder is absent."""
    d = data_dir or find_data_dir()
    if d is None:
        return []
    files = sorted(glob.glob(os.path.join(d, "helipad-frames", "images", "*.jpg")))
    files += sorted(glob.glob(os.path.join(d, "chessboard-left", "*.jpg")))
    out = []
    for f in files[: limit or len(files)]:
        try:
            out.append(_core.imread(f))
        except ValueError:
            continue
    return out


# ----------------------------------------------------------------------------- the render
def pad_truth(camera, pad, R_pad_cam, position_m):
    """Exact truth for a pose: corners (pad order), the 9 model points, tight box of the outline."""
    pts = np.asarray(pad.points())
    px = project_points(camera, R_pad_cam, position_m, pts)
    # Tight box of the distorted outline: sample the four sides densely.
    W, H = pad.width_m / 2, pad.height_m / 2
    s = np.linspace(-1, 1, 201)
    outline = np.concatenate([np.stack([s * W, np.full_like(s, H)], 1), np.stack([s * W, np.full_like(s, -H)], 1),
                              np.stack([np.full_like(s, W), s * H], 1), np.stack([np.full_like(s, -W), s * H], 1)])
    opx = project_points(camera, R_pad_cam, position_m, np.c_[outline, np.zeros(len(outline))])
    R = np.asarray(R_pad_cam)
    t_cam_pad = -R.T @ np.asarray(position_m, float)
    truth = {
        "corners_px": px[:4].tolist(),
        "points_px": px.tolist(),
        "position_m": list(map(float, position_m)),
        "R_pad_cam": R.tolist(),
        "t_cam_pad": t_cam_pad.tolist(),
        "pad_px": float(np.nanmax(opx[:, 0]) - np.nanmin(opx[:, 0])) if np.isfinite(opx).all() else 0.0,
    }
    if np.isfinite(opx).all():
        x0, y0 = np.min(opx, axis=0)
        x1, y1 = np.max(opx, axis=0)
        # Box edges at pixel boundaries: a pixel centre u covers [u - 0.5, u + 0.5].
        truth["bbox"] = [float(x0 + 0.5), float(y0 + 0.5), float(x1 - x0), float(y1 - y0)]
        truth["bbox"] = [float(x0), float(y0), float(x1 - x0), float(y1 - y0)]
        inside = (x0 >= 0) and (y0 >= 0) and (x1 <= camera.width - 1) and (y1 <= camera.height - 1)
    else:
        truth["bbox"] = None
        inside = False
    truth["visible"] = bool(inside)
    return truth


def apply_camera_effects(img, camera, rng, *, exposure=1.0, white_balance=(1.0, 1.0, 1.0), vignette=0.0,
                         blur_sigma=0.0, motion_blur_px=0.0, motion_angle_deg=0.0, noise_sigma=0.0, jpeg_quality=None):
    """The optics and sensor chain on a float BGR image of the scene (0-255): exposure, white balance,
    vignetting, optics blur, motion blur, noise (drawn from ``rng``), JPEG. Returns uint8, C-contiguous."""
    img = img * exposure * np.asarray(white_balance, float)[None, None, :]
    if vignette > 0:
        yy, xx = np.mgrid[0:camera.height, 0:camera.width]
        r2 = ((xx - camera.cx) ** 2 + (yy - camera.cy) ** 2) / (camera.width / 2) ** 2
        img = img * (1.0 - vignette * r2)[..., None]
    img = np.clip(img, 0, 255).astype(np.uint8)
    if blur_sigma > 0:
        img = _core.gaussian_blur(img, blur_sigma)
    if motion_blur_px >= 1:
        img = _core.motion_blur(img, motion_blur_px, motion_angle_deg)
    if noise_sigma > 0:
        img = np.clip(img + rng.normal(0, noise_sigma, img.shape), 0, 255).astype(np.uint8)
    if jpeg_quality:
        img = _core.imdecode(_core.imencode(np.ascontiguousarray(img), ".jpg", int(jpeg_quality)))
    return np.ascontiguousarray(img)


def render_frame(camera, pad, R_pad_cam, position_m, *, ground: Ground | None = None, supersample=3, seed=0,
                 blur_sigma=0.0, motion_blur_px=0.0, motion_angle_deg=0.0, noise_sigma=0.0, jpeg_quality=None,
                 exposure=1.0, white_balance=(1.0, 1.0, 1.0), vignette=0.0, shadow=None, colour_jitter=12.0,
                 draw_pad=True):
    """Renders one frame. Returns (image uint8 BGR H x W x 3, truth dict).

    shadow: None or (strength 0-1, offset_m, angle_deg) -- a straight-edged shadow over part of the pad.
    colour_jitter: per-frame random change of each printed colour (BGR levels), so the renders never
    match the labeller's reference colours exactly.
    """
    rng = np.random.default_rng(seed)
    ground = ground or Ground(seed=seed)
    rays = rays_for(camera, supersample)
    R = np.asarray(R_pad_cam, float)
    C = np.asarray(position_m, float)
    d = rays @ R.T.astype(np.float32)  # pad-frame directions
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -C[2] / d[..., 2]
    hit = lam > 0
    lam = np.where(hit, lam, 0.0)
    X = C[0] + lam * d[..., 0]
    Y = C[1] + lam * d[..., 1]
    # The ground is smooth at the scale of a pixel: its colour is taken once per pixel (at the mean of
    # the pixel's sample points); the pad's edges, which need it, get the full supersampling.
    n = supersample * supersample
    shade = np.ones(X.shape, np.float32)
    if shadow is not None:
        strength, offset, angle = shadow
        a = np.deg2rad(angle)
        shade = np.where(hit & ((np.cos(a) * X + np.sin(a) * Y) > offset), 1.0 - strength, 1.0)
    if draw_pad:
        W, H = pad.width_m / 2, pad.height_m / 2
        on = hit & (np.abs(X) <= W) & (np.abs(Y) <= H)
    else:
        on = np.zeros(X.shape, bool)
    ground_w = ((hit & ~on) * shade).sum(axis=(2, 3)) / n
    sky_w = (~hit).sum(axis=(2, 3)) / n
    Xp, Yp = X.mean(axis=(2, 3)), Y.mean(axis=(2, 3))
    img = ground.colour(Xp, Yp) * ground_w[..., None] + np.array([200.0, 190.0, 180.0]) * sky_w[..., None]
    if draw_pad:
        if pad.has_quadrants():
            q = np.where(Y > 0, 0, 2) + np.where(X > 0, 1, 0)  # TL TR BL BR
            refs = np.array([np.asarray(_core.colour_bgr(c)) for c in pad.quadrants], float)
            refs = np.clip(refs + rng.uniform(-colour_jitter, colour_jitter, refs.shape), 0, 255)
            for k in range(4):
                wk = ((on & (q == k)) * shade).sum(axis=(2, 3)) / n
                img += refs[k] * wk[..., None]
        else:
            img += np.array([235.0, 235.0, 235.0]) * ((on * shade).sum(axis=(2, 3)) / n)[..., None]
    img = apply_camera_effects(img, camera, rng, exposure=exposure, white_balance=white_balance, vignette=vignette,
                               blur_sigma=blur_sigma, motion_blur_px=motion_blur_px,
                               motion_angle_deg=motion_angle_deg, noise_sigma=noise_sigma, jpeg_quality=jpeg_quality)
    truth = pad_truth(camera, pad, R, C)
    return img, truth
