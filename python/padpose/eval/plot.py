"""Plots and overlays drawn straight into numpy images (no matplotlib): lines, markers, a 5x7 font,
and a line/scatter chart with axes. Written with ``padpose.imwrite``. Vectorised numpy only.
"""
from __future__ import annotations

import numpy as np

# 5x7 glyphs, one string of 7 rows of 5 bits per character.
_FONT = {
    "0": "01110100011001110101110011000101110", "1": "00100011000010000100001000010001110",
    "2": "01110100010000100010001000100011111", "3": "11111000100010000010000011000101110",
    "4": "00010001100101010010111110001000010", "5": "11111100001111000001000011000101110",
    "6": "00110010001000011110100011000101110", "7": "11111000010001000100010000100001000",
    "8": "01110100011000101110100011000101110", "9": "01110100011000101111000010001001100",
    ".": "00000000000000000000000000110001100", "-": "00000000000000011111000000000000000",
    "+": "00000001000010011111001000010000000", " ": "0" * 35, ":": "00000011000110000000011000110000000",
    "%": "11000110010001000100010001001100011", "/": "00000000010001000100010001000000000",
    "(": "00010001000100001000010000010000010", ")": "01000001000001000010000100010001000",
    "=": "00000000001111100000111110000000000", ",": "00000000000000000000001100010001000",
    "_": "00000000000000000000000000000011111",
}
_LETTERS = {
    "A": "01110100011000111111100011000110001", "B": "11110100011000111110100011000111110",
    "C": "01110100011000010000100001000101110", "D": "11100100101000110001100011001011100",
    "E": "11111100001000011110100001000011111", "F": "11111100001000011110100001000010000",
    "G": "01110100011000010111100011000101111", "H": "10001100011000111111100011000110001",
    "I": "01110001000010000100001000010001110", "J": "00111000100001000010000101001001100",
    "K": "10001100101010011000101001001010001", "L": "10000100001000010000100001000011111",
    "M": "10001110111010110101100011000110001", "N": "10001100011100110101100111000110001",
    "O": "01110100011000110001100011000101110", "P": "11110100011000111110100001000010000",
    "Q": "01110100011000110001101011001001101", "R": "11110100011000111110101001001010001",
    "S": "01111100001000001110000010000111110", "T": "11111001000010000100001000010000100",
    "U": "10001100011000110001100011000101110", "V": "10001100011000110001100010101000100",
    "W": "10001100011000110101101011010101010", "X": "10001100010101000100010101000110001",
    "Y": "10001100011000101010001000010000100", "Z": "11111000010001000100010001000011111",
}
_FONT.update(_LETTERS)
_GLYPHS = {k: np.array([int(b) for b in v], bool).reshape(7, 5) for k, v in _FONT.items()}


def text(img, s, x, y, colour=(255, 255, 255), scale=1, bg=None):
    """Draws ``s`` (upper-cased) with its top-left at (x, y); ``scale`` integer pixels per font dot."""
    s = str(s).upper()
    w = len(s) * 6 * scale
    if bg is not None:
        fill_rect(img, x - scale, y - scale, w + scale, 9 * scale, bg)
    for k, ch in enumerate(s):
        g = _GLYPHS.get(ch, _GLYPHS[" "])
        if scale > 1:
            g = np.kron(g, np.ones((scale, scale), bool))
        x0 = x + k * 6 * scale
        h, wg = g.shape
        ys, xs = np.nonzero(g)
        ys, xs = ys + y, xs + x0
        ok = (ys >= 0) & (ys < img.shape[0]) & (xs >= 0) & (xs < img.shape[1])
        img[ys[ok], xs[ok]] = colour
    return w


def fill_rect(img, x, y, w, h, colour):
    H, W = img.shape[:2]
    x0, y0 = max(0, int(x)), max(0, int(y))
    x1, y1 = min(W, int(x + w)), min(H, int(y + h))
    if x1 > x0 and y1 > y0:
        img[y0:y1, x0:x1] = colour


def polyline(img, pts, colour, thickness=1, closed=False):
    """Draws straight segments between consecutive points (pixel-centre coordinates); NaN breaks the line."""
    p = np.asarray(pts, float).reshape(-1, 2)
    if closed and len(p) > 2:
        p = np.vstack([p, p[:1]])
    H, W = img.shape[:2]
    r = max(0, (int(thickness) - 1) // 2)
    offs = np.array([(dx, dy) for dx in range(-r, r + 1) for dy in range(-r, r + 1)])
    for a, b in zip(p[:-1], p[1:]):
        if not (np.isfinite(a).all() and np.isfinite(b).all()):
            continue
        n = int(max(abs(b[0] - a[0]), abs(b[1] - a[1]), 1)) + 1
        if n > 10000:
            continue
        s = np.linspace(0, 1, n)[:, None]
        q = np.rint(a + s * (b - a)).astype(int)
        q = (q[:, None, :] + offs[None]).reshape(-1, 2)
        ok = (q[:, 0] >= 0) & (q[:, 0] < W) & (q[:, 1] >= 0) & (q[:, 1] < H)
        img[q[ok, 1], q[ok, 0]] = colour


def box(img, b, colour, thickness=1):
    x, y, w, h = b
    polyline(img, [(x, y), (x + w, y), (x + w, y + h), (x, y + h)], colour, thickness, closed=True)


def marker(img, u, v, colour, size=3):
    polyline(img, [(u - size, v), (u + size, v)], colour)
    polyline(img, [(u, v - size), (u, v + size)], colour)


def nice_ticks(lo, hi, n=5):
    """Round tick values covering [lo, hi]: the smallest step of 1, 2, 2.5 or 5 times a power of ten that
    covers the range in at most ``n + 1`` intervals; the first tick is at or below ``lo``, the last at or
    above ``hi``."""
    lo, hi = float(lo), float(hi)
    if not hi > lo:
        hi = lo + 1.0
    e = int(np.floor(np.log10((hi - lo) / max(1, n))))
    for step in sorted(m * 10.0 ** k for k in (e - 1, e, e + 1, e + 2) for m in (1.0, 2.0, 2.5, 5.0)):
        first = np.floor(lo / step + 1e-9) * step
        last = np.ceil(hi / step - 1e-9) * step
        count = int(round((last - first) / step))
        if count <= n + 1:
            break
    ticks = first + step * np.arange(count + 1)
    return [0.0 if abs(t) < 1e-9 * step else float(round(t, 12)) for t in ticks]


def chart_layout(width, height, labels):
    """(plot area (x, y, w, h), legend origin (x, y) or None) of :func:`chart`: the legend gets its own
    column to the right of the plot area, so it never covers a curve."""
    left, top, bottom = 64, 28, 40
    legend_w = (24 + 6 * max(len(str(s)) for s in labels)) if labels else 0
    right = 16 + legend_w
    plot = (left, top, width - left - right, height - top - bottom)
    return plot, ((left + plot[2] + 12, top + 4) if labels else None)


def chart(series, *, width=640, height=400, title="", xlabel="", ylabel="", xlim=None, ylim=None, legend=True,
          invert_x=False):
    """A chart image (BGR, white background). ``series``: list of dicts with ``x``, ``y``, ``colour`` (BGR),
    ``label`` and ``style`` ("line" or "dots"). Axes run over round tick values (:func:`nice_ticks`) that
    cover the data (or ``xlim`` / ``ylim``); the legend sits beside the plot area."""
    img = np.full((height, width, 3), 255, np.uint8)
    labels = [s["label"] for s in series if s.get("label")] if legend else []
    (left, top, pw, ph), legend_at = chart_layout(width, height, labels)
    xs = np.concatenate([np.asarray(s["x"], float) for s in series]) if series else np.zeros(1)
    ys = np.concatenate([np.asarray(s["y"], float) for s in series]) if series else np.zeros(1)
    xs, ys = xs[np.isfinite(xs)], ys[np.isfinite(ys)]
    xticks = nice_ticks(*(xlim or ((xs.min(), xs.max()) if xs.size else (0.0, 1.0))))
    yticks = nice_ticks(*(ylim or ((ys.min(), ys.max()) if ys.size else (0.0, 1.0))))
    x0, x1 = (xlim if xlim else (xticks[0], xticks[-1]))
    y0, y1 = (ylim if ylim else (yticks[0], yticks[-1]))
    if x1 <= x0:
        x1 = x0 + 1.0
    if y1 <= y0:
        y1 = y0 + 1.0

    def to_px(x, y):
        fx = (np.asarray(x, float) - x0) / (x1 - x0)
        if invert_x:
            fx = 1 - fx
        return left + fx * pw, top + (1 - (np.asarray(y, float) - y0) / (y1 - y0)) * ph

    grey, dark = (220, 220, 220), (60, 60, 60)
    for xv in xticks:
        if x0 - 1e-9 <= xv <= x1 + 1e-9:
            px, _ = to_px(xv, y0)
            polyline(img, [(px, top), (px, top + ph)], grey)
            lab = _fmt_tick(xv, xticks)
            text(img, lab, int(px) - 3 * len(lab), top + ph + 6, dark)
    for yv in yticks:
        if y0 - 1e-9 <= yv <= y1 + 1e-9:
            _, py = to_px(x0, yv)
            polyline(img, [(left, py), (left + pw, py)], grey)
            lab = _fmt_tick(yv, yticks)
            text(img, lab, left - 6 - 6 * len(lab), int(py) - 3, dark)
    box(img, (left, top, pw, ph), dark)
    for s in series:  # inside the plot area only: values beyond xlim / ylim are not drawn over the axes
        u, v = to_px(s["x"], s["y"])
        col = s.get("colour", (0, 0, 0))
        if s.get("style", "line") == "dots":
            for a, b in zip(u, v):
                if left <= a <= left + pw and top <= b <= top + ph:
                    fill_rect(img, a - 1, b - 1, 3, 3, col)
        else:
            polyline(img, np.c_[np.clip(u, left, left + pw), np.clip(v, top, top + ph)], col,
                     thickness=s.get("thickness", 2))
    text(img, title, left, 8, (0, 0, 0))
    text(img, xlabel, left + pw // 2 - 3 * len(xlabel), height - 14, dark)
    if ylabel:
        text(img, ylabel, left + 4, top + 4, dark)
    if legend_at is not None:
        lx, yy = legend_at
        for s in series:
            if s.get("label"):
                fill_rect(img, lx, yy, 12, 5, s.get("colour", (0, 0, 0)))
                text(img, s["label"], lx + 18, yy - 1, dark)
                yy += 12
    return img


def _fmt_tick(v, ticks):
    """A tick label with as many decimals as the step needs (0, 5, 10; 0.5, 1.0; 0.25, 0.50)."""
    step = abs(ticks[1] - ticks[0]) if len(ticks) > 1 else 1.0
    dec = 0
    while dec < 4 and abs(round(step, dec) - step) > 1e-9 * max(1.0, step):
        dec += 1
    return f"{v:.{dec}f}"


def stack(images, cols=1, bg=255):
    """Tiles equal-width images in a grid."""
    h = max(i.shape[0] for i in images)
    w = max(i.shape[1] for i in images)
    rows = (len(images) + cols - 1) // cols
    out = np.full((rows * h, cols * w, 3), bg, np.uint8)
    for k, im in enumerate(images):
        r, c = divmod(k, cols)
        out[r * h:r * h + im.shape[0], c * w:c * w + im.shape[1]] = im
    return out
