"""A printed "H" helipad as a template pad: a dark octagon on a light sheet, a light ring inside it, a white H,
and a white triangle above the H that tells its top from its bottom (an H alone looks the same turned half
round, and so would its pose's heading). Drawn in numpy at 4 x 4 samples a pixel (area anti-aliased)."""
from __future__ import annotations

import numpy as np

from .. import _core

SIZE_M = 0.40  # the sheet's side (a square pad), m


def _inside(x, y):
    """Grey level (0-255) of the design at pad coordinates x, y in [-0.5, 0.5] (y up)."""
    paper, dark, light = 232.0, 48.0, 240.0
    out = np.full(x.shape, paper)
    r = 0.46
    octagon = (np.abs(x) <= r) & (np.abs(y) <= r) & (np.abs(x + y) <= r * np.sqrt(2) * np.cos(np.pi / 8) * 1.082) & \
              (np.abs(x - y) <= r * np.sqrt(2) * np.cos(np.pi / 8) * 1.082)
    out[octagon] = dark
    ring = (np.hypot(x, y) >= 0.385) & (np.hypot(x, y) <= 0.40)
    out[ring] = light
    bars = ((np.abs(np.abs(x) - 0.14) <= 0.04) & (np.abs(y) <= 0.21)) | ((np.abs(x) <= 0.14) & (np.abs(y) <= 0.03))
    out[bars] = light
    # The triangle above the H, apex up: y in [0.26, 0.34], half width 0.06 at its base.
    tri = (y >= 0.26) & (y <= 0.34) & (np.abs(x) <= 0.06 * (0.34 - y) / 0.08)
    out[tri] = light
    # A dot at the bottom right, so the design has no mirror symmetry either.
    out[np.hypot(x - 0.2, y + 0.28) <= 0.03] = light
    return out


def h_pad_image(px: int = 512) -> np.ndarray:
    """The design, px x px, uint8 BGR (grey)."""
    ss = 4
    c = (np.arange(px * ss) + 0.5) / (px * ss) - 0.5
    x, y = np.meshgrid(c, -c)
    g = _inside(x, y).reshape(px, ss, px, ss).mean(axis=(1, 3))
    g = np.clip(np.round(g), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(np.repeat(g[..., None], 3, axis=2))


def h_pad(px: int = 512, size_m: float = SIZE_M):
    """The helipad as a template pad (``_core.PadModel`` of kind template), size_m a side."""
    return _core.make_template_pad(h_pad_image(px), size_m, size_m, "helipad_h.png")


__all__ = ["h_pad_image", "h_pad", "SIZE_M"]
