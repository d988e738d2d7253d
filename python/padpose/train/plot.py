"""A loss-curve PNG without matplotlib: numpy raster, encoded by the core (padpose.imwrite)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

# 3x5 bitmap digits for the axis labels.
_FONT = {
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111", "3": "111001111001111",
    "4": "101101111001001", "5": "111100111001111", "6": "111100111101111", "7": "111001010010010",
    "8": "111101111101111", "9": "111101111001111", ".": "000000000000010", "-": "000000111000000",
    "e": "000111111100111",
}


def _text(img: np.ndarray, x: int, y: int, s: str, colour, k: int = 2) -> None:
    for ch in s:
        bits = _FONT.get(ch)
        if bits:
            glyph = np.array([int(b) for b in bits], dtype=bool).reshape(5, 3)
            patch = np.kron(glyph, np.ones((k, k), dtype=bool))
            ys, xs = np.nonzero(patch)
            yy, xx = ys + y, xs + x
            ok = (yy >= 0) & (yy < img.shape[0]) & (xx >= 0) & (xx < img.shape[1])
            img[yy[ok], xx[ok]] = colour
        x += 4 * k


def _polyline(img: np.ndarray, xs: np.ndarray, ys: np.ndarray, colour, thick: int = 1) -> None:
    if len(xs) < 2:
        return
    seg = np.hypot(np.diff(xs), np.diff(ys))
    n = int(seg.sum()) * 2 + 2
    t = np.linspace(0, len(xs) - 1, n)
    px = np.interp(t, np.arange(len(xs)), xs)
    py = np.interp(t, np.arange(len(ys)), ys)
    for dx in range(-(thick // 2), thick // 2 + 1):
        for dy in range(-(thick // 2), thick // 2 + 1):
            xi = np.clip(np.round(px).astype(int) + dx, 0, img.shape[1] - 1)
            yi = np.clip(np.round(py).astype(int) + dy, 0, img.shape[0] - 1)
            img[yi, xi] = colour


def loss_curve_png(path: str | Path, step_loss, epochs, train_loss, val_loss, size=(720, 405)) -> Path:
    """Per-step loss (light blue), per-epoch train (blue) and val (red) loss, log y axis."""
    import padpose

    W, H = size
    img = np.full((H, W, 3), 255, np.uint8)
    left, right, top, bottom = 70, 20, 20, 40
    pw, ph = W - left - right, H - top - bottom
    vals = [v for v in list(step_loss) + list(train_loss) + list(val_loss) if np.isfinite(v) and v > 0]
    if not vals:
        vals = [1.0]
    lo, hi = np.log10(min(vals)), np.log10(max(vals))
    if hi - lo < 1e-6:
        lo, hi = lo - 0.5, hi + 0.5
    n_steps = max(1, len(step_loss))
    n_ep = max(1, len(epochs))

    def ymap(v):
        return top + ph * (hi - np.log10(np.maximum(np.asarray(v, float), 1e-12))) / (hi - lo)

    for k in range(5):  # grid
        y = int(top + ph * k / 4)
        img[y, left:left + pw] = 225
        _text(img, 4, y - 5, f"{10 ** (hi - (hi - lo) * k / 4):.3g}", (60, 60, 60))
    for k in range(n_ep + 1):
        x = int(left + pw * k / n_ep)
        img[top:top + ph, x] = 235
    img[top:top + ph, left] = 0
    img[top + ph, left:left + pw] = 0
    _text(img, left + pw - 30, top + ph + 12, str(n_ep), (60, 60, 60))
    _text(img, left, top + ph + 12, "0", (60, 60, 60))
    if len(step_loss) > 1:
        sl = np.asarray(step_loss, float)
        _polyline(img, left + pw * np.arange(len(sl)) / n_steps, ymap(sl), (240, 200, 160))  # BGR light blue
    ex = left + pw * np.asarray(epochs, float) / n_ep
    _polyline(img, ex, ymap(train_loss), (200, 60, 0), 3)
    vl = np.asarray(val_loss, float)
    if np.isfinite(vl).all() and len(vl) > 1:
        _polyline(img, ex, ymap(vl), (0, 0, 220), 3)
    img[top + 5:top + 15, left + pw - 60:left + pw - 50] = (200, 60, 0)
    img[top + 20:top + 30, left + pw - 60:left + pw - 50] = (0, 0, 220)
    path = Path(path)
    padpose.imwrite(str(path), img)
    return path
