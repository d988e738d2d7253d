"""The project's small pad detector (PyTorch), its loss and its ONNX export.

One class, one stride-8 output grid fed by stride-16 and stride-32 features (a two-level FPN
without its top-down convolutions), ``grid-v1`` layout (see ``padpose.detect``): per cell an
objectness logit, x/y offsets ``(2 sigmoid - 0.5)`` cells (YOLOv5's, so neighbour cells can also
predict a box) and log width/height in strides. About 0.17 M parameters; about 1.5 ms for a
320x256 input on one core in onnxruntime.
"""
from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

STRIDE = 8
LAYOUT = "grid-v1"


def _cbr(ci: int, co: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(ci, co, 3, stride, 1, bias=False), nn.BatchNorm2d(co), nn.ReLU(inplace=True))


STEMS = ("s2", "s4")


class PadNet(nn.Module):
    """Input: float N x 3 x H x W, BGR in 0..1. Output: N x 5 x H/stride x W/stride.

    stem "s2" (the first bundled model): a 3x3 stride-2 conv first, stride 8 overall, meant for a
    half-resolution input (320x256 for a 640x480 frame). stem "s4": a 4x4 stride-4 conv
    (a learned space-to-depth) first, stride 16 overall, meant for the full-resolution input
    (640x512): the same grid and nearly the same cost as "s2" at half resolution, but the
    first layer sees every pixel of the frame, which is what pads of 12-20 px need.
    H and W: multiples of 4 * stride.
    """

    def __init__(self, widths: tuple[int, int, int, int, int] = (16, 24, 32, 64, 64), stem: str = "s2",
                 context: int = 0):
        super().__init__()
        if stem not in STEMS:
            raise ValueError(f"PadNet: stem must be one of {STEMS}, not {stem!r}")
        if not 0 <= int(context) <= 4:
            raise ValueError(f"PadNet: context must be 0 to 4, not {context!r}")
        a, b, c, d, e = widths
        self.widths = tuple(widths)
        self.stem = stem
        self.stride = STRIDE if stem == "s2" else 2 * STRIDE
        first = _cbr(3, a, 2) if stem == "s2" else nn.Sequential(
            nn.Conv2d(3, a, 4, 4, 0, bias=False), nn.BatchNorm2d(a), nn.ReLU(inplace=True))
        self.s8 = nn.Sequential(first, _cbr(a, b, 2), _cbr(b, c, 2), _cbr(c, c))
        self.s16 = nn.Sequential(_cbr(c, d, 2), _cbr(d, d))
        self.context = int(context)
        # ``context`` more 3x3 convs at stride 32: each widens an output cell's receptive field by 64
        # input pixels (s2: 207 px wide without, 271 with one), for pads that fill most of the input
        self.s32 = nn.Sequential(_cbr(d, e, 2), _cbr(e, e), *[_cbr(e, e) for _ in range(self.context)])
        self.lat16 = nn.Conv2d(d, c, 1)
        self.lat32 = nn.Conv2d(e, c, 1)
        self.neck = _cbr(c, c)
        self.head = nn.Conv2d(c, 5, 1)
        with torch.no_grad():  # start with few confident cells (RetinaNet's prior), sizes ~2 strides
            self.head.bias.zero_()
            self.head.bias[0] = -5.0
            self.head.bias[3:5] = 0.7

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f8 = self.s8(x)
        f16 = self.s16(f8)
        f32 = self.s32(f16)
        f = f8 + F.interpolate(self.lat16(f16), scale_factor=2.0, mode="nearest") \
            + F.interpolate(self.lat32(f32), scale_factor=4.0, mode="nearest")
        return self.head(self.neck(f))


class _UInt8Wrapper(nn.Module):
    """The exported graph: uint8 N x H x W x 3 BGR (the core's letterbox output as it is) -> grid.

    The 1/255 input scaling is folded into the first convolution's weights (it has no bias; a
    batch norm follows), which saves a full-resolution multiply in onnxruntime."""

    def __init__(self, net: PadNet):
        super().__init__()
        import copy

        self.net = copy.deepcopy(net).eval()
        with torch.no_grad():
            self.net.s8[0][0].weight.mul_(1.0 / 255.0)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.permute(0, 3, 1, 2).float())


def decode(grid: torch.Tensor, stride: int = STRIDE) -> torch.Tensor:
    """N x 5 x gh x gw -> N x gh x gw x 4 boxes (x1, y1, x2, y2) in input pixels."""
    n, _, gh, gw = grid.shape
    gy, gx = torch.meshgrid(torch.arange(gh, device=grid.device), torch.arange(gw, device=grid.device), indexing="ij")
    cx = (gx + 2.0 * torch.sigmoid(grid[:, 1]) - 0.5) * stride
    cy = (gy + 2.0 * torch.sigmoid(grid[:, 2]) - 0.5) * stride
    w = torch.exp(grid[:, 3].clamp(-8, 8)) * stride
    h = torch.exp(grid[:, 4].clamp(-8, 8)) * stride
    return torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], dim=-1)


def _giou(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """IoU and generalised IoU of two ... x 4 xyxy tensors (matching rows, or any shapes that broadcast)."""
    iw = (torch.minimum(a[..., 2], b[..., 2]) - torch.maximum(a[..., 0], b[..., 0])).clamp(min=0)
    ih = (torch.minimum(a[..., 3], b[..., 3]) - torch.maximum(a[..., 1], b[..., 1])).clamp(min=0)
    inter = iw * ih
    area_a = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    area_b = (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    union = area_a + area_b - inter + 1e-9
    iou = inter / union
    cw = torch.maximum(a[..., 2], b[..., 2]) - torch.minimum(a[..., 0], b[..., 0])
    ch = torch.maximum(a[..., 3], b[..., 3]) - torch.minimum(a[..., 1], b[..., 1])
    hull = cw * ch + 1e-9
    return iou, iou - (hull - union) / hull


def build_targets(boxes: list[torch.Tensor], gh: int, gw: int, stride: int = STRIDE):
    """Positive cells for each image's boxes (K x 4 xyxy input pixels).

    The cell holding the box centre is positive, and for boxes larger than two strides also the
    nearer horizontal and vertical neighbours (YOLOv5's rule; offsets stay within -0.5..1.5 cells).
    Returns (batch index, cell y, cell x, target box xyxy) for the positives.
    """
    bi, ys, xs, tb = [], [], [], []
    for i, b in enumerate(boxes):
        for row in b.tolist():
            x1, y1, x2, y2 = row
            w, h = x2 - x1, y2 - y1
            if w < 1 or h < 1:
                continue
            cx, cy = (x1 + x2) / 2 / stride, (y1 + y2) / 2 / stride
            gx, gy = int(min(max(cx, 0), gw - 1e-6)), int(min(max(cy, 0), gh - 1e-6))
            cells = [(gy, gx)]
            if min(w, h) > 2 * stride:
                fx, fy = cx - gx, cy - gy
                cells.append((gy, gx - 1 if fx < 0.5 else gx + 1))
                cells.append((gy - 1 if fy < 0.5 else gy + 1, gx))
            for cyy, cxx in cells:
                if 0 <= cyy < gh and 0 <= cxx < gw:
                    bi.append(i)
                    ys.append(cyy)
                    xs.append(cxx)
                    tb.append(row)
    dev = boxes[0].device if boxes else None
    return (torch.tensor(bi, dtype=torch.long, device=dev), torch.tensor(ys, dtype=torch.long, device=dev),
            torch.tensor(xs, dtype=torch.long, device=dev), torch.tensor(tb, dtype=torch.float32, device=dev).reshape(-1, 4))


def ignore_mask(grid: torch.Tensor, boxes: list[torch.Tensor], stride: int = STRIDE,
                ignore: list[torch.Tensor] | None = None, iou_ignore: float = 0.6) -> torch.Tensor:
    """N x gh x gw: True for the cells the objectness loss leaves alone when they are not positive.

    Two kinds: cells whose centre lies in an ``ignore`` box (a pad the crop cut: neither a target
    nor background), and cells whose own predicted box already overlaps a target at IoU
    ``iou_ignore`` or more (YOLOv3's rule: a large pad's near-centre cells that predict it well
    are not punished for it; NMS keeps one box)."""
    n, _, gh, gw = grid.shape
    mask = torch.zeros((n, gh, gw), dtype=torch.bool, device=grid.device)
    cy = (torch.arange(gh, device=grid.device, dtype=torch.float32) + 0.5) * stride
    cx = (torch.arange(gw, device=grid.device, dtype=torch.float32) + 0.5) * stride
    for i, b in enumerate(ignore or []):  # a cell centre inside any of the image's ignore boxes (gh x gw x K)
        b = b.reshape(-1, 4).to(cy)
        if len(b):
            inside_y = (cy[:, None] >= b[:, 1]) & (cy[:, None] <= b[:, 3])
            inside_x = (cx[:, None] >= b[:, 0]) & (cx[:, None] <= b[:, 2])
            mask[i] |= (inside_y[:, None, :] & inside_x[None, :, :]).any(dim=2)
    if iou_ignore < 1.0 and any(b.numel() for b in boxes):
        with torch.no_grad():
            pred = decode(grid.detach(), stride).reshape(n, -1, 4)
            for i, b in enumerate(boxes):  # every cell's box against every target of the image (cells x K)
                b = b.reshape(-1, 4).to(pred)
                if len(b):
                    iou, _ = _giou(pred[i][:, None, :], b[None, :, :])
                    mask[i] |= (iou >= iou_ignore).any(dim=1).reshape(gh, gw)
    return mask


def detection_loss(grid: torch.Tensor, boxes: list[torch.Tensor], stride: int = STRIDE,
                   ignore: list[torch.Tensor] | None = None, iou_ignore: float = 1.0) -> tuple[torch.Tensor, dict]:
    """Objectness loss over all cells + (1 - GIoU) and log-size L1 on the positive cells (stride: the
    network's, ``PadNet.stride``). ``ignore`` (per image, boxes of pads cut by the crop) and
    ``iou_ignore`` (below 1: YOLOv3's ignore threshold) take cells out of the background term
    (``ignore_mask``)."""
    n, _, gh, gw = grid.shape
    bi, ys, xs, tb = build_targets(boxes, gh, gw, stride)
    obj_t = torch.zeros((n, gh, gw), device=grid.device)
    obj_t[bi, ys, xs] = 1.0
    logits = grid[:, 0]
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, obj_t, reduction="none")
    # Positives: plain cross-entropy (scores near 1 for a clear pad, so one threshold works across
    # models); negatives: focal-weighted (RetinaNet's gamma 2), as almost every cell is background.
    weight = torch.where(obj_t > 0, torch.ones_like(p), p.detach() ** 2)
    if ignore is not None or iou_ignore < 1.0:
        weight = torch.where((obj_t == 0) & ignore_mask(grid, boxes, stride, ignore, iou_ignore),
                             torch.zeros_like(weight), weight)
    npos = max(1, int(bi.numel()))
    l_obj = (weight * ce).sum() / npos
    if bi.numel():
        pred = decode(grid, stride)[bi, ys, xs]
        iou, giou = _giou(pred, tb)
        l_box = (1 - giou).mean()
        tw = torch.log(((tb[:, 2] - tb[:, 0]) / stride).clamp(min=1e-3))
        th = torch.log(((tb[:, 3] - tb[:, 1]) / stride).clamp(min=1e-3))
        g = grid[bi, :, ys, xs]
        l_size = (g[:, 3] - tw).abs().mean() + (g[:, 4] - th).abs().mean()
        miou = float(iou.detach().mean())
    else:
        l_box = l_size = grid.sum() * 0.0
        miou = 0.0
    loss = l_obj + 2.0 * l_box + 0.5 * l_size
    return loss, {"obj": float(l_obj.detach()), "box": float(l_box.detach()), "size": float(l_size.detach()), "iou": miou}


def export_onnx(net: PadNet, path: str | Path, input_size: tuple[int, int], metadata: dict | None = None) -> Path:
    """Writes the ``grid-v1`` ONNX model (uint8 NHWC BGR input, dynamic H/W) with its metadata."""
    import onnx

    w, h = input_size
    net = net.eval()
    wrapper = _UInt8Wrapper(net).eval()
    buf = io.BytesIO()
    with warnings.catch_warnings():
        # torch >= 2.9 warns that the TorchScript exporter is legacy; it needs no onnxscript and
        # gives a plain static graph, which is what this small model wants.
        warnings.simplefilter("ignore")
        torch.onnx.export(wrapper, torch.zeros((1, h, w, 3), dtype=torch.uint8), buf, dynamo=False,
                          input_names=["images"], output_names=["grid"], opset_version=13,
                          dynamic_axes={"images": {1: "height", 2: "width"}, "grid": {2: "gh", 3: "gw"}})
    model = onnx.load_from_string(buf.getvalue())
    meta = {"padpose_layout": LAYOUT, "stride": str(net.stride), "input_size": f"{w}x{h}", "classes": "pad",
            "widths": ",".join(str(v) for v in net.widths), "stem": net.stem, "context": str(net.context)}
    meta.update({k: str(v) for k, v in (metadata or {}).items()})
    del model.metadata_props[:]
    for k, v in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    model.producer_name = "padpose"
    onnx.checker.check_model(model)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(model.SerializeToString())
    return path


def count_parameters(net: nn.Module) -> int:
    return int(sum(p.numel() for p in net.parameters()))


def to_tensor_batch(images: list[np.ndarray]) -> torch.Tensor:
    """uint8 H x W x 3 BGR arrays (same size) -> float N x 3 x H x W in 0..1."""
    return torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).float().div_(255.0)
