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
