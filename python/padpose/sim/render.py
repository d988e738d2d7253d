"""Ray-cast renderer of the landing pad on a textured ground plane, with exact truth.

Every output pixel is supersampled: each sample's distorted pixel position is undistorted through
the camera model, cast as a ray from the camera centre and intersected with the ground (pad frame
z = 0). Inside the pad the sample takes its quadrant's colour, outside the ground texture's. Colours
are reflectances given as sRGB levels (0-255, what a photo or a colour name holds) and are turned into
linear light first, so the samples average as light does: ``render_radiance`` gives the scene's
linear-light radiance (1.0 = a white surface). ``render_frame`` then forms the camera's image of it
in the order physics applies it (``padpose.sim.sensor.expose``: optics PSF and motion blur on linear
light, colour filter array, shot and read noise, demosaic, white balance, tone curve, YUV 4:2:0, JPEG),
all in the C++ core or numpy (no per-pixel Python loops).

Truth is analytic: corners are the distorted projections of the pad model's corners.
Conventions are the core's (see ``padpose/pose.hpp``): pad frame x right, y top, z up; the camera
centre ``position_m`` in the pad frame; ``R_pad_cam`` takes camera vectors to pad vectors.
"""
from __future__ import annotations

import functools
import glob
import math
import os
from dataclasses import dataclass, field

import numpy as np

from .. import _core
from .sensor import SensorModel, expose, linear_to_srgb, model_from_effects, srgb_to_linear

DEFAULT_MOUNT = np.asarray(_core.PoseOptions().R_body_cam, float)  # R_body_cam: the core's default, straight down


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


def ground_hits(rays, R_pad_cam, position_m, dtype=np.float64):
    """Where camera-frame ``rays`` (..., 3) from the camera at ``position_m`` meet the pad plane z = 0:
    (X, Y, hit) in the pad frame, m; hit is False for rays that never reach it (X, Y are then the camera's).
    ``dtype``: the precision of the rotated directions (float32 for a whole frame's rays)."""
    C = position_m
    d = rays @ R_pad_cam.T.astype(dtype)  # pad-frame directions
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = -C[2] / d[..., 2]
    hit = lam > 0
    lam = np.where(hit, lam, 0.0)
    return C[0] + lam * d[..., 0], C[1] + lam * d[..., 1], hit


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
# Busy grounds, drawn at their true scale (metres), colours as sRGB levels (BGR).
BRICK = dict(length_m=0.215, height_m=0.065, joint_m=0.010, colours=((48, 62, 140), (40, 55, 120), (60, 80, 160),
                                                                       (55, 70, 110), (35, 45, 95)),
             mortar=(165, 170, 175))
GRAVEL = dict(cells_m=(0.035, 0.018, 0.009), palette=((95, 105, 115), (150, 155, 160), (60, 66, 72)))
TARMAC = dict(base=(58, 60, 62), cells_m=(0.03, 0.012), paint=(225, 228, 230), line_width_m=(0.10, 0.15))


def _hash01(a, b, seed):
    """A deterministic pseudo-random number in [0, 1) per integer pair (vectorised)."""
    h = (np.asarray(a, np.int64) * 73856093) ^ (np.asarray(b, np.int64) * 19349663) ^ (seed * 83492791)
    h = (h ^ (h >> 13)) * 1274126177
    return ((h ^ (h >> 16)) & 0xFFFFFF) / float(1 << 24)


def _covered(x, lo, hi, period, width):
    """The fraction of [lo, hi] (box-filtered) covered by stripes [k period, k period + width) (vectorised)."""
    def F(t):
        return np.floor(t / period) * width + np.minimum(np.mod(t, period), width)
    span = np.maximum(hi - lo, 1e-12)
    return np.where(hi - lo > 1e-9, (F(hi) - F(lo)) / span, (np.mod(x, period) < width).astype(float))


@dataclass
class Ground:
    """Ground texture at its true scale on the ground (pad frame, metres):

    - "procedural": seeded fractal noise (smooth at the scale of a pixel);
    - "photo": a real photo, mirror-tiled, ``metres_per_texel`` of ground per texel;
    - "brick": stretcher-bond brick paving (215 x 65 mm bricks, 10 mm mortar joints), each brick its own colour;
    - "gravel": stones of 1-4 cm (noise octaves of 35, 18 and 9 mm cells);
    - "tarmac": dark asphalt with two white painted lines 10-15 cm wide.

    ``angle_deg`` / ``offset_m`` turn and shift the texture on the ground (0: a brick course or a painted
    line runs along the pad's sides, the hardest case for a corner). Texture finer than a pixel is averaged
    (``radiance(..., footprint)``): a photo's mip levels, box-filtered joints and paint, noise octaves damped."""

    kind: str = "procedural"
    seed: int = 0
    photo: np.ndarray | None = None
    metres_per_texel: float = 0.01
    palette: tuple = ((70, 110, 90), (95, 125, 120), (60, 80, 75))  # BGR
    angle_deg: float = 0.0
    offset_m: tuple = (0.0, 0.0)
    _grids: list = field(default_factory=list, repr=False)

    def __post_init__(self):
        rng = np.random.default_rng(self.seed)
        if self.kind == "procedural":
            # Octaves: (cell size in metres, amplitude); colour from a seeded palette blend.
            self._grids = [(cell, amp, rng.random((64, 64, 3))) for cell, amp in
                           ((4.0, 0.5), (1.0, 0.3), (0.25, 0.15), (0.06, 0.08))]
            pal = np.array(self.palette, float) * rng.uniform(0.7, 1.4, size=(1, 3))
            self._palette = np.clip(pal, 10, 240)
        elif self.kind == "photo":
            if self.photo is None:
                raise ValueError("Ground(kind='photo') needs a photo array")
            photo = np.asarray(self.photo)
            # The photo's levels are sRGB-encoded; its texels are averaged as light: linear first.
            tex = srgb_to_linear(photo if photo.dtype == np.uint8 else np.clip(photo, 0, 255)).astype(np.float32)
            if tex.ndim == 2:
                tex = np.repeat(tex[..., None], 3, axis=2)
            self._mips = [tex]
            while min(self._mips[-1].shape[:2]) >= 4:
                t = self._mips[-1]
                h2, w2 = t.shape[0] // 2 * 2, t.shape[1] // 2 * 2
                t = t[:h2, :w2]
                self._mips.append(0.25 * (t[0::2, 0::2] + t[1::2, 0::2] + t[0::2, 1::2] + t[1::2, 1::2]))
            self._tex = tex
        elif self.kind == "brick":
            self._brick_shade = float(rng.uniform(0.8, 1.15))
        elif self.kind == "gravel":
            self._grids = [(cell, rng.random((97, 97, 3))) for cell in GRAVEL["cells_m"]]
        elif self.kind == "tarmac":
            self._grids = [(cell, rng.random((97, 97, 1))) for cell in TARMAC["cells_m"]]
            # Two painted lines: one through the pad's neighbourhood, one farther off.
            self._lines = [(float(rng.uniform(-1.0, 1.0)), float(rng.uniform(*TARMAC["line_width_m"]))),
                           (float(rng.uniform(2.5, 4.0)) * float(rng.choice([-1, 1])), float(rng.uniform(*TARMAC["line_width_m"])))]
        else:
            raise ValueError(f"unknown ground kind {self.kind!r} (procedural, photo, brick, gravel, tarmac)")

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

    def colour(self, X, Y, footprint=None):
        """sRGB levels (0-255, BGR) of the ground at pad-frame points (metres)."""
        return linear_to_srgb(self.radiance(X, Y, footprint))

    def radiance(self, X, Y, footprint=None):
        """Linear-light reflectance (BGR, 1.0 = white) of the ground at pad-frame points (metres). footprint:
        the metres of ground one pixel spans there (an array like X, or a number; None: point samples)."""
        X = np.asarray(X, float)
        Y = np.asarray(Y, float)
        if self.angle_deg or self.offset_m[0] or self.offset_m[1]:
            a = math.radians(self.angle_deg)
            X, Y = (math.cos(a) * X + math.sin(a) * Y + self.offset_m[0],
                    -math.sin(a) * X + math.cos(a) * Y + self.offset_m[1])
        fp = np.zeros(X.shape) if footprint is None else np.broadcast_to(np.asarray(footprint, float), X.shape)
        if self.kind == "photo":
            return self._photo(X, Y, fp)
        if self.kind == "brick":
            return self._brick(X, Y, fp)
        if self.kind == "gravel":
            return self._gravel(X, Y, fp)
        if self.kind == "tarmac":
            return self._tarmac(X, Y, fp)
        t = np.zeros(X.shape + (3,))
        for cell, amp, grid in self._grids:
            t += amp * self._bilinear(grid, X / cell, Y / cell)
        t = np.clip(t / 1.03, 0, 1)
        # Blend the palette: t channel 0 picks between the first two colours, channel 1 adds the third.
        p = self._palette
        c = p[0] * (1 - t[..., :1]) + p[1] * t[..., :1]
        c = c * (1 - 0.5 * t[..., 1:2]) + p[2] * 0.5 * t[..., 1:2]
        return srgb_to_linear(np.clip(c * (0.75 + 0.5 * t[..., 2:3]), 0, 255))

    def _photo(self, X, Y, fp):
        # Mirror-tiled photo (no seams); each point reads the mip level whose texels match its footprint.
        level = np.clip(np.floor(np.log2(np.maximum(fp, 1e-12) / self.metres_per_texel)), 0, len(self._mips) - 1).astype(int)
        out = np.empty(X.shape + (3,), np.float64)
        for L in np.unique(level):
            sel = level == L
            tex = self._mips[L]
            h, w = tex.shape[:2]
            m = self.metres_per_texel * self._tex.shape[1] / w  # this level's texel on the ground
            gx = np.abs(((X[sel] / m) % (2 * w)) - w)
            gy = np.abs(((Y[sel] / m) % (2 * h)) - h)
            out[sel] = self._bilinear(tex, np.clip(gx, 0, w - 1.001), np.clip(gy, 0, h - 1.001))
        return out

    def _brick(self, X, Y, fp):
        b = BRICK
        px, py = b["length_m"] + b["joint_m"], b["height_m"] + b["joint_m"]
        row = np.floor(Y / py).astype(np.int64)
        shift = np.where(row % 2 == 0, 0.0, 0.5 * px)
        col = np.floor((X + shift) / px).astype(np.int64)
        half = 0.5 * fp
        # Joints (box-filtered over the footprint): horizontal courses, then the vertical joints of this course.
        jy = _covered(Y, Y - half, Y + half, py, b["joint_m"])
        jx = _covered(X + shift, X + shift - half, X + shift + half, px, b["joint_m"])
        mortar = 1 - (1 - jy) * (1 - jx)
        cols = srgb_to_linear(np.array(b["colours"], float)) * self._brick_shade
        pick = (_hash01(row, col, self.seed) * len(cols)).astype(int)
        vary = 0.85 + 0.3 * _hash01(col, row, self.seed + 1)
        own = cols[pick] * vary[..., None]
        # Many bricks in one pixel: their mean colour.
        a = np.clip(1.0 - fp / (2 * b["height_m"]), 0.0, 1.0)[..., None]
        brick = a * own + (1 - a) * cols.mean(axis=0) * 1.0
        return brick * (1 - mortar[..., None]) + srgb_to_linear(np.array(b["mortar"], float)) * mortar[..., None]

    def _gravel(self, X, Y, fp):
        t = np.zeros(X.shape + (3,))
        for k, (cell, grid) in enumerate(self._grids):
            damp = np.minimum(1.0, cell / np.maximum(fp, 1e-12))[..., None]  # a box filter's damping of finer noise
            t += (0.5 ** k) * damp * (self._bilinear(grid, X / cell, Y / cell) - 0.5)
        p = srgb_to_linear(np.array(GRAVEL["palette"], float))
        u = np.clip(0.5 + 1.2 * t, 0, 1)
        return p[2] + (p[1] - p[2]) * u[..., :1] * (0.6 + 0.4 * u[..., 1:2]) + (p[0] - p[2]) * 0.3 * u[..., 2:3]

    def _tarmac(self, X, Y, fp):
        t = np.zeros(X.shape)
        for k, (cell, grid) in enumerate(self._grids):
            damp = np.minimum(1.0, cell / np.maximum(fp, 1e-12))
            t += (0.6 ** k) * damp * (self._bilinear(grid, X / cell, Y / cell)[..., 0] - 0.5)
        base = srgb_to_linear(np.array(TARMAC["base"], float)) * (1 + 0.8 * t)[..., None]
        paint = np.zeros(X.shape)
        half = 0.5 * np.maximum(fp, 1e-9)
        for off, width in self._lines:  # lines along the texture's x axis, at y = off
            lo, hi = np.maximum(Y - half, off), np.minimum(Y + half, off + width)
            paint = np.maximum(paint, np.clip((hi - lo) / (2 * half), 0, 1))
        return base * (1 - paint[..., None]) + srgb_to_linear(np.array(TARMAC["paint"], float)) * paint[..., None]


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


HELIPAD_PRINT_M = 0.19  # the printed octagonal helipad of helipad-photos / helipad-frames: an A4 sheet's width


def true_scale_photos(data_dir=None, limit=None):
    """Real photos as ground at their true scale: [(name, BGR array, metres per texel)], empty where the shared
    folder is absent. helipad-photos (floor tiles, furniture) and helipad-frames (a desk): the printed
    helipad in each is taken as 0.19 m across (its label box's longer side), which puts the floor tiles at
    about 0.6 m; chessboard-left: the 25 mm squares through OpenCV's calibration of those views (the
    board's distance / fx). A photo is of a floor seen obliquely: its scale is the printed sheet's, a mean."""
    d = data_dir or find_data_dir()
    if d is None:
        return []
    out = []
    for sub, (W, H) in (("helipad-photos", (640, 360)), ("helipad-frames", (600, 400))):
        for f in sorted(glob.glob(os.path.join(d, sub, "images", "*.jpg"))):
            lab = os.path.join(d, sub, "labels", os.path.splitext(os.path.basename(f))[0] + ".txt")
            try:
                with open(lab) as fh:
                    rows = [r.split() for r in fh if len(r.split()) >= 5]
                img = _core.imread(f)
            except (OSError, ValueError):
                continue
            if not rows:
                continue
            side = max(float(rows[0][3]) * img.shape[1], float(rows[0][4]) * img.shape[0])
            if side > 8:
                out.append((f"{sub}/{os.path.basename(f)}", img, HELIPAD_PRINT_M / side))
    cal = os.path.join(d, "chessboard-left", "left_intrinsics.yml")
    if os.path.exists(cal):
        try:
            cam = _core.load_camera(cal)
            fs = _read_extrinsics(cal)
        except (OSError, ValueError):
            fs = []
        for f, tz in zip(sorted(glob.glob(os.path.join(d, "chessboard-left", "left*.jpg"))), fs):
            try:
                out.append((f"chessboard-left/{os.path.basename(f)}", _core.imread(f), tz / cam.fx))
            except ValueError:
                continue
    # Interleaved by source, so a short list still holds each kind.
    by = {}
    for o in out:
        by.setdefault(o[0].split("/")[0], []).append(o)
    mixed = [x for group in zip(*by.values()) for x in group] if by else []
    rest = [o for o in out if o not in mixed]
    mixed += rest
    return mixed[: limit or len(mixed)]


def _read_extrinsics(path):
    """The board distances (t_z, m) of each view in OpenCV's calibration file (extrinsic_parameters rows:
    rvec, tvec)."""
    import re

    with open(path) as f:
        text = f.read()
    m = re.search(r"extrinsic_parameters:.*?data:\s*\[(.*?)\]", text, re.S)
    if not m:
        return []
    v = [float(x) for x in m.group(1).replace("\n", " ").split(",") if x.strip()]
    return [v[k + 5] for k in range(0, len(v) - 5, 6)]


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


SKY_LEVELS = (200.0, 190.0, 180.0)  # BGR sRGB levels of what a ray that misses the ground sees


def _effects_model(sensor, effects):
    """The SensorModel of a render: ``sensor`` as given, or the effect keywords (``model_from_effects``).
    Both at once is an error: the keywords would be silently ignored."""
    defaults = dict(blur_sigma=0.0, motion_blur_px=0.0, motion_angle_deg=0.0, noise_sigma=0.0, jpeg_quality=None,
                    exposure=1.0, white_balance=(1.0, 1.0, 1.0), vignette=0.0)
    if sensor is not None:
        changed = [k for k, v in effects.items() if v != defaults[k] and not (k == "white_balance" and tuple(v) == defaults[k])]
        if changed:
            raise ValueError(f"render: give either sensor= or the effect keywords ({', '.join(changed)}), not both")
        return sensor
    return model_from_effects(**effects)


def render_radiance(camera, pad, R_pad_cam, position_m, *, ground: Ground | None = None, supersample=3, seed=0,
                    shadow=None, colour_jitter=12.0, draw_pad=True):
    """The scene's linear-light radiance seen through the camera's geometry (rays, distortion), each pixel
    the mean of its supersamples. Returns (H x W x 3 float32 BGR, 1.0 = a white surface; truth dict).

    shadow: None or (strength 0-1, offset_m, angle_deg) -- a straight-edged shadow over part of the scene
    (the light there scaled by 1 - strength); or (strength, offset_m, angle_deg, penumbra_m): its edge
    ramps over penumbra_m metres on the ground, as a shadow cast by a real (not point) sun does.
    colour_jitter: per-frame random change of each printed colour (sRGB levels), so the renders never
    match the labeller's reference colours exactly."""
    rng = np.random.default_rng(seed)
    ground = ground or Ground(seed=seed)
    rays = rays_for(camera, supersample)
    R = np.asarray(R_pad_cam, float)
    C = np.asarray(position_m, float)
    X, Y, hit = ground_hits(rays, R, C, np.float32)
    # The ground is smooth at the scale of a pixel: its colour is taken once per pixel (at the mean of
    # the pixel's sample points); the pad's edges, which need it, get the full supersampling.
    n = supersample * supersample
    shade = shadow_factor(shadow, X, Y, hit)
    if draw_pad:
        W, H = pad.width_m / 2, pad.height_m / 2
        on = hit & (np.abs(X) <= W) & (np.abs(Y) <= H)
    else:
        on = np.zeros(X.shape, bool)
    ground_w = ((hit & ~on) * shade).sum(axis=(2, 3)) / n
    sky_w = (~hit).sum(axis=(2, 3)) / n
    Xp, Yp = X.mean(axis=(2, 3)), Y.mean(axis=(2, 3))
    img = ground.radiance(Xp, Yp, pixel_footprint(Xp, Yp)) * ground_w[..., None] + srgb_to_linear(np.array(SKY_LEVELS)) * sky_w[..., None]
    if draw_pad:
        if pad.has_quadrants():
            q = np.where(Y > 0, 0, 2) + np.where(X > 0, 1, 0)  # TL TR BL BR
            refs = np.array([np.asarray(_core.colour_bgr(c)) for c in pad.quadrants], float)
            refs = srgb_to_linear(np.clip(refs + rng.uniform(-colour_jitter, colour_jitter, refs.shape), 0, 255))
            for k in range(4):
                wk = ((on & (q == k)) * shade).sum(axis=(2, 3)) / n
                img += refs[k] * wk[..., None]
        else:
            img += srgb_to_linear(np.array([235.0, 235.0, 235.0])) * ((on * shade).sum(axis=(2, 3)) / n)[..., None]
    truth = pad_truth(camera, pad, R, C)
    return np.ascontiguousarray(img, dtype=np.float32), truth


def pixel_footprint(Xp, Yp):
    """The metres of ground each pixel spans (the larger step to its neighbours, from its centre's ground point)."""
    with np.errstate(invalid="ignore"):
        du = np.hypot(np.gradient(Xp, axis=1), np.gradient(Yp, axis=1))
        dv = np.hypot(np.gradient(Xp, axis=0), np.gradient(Yp, axis=0))
    fp = np.maximum(du, dv)
    return np.where(np.isfinite(fp), fp, 0.0)


def shadow_factor(shadow, X, Y, hit=None):
    """The light's scale (1 in the sun, 1 - strength in the shadow) at pad-frame points, for ``shadow`` =
    None, (strength, offset_m, angle_deg) or (strength, offset_m, angle_deg, penumbra_m)."""
    if shadow is None:
        return np.ones(np.shape(X), np.float32)
    strength, offset, angle = shadow[:3]
    pen = float(shadow[3]) if len(shadow) > 3 else 0.0
    a = np.deg2rad(angle)
    s = np.cos(a) * X + np.sin(a) * Y - offset
    inside = np.clip(0.5 + s / pen, 0.0, 1.0) if pen > 0 else (s > 0).astype(np.float32)
    f = 1.0 - strength * inside
    if hit is not None:
        f = np.where(hit, f, 1.0)
    return f.astype(np.float32)


def render_frame(camera, pad, R_pad_cam, position_m, *, ground: Ground | None = None, supersample=3, seed=0,
                 blur_sigma=0.0, motion_blur_px=0.0, motion_angle_deg=0.0, noise_sigma=0.0, jpeg_quality=None,
                 exposure=1.0, white_balance=(1.0, 1.0, 1.0), vignette=0.0, shadow=None, colour_jitter=12.0,
                 draw_pad=True, sensor: SensorModel | None = None):
    """Renders one frame: ``render_radiance``, then the camera (``sensor.expose``). Returns (image uint8
    BGR H x W x 3, truth dict).

    sensor: the camera's optics, sensor and ISP (``sensor.SensorModel()``: the whole Pi camera); or, without
    it, the effect keywords (blur_sigma, motion_blur_px, motion_angle_deg, noise_sigma, jpeg_quality,
    exposure, white_balance, vignette) and no others, in the camera's order (``sensor.model_from_effects``).
    The noise is drawn from ``seed``. shadow, colour_jitter, draw_pad: see ``render_radiance``.
    """
    model = _effects_model(sensor, dict(blur_sigma=blur_sigma, motion_blur_px=motion_blur_px,
                                        motion_angle_deg=motion_angle_deg, noise_sigma=noise_sigma,
                                        jpeg_quality=jpeg_quality, exposure=exposure, white_balance=white_balance,
                                        vignette=vignette))
    rad, truth = render_radiance(camera, pad, R_pad_cam, position_m, ground=ground, supersample=supersample, seed=seed,
                                 shadow=shadow, colour_jitter=colour_jitter, draw_pad=draw_pad)
    return expose(rad, model, seed), truth
