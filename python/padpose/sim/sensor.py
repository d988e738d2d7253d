"""The camera in the order physics applies it: the pixel work is the C++ core's ``expose``.

    radiance (linear-light BGR, 1.0 = a white surface at exposure 1)
      -> exposure, vignetting -> optics PSF (Gaussian) -> motion blur      (linear light)
      -> colour filter array -> shot + read noise on the raw values -> raw quantisation (RAW10)
      -> demosaic -> white balance -> tone curve -> YUV 4:2:0 -> JPEG      (uint8 BGR out)

A blur or noise applied after the tone curve, on gamma-encoded levels, leaves every edge's profile
symmetric in the encoded levels; a camera's is not, and an edge locator tuned on such renders is
biased on real frames (issue 14: 0.1 px on the project's old renders, 0.85 px on physically ordered ones).

``SensorModel`` defaults stand for the Raspberry Pi camera v2 (Sony IMX219) at 640x480:

- ``blur_sigma_px`` 0.6: the optics PSF at the output resolution (an estimate).
- ``bayer`` BGGR sampled at the output resolution (a sensor mode read at 640x480; a frame scaled down
  from the full sensor samples colour more finely: ``bayer="none"``).
- ``full_well_e`` / ``read_noise_e``: an output pixel's *equivalent* electrons at the clip level and read
  noise (estimates: the sensor's 1.12 um pixels hold about 4300 e- each at 3400 e-/um^2, as measured on
  its sibling IMX477; the ISP bins, scales and denoises, so a 640x480 output pixel behaves like a larger
  one). ``inf`` / 0: no noise.
- ``tone`` srgb, ``chroma`` 420: the Pi's JPEG and YUV outputs are 4:2:0 (its JPEG frames in
  ``../shared/data/helipad-picam`` say so in their headers).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .. import _core

# sRGB-encoded level (0-255) -> linear light, for uint8 input (a table is exact and fast).
_SRGB_LUT = None


def srgb_to_linear(bgr_levels) -> np.ndarray:
    """0-255 sRGB-encoded colours (any shape; uint8 or float) -> linear light in [0, 1] (IEC 61966-2-1).
    float32 for uint8 input (images), float64 otherwise."""
    global _SRGB_LUT
    a = np.asarray(bgr_levels)
    if a.dtype == np.uint8:
        if _SRGB_LUT is None:
            _SRGB_LUT = _srgb_decode(np.arange(256, dtype=np.float64) / 255.0).astype(np.float32)
        return _SRGB_LUT[a]
    return _srgb_decode(np.clip(a.astype(np.float64) / 255.0, 0.0, 1.0))


def _srgb_decode(c):
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(linear) -> np.ndarray:
    """Linear light in [0, 1] -> 0-255 sRGB-encoded levels (float64): the inverse of ``srgb_to_linear``."""
    v = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return 255.0 * np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)


@dataclass
class SensorModel:
    """One camera's optics, sensor and ISP (C++ ``padpose::SensorModel``; units and reasons in
    ``padpose/sensor.hpp``). Defaults: the Raspberry Pi camera v2 (IMX219) at 640x480."""

    blur_sigma_px: float = 0.6            # optics PSF (Gaussian sigma, output px) in linear light
    motion_blur_px: float = 0.0           # motion streak length during the exposure, px, in linear light
    motion_angle_deg: float = 0.0         # its direction, degrees from +u toward +v
    exposure: float = 1.0                 # scales the radiance reaching the sensor
    white_balance: tuple = (1.0, 1.0, 1.0)  # B, G, R gains after demosaicing
    vignette: float = 0.0                 # light scaled by 1 - vignette r^2 (r: distance from centre / half width)
    bayer: str = "BGGR"                   # colour filter array (BGGR, RGGB, GRBG, GBRG) or "none"
    full_well_e: float = 8000.0           # equivalent electrons at the raw clip level (shot noise); inf: none
    read_noise_e: float = 8.0             # equivalent read noise, electrons RMS
    demosaic: str = "bilinear"            # bilinear, edge_aware (OpenCV _EA) or vng (OpenCV VNG)
    tone: str = "srgb"                    # tone curve after demosaic: srgb, gamma:2.2, linear
    chroma: str = "420"                   # YUV 4:2:0 chroma subsampling (444: none)
    jpeg_quality: int | None = None       # JPEG quality 1-100 (always 4:2:0), None: no JPEG
    raw_bits: int = 10                    # ADC depth (IMX219: RAW10)

    def to_core(self) -> "_core.SensorModel":
        """The C++ model; ValueError (from the core) for a bad value."""
        m = _core.SensorModel()
        m.blur_sigma_px = float(self.blur_sigma_px)
        m.motion_blur_px = float(self.motion_blur_px)
        m.motion_angle_deg = float(self.motion_angle_deg)
        m.exposure = float(self.exposure)
        wb = tuple(float(v) for v in self.white_balance)
        if len(wb) != 3:
            raise ValueError("sensor: white_balance needs three gains (B, G, R)")
        m.white_balance = wb
        m.vignette = float(self.vignette)
        m.bayer = str(self.bayer)
        m.full_well_e = float(self.full_well_e)
        m.read_noise_e = float(self.read_noise_e)
        m.raw_bits = int(self.raw_bits)
        m.demosaic = str(self.demosaic)
        m.tone = str(self.tone)
        m.chroma = str(self.chroma)
        m.jpeg_quality = 0 if self.jpeg_quality is None else int(self.jpeg_quality)
        if self.jpeg_quality is not None and m.jpeg_quality < 1:
            raise ValueError("sensor: jpeg_quality must be 1-100 or None")
        m.validate()
        return m


def expose(radiance: np.ndarray, model: SensorModel, seed: int) -> np.ndarray:
    """The camera's frame of a scene. radiance: H x W x 3 linear-light BGR (1.0 = a white surface at
    exposure 1; converted to float32 C-contiguous if needed). Returns H x W x 3 uint8 BGR, C-contiguous:
    PSF -> motion blur -> CFA -> noise -> demosaic -> WB -> tone -> YUV 4:2:0 -> JPEG. The noise is drawn
    from ``seed`` (the same seed gives the same frame). ValueError for a bad radiance or model."""
    r = np.ascontiguousarray(radiance, dtype=np.float32)
    return _core.expose(r, (model or SensorModel()).to_core(), int(seed) & ((1 << 64) - 1))


# What sample_model draws, by default: the ranges of issue 14's accuracy targets.
SAMPLE_RANGES = {
    "blur_sigma_px": (0.3, 1.2),
    "motion_blur_px": (0.0, 4.0),
    "motion_angle_deg": (0.0, 180.0),
    "exposure": (0.8, 1.15),
    "white_balance": (0.92, 1.08),        # each gain
    "vignette": (0.0, 0.25),
    "full_well_e": (2000.0, 16000.0),     # log-uniform: dim light (analogue gain) to bright
    "read_noise_e": (4.0, 12.0),
    "demosaic": ("bilinear", "edge_aware"),
    "jpeg_quality": (70, 95),             # integers, both ends included
}


def sample_model(rng, **ranges) -> SensorModel:
    """A randomised ``SensorModel`` for a suite, drawn from ``rng`` (numpy Generator or int seed).

    Defaults (``SAMPLE_RANGES``): optics blur 0.3-1.2 px, motion up to 4 px at any angle, exposure
    0.8-1.15, white balance gains 0.92-1.08, vignetting up to 0.25, full well 2000-16000 e- (log-uniform)
    and read noise 4-12 e-, bilinear or edge-aware demosaic, JPEG 70-95. A keyword overrides one field:
    a (lo, hi) pair of numbers draws uniformly (log-uniformly for full_well_e; integers for
    jpeg_quality), a tuple or list of strings picks one, anything else (a number, a string, None, a
    3-tuple of gains) is used as it is. Other SensorModel fields (bayer, tone, chroma, raw_bits) may be
    given fixed values. The draws happen in a fixed order, so a seed gives one model."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    names = {f.name for f in fields(SensorModel)}
    bad = sorted(set(ranges) - names)
    if bad:
        raise ValueError(f"sample_model: unknown fields {', '.join(bad)} (SensorModel has {', '.join(sorted(names))})")
    spec = {**SAMPLE_RANGES, **ranges}
    out = {}
    for name in [f.name for f in fields(SensorModel)]:
        if name not in spec:
            continue
        v = spec[name]
        if isinstance(v, (tuple, list)) and v and all(isinstance(x, str) for x in v):
            out[name] = str(v[int(rng.integers(len(v)))])
        elif name == "white_balance" and isinstance(v, (tuple, list)) and len(v) == 2:
            out[name] = tuple(float(g) for g in rng.uniform(float(v[0]), float(v[1]), 3))
        elif isinstance(v, (tuple, list)) and len(v) == 2 and name != "white_balance":
            lo, hi = float(v[0]), float(v[1])
            if hi < lo:
                raise ValueError(f"sample_model: {name} range ({lo}, {hi}) is reversed")
            if name == "jpeg_quality":
                out[name] = int(rng.integers(int(lo), int(hi) + 1))
            elif name == "full_well_e" and lo > 0:
                out[name] = float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
            else:
                out[name] = float(rng.uniform(lo, hi))
        else:
            out[name] = tuple(v) if isinstance(v, list) else v
    return SensorModel(**out)


# The sRGB curve's slope at 20 % grey: how one electron-limited sigma shows up in 8-bit levels there.
_SRGB_SLOPE_20 = 1.055 / 2.4 * 0.2 ** (1 / 2.4 - 1)


def model_from_effects(*, blur_sigma=0.0, motion_blur_px=0.0, motion_angle_deg=0.0, noise_sigma=0.0, jpeg_quality=None,
                       exposure=1.0, white_balance=(1.0, 1.0, 1.0), vignette=0.0) -> SensorModel:
    """The renderers' effect keywords as a ``SensorModel``: those effects and no others, in the camera's
    order. Blur and motion blur act on linear light, then the sRGB curve; colour stays at full resolution
    unless ``jpeg_quality`` is given (JPEG is 4:2:0), and there is no colour filter array (the keywords never
    had one; ``SensorModel()`` is the whole Pi camera). ``noise_sigma`` (8-bit levels) becomes the shot
    noise that gives that many levels at 20 % grey after the sRGB curve (0: no noise); motion below 1 px is
    none, as before."""
    if noise_sigma and noise_sigma > 0:
        fw = 0.2 * (255.0 * _SRGB_SLOPE_20 / float(noise_sigma)) ** 2
        noise = dict(full_well_e=fw, read_noise_e=0.0)
    else:
        noise = dict(full_well_e=math.inf, read_noise_e=0.0)
    return SensorModel(blur_sigma_px=float(blur_sigma), motion_blur_px=float(motion_blur_px) if motion_blur_px >= 1 else 0.0,
                       motion_angle_deg=float(motion_angle_deg), exposure=float(exposure),
                       white_balance=tuple(float(v) for v in white_balance), vignette=float(vignette), bayer="none",
                       chroma="420" if jpeg_quality else "444", jpeg_quality=int(jpeg_quality) if jpeg_quality else None,
                       **noise)


__all__ = ["SensorModel", "SAMPLE_RANGES", "expose", "linear_to_srgb", "model_from_effects", "sample_model",
           "srgb_to_linear"]
