#!/usr/bin/env python3
"""Do the simulator's frames look like a real Raspberry Pi camera's? The same three measurements on the
real Pi camera v2 frames in ../shared/data/helipad-picam and on renders of the pad through
``padpose.sim.sensor`` (its default ``SensorModel``, or the one given):

- noise: the standard deviation of the luma noise in flat regions, by brightness, at the pixel scale
  (Immerkaer's mask, robust: median |response| / 0.6745 / 6) and on the image binned 2x2 (white noise
  halves there; noise an ISP has smoothed halves less);
- edge spread: the 10-90 % rise of luma across sharp straight edges (steps of 50 levels or more with
  flat sides), per frame the 10th percentile (the sharpest edges: those along a frame's motion are not
  motion-blurred), and the overshoot past the bright side (a sharpening ISP rings);
- chroma resolution: on the same edges where they also step in colour, the 10-90 % rise of the colour
  difference (Cb or Cr) against luma's (4:2:0 colour, upsampled, rises over about twice the width), and
  the JPEG header's sampling factors.

    PYTHONPATH=build/python .venv/bin/python tools/compare_picam.py [--renders 24] [--json]
        [--blur 0.6] [--full-well 8000] [--read-noise 8]

Everything is measured on the decoded 8-bit frames, as the corner stage sees them.
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import sys

import numpy as np

LEVEL_BINS = ((10, 60), (60, 110), (110, 160), (160, 210), (210, 250))


# ----------------------------------------------------------------------------- helpers (numpy only)
def luma_chroma(bgr):
    """JFIF (full-range BT.601) Y, Cb, Cr of a BGR uint8 frame, float64."""
    b, g, r = (bgr[..., k].astype(np.float64) for k in range(3))
    y = 0.299 * r + 0.587 * g + 0.114 * b
    return y, 0.564 * (b - y), 0.713 * (r - y)


def _conv_sep(img, k):
    k = np.asarray(k, float)
    h = len(k) // 2
    p = np.pad(img, h, mode="reflect")
    rows = sum(k[i] * p[i:i + img.shape[0], h:h + img.shape[1]] for i in range(len(k)))
    p2 = np.pad(rows, ((0, 0), (h, h)), mode="reflect")
    return sum(k[i] * p2[:, i:i + img.shape[1]] for i in range(len(k)))


def gaussian(img, sigma):
    r = max(1, int(math.ceil(3 * sigma)))
    x = np.arange(-r, r + 1)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return _conv_sep(img, k / k.sum())


def bilinear(img, u, v):
    h, w = img.shape
    u = np.clip(u, 0, w - 1.001)
    v = np.clip(v, 0, h - 1.001)
    x0, y0 = u.astype(int), v.astype(int)
    fx, fy = u - x0, v - y0
    return ((1 - fy) * ((1 - fx) * img[y0, x0] + fx * img[y0, x0 + 1])
            + fy * ((1 - fx) * img[y0 + 1, x0] + fx * img[y0 + 1, x0 + 1]))


# ----------------------------------------------------------------------------- noise
def _immerkaer(y):
    m = (y[:-2, :-2] - 2 * y[:-2, 1:-1] + y[:-2, 2:] - 2 * y[1:-1, :-2] + 4 * y[1:-1, 1:-1] - 2 * y[1:-1, 2:]
         + y[2:, :-2] - 2 * y[2:, 1:-1] + y[2:, 2:])
    return np.pad(np.abs(m), 1, mode="edge") / 6.0  # a unit white noise gives |N(0, 1)|


def noise_samples(y):
    """(level, |mask response|) at flat pixels, at the pixel scale and on the 2x2-binned image."""
    out = []
    for img in (y, 0.25 * (y[0:-1:2, 0:-1:2] + y[1::2, 0:-1:2] + y[0:-1:2, 1::2] + y[1::2, 1::2])):
        sm = gaussian(img, 1.5)
        gy, gx = np.gradient(sm)
        flat = np.hypot(gx, gy) < 0.6
        flat[:3], flat[-3:], flat[:, :3], flat[:, -3:] = False, False, False, False
        out.append((sm[flat], _immerkaer(img)[flat]))
    return out


def noise_table(samples):
    """{scale: [(bin, sigma, n)]} from concatenated noise samples."""
    table = {}
    for scale, name in ((0, "1px"), (1, "2x2")):
        lv = np.concatenate([s[scale][0] for s in samples])
        r = np.concatenate([s[scale][1] for s in samples])
        rows = []
        for lo, hi in LEVEL_BINS:
            sel = (lv >= lo) & (lv < hi)
            n = int(sel.sum())
            rows.append(((lo, hi), float(np.median(r[sel]) / 0.6745) if n >= 200 else float("nan"), n))
        table[name] = rows
    return table


# ----------------------------------------------------------------------------- edges
def _rise(t, q):
    """10-90 % rise of each normalised profile row of q (NaN where a level is crossed other than once)."""
    out = np.full(len(q), np.nan)
    for k, row in enumerate(q):
        xs = []
        for level in (0.1, 0.9):
            idx = np.nonzero((row[:-1] < level) & (row[1:] >= level))[0]
            if idx.size != 1:
                break
            i = idx[0]
            xs.append(t[i] + (level - row[i]) / (row[i + 1] - row[i]) * (t[i + 1] - t[i]))
        if len(xs) == 2:
            out[k] = xs[1] - xs[0]
    return out


def edge_widths(bgr, rng, max_points=3000, min_contrast=50.0, min_chroma=6.0):
    """Across sharp straight luma edges (steps of min_contrast levels or more with flat sides): the 10-90 %
    rise widths (px), the overshoots (fraction of the step), and, where the same edge also steps by
    min_chroma levels or more in Cb or Cr, the pairs (luma width, colour-difference width)."""
    y, cb, cr = luma_chroma(bgr)
    sm = gaussian(y, 1.0)
    gy, gx = np.gradient(sm)
    mag = np.hypot(gx, gy)
    h, w = y.shape
    thr = max(8.0, np.percentile(mag, 97))
    cand = np.argwhere(mag > thr)
    cand = cand[(cand[:, 0] > 10) & (cand[:, 0] < h - 11) & (cand[:, 1] > 10) & (cand[:, 1] < w - 11)]
    if len(cand) == 0:
        return np.zeros(0), np.zeros(0), np.zeros((0, 2))
    if len(cand) > 4 * max_points:
        cand = cand[rng.choice(len(cand), 4 * max_points, replace=False)]
    v, u = cand[:, 0].astype(float), cand[:, 1].astype(float)
    nx, ny = gx[cand[:, 0], cand[:, 1]], gy[cand[:, 0], cand[:, 1]]
    nn = np.hypot(nx, ny)
    nx, ny = nx / nn, ny / nn
    # Straight: the gradient direction 3 px along the edge either way agrees, and is as strong.
    ok = np.ones(len(u), bool)
    for s in (-3.0, 3.0):
        uu, vv = u - s * ny, v + s * nx
        ax, ay = bilinear(gx, uu, vv), bilinear(gy, uu, vv)
        an = np.hypot(ax, ay) + 1e-9
        ok &= ((ax * nx + ay * ny) / an > 0.97) & (an > 0.5 * nn)
    u, v, nx, ny = u[ok], v[ok], nx[ok], ny[ok]
    t = np.arange(-7.0, 7.001, 0.25)
    side_lo, side_hi, mid = t <= -4.5, t >= 4.5, np.abs(t) <= 4.5

    def profiles(img):
        prof = np.stack([bilinear(img, u + k * nx, v + k * ny) for k in t], 1)
        lo, hi = prof[:, side_lo].mean(1), prof[:, side_hi].mean(1)
        c = hi - lo
        flat = (prof[:, side_lo].std(1) < 0.06 * np.abs(c)) & (prof[:, side_hi].std(1) < 0.06 * np.abs(c))
        q = (prof - lo[:, None]) / np.where(c == 0, 1, c)[:, None]
        return q, c, flat

    qy, cy, fy = profiles(y)
    good = (cy >= min_contrast) & fy
    if good.sum() > max_points:
        good &= np.cumsum(good) <= max_points
    wy = _rise(t[mid], qy[good][:, mid])
    over = np.maximum(0.0, qy[good][:, mid].max(1) - 1.0)
    pairs = []
    for plane in (cb, cr):
        qc, cc, fc = profiles(plane)
        sel = (np.abs(cc[good]) >= min_chroma) & fc[good]
        wc = _rise(t[mid], qc[good][sel][:, mid])
        pairs.append(np.c_[wy[sel], wc])
    pairs = np.concatenate(pairs)
    keep = np.isfinite(wy)
    return wy[keep], over[keep], pairs[np.isfinite(pairs).all(1)]


# ----------------------------------------------------------------------------- chroma
def jpeg_sampling(path):
    """Sampling factors "HxV" of each component from a JPEG's frame header, e.g. ['2x2', '1x1', '1x1']."""
    with open(path, "rb") as f:
        data = f.read()
    i = 2
    while i + 4 < len(data):
        if data[i] != 0xFF:
            i += 1
            continue
        marker = data[i + 1]
        length = int.from_bytes(data[i + 2:i + 4], "big")
        if marker in (0xC0, 0xC1, 0xC2):
            n = data[i + 9]
            return [f"{data[i + 11 + 3 * k] >> 4}x{data[i + 11 + 3 * k] & 15}" for k in range(n)]
        i += 2 + length
    return []


# ----------------------------------------------------------------------------- the two sets
def measure(frames, seed=0):
    rng = np.random.default_rng(seed)
    noise, per_frame_w, all_over, pairs = [], [], [], []
    for img in frames:
        y, _, _ = luma_chroma(img)
        noise.append(noise_samples(y))
        w, o, pr = edge_widths(img, rng)
        if len(w) >= 20:
            per_frame_w.append(float(np.percentile(w, 10)))
            all_over.append(o)
        pairs.append(pr)
    over = np.concatenate(all_over) if all_over else np.zeros(0)
    pairs = np.concatenate(pairs) if pairs else np.zeros((0, 2))
    nan = float("nan")
    return {
        "frames": len(frames),
        "noise": noise_table(noise),
        "edge_p10_width_px": {"frames_with_edges": len(per_frame_w),
                              "min": float(np.min(per_frame_w)) if per_frame_w else nan,
                              "q25": float(np.percentile(per_frame_w, 25)) if per_frame_w else nan,
                              "median": float(np.median(per_frame_w)) if per_frame_w else nan},
        "edge_overshoot_median": float(np.median(over)) if over.size else nan,
        "colour_edges": {"n": int(len(pairs)),
                         "luma_width_median": float(np.median(pairs[:, 0])) if len(pairs) else nan,
                         "chroma_width_median": float(np.median(pairs[:, 1])) if len(pairs) else nan},
    }


def real_frames(data_dir):
    files = sorted(glob.glob(os.path.join(data_dir, "helipad-picam", "*.jpg")))
    import padpose

    return files, [np.asarray(padpose.imread(f)) for f in files]


def render_frames(n, model, seed=11):
    """Renders of the paper's pad at 2-8 m (pads of 90-350 px, as large as the Pi frames' sheet) on the test
    split's real ground photos and procedural grounds, through ``model``, no motion."""
    from padpose import _core
    from padpose.sim.render import Ground, pose_from_attitude, render_frame
    from padpose.train.renders import ground_photo_paths

    import padpose

    cam = _core.camera_preset("rpi_v2_640x480")
    pad = _core.pad_preset("paper")
    photos = ground_photo_paths("test")
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        h = rng.uniform(2.5, 8.0)
        R, C = pose_from_attitude(h, *rng.uniform(-0.15, 0.15, 2) * h, rng.uniform(-math.pi, math.pi),
                                  *np.deg2rad(rng.uniform(-10, 10, 2)))
        if photos and k % 2:
            ph = np.asarray(padpose.imread(str(photos[int(rng.integers(len(photos)))])))
            ground = Ground("photo", photo=ph, metres_per_texel=h * 1.3 / ph.shape[1])
        else:
            ground = Ground("procedural", seed=int(rng.integers(1 << 30)))
        img, _ = render_frame(cam, pad, R, C, ground=ground, supersample=2, seed=int(rng.integers(1 << 30)), sensor=model)
        out.append(img)
    return out


def format_report(real, ren, real_sampling):
    def cells(m, key):
        return " | ".join(f"{v:.2f}" if math.isfinite(v) else "-" for _, v, _ in m["noise"][key])

    bins = " | ".join(f"luma {lo}-{hi}" for lo, hi in LEVEL_BINS)
    lines = [f"| luma noise sigma, levels | {bins} |", "|---|" + "---:|" * len(LEVEL_BINS)]
    for key in ("1px", "2x2"):
        lines.append(f"| real Pi frames, {key} | {cells(real, key)} |")
        lines.append(f"| renders, {key} | {cells(ren, key)} |")
    lines += ["", "| | real Pi frames | renders |", "|---|---:|---:|",
              f"| frames | {real['frames']} | {ren['frames']} |",
              "| edge 10-90 % rise, px: per-frame 10th percentile, min / lower quartile / median | "
              + " | ".join(f"{m['edge_p10_width_px']['min']:.2f} / {m['edge_p10_width_px']['q25']:.2f} / "
                           f"{m['edge_p10_width_px']['median']:.2f}" for m in (real, ren)) + " |",
              f"| edge overshoot past the bright side, median | {real['edge_overshoot_median']:.3f} | "
              f"{ren['edge_overshoot_median']:.3f} |",
              f"| edges that also step in colour: 10-90 % rise of luma / of Cb or Cr, median px (edges) | "
              f"{real['colour_edges']['luma_width_median']:.2f} / {real['colour_edges']['chroma_width_median']:.2f} "
              f"({real['colour_edges']['n']}) | {ren['colour_edges']['luma_width_median']:.2f} / "
              f"{ren['colour_edges']['chroma_width_median']:.2f} ({ren['colour_edges']['n']}) |",
              f"| JPEG sampling (Y, Cb, Cr) | {', '.join(real_sampling)} | 4:2:0 (model chroma) |"]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="Example: tools/compare_picam.py --renders 24")
    ap.add_argument("--renders", type=int, default=24, help="rendered frames to measure (default 24)")
    ap.add_argument("--blur", type=float, help="blur_sigma_px of the rendering model (default: SensorModel's)")
    ap.add_argument("--full-well", type=float, help="full_well_e of the rendering model")
    ap.add_argument("--read-noise", type=float, help="read_noise_e of the rendering model")
    ap.add_argument("--real-limit", type=int, default=0, help="measure only the first N real frames")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if a.renders < 1:
        print("compare_picam: --renders must be at least 1", file=sys.stderr)
        return 2
    from padpose.sim.render import find_data_dir
    from padpose.sim.sensor import SensorModel

    d = find_data_dir()
    if d is None or not os.path.isdir(os.path.join(d, "helipad-picam")):
        print("compare_picam: ../shared/data/helipad-picam is absent (see ../shared/data/README.md)", file=sys.stderr)
        return 2
    model = SensorModel()
    if a.blur is not None:
        model.blur_sigma_px = a.blur
    if a.full_well is not None:
        model.full_well_e = a.full_well
    if a.read_noise is not None:
        model.read_noise_e = a.read_noise
    files, frames = real_frames(d)
    if a.real_limit:
        files, frames = files[:a.real_limit], frames[:a.real_limit]
    sampling = jpeg_sampling(files[0])
    real = measure(frames)
    ren = measure(render_frames(a.renders, model))
    if a.json:
        print(json.dumps({"model": model.__dict__, "real": real, "renders": ren, "real_jpeg_sampling": sampling},
                         default=str))
    else:
        print(f"model: blur {model.blur_sigma_px} px, full well {model.full_well_e} e-, read noise "
              f"{model.read_noise_e} e-, {model.bayer} {model.demosaic}, {model.tone}, {model.chroma}")
        print(format_report(real, ren, sampling))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
