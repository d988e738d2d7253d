"""Batch augmentation in PyTorch: rotation, scale, shift, flip, colour, blur, motion blur, noise.

Works on float N x 3 x H x W batches (0..1) with per-image boxes (K x 4, x1 y1 x2 y2 input
pixels) and, where known, the pad's corners (K x 4 x 2), which give exact boxes after a rotation.
Without corners a rotated box is taken as the box of the ellipse inscribed in it (exact for the
round and octagonal helipads, and far tighter than the box of the rotated rectangle).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

FILL = 114.0 / 255.0  # the letterbox grey


@dataclass
class AugmentOptions:
    rotate_deg: float = 180.0     # rotation drawn uniformly in +-rotate_deg
    scale: tuple[float, float] = (0.5, 1.4)  # zoom factor range (log-uniform)
    shift: float = 0.3            # translation, fraction of the image size
    hflip: float = 0.5            # probability of a mirror image (0 for chiral pads)
    brightness: float = 0.35      # multiplicative, +-
    contrast: float = 0.35        # about the mean, +-
    saturation: float = 0.5       # mix with grey, +-
    channel_gain: float = 0.12    # white balance, per channel +-
    blur_p: float = 0.3           # probability of a Gaussian blur
    blur_sigma: float = 1.5       # its largest sigma, pixels
    motion_p: float = 0.2         # probability of motion blur
    motion_len: float = 9.0       # its largest length, pixels
    noise: float = 0.03           # Gaussian noise sigma drawn in 0..noise
    min_size: float = 2.0         # boxes smaller than this after the warp are dropped (pixels)
    crop_on_pad: float = 0.8      # probability that a crop is placed around a pad (vs anywhere)


def _affine_matrices(n: int, w: int, h: int, opt: AugmentOptions, g: torch.Generator) -> torch.Tensor:
    """N x 3 x 3 forward maps (input pixel edges -> output pixel edges)."""
    ang = (torch.rand(n, generator=g) * 2 - 1) * math.radians(opt.rotate_deg)
    lo, hi = math.log(opt.scale[0]), math.log(opt.scale[1])
    s = torch.exp(lo + torch.rand(n, generator=g) * (hi - lo))
    tx = (torch.rand(n, generator=g) * 2 - 1) * opt.shift * w
    ty = (torch.rand(n, generator=g) * 2 - 1) * opt.shift * h
    flip = torch.where(torch.rand(n, generator=g) < opt.hflip, -1.0, 1.0)
    c, si = torch.cos(ang) * s, torch.sin(ang) * s
    cx, cy = w / 2, h / 2
    m = torch.zeros(n, 3, 3)
    # out = R S F (in - c) + c + t
    m[:, 0, 0], m[:, 0, 1] = c * flip, -si
    m[:, 1, 0], m[:, 1, 1] = si * flip, c
    m[:, 0, 2] = cx + tx - (m[:, 0, 0] * cx + m[:, 0, 1] * cy)
    m[:, 1, 2] = cy + ty - (m[:, 1, 0] * cx + m[:, 1, 1] * cy)
    m[:, 2, 2] = 1
    return m


def warp(images: torch.Tensor, m: torch.Tensor, out_size: tuple[int, int] | None = None) -> torch.Tensor:
    """Applies forward pixel maps m (N x 3 x 3) to a batch, filling with the letterbox grey."""
    n, c, h, w = images.shape
    ow, oh = out_size or (w, h)
    n_in = torch.tensor([[2.0 / w, 0, -1], [0, 2.0 / h, -1], [0, 0, 1]])
    n_out = torch.tensor([[2.0 / ow, 0, -1], [0, 2.0 / oh, -1], [0, 0, 1]])
    theta = n_in @ torch.linalg.inv(m) @ torch.linalg.inv(n_out)
    grid = F.affine_grid(theta[:, :2].to(images.dtype), [n, c, oh, ow], align_corners=False)
    out = F.grid_sample(images - FILL, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out + FILL


def warp_boxes(boxes: torch.Tensor, m: torch.Tensor, corners: torch.Tensor | None = None) -> torch.Tensor:
    """Boxes (K x 4 xyxy) of one image under the map m (3 x 3), from corners when given."""
    if boxes.numel() == 0:
        return boxes.reshape(0, 4)
    a = m[:2, :2]
    t = m[:2, 2]
    if corners is not None and corners.numel():
        p = corners.reshape(-1, 2) @ a.T + t
        p = p.reshape(-1, 4, 2)
        return torch.cat([p.min(dim=1).values, p.max(dim=1).values], dim=1)
    c = (boxes[:, :2] + boxes[:, 2:]) / 2 @ a.T + t
    rx, ry = (boxes[:, 2] - boxes[:, 0]) / 2, (boxes[:, 3] - boxes[:, 1]) / 2
    # half extents of the image of the inscribed ellipse: sqrt((a00 rx)^2 + (a01 ry)^2), ...
    hx = torch.sqrt((a[0, 0] * rx) ** 2 + (a[0, 1] * ry) ** 2)
    hy = torch.sqrt((a[1, 0] * rx) ** 2 + (a[1, 1] * ry) ** 2)
    return torch.stack([c[:, 0] - hx, c[:, 1] - hy, c[:, 0] + hx, c[:, 1] + hy], dim=1)


def clip_boxes(boxes: torch.Tensor, w: int, h: int, min_size: float, min_visible: float = 0.6,
               dropped: list | None = None) -> torch.Tensor:
    """Clips boxes to the image; drops those mostly outside it or smaller than min_size. The
    dropped ones that still show in the image (clipped) are appended to ``dropped`` when given:
    a pad cut by the crop edge is neither a target nor background."""
    if boxes.numel() == 0:
        if dropped is not None:
            dropped.append(boxes.reshape(0, 4))
        return boxes.reshape(0, 4)
    area = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    c = boxes.clone()
    c[:, 0::2] = c[:, 0::2].clamp(0, w)
    c[:, 1::2] = c[:, 1::2].clamp(0, h)
    cw, ch = c[:, 2] - c[:, 0], c[:, 3] - c[:, 1]
    keep = (cw * ch >= min_visible * area) & (cw >= min_size) & (ch >= min_size)
    if dropped is not None:
        dropped.append(c[~keep & (cw > 0) & (ch > 0)])
    return c[keep]


def _gaussian_kernel(sigma: float) -> torch.Tensor:
    r = max(1, int(math.ceil(2.5 * sigma)))
    x = torch.arange(-r, r + 1, dtype=torch.float32)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def _blur(img: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian blur of an N x 3 x H x W batch: separable, as one weighted sum of shifted views per
    axis (on CPU about a third faster than the grouped convolutions, the same result)."""
    k = _gaussian_kernel(sigma).tolist()
    r = len(k) // 2
    _, _, h, w = img.shape
    p = F.pad(img, (r, r, r, r), mode="replicate")
    x = p[:, :, :, 0:w] * k[0]
    for i in range(1, len(k)):
        x.add_(p[:, :, :, i:i + w], alpha=k[i])
    out = x[:, :, 0:h] * k[0]
    for i in range(1, len(k)):
        out.add_(x[:, :, i:i + h], alpha=k[i])
    return out


def _motion_kernel(length: float, angle: float) -> dict[tuple[int, int], float]:
    """The taps (dy, dx) -> weight of a linear motion blur of ``length`` px at ``angle`` rad: the
    line sampled every half pixel, each sample rounded to its pixel."""
    taps: dict[tuple[int, int], float] = {}
    n = max(2, int(length * 2))
    for j in range(n):
        t = -length / 2 + length * j / (n - 1)
        key = (int(round(t * math.sin(angle))), int(round(t * math.cos(angle))))
        taps[key] = taps.get(key, 0.0) + 1.0 / n
    return taps


def _motion_blur(img: torch.Tensor, length: float, angle: float) -> torch.Tensor:
    """Linear motion blur of an N x 3 x H x W batch (a weighted sum of shifted views, one per tap)."""
    taps = _motion_kernel(length, angle)
    r = max(max(abs(dy), abs(dx)) for dy, dx in taps)
    _, _, h, w = img.shape
    p = F.pad(img, (r, r, r, r), mode="replicate")
    out = torch.zeros_like(img)
    for (dy, dx), wt in taps.items():
        out.add_(p[:, :, r + dy:r + dy + h, r + dx:r + dx + w], alpha=wt)
    return out


_NOISE_SLABS = 8
_NOISE_MARGIN = 32
_noise_cache: dict[tuple[int, int], torch.Tensor] = {}


def _noise_bank(h: int, w: int) -> torch.Tensor:
    """A fixed bank of unit Gaussian noise, ``_NOISE_SLABS`` x 3 x (h + margin) x (w + margin), drawn
    once per size with its own seed; each image takes a window of a slab at a random offset (fresh
    noise for every batch would cost about an eighth of a training step)."""
    key = (h, w)
    if key not in _noise_cache:
        g = torch.Generator().manual_seed(0x5EED)
        _noise_cache[key] = torch.randn((_NOISE_SLABS, 3, h + _NOISE_MARGIN, w + _NOISE_MARGIN), generator=g)
    return _noise_cache[key]


def colour_matrices(mean: torch.Tensor, contrast: torch.Tensor, saturation: torch.Tensor,
                    gain: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The colour jitter as one affine map per image, ``out = M @ pixel + b``: contrast ``k`` about the
    image's mean ``m``, saturation ``s`` about the pixel's grey, then per-channel gain ``D``:
    M = D (s I + (1 - s) J) k (J: the 3 x 3 channel mean), b = D (1 - k) m (the grey of a constant
    is itself). mean, contrast, saturation: N; gain: N x 3. Returns M (N x 3 x 3) and b (N x 3)."""
    n = mean.shape[0]
    eye = torch.eye(3).expand(n, 3, 3)
    j = torch.full((n, 3, 3), 1.0 / 3.0)
    s = saturation.view(n, 1, 1)
    m = gain.view(n, 3, 1) * (s * eye + (1 - s) * j) * contrast.view(n, 1, 1)
    b = gain * ((1 - contrast) * mean).view(n, 1)
    return m, b


def _crop_offsets(n: int, boxes: list[torch.Tensor], m: torch.Tensor, size: tuple[int, int],
                  out: tuple[int, int], opt: "AugmentOptions", g: torch.Generator) -> torch.Tensor:
    """Top-left corners of the crop windows: holding a whole pad (placed at random inside) with
    probability opt.crop_on_pad, else anywhere; kept inside the canvas where they fit."""
    w, h = size
    cw, ch = out
    off = torch.zeros(n, 2)
    r = torch.rand(n, 4, generator=g)
    for i, b in enumerate(boxes):
        if b.numel() and float(r[i, 0]) < opt.crop_on_pad:
            k = int(r[i, 1] * b.shape[0]) % b.shape[0]
            wb = warp_boxes(b[k:k + 1], m[i])[0]  # the pad's box after the warp
            for axis, size_out in ((0, cw), (1, ch)):
                lo_edge, hi_edge = float(wb[axis]), float(wb[axis + 2])
                if hi_edge - lo_edge <= 0.9 * size_out:
                    # the whole pad inside the crop, anywhere (a pad cut by the crop edge would be
                    # dropped from the targets and so taught as background)
                    lo, hi = hi_edge - 0.95 * size_out, lo_edge - 0.05 * size_out
                else:  # larger than the crop: centre it
                    lo = hi = (lo_edge + hi_edge - size_out) / 2
                off[i, axis] = lo + float(r[i, 2 + axis]) * (hi - lo)
        else:
            off[i, 0] = r[i, 2] * max(0, w - cw)
            off[i, 1] = r[i, 3] * max(0, h - ch)
    off[:, 0] = off[:, 0].clamp(min(0, w - cw), max(0, w - cw))
    off[:, 1] = off[:, 1].clamp(min(0, h - ch), max(0, h - ch))
    return off.round()


def augment_batch(images: torch.Tensor, boxes: list[torch.Tensor], corners: list[torch.Tensor | None],
                  opt: AugmentOptions, g: torch.Generator,
                  out_size: tuple[int, int] | None = None, ignore: list | None = None
                  ) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Augments a batch, warping into out_size = (w, h) crops (default: the input size).

    Returns the new images and each image's boxes (x1 y1 x2 y2, output pixels). ``ignore``, when
    given, receives per image the (clipped) boxes of the pads the warp or crop cut or shrank out
    of the targets, for the loss to leave alone (``detection_loss(..., ignore=)``).
    """
    n, _, h, w = images.shape
    cw, ch = out_size or (w, h)
    m = _affine_matrices(n, w, h, opt, g)
    if (cw, ch) != (w, h):
        off = _crop_offsets(n, boxes, m, (w, h), (cw, ch), opt, g)
        m[:, 0, 2] -= off[:, 0]
        m[:, 1, 2] -= off[:, 1]
    out = warp(images, m, (cw, ch))
    new_boxes = [clip_boxes(warp_boxes(b, m[i], corners[i]), cw, ch, opt.min_size, dropped=ignore)
                 for i, b in enumerate(boxes)]

    def u(lo: float, hi: float, shape=(n,)) -> torch.Tensor:
        return lo + torch.rand(shape, generator=g) * (hi - lo)

    # contrast, saturation, brightness and white balance: one 3 x 3 map per image, one pass
    k = u(1 - opt.contrast, 1 + opt.contrast)
    s = u(1 - opt.saturation, 1 + opt.saturation)
    gain = u(1 - opt.brightness, 1 + opt.brightness).view(n, 1) * u(1 - opt.channel_gain, 1 + opt.channel_gain, (n, 3))
    cm, cb = colour_matrices(out.mean(dim=(1, 2, 3)), k, s, gain)
    out = torch.baddbmm(cb.view(n, 3, 1), cm, out.reshape(n, 3, ch * cw)).view(n, 3, ch, cw)
    r = torch.rand(n, generator=g)
    blur = torch.nonzero(r < opt.blur_p).flatten()
    if blur.numel():  # one sigma per batch keeps this one pass
        out[blur] = _blur(out[blur], 0.3 + float(torch.rand(1, generator=g)) * (opt.blur_sigma - 0.3))
    motion = torch.nonzero((r >= opt.blur_p) & (r < opt.blur_p + opt.motion_p)).flatten()
    if motion.numel():
        out[motion] = _motion_blur(out[motion], 2 + float(torch.rand(1, generator=g)) * (opt.motion_len - 2),
                                   float(torch.rand(1, generator=g)) * math.pi)
    if opt.noise > 0:
        bank = _noise_bank(ch, cw)
        sig = u(0, opt.noise)
        slab = torch.randint(0, bank.shape[0], (n,), generator=g).tolist()
        oy = torch.randint(0, _NOISE_MARGIN + 1, (n,), generator=g).tolist()
        ox = torch.randint(0, _NOISE_MARGIN + 1, (n,), generator=g).tolist()
        for i in range(n):
            out[i].add_(bank[slab[i], :, oy[i]:oy[i] + ch, ox[i]:ox[i] + cw], alpha=float(sig[i]))
    return out.clamp_(0, 1), new_boxes
