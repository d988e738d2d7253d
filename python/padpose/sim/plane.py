"""The simulator's fast render, for real-time sequences (the closed loop against ArduPilot, ``padpose sitl``).

The ground with the pad on it is one plane, so a frame is one ray-plane intersection and a texture read per
sample (``_core.PlaneRenderer``, C++). The plane is held as a clipmap: textures of 512 x 512 texels
centred on the pad, from 0.5 mm to 128 mm a texel, each twice the last; every sample reads the two levels
whose texel sizes bracket its footprint (trilinear mipmapping), so the pad's edges are filtered alike from
0.5 m to 60 m of height, and the ground far from the pad comes from the coarse levels.

Everything in the texture is linear light (reflectance x illumination, 1.0 = white at exposure 1); the
pad's edges are area-sampled exactly in every level (its sides lie on texel rows and columns of the pad
frame). The frame then goes through the camera's sensor chain (``padpose.sim.sensor``).

Truth is the same as every other render's: ``padpose.sim.render.pad_truth`` (analytic projections).
"""
from __future__ import annotations

import math

import numpy as np

from .. import _core
from .render import Ground, pad_truth
from .sensor import SensorModel, expose, srgb_to_linear

TEXELS = 512      # texels a side of each level (3 MB of float32: the levels stay in cache)
FINEST_M = 0.0005 # the finest level's texel, m (a sample's footprint at 0.5 m of height)
N_LEVELS = 9      # up to 128 mm a texel, 65 m across
LOD_BIAS = -1.5   # read levels about 2.8x finer than a sample's footprint (see PlaneCamera)
ARTWORK_PX_PER_CELL = 48  # a marker's cells drawn this many pixels a side (0.4 mm for a 0.15 m 4x4 ArUco's cell)


def _coverage(centres, half_texel, a, b):
    """Fraction of each texel [c - h, c + h] inside [a, b]."""
    return np.clip((np.minimum(centres + half_texel, b) - np.maximum(centres - half_texel, a)) / (2 * half_texel), 0, 1)


class PlaneScene:
    """The pad on its ground, as clipmap levels of linear-light textures (finest first).

    ``ground``: a :class:`padpose.sim.render.Ground` (procedural or a photo at ``metres_per_texel``);
    ``colour_jitter``: a random change of each printed colour (BGR levels, seeded), as in the other renders;
    ``draw_pad``: False renders the bare ground (pad-free frames)."""

    def __init__(self, pad, ground: Ground | None = None, *, seed: int = 0, colour_jitter: float = 12.0,
                 texels: int = TEXELS, finest_m: float = FINEST_M, n_levels: int = N_LEVELS, draw_pad: bool = True):
        self.pad = pad
        self.ground = ground or Ground("procedural", seed=seed)
        rng = np.random.default_rng(seed)
        self.colours = None
        if pad.has_quadrants():
            refs = np.array([np.asarray(_core.colour_bgr(c)) for c in pad.quadrants], float)
            refs = np.clip(refs + rng.uniform(-colour_jitter, colour_jitter, refs.shape), 0, 255)
            self.colours = srgb_to_linear(refs)  # TL TR BL BR, linear
        self.draw_pad = draw_pad
        # A marker or template pad: what is printed (the marker with its quiet zone, the pad's image), in linear
        # light, painted over the ground by exact area coverage of its extent.
        self.artwork = None
        if pad.kind != _core.PadKind.quadrant:
            art = _core.pad_artwork(pad, ARTWORK_PX_PER_CELL)
            self.artwork = (np.asarray(art.image), float(art.width_m), float(art.height_m))
        self.texels = int(texels)
        images = [self._level_image(finest_m * 2 ** k) for k in range(n_levels)]
        self.levels = [_core.PlaneTexture(img, float(x0), float(y0), float(m)) for img, x0, y0, m in images]
        self.mean_ground = images[-1][0].reshape(-1, 3).mean(0)  # beyond the coarsest level

    # ------------------------------------------------------------------ texture levels
    def _ground_linear(self, m: float, x0: float, y0: float) -> np.ndarray:
        n = self.texels
        g = self.ground
        if g.kind == "procedural":
            # The same fractal noise as Ground.colour: each octave's 64 x 64 grid resampled onto the level.
            t = np.zeros((n, n, 3), np.float32)
            for cell, amp, grid in g._grids:  # noqa: SLF001 - the ground's own octaves
                A = np.array([[m / cell, 0.0, x0 / cell], [0.0, -m / cell, y0 / cell]])
                t += amp * _core.resample_affine(np.ascontiguousarray(grid, np.float32), A, n, n, _core.Border.wrap)
            t = np.clip(t / 1.03, 0, 1)
            p = g._palette.astype(np.float32)  # noqa: SLF001
            c = p[0] * (1 - t[..., :1]) + p[1] * t[..., :1]
            c = c * (1 - 0.5 * t[..., 1:2]) + p[2] * 0.5 * t[..., 1:2]
            c = c * (0.75 + 0.5 * t[..., 2:3])
            return srgb_to_linear(c)
        # A photo, mirror-tiled at its ground scale; shrunk first (area) where a texel spans several of its pixels.
        photo = np.asarray(g.photo)
        scale = g.metres_per_texel
        f = m / scale
        if f > 1.5:
            h, w = photo.shape[:2]
            photo = _core.resize(np.ascontiguousarray(photo, np.uint8), max(2, int(round(w / f))), max(2, int(round(h / f))))
            scale = scale * w / photo.shape[1]
        lin = srgb_to_linear(photo)
        # Photo rows run toward +Y in Ground.colour (row = Y / scale): the same orientation here.
        A = np.array([[m / scale, 0.0, x0 / scale], [0.0, -m / scale, y0 / scale]])
        return _core.resample_affine(np.ascontiguousarray(lin), A, n, n, _core.Border.reflect)

    def _level_image(self, m: float):
        n = self.texels
        x0 = -(n - 1) / 2 * m  # the pad's centre at the texture's centre
        y0 = (n - 1) / 2 * m
        img = self._ground_linear(m, x0, y0)
        if self.draw_pad and self.artwork is not None:
            self._paint_artwork(img, m, x0, y0)
        elif self.draw_pad:
            W, H = self.pad.width_m / 2, self.pad.height_m / 2
            xs = x0 + np.arange(n) * m
            ys = y0 - np.arange(n) * m
            # Exact area coverage of each quadrant (the pad's sides lie along the texture's axes).
            cx = {"L": _coverage(xs, m / 2, -W, 0.0), "R": _coverage(xs, m / 2, 0.0, W)}
            cy = {"T": _coverage(ys, m / 2, 0.0, H), "B": _coverage(ys, m / 2, -H, 0.0)}
            jx = np.nonzero(cx["L"] + cx["R"])[0]
            iy = np.nonzero(cy["T"] + cy["B"])[0]
            if len(jx) and len(iy):
                sl = (slice(iy[0], iy[-1] + 1), slice(jx[0], jx[-1] + 1))
                patch = img[sl]
                cover = np.zeros(patch.shape[:2], np.float32)
                paint = np.zeros(patch.shape, np.float32)
                quads = (("T", "L"), ("T", "R"), ("B", "L"), ("B", "R"))  # TL TR BL BR
                for k, (row, col) in enumerate(quads):
                    w = np.outer(cy[row][sl[0]], cx[col][sl[1]]).astype(np.float32)
                    colour = self.colours[k] if self.colours is not None else srgb_to_linear([235, 235, 235])
                    paint += w[..., None] * colour
                    cover += w
                img[sl] = patch * (1 - cover[..., None]) + paint
        return np.ascontiguousarray(img, np.float32), x0, y0, m

    def _paint_artwork(self, img, m: float, x0: float, y0: float) -> None:
        """The artwork over the level (in place): shrunk by area where a texel spans several of its pixels, read
        bilinearly at each texel's centre, blended by the texel's exact coverage of the artwork's extent."""
        art, aw, ah = self.artwork
        n = self.texels
        xs = x0 + np.arange(n) * m
        ys = y0 - np.arange(n) * m
        cx = _coverage(xs, m / 2, -aw / 2, aw / 2)
        cy = _coverage(ys, m / 2, -ah / 2, ah / 2)
        jx, iy = np.nonzero(cx)[0], np.nonzero(cy)[0]
        if not (len(jx) and len(iy)):
            return
        mpp = aw / art.shape[1]  # metres a pixel of the artwork
        if m / mpp > 1.5:
            w = max(2, int(round(art.shape[1] * mpp / m)))
            h = max(2, int(round(art.shape[0] * mpp / m)))
            art = np.asarray(_core.resize(np.ascontiguousarray(art, np.uint8), w, h))
            mpp = aw / art.shape[1]
        lin = np.ascontiguousarray(srgb_to_linear(art), np.float32)
        sl = (slice(iy[0], iy[-1] + 1), slice(jx[0], jx[-1] + 1))
        # Artwork pixel (col, row) centre at X = -aw/2 + (col + 0.5) mpp, Y = ah/2 - (row + 0.5) mpp.
        ox, oy = xs[jx[0]], ys[iy[0]]
        A = np.array([[m / mpp, 0.0, (ox + aw / 2) / mpp - 0.5], [0.0, m / mpp, (ah / 2 - oy) / mpp - 0.5]])
        paint = np.asarray(_core.resample_affine(lin, A, jx[-1] - jx[0] + 1, iy[-1] - iy[0] + 1, _core.Border.reflect))
        cover = np.outer(cy[sl[0]], cx[sl[1]]).astype(np.float32)[..., None]
        img[sl] = img[sl] * (1 - cover) + paint * cover


class PlaneCamera:
    """A camera over a :class:`PlaneScene`: ``capture(R_pad_cam, position_m, seed)`` gives the frame
    (uint8 BGR, the camera's size) and its truth (``padpose.sim.render.pad_truth``)."""

    def __init__(self, camera, scene: PlaneScene, supersample: int = 1, lod_bias: float = LOD_BIAS):
        """``supersample`` 1 and ``lod_bias`` -1.5 (levels 2.8x finer than the footprint): on 12 views at
        3-25 m (procedural ground, a texture averaged in encoded levels and a 0.5 px blur after it, the
        geometry alone; in linear light with the blur before the sRGB curve, 0.032 px) the corner stage is 0.064 px from the truth, against 0.032 px at supersample 2 and
        0.027 px for ``render_composite``'s 3 x 3 supersampling, in a third of supersample 2's time (16 against
        56 ms of CPU a 640 x 480 frame; tests/test_sitl.py asserts the linear-light mean below 0.05 px)."""
        self.camera = camera
        self.scene = scene
        self.renderer = _core.PlaneRenderer(camera, supersample)
        self.renderer.lod_bias = float(lod_bias)

    def radiance(self, R_pad_cam, position_m) -> np.ndarray:
        """The scene in linear light (H x W x 3 float32) before the sensor."""
        outside = [float(v) for v in self.scene.mean_ground]
        return self.renderer.render(self.scene.levels, np.asarray(R_pad_cam, float), [float(v) for v in position_m],
                                    outside)

    def capture(self, R_pad_cam, position_m, seed: int = 0, sensor: SensorModel | None = None):
        """The frame through the camera's sensor chain (``padpose.sim.sensor.expose``: PSF, motion blur,
        CFA, noise, demosaic, tone curve, 4:2:0 in the order a camera applies them) and its truth."""
        img = expose(self.radiance(R_pad_cam, position_m), sensor or SensorModel(), seed)
        return img, pad_truth(self.camera, self.scene.pad, np.asarray(R_pad_cam, float), np.asarray(position_m, float))


def motion_blur_for(camera, R0, C0, R1, C1, dt: float, exposure_s: float) -> tuple[float, float]:
    """(length px, angle deg) of the blur of the pad centre's image moving from pose 0 to pose 1 in dt,
    over an exposure of exposure_s."""
    from .render import project_points

    p0 = project_points(camera, R0, C0, np.zeros((1, 3)))[0]
    p1 = project_points(camera, R1, C1, np.zeros((1, 3)))[0]
    if dt <= 0 or not (np.isfinite(p0).all() and np.isfinite(p1).all()):
        return 0.0, 0.0
    d = (p1 - p0) / dt * exposure_s
    return float(math.hypot(*d)), float(math.degrees(math.atan2(d[1], d[0])))


__all__ = ["PlaneScene", "PlaneCamera", "motion_blur_for"]
