"""Negatives and context breaking for the learning phase.

A detector trained on one video of a pad learns the pad's surroundings along with the pad (the
same table, the same chair), and scores pad-like things of a new video (a round stool top, chair
slats) as pads. Three things work against that:

* **Background windows**: crops of the labelled images that hold no pad (and pad-free images,
  whole and cropped), letterboxed like the training images, are negatives of their own; zoomed in,
  their objects appear at the pad's scales.
* **Hard-negative mining** (:class:`NegativePool`): every so often the network scores the whole
  pool, and negatives are then drawn in proportion to the best score the network gives them, so the
  steps go to the grounds it confuses with a pad.
* **Copy-paste** (:class:`PatchBank`): each labelled pad, with a margin of its ground, is pasted
  (feathered edges, any scale) onto other images and negatives, so the pad is seen on grounds it
  never lay on and the old ground is no evidence for it.
"""
from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

# DISTRACTOR_KINDS: the kinds of distractor distractor_patch draws (defined in the package, without torch)
from padpose.train import DISTRACTOR_KINDS


def background_windows(width: int, height: int, boxes_xywh, rng: np.random.Generator, n: int,
                       frac: tuple[float, float] = (0.3, 0.7), grow: float = 0.5, tries: int = 40) -> list[tuple[int, int, int, int]]:
    """Up to ``n`` windows (x0, y0, x1, y1 pixels) with the image's aspect ratio, each side
    ``frac`` of the image's, that keep clear of every box grown by ``grow`` of its size each way."""
    b = np.asarray(boxes_xywh, float).reshape(-1, 4)
    g = np.stack([b[:, 0] - grow * b[:, 2], b[:, 1] - grow * b[:, 3],
                  b[:, 0] + (1 + grow) * b[:, 2], b[:, 1] + (1 + grow) * b[:, 3]], axis=1)
    out: list[tuple[int, int, int, int]] = []
    for _ in range(n * tries):
        if len(out) >= n:
            break
        f = math.exp(rng.uniform(math.log(frac[0]), math.log(frac[1])))
        ww, hh = max(16, int(f * width)), max(16, int(f * height))
        x0 = int(rng.integers(0, max(1, width - ww + 1)))
        y0 = int(rng.integers(0, max(1, height - hh + 1)))
        x1, y1 = x0 + ww, y0 + hh
        if len(g) and np.any((g[:, 0] < x1) & (g[:, 2] > x0) & (g[:, 1] < y1) & (g[:, 3] > y0)):
            continue
        out.append((x0, y0, x1, y1))
    return out


def background_crops(image: np.ndarray, boxes_xywh, rng: np.random.Generator, n: int, **kw) -> list[np.ndarray]:
    """The image crops of :func:`background_windows` (copies)."""
    h, w = image.shape[:2]
    return [np.ascontiguousarray(image[y0:y1, x0:x1]) for x0, y0, x1, y1 in background_windows(w, h, boxes_xywh, rng, n, **kw)]


class NegativePool:
    """Pad-free canvases (uint8 H x W x 3, the network size) drawn by hardness.

    ``rescore(net)`` runs the network over every canvas and keeps its best objectness per canvas;
    ``draw`` then picks canvases with probability ``floor + hardness`` (uniform before the first
    rescore)."""

    def __init__(self, canvases: list[np.ndarray], floor: float = 0.05):
        self.canvases = canvases
        self.hardness = np.zeros(len(canvases))
        self.floor = floor
        self.rescored = 0

    def __len__(self) -> int:
        return len(self.canvases)

    def rescore(self, net, batch: int = 64) -> np.ndarray:
        from .model import to_tensor_batch

        was_training = net.training
        net.eval()
        out = np.zeros(len(self.canvases))
        with torch.no_grad():
            for i in range(0, len(self.canvases), batch):
                x = to_tensor_batch(self.canvases[i:i + batch]).contiguous(memory_format=torch.channels_last)
                out[i:i + batch] = torch.sigmoid(net(x)[:, 0]).amax(dim=(1, 2)).numpy()
        net.train(was_training)
        self.hardness = out
        self.rescored += 1
        return out

    def draw(self, k: int, rng: np.random.Generator) -> np.ndarray:
        p = self.floor + self.hardness
        return rng.choice(len(self.canvases), size=k, p=p / p.sum())


class PatchBank:
    """Pads cut from the training canvases with a margin of their ground, to paste elsewhere.

    Each patch is float 3 x h x w (0..1) with the pad's box in patch pixels; pads touching the
    canvas edge (maybe cut by the frame) are left out."""

    def __init__(self, items, margin: float = 0.25, min_side: float = 8.0):
        self.patches: list[torch.Tensor] = []
        self.boxes: list[tuple[float, float, float, float]] = []
        for it in items:
            img = it.image
            H, W = img.shape[:2]
            for x1, y1, x2, y2 in np.asarray(it.boxes, float).reshape(-1, 4):
                bw, bh = x2 - x1, y2 - y1
                if min(bw, bh) < min_side or x1 < 1 or y1 < 1 or x2 > W - 1 or y2 > H - 1:
                    continue
                X0, Y0 = int(max(0, math.floor(x1 - margin * bw))), int(max(0, math.floor(y1 - margin * bh)))
                X1, Y1 = int(min(W, math.ceil(x2 + margin * bw))), int(min(H, math.ceil(y2 + margin * bh)))
                p = torch.from_numpy(np.ascontiguousarray(img[Y0:Y1, X0:X1])).permute(2, 0, 1).float() / 255.0
                self.patches.append(p)
                self.boxes.append((x1 - X0, y1 - Y0, x2 - X0, y2 - Y0))

    def __len__(self) -> int:
        return len(self.patches)

    def paste(self, image: torch.Tensor, boxes: torch.Tensor, g: torch.Generator,
              side: tuple[float, float] = (0.08, 0.6), tries: int = 6) -> torch.Tensor:
        """Pastes one random patch into ``image`` (3 x H x W, in place) at a random place and scale
        (the pad's longer side ``side`` of the image height, log-uniform) clear of ``boxes``
        (K x 4 xyxy); returns the boxes with the pasted pad's added (unchanged when it found no room)."""
        if not self.patches:
            return boxes
        _, H, W = image.shape
        r = torch.rand(4 + 2 * tries, generator=g)
        k = int(r[0] * len(self.patches)) % len(self.patches)
        patch, (bx1, by1, bx2, by2) = self.patches[k], self.boxes[k]
        want = H * math.exp(math.log(side[0]) + float(r[1]) * (math.log(side[1]) - math.log(side[0])))
        s = want / max(bx2 - bx1, by2 - by1)
        ph, pw = patch.shape[1:]
        nh, nw = max(2, int(round(ph * s))), max(2, int(round(pw * s)))
        if nh >= H or nw >= W:
            return boxes
        for t in range(tries):
            x0 = int(float(r[4 + 2 * t]) * (W - nw))
            y0 = int(float(r[5 + 2 * t]) * (H - nh))
            nb = torch.tensor([[x0 + bx1 * nw / pw, y0 + by1 * nh / ph, x0 + bx2 * nw / pw, y0 + by2 * nh / ph]])
            b = boxes.reshape(-1, 4)
            if len(b) and bool(((b[:, 0] < x0 + nw) & (b[:, 2] > x0) & (b[:, 1] < y0 + nh) & (b[:, 3] > y0)).any()):
                continue  # would cover (part of) a pad already there
            p = F.interpolate(patch[None], size=(nh, nw), mode="bilinear", align_corners=False)[0]
            # feathered edges: full weight on the pad's box, falling to 0 across the margin
            yy = torch.arange(nh, dtype=torch.float32) + 0.5
            xx = torch.arange(nw, dtype=torch.float32) + 0.5
            my = torch.clamp(torch.minimum(yy / max(1e-3, by1 * nh / ph), (nh - yy) / max(1e-3, (ph - by2) * nh / ph)), 0, 1)
            mx = torch.clamp(torch.minimum(xx / max(1e-3, bx1 * nw / pw), (nw - xx) / max(1e-3, (pw - bx2) * nw / pw)), 0, 1)
            m = (my[:, None] * mx[None, :])[None]
            # the pad's light matched to its new ground about half the time (exposure breaks with the context)
            if float(r[2]) < 0.5:
                region = image[:, y0:y0 + nh, x0:x0 + nw]
                gain = (region.mean() / p.mean().clamp(min=1e-3)).clamp(0.6, 1.4) ** float(r[3])
                p = (p * gain).clamp(0, 1)
            image[:, y0:y0 + nh, x0:x0 + nw] = m * p + (1 - m) * image[:, y0:y0 + nh, x0:x0 + nw]
            return torch.cat([b, nb.to(b)], dim=0)
        return boxes


# Stroke glyphs for the distractors, segments (x0, y0, x1, y1) in a unit box [-1, 1]^2 (y down): letters
# and signs that are not an H (nor look like one: no two uprights joined by a bar).
GLYPHS: dict[str, tuple[tuple[float, float, float, float], ...]] = {
    "T": ((-0.7, -0.8, 0.7, -0.8), (0.0, -0.8, 0.0, 0.8)),
    "L": ((-0.5, -0.8, -0.5, 0.8), (-0.5, 0.8, 0.6, 0.8)),
    "E": ((-0.5, -0.8, -0.5, 0.8), (-0.5, -0.8, 0.6, -0.8), (-0.5, 0.0, 0.4, 0.0), (-0.5, 0.8, 0.6, 0.8)),
    "F": ((-0.5, -0.8, -0.5, 0.8), (-0.5, -0.8, 0.6, -0.8), (-0.5, 0.0, 0.4, 0.0)),
    "X": ((-0.6, -0.8, 0.6, 0.8), (0.6, -0.8, -0.6, 0.8)),
    "V": ((-0.6, -0.8, 0.0, 0.8), (0.0, 0.8, 0.6, -0.8)),
    "A": ((-0.6, 0.8, 0.0, -0.8), (0.0, -0.8, 0.6, 0.8), (-0.3, 0.2, 0.3, 0.2)),
    "Z": ((-0.6, -0.8, 0.6, -0.8), (0.6, -0.8, -0.6, 0.8), (-0.6, 0.8, 0.6, 0.8)),
    "K": ((-0.5, -0.8, -0.5, 0.8), (-0.5, 0.1, 0.5, -0.8), (-0.3, -0.1, 0.5, 0.8)),
    "Y": ((-0.6, -0.8, 0.0, 0.0), (0.6, -0.8, 0.0, 0.0), (0.0, 0.0, 0.0, 0.8)),
    "+": ((-0.7, 0.0, 0.7, 0.0), (0.0, -0.7, 0.0, 0.7)),
    "=": ((-0.7, -0.3, 0.7, -0.3), (-0.7, 0.3, 0.7, 0.3)),
    "triangle": ((0.0, -0.8, 0.7, 0.6), (0.7, 0.6, -0.7, 0.6), (-0.7, 0.6, 0.0, -0.8)),
    "arrow": ((0.0, 0.8, 0.0, -0.8), (0.0, -0.8, -0.5, -0.3), (0.0, -0.8, 0.5, -0.3)),
    "asterisk": ((-0.7, 0.0, 0.7, 0.0), (-0.35, -0.6, 0.35, 0.6), (0.35, -0.6, -0.35, 0.6)),
}


def _segments_mask(u: np.ndarray, v: np.ndarray, segs, thick: float) -> np.ndarray:
    """Ink where (u, v) lies within ``thick`` / 2 of any segment (unit-box coordinates)."""
    m = np.zeros(u.shape, bool)
    for x0, y0, x1, y1 in segs:
        dx, dy = x1 - x0, y1 - y0
        t = np.clip(((u - x0) * dx + (v - y0) * dy) / max(1e-9, dx * dx + dy * dy), 0, 1)
        m |= (u - x0 - t * dx) ** 2 + (v - y0 - t * dy) ** 2 <= (thick / 2) ** 2
    return m


def distractor_patch(rng: np.random.Generator, side: int = 72, supersample: int = 3,
                     kinds: tuple[str, ...] = DISTRACTOR_KINDS) -> tuple[np.ndarray, np.ndarray]:
    """One pad-like thing that is not the pad: (colour uint8 h x w x 3 BGR, alpha uint8 h x w).

    A sheet of paper (or, a third of the time, ink straight on the ground: alpha only where the
    ink is) holding one of ``kinds`` (drawn uniformly; :data:`DISTRACTOR_KINDS`: nothing, a circle,
    a disk with a hole (a stool top), a letter or sign that is not an H (alone, in a circle, or light
    on a dark polygon), a checkerboard, stripes (slats), or lines of text); anti-aliased, at a random
    rotation."""
    aspect = math.exp(rng.uniform(math.log(0.7), math.log(1.4)))
    h, w = (side, max(8, int(side * aspect))) if aspect >= 1 else (max(8, int(side / aspect)), side)
    H, W = h * supersample, w * supersample
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    r0 = min(H, W) / 2
    a = rng.uniform(0, 2 * math.pi)
    cu, cv = (xx - W / 2) / r0, (yy - H / 2) / r0
    u = cu * math.cos(a) + cv * math.sin(a)  # rotated unit coordinates
    v = -cu * math.sin(a) + cv * math.cos(a)
    if not kinds or any(k not in DISTRACTOR_KINDS for k in kinds):
        raise ValueError(f"distractor kinds must be some of {', '.join(DISTRACTOR_KINDS)}, not {kinds!r}")
    kind = kinds[int(rng.integers(len(kinds)))]
    ink = np.zeros((H, W), bool)
    light = np.zeros((H, W), bool)  # paper-coloured ink on a dark shape
    rr = np.sqrt(u * u + v * v)
    glyph = GLYPHS[list(GLYPHS)[int(rng.integers(len(GLYPHS)))]]
    if kind == "ring":
        R, t = rng.uniform(0.5, 0.92), rng.uniform(0.02, 0.15)
        ink = np.abs(rr - R) <= t / 2
    elif kind == "holed_disk":
        R = rng.uniform(0.6, 0.95)
        ink = (rr <= R) & (rr >= R * rng.uniform(0.1, 0.45))
    elif kind == "glyph":
        s = rng.uniform(0.4, 0.9)
        ink = _segments_mask(u / s, v / s, glyph, rng.uniform(0.12, 0.32))
    elif kind == "ring_glyph":
        R, t, s = rng.uniform(0.6, 0.92), rng.uniform(0.02, 0.08), rng.uniform(0.15, 0.45)
        ink = (np.abs(rr - R) <= t / 2) | _segments_mask(u / s, v / s, glyph, rng.uniform(0.12, 0.32))
    elif kind == "polygon_glyph":
        k, R = int(rng.integers(5, 9)), rng.uniform(0.6, 0.95)
        ang = np.arctan2(v, u)
        # a regular k-gon of circumradius R: inside where r cos(angle to the nearest face normal) <= apothem
        face = np.abs(((ang + math.pi / k) % (2 * math.pi / k)) - math.pi / k)
        ink = rr * np.cos(face) <= R * math.cos(math.pi / k)
        s = rng.uniform(0.25, 0.5) * R
        light = _segments_mask(u / s, v / s, glyph, rng.uniform(0.12, 0.3)) & ink
    elif kind == "checker":
        n = rng.uniform(1.5, 4.5)  # squares per unit: 3 to 9 across
        e = rng.uniform(0.6, 0.95)
        ink = ((np.floor(u * n).astype(int) + np.floor(v * n).astype(int)) % 2 == 0) & (np.abs(u) <= e) & (np.abs(v) <= e)
    elif kind == "stripes":
        p, duty, e = rng.uniform(0.15, 0.5), rng.uniform(0.25, 0.6), rng.uniform(0.6, 0.95)
        ink = ((u / p) % 1.0 < duty) & (np.abs(u) <= e) & (np.abs(v) <= e)
    elif kind == "text":
        lh, e = rng.uniform(0.08, 0.2), rng.uniform(0.5, 0.9)
        line = np.floor(v / lh).astype(int)
        word = np.floor((u + 3) / rng.uniform(0.15, 0.4)).astype(int)
        gap = (line * 7919 + word * 104729) % 5 == 0
        ink = ((v / lh) % 1.0 < 0.55) & ~gap & (np.abs(u) <= e) & (np.abs(v) <= e)
    on_ground = bool(rng.random() < 1 / 3) and kind != "blank"
    paper = rng.uniform(0.7, 1.0) * (1 + rng.uniform(-0.05, 0.05, 3))
    dark = rng.uniform(0.0, 0.3) * (1 + rng.uniform(-0.1, 0.1, 3))
    if rng.random() < 0.2:  # light ink on a dark sheet
        paper, dark = dark, paper
    inkf = ink.astype(np.float32) - light
    col = paper[None, None, :] * (1 - inkf[..., None]) + dark[None, None, :] * inkf[..., None]
    alpha = ink.astype(np.float32) if on_ground else np.ones((H, W), np.float32)

    def down(x):  # block mean: anti-aliased edges
        return x.reshape(h, supersample, w, supersample, *x.shape[2:]).mean(axis=(1, 3))

    return (np.clip(down(col) * 255, 0, 255).astype(np.uint8), np.clip(down(alpha) * 255, 0, 255).astype(np.uint8))


class DistractorBank:
    """Pad-like things that are not the pad (:func:`distractor_patch`), pasted onto training images
    and negatives as background: whatever sets the pad apart must be the pad itself, not a sheet of
    paper, a circle, a dark shape with a light sign in it, a checkerboard or slats."""

    def __init__(self, n: int, seed: int = 0, side: tuple[int, int] = (40, 96),
                 kinds: tuple[str, ...] = DISTRACTOR_KINDS):
        rng = np.random.default_rng(seed)
        self.patches: list[tuple[torch.Tensor, torch.Tensor]] = []
        for _ in range(n):
            col, alpha = distractor_patch(rng, int(rng.integers(side[0], side[1] + 1)), kinds=tuple(kinds))
            self.patches.append((torch.from_numpy(np.ascontiguousarray(col)).permute(2, 0, 1),
                                 torch.from_numpy(alpha)[None]))

    def __len__(self) -> int:
        return len(self.patches)

    def paste(self, image: torch.Tensor, boxes: torch.Tensor, g: torch.Generator,
              side: tuple[float, float] = (0.08, 0.6), tries: int = 6, grow: float = 0.25) -> bool:
        """Pastes one random distractor into ``image`` (float 3 x H x W, in place) at a random place
        and scale (longer side ``side`` of the image height, log-uniform), clear of ``boxes`` (K x 4
        xyxy) grown by ``grow`` of their size; the boxes stay as they are. Returns whether it pasted."""
        if not self.patches:
            return False
        _, H, W = image.shape
        r = torch.rand(4 + 2 * tries, generator=g)
        col, alpha = self.patches[int(r[0] * len(self.patches)) % len(self.patches)]
        want = H * math.exp(math.log(side[0]) + float(r[1]) * (math.log(side[1]) - math.log(side[0])))
        s = want / max(col.shape[1:])
        nh, nw = max(2, int(round(col.shape[1] * s))), max(2, int(round(col.shape[2] * s)))
        if nh >= H or nw >= W:
            return False
        b = boxes.reshape(-1, 4)
        gw, gh = grow * (b[:, 2] - b[:, 0]), grow * (b[:, 3] - b[:, 1])
        for t in range(tries):
            x0 = int(float(r[4 + 2 * t]) * (W - nw))
            y0 = int(float(r[5 + 2 * t]) * (H - nh))
            if len(b) and bool(((b[:, 0] - gw < x0 + nw) & (b[:, 2] + gw > x0) & (b[:, 1] - gh < y0 + nh)
                                & (b[:, 3] + gh > y0)).any()):
                continue
            p = F.interpolate(col[None].float() / 255.0, size=(nh, nw), mode="bilinear", align_corners=False)[0]
            m = F.interpolate(alpha[None].float() / 255.0, size=(nh, nw), mode="bilinear", align_corners=False)[0]
            region = image[:, y0:y0 + nh, x0:x0 + nw]
            if float(r[2]) < 0.5:  # its light matched to the ground about half the time, as the pads are
                p = (p * (region.mean() / p.mean().clamp(min=1e-3)).clamp(0.6, 1.4) ** float(r[3])).clamp(0, 1)
            image[:, y0:y0 + nh, x0:x0 + nw] = m * p + (1 - m) * region
            return True
        return False
