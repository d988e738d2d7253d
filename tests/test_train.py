"""The learning phase: YOLO txt I/O, data files, Table 2, augmentation geometry, the loss curve,
and a few real training steps on labelled photos (loss falls, the export loads in onnxruntime)."""
from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path

import numpy as np
import pytest

padpose = pytest.importorskip("padpose")

from padpose.train.dataset import (  # noqa: E402
    box_to_yolo, label_path_for, list_images, load_data_yaml, load_samples, read_corner_labels, read_yolo_labels,
    write_corner_labels, write_yolo_labels, yolo_to_box)
from padpose.train.evaluate import by_size, match_image, table2  # noqa: E402

DATA = Path(os.environ.get("PADPOSE_DATA") or Path(__file__).resolve().parents[1] / ".." / "shared" / "data")
FRAMES = DATA / "helipad-frames" / "images"


def test_yolo_labels_round_trip_and_pixel_convention(tmp_path):
    rows = np.array([[0, 0.5, 0.25, 0.1, 0.2], [3, 0.123456, 0.654321, 0.05, 0.5]])
    p = tmp_path / "labels" / "a.txt"
    write_yolo_labels(p, rows)
    assert np.allclose(read_yolo_labels(p), rows, atol=1e-6)
    assert read_yolo_labels(tmp_path / "missing.txt").shape == (0, 5)
    # a box whose left edge is the left edge of pixel 0 starts at x = -0.5 (pixel centres are integers)
    assert yolo_to_box(0.05, 0.5, 0.1, 0.2, 640, 480) == pytest.approx((-0.5, 191.5, 64.0, 96.0))
    assert box_to_yolo(-0.5, 191.5, 64.0, 96.0, 640, 480) == pytest.approx((0.05, 0.5, 0.1, 0.2))
    assert label_path_for("/d/train/images/x/img.jpg") == Path("/d/train/labels/x/img.txt")
    assert label_path_for("/d/img.png") == Path("/d/img.txt")
    bad = tmp_path / "bad.txt"
    bad.write_text("0 0.5 0.5\n")
    with pytest.raises(ValueError, match="bad.txt:1"):
        read_yolo_labels(bad)


def test_corner_labels_round_trip(tmp_path):
    quad = np.array([[[10.0, 20.0], [110.0, 22.0], [108.0, 90.0], [12.0, 88.0]]])
    p = tmp_path / "corners" / "a.txt"
    write_corner_labels(p, quad, 640, 480)
    assert np.allclose(read_corner_labels(p, 640, 480), quad, atol=1e-3)


def test_data_yaml_folders_and_lists(tmp_path):
    for split in ("train", "val"):
        (tmp_path / split / "images").mkdir(parents=True)
        img = np.full((40, 60, 3), 128, np.uint8)
        padpose.imwrite(str(tmp_path / split / "images" / "f.png"), img)
        write_yolo_labels(tmp_path / split / "labels" / "f.txt", [[0, 0.5, 0.5, 0.5, 0.25]])
    (tmp_path / "list.txt").write_text("train/images/f.png\n")
    (tmp_path / "d.yaml").write_text("path: .\ntrain: [train, list.txt]\nval: val\nnames: [pad]\n")
    d = load_data_yaml(tmp_path / "d.yaml")
    assert len(d["train"]) == 2 and d["names"] == ["pad"]
    assert len(list_images(d["train"][0])) == 1 and len(list_images(d["train"][1])) == 1
    s = load_samples(d["val"][0])
    assert len(s) == 1 and s[0].boxes[0] == pytest.approx([14.5, 14.5, 30.0, 10.0])
    with pytest.raises(FileNotFoundError, match="nope.yaml"):
        load_data_yaml(tmp_path / "nope.yaml")


def test_table2_counts_and_f1():
    truth = [np.array([[0, 0, 100, 100]]), np.array([[0, 0, 50, 50]]), np.zeros((0, 4))]
    pred = [np.array([[0, 0, 100, 90], [200, 200, 10, 10]]),   # IoU 0.9 + one FP
            np.array([[10, 0, 50, 50]]),                       # IoU 40*50/(60*50) = 0.667
            np.array([[5, 5, 5, 5]])]                          # FP on a pad-free frame
    rows = {r.threshold: r for r in table2(pred, truth)}
    r = rows[0.5]
    assert (r.tp, r.fp, r.fn) == (2, 2, 0)
    assert r.average_iou == pytest.approx((0.9 + 2 / 3) / 2)
    assert r.f1 == pytest.approx(4 / 6)
    r = rows[0.75]
    assert (r.tp, r.fp, r.fn) == (1, 3, 1) and r.f1 == pytest.approx(2 / 6)
    assert rows[0.95].tp == 0 and rows[0.95].fn == 2
    ious, fp, fn, used = match_image(pred[0], truth[0], 0.5)
    assert ious == [pytest.approx(0.9)] and fp == 1 and fn == 0 and used.tolist() == [True]
    m = by_size(pred, truth, ranges=((60, 1e9), (0, 60)))
    assert m[">=60px"]["tp"] == 1 and m[">=60px"]["fp"] == 1
    assert m["0-60px"]["tp"] == 1 and m["pad_free"]["fp_per_1000"] == 1000.0


needs_torch = pytest.mark.skipif(
    importlib.util.find_spec("torch") is None or importlib.util.find_spec("onnx") is None,
    reason="PyTorch and onnx are not installed (pip install 'padpose[train]')")


@needs_torch
def test_augment_warp_moves_pixels_and_boxes_together():
    import torch

    from padpose.train.augment import AugmentOptions, _affine_matrices, warp, warp_boxes

    img = torch.zeros(1, 3, 64, 96)
    img[0, :, 20:24, 30:34] = 1.0  # a bright square, pixel edges x 30..34, y 20..24
    g = torch.Generator().manual_seed(3)
    m = _affine_matrices(1, 96, 64, AugmentOptions(rotate_deg=40, scale=(0.8, 1.2), shift=0.1, hflip=0.5), g)
    out = warp(img, m)[0, 0]
    ys, xs = torch.nonzero(out > 0.9, as_tuple=True)
    centre = torch.tensor([float(xs.float().mean()) + 0.5, float(ys.float().mean()) + 0.5])
    box = warp_boxes(torch.tensor([[30.0, 20.0, 34.0, 24.0]]), m[0],
                     torch.tensor([[[30.0, 20.0], [34.0, 20.0], [34.0, 24.0], [30.0, 24.0]]]))[0]
    assert torch.allclose(centre, (box[:2] + box[2:]) / 2, atol=0.6)
    # rotating a box by 90 degrees swaps its sides exactly (ellipse rule, no corners)
    r90 = torch.tensor([[0.0, -1.0, 50.0], [1.0, 0.0, 0.0], [0, 0, 1]])
    b = warp_boxes(torch.tensor([[10.0, 20.0, 30.0, 60.0]]), r90)[0]
    assert (b[2] - b[0]).item() == pytest.approx(40.0) and (b[3] - b[1]).item() == pytest.approx(20.0)
    r45 = torch.tensor([[math.cos(0.785398), -math.sin(0.785398), 0.0], [math.sin(0.785398), math.cos(0.785398), 0.0], [0, 0, 1]])
    b = warp_boxes(torch.tensor([[0.0, 0.0, 20.0, 20.0]]), r45)[0]
    assert (b[2] - b[0]).item() == pytest.approx(20.0, abs=1e-3)  # a circle stays 20 across


def test_loss_curve_png(tmp_path):
    from padpose.train.plot import loss_curve_png

    p = loss_curve_png(tmp_path / "loss.png", [3, 2.5, 2, 1.5, 1.2, 1.0], [1, 2], [2.5, 1.2], [2.6, 1.4])
    img = padpose.imread(str(p))
    assert img.shape == (405, 720, 3)
    assert int((img[:, :, 2] > 200).sum() - (img[:, :, 0] > 200).sum()) > 50  # the red val curve is drawn


@needs_torch
def test_model_export_runs_in_onnxruntime_at_two_sizes(tmp_path):
    import torch

    from padpose.detect import Detector
    from padpose.train.model import PadNet, export_onnx

    torch.manual_seed(0)
    net = PadNet()
    p = export_onnx(net, tmp_path / "m.onnx", (320, 256), {"score_threshold": 0.5})
    assert p.stat().st_size < 2_000_000
    x = torch.randint(0, 255, (1, 256, 320, 3), dtype=torch.uint8)
    with torch.no_grad():
        ref = net.eval()(x.permute(0, 3, 1, 2).float() / 255)
    det = Detector(p)
    assert det.layout == "padpose-grid" and det.input_size == (320, 256)
    got = det.session.run(None, {"images": x.numpy()})[0]
    assert got.shape == (1, 5, 32, 40)
    assert np.abs(got - ref.numpy()).max() < 1e-3
    det2 = Detector(p, input_size=(256, 192))
    assert det2.session.run(None, {"images": np.zeros((1, 192, 256, 3), np.uint8)})[0].shape == (1, 5, 24, 32)


@needs_torch
def test_full_resolution_stem_exports_stride_16(tmp_path):
    """stem "s4" (a 4x4 stride-4 first conv on the full 640x512 letterbox): same grid as the
    half-resolution model, stride 16 in the metadata, the 1/255 folded into the first conv."""
    import torch

    from padpose.detect import Detector
    from padpose.train.model import PadNet, export_onnx

    torch.manual_seed(1)
    net = PadNet(stem="s4")
    assert net.stride == 16
    p = export_onnx(net, tmp_path / "m4.onnx", (640, 512))
    x = torch.randint(0, 255, (1, 512, 640, 3), dtype=torch.uint8)
    with torch.no_grad():
        ref = net.eval()(x.permute(0, 3, 1, 2).float() / 255)
    det = Detector(p)
    assert det.input_size == (640, 512) and det.metadata["stride"] == "16"
    got = det.session.run(None, {"images": x.numpy()})[0]
    assert got.shape == (1, 5, 32, 40)
    assert np.abs(got - ref.numpy()).max() < 1e-3
    with pytest.raises(ValueError, match="stem"):
        PadNet(stem="s3")


@needs_torch
def test_context_convs_widen_the_receptive_field(tmp_path):
    """PadNet(context=1): one more 3x3 conv at stride 32 widens what an output cell sees from 207 to
    271 input pixels (measured: the input columns with a gradient from the centre cell's score),
    enough for a pad 176 px wide centred on it; it exports and runs in onnxruntime like the others."""
    import torch

    from padpose.detect import Detector
    from padpose.train.model import PadNet, export_onnx

    widths = {}
    for ctx in (0, 1):
        torch.manual_seed(0)
        net = PadNet(context=ctx).eval()
        x = torch.rand(1, 3, 512, 640, requires_grad=True)
        y = net(x)
        y[0, 0, y.shape[2] // 2, y.shape[3] // 2].backward()
        cols = torch.nonzero(x.grad[0].abs().sum(dim=(0, 1)) > 0).flatten()
        widths[ctx] = (int(cols.min()), int(cols.max()))
    cx = (640 // 8 // 2 + 0.5) * 8  # the centre cell's centre, input pixels
    assert widths[0][1] - widths[0][0] + 1 == 207 and widths[1][1] - widths[1][0] + 1 == 271
    assert cx - widths[0][0] > 88 and widths[0][1] - cx < 88  # context 0: a 176 px pad's right edge unseen
    assert cx - widths[1][0] > 88 and widths[1][1] - cx > 88  # context 1: both edges seen
    p = export_onnx(net, tmp_path / "c.onnx", (320, 256))
    det = Detector(p)
    assert det.metadata["context"] == "1"
    xi = torch.randint(0, 255, (1, 256, 320, 3), dtype=torch.uint8)
    with torch.no_grad():
        ref = net(xi.permute(0, 3, 1, 2).float() / 255)
    assert np.abs(det.session.run(None, {"images": xi.numpy()})[0] - ref.numpy()).max() < 1e-3
    with pytest.raises(ValueError, match="context"):
        PadNet(context=5)


@needs_torch
@pytest.mark.skipif(not FRAMES.is_dir(), reason=f"real labelled frames not found at {FRAMES}")
def test_few_training_steps_on_real_frames_lower_the_loss(tmp_path):
    from padpose.detect import Detector
    from padpose.train.augment import AugmentOptions
    from padpose.train.loop import TrainConfig, items_from_samples, save_outputs, train

    images = sorted(FRAMES.glob("20190926_125848_*.jpg"))[::10][:8]
    samples = load_samples(None, images)
    assert sum(len(s.boxes) for s in samples) == 8
    size = (192, 128)
    items = items_from_samples(samples, size)
    aug = AugmentOptions(rotate_deg=10, scale=(0.9, 1.1), shift=0.05, blur_p=0, motion_p=0, noise=0)
    cfg = TrainConfig(input_size=size, epochs=4, batch=8, lr=4e-3, warmup_steps=5, min_steps_per_epoch=8,
                      crop=None, seed=1, augment=aug)
    net, hist = train(items, items[:2], cfg, progress=False)
    steps = hist["step_loss"]
    assert len(steps) == 32
    first, last = np.mean(steps[:4]), np.mean(steps[-4:])
    assert last < 0.7 * first, (first, last)
    files = save_outputs(net, hist, tmp_path / "m.onnx", cfg)
    assert Path(files["loss_png"]).is_file()
    det = Detector(files["model"], score_threshold=0.01)
    boxes = det.detect(padpose.imread(str(images[0])))
    assert det.layout == "padpose-grid" and len(boxes) >= 1


def test_cli_evaluate_prints_table2(tmp_path):
    """`padpose train --evaluate` on a model whose one box is known: 1 TP, 1 FP, 1 FN at every threshold."""
    import json
    import subprocess
    import sys

    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from onnx import TensorProto, helper, numpy_helper

    out = np.zeros((1, 5, 8), np.float32)
    out[0, :, 0] = [320, 240, 100, 50, 0.9]  # YOLOv8 layout, input pixels
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"]), helper.make_node("Add", ["c", "z"], ["output0"])]
    graph = helper.make_graph(nodes, "c", [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 640, 640])],
                              [helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 5, 8])],
                              [numpy_helper.from_array(out, "c"), numpy_helper.from_array(np.zeros((), np.float32), "zero")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(tmp_path / "m.onnx"))
    val = tmp_path / "val"
    (val / "images").mkdir(parents=True)
    for name, row in (("a", [0, 0.5, 0.375, 100 / 640, 50 / 640]), ("b", [0, 0.2, 0.8, 0.1, 0.1])):
        padpose.imwrite(str(val / "images" / f"{name}.png"), np.zeros((640, 640, 3), np.uint8))
        write_yolo_labels(val / "labels" / f"{name}.txt", [row])
    (tmp_path / "d.yaml").write_text("train: val\nval: val\n")
    r = subprocess.run([sys.executable, "-m", "padpose", "train", "--evaluate", str(tmp_path / "m.onnx"),
                        "--data", str(tmp_path / "d.yaml"), "--json"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["images"] == 2 and [row["threshold"] for row in res["table2"]] == [0.25, 0.5, 0.75, 0.85, 0.9, 0.95, 0.99]
    for row in res["table2"]:
        assert (row["tp"], row["fp"], row["fn"], row["f1"]) == (1, 1, 1, 0.5)
        assert row["average_iou"] == pytest.approx(1.0, abs=0.03)
    r = subprocess.run([sys.executable, "-m", "padpose", "train", "--evaluate", str(tmp_path / "m.onnx")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--data" in r.stderr


@needs_torch
def test_blur_and_colour_passes_match_their_direct_forms():
    """The augmentation's cheap passes give what the direct forms give: the separable Gaussian and the
    motion blur as shifted sums against 2-D convolutions with their kernels (replicated edges), and the
    colour jitter as one 3 x 3 map per image against contrast about the mean, saturation about the grey
    and per-channel gain applied one after another."""
    import torch
    import torch.nn.functional as F

    from padpose.train.augment import _gaussian_kernel, _motion_blur, _motion_kernel, _blur, colour_matrices

    torch.manual_seed(0)
    x = torch.rand(3, 3, 40, 56)

    def conv(img, k2):
        r = k2.shape[0] // 2
        return F.conv2d(F.pad(img, (r, r, r, r), mode="replicate"), k2.view(1, 1, *k2.shape).repeat(3, 1, 1, 1),
                        groups=3)

    for sigma in (0.3, 0.9, 1.5):
        k = _gaussian_kernel(sigma)
        assert torch.allclose(_blur(x, sigma), conv(x, k[:, None] * k[None, :]), atol=1e-5)
    for length, angle in ((2.0, 0.3), (5.5, 1.2), (9.0, 2.9)):
        taps = _motion_kernel(length, angle)
        assert sum(taps.values()) == pytest.approx(1.0)
        r = max(max(abs(dy), abs(dx)) for dy, dx in taps)
        k2 = torch.zeros(2 * r + 1, 2 * r + 1)
        for (dy, dx), w in taps.items():
            k2[r + dy, r + dx] = w
        assert torch.allclose(_motion_blur(x, length, angle), conv(x, k2), atol=1e-5)
    # a horizontal streak of 4 px: taps along the row only, centred
    row = _motion_kernel(4.0, 0.0)
    assert {dy for dy, _ in row} == {0} and sorted(dx for _, dx in row) == [-2, -1, 0, 1, 2]
    k = torch.tensor([0.7, 1.3, 1.0])
    s = torch.tensor([0.5, 1.4, 0.0])
    gain = torch.tensor([[1.0, 1.1, 0.9], [0.8, 0.8, 0.8], [1.2, 1.0, 1.0]])
    m = x.mean(dim=(1, 2, 3), keepdim=True)
    ref = (x - m) * k.view(3, 1, 1, 1) + m
    grey = ref.mean(dim=1, keepdim=True)
    ref = (grey + (ref - grey) * s.view(3, 1, 1, 1)) * gain.view(3, 3, 1, 1)
    cm, cb = colour_matrices(x.mean(dim=(1, 2, 3)), k, s, gain)
    got = (torch.bmm(cm, x.reshape(3, 3, -1)) + cb.view(3, 3, 1)).view_as(x)
    assert torch.allclose(got, ref, atol=1e-5)
    assert torch.allclose(got[2, 0], 1.2 * got[2, 1], atol=1e-5) and torch.equal(got[2, 1], got[2, 2])  # saturation 0: grey


@needs_torch
def test_steps_end_the_schedule_and_the_batch_thread_changes_nothing():
    """TrainConfig.steps: exactly that many steps whatever the epochs; the batches built in the second
    thread (prefetch, with pasting, distractors and mined negatives) are the ones built in line: the same
    losses."""
    from padpose.train.loop import Item, TrainConfig, train

    rng = np.random.default_rng(2)
    items = [Item(rng.integers(0, 255, (64, 96, 3), dtype=np.uint8), np.array([[20, 12, 52, 44]], np.float32))
             for _ in range(6)]
    negatives = [rng.integers(0, 255, (64, 96, 3), dtype=np.uint8) for _ in range(5)]
    runs = {}
    for prefetch in (True, False):
        cfg = TrainConfig(input_size=(96, 64), epochs=1, steps=13, batch=4, crop=None, min_steps_per_epoch=5,
                          warmup_steps=2, neg_fraction=0.25, paste_p=0.5, distract_p=0.5, distractors=20, mine_every=4,
                          prefetch=prefetch, seed=3)
        _, hist = train(items, [], cfg, progress=False, negatives=negatives)
        assert hist["steps"] == hist["planned_steps"] == 13 and len(hist["epoch"]) == 3  # 5 + 5 + 3 steps
        assert hist["distractors"] == 20 and hist["negatives"] == 5 + 2  # half as many again carry a distractor
        assert hist["mining_rounds"] == 3
        runs[prefetch] = hist["step_loss"]
    assert runs[True] == runs[False]
    assert len(set(runs[True])) == 13


@needs_torch
def test_crops_hold_the_whole_pad():
    """Crops placed on a pad keep all of it (a cut pad would be taught as background)."""
    import torch

    from padpose.train.augment import AugmentOptions, augment_batch

    g = torch.Generator().manual_seed(7)
    imgs = torch.full((16, 3, 256, 320), 0.5)
    boxes = [torch.tensor([[60.0, 50.0, 60.0 + s, 50.0 + s]]) for s in torch.linspace(10, 140, 16).tolist()]
    opt = AugmentOptions(rotate_deg=0, scale=(1, 1), shift=0, hflip=0, crop_on_pad=1.0)
    _, out = augment_batch(imgs, boxes, [None] * 16, opt, g, (192, 160))
    sides = [float(b[0, 2] - b[0, 0]) for b in out]
    assert all(len(b) == 1 for b in out)
    assert sides == pytest.approx(torch.linspace(10, 140, 16).tolist(), abs=1e-3)


@needs_torch
def test_cut_pads_are_ignored_not_taught_as_background():
    """A pad the crop cuts is no target; its cells drop out of the background term, and so do
    the cells whose own box already fits a target (YOLOv3's ignore rule)."""
    import torch

    from padpose.train.augment import AugmentOptions, augment_batch
    from padpose.train.model import decode, detection_loss, ignore_mask

    g = torch.Generator().manual_seed(3)
    imgs = torch.full((2, 3, 160, 192), 0.5)
    # image 0: a pad half outside the (uncropped) canvas; image 1: a whole pad
    boxes = [torch.tensor([[150.0, 40.0, 230.0, 120.0]]), torch.tensor([[40.0, 40.0, 120.0, 120.0]])]
    opt = AugmentOptions(rotate_deg=0, scale=(1, 1), shift=0, hflip=0, noise=0, blur_p=0, motion_p=0)
    cut: list = []
    _, out = augment_batch(imgs, boxes, [None, None], opt, g, None, ignore=cut)
    assert len(out[0]) == 0 and len(out[1]) == 1  # 42 of 80 px visible: under 60 %, dropped
    assert len(cut) == 2 and cut[0].tolist() == [[150.0, 40.0, 192.0, 120.0]] and len(cut[1]) == 0
    # A grid scoring every cell 0.5 with boxes of 2 strides: cells inside the cut pad are ignored.
    grid = torch.zeros((2, 5, 20, 24))
    m = ignore_mask(grid, out, 8, cut, iou_ignore=1.0)
    assert m[0].sum() == 10 * 5 and m[0, 5:15, 19:24].all() and not m[1].any()
    # Without the ignore, the cut pad's 50 cells are background: the loss is higher by exactly their
    # focal-weighted cross-entropy, 0.25 * ln 2 each, over the one image's positives.
    full, _ = detection_loss(grid, out, 8)
    kept, _ = detection_loss(grid, out, 8, ignore=cut)
    npos = 3  # the whole pad: its centre cell and two neighbours
    assert float(full - kept) == pytest.approx(50 * 0.25 * math.log(2) / npos, rel=1e-5)
    # IoU ignore: make one non-positive cell predict the whole pad exactly; it leaves the background term.
    g1 = torch.zeros((1, 5, 20, 24))
    g1[0, 3:5] = math.log(80 / 8)  # every cell's box is 80 x 80 px
    pred = decode(g1, 8)[0]
    iou_cells = [(y, x) for y in range(20) for x in range(24)
                 if abs(float(pred[y, x, 0]) - 40) < 9 and abs(float(pred[y, x, 1]) - 40) < 9]
    m = ignore_mask(g1, [out[1]], 8, None, iou_ignore=0.6)
    assert m.sum() >= len(iou_cells) >= 4 and all(bool(m[0, y, x]) for y, x in iou_cells)
    assert not m[0, 0, 23] and not m[0, 19, 0]  # far cells stay background
    # Several pads (and several cut pads) in one image: the mask is the union of each one's.
    two = torch.tensor([[40.0, 40.0, 120.0, 120.0], [100.0, 60.0, 180.0, 140.0]])
    cuts = torch.tensor([[0.0, 0.0, 30.0, 20.0], [150.0, 0.0, 192.0, 30.0]])
    m2 = ignore_mask(g1, [two], 8, [cuts], iou_ignore=0.6)
    each = [ignore_mask(g1, [two[k:k + 1]], 8, [cuts[k:k + 1]], iou_ignore=0.6) for k in range(2)]
    assert torch.equal(m2, each[0] | each[1]) and m2.sum() > max(int(e.sum()) for e in each)


def test_pick_threshold_drops_the_weaker_false_positives():
    from padpose.detect import Detection, DetectorOptions
    from padpose.train.evaluate import pick_threshold

    class Fake:
        options = DetectorOptions(score_threshold=0.3)

        def detect(self, img):
            out = [Detection(10, 10, 20, 20, 0.8), Detection(50, 50, 10, 10, 0.52)]
            return [d for d in out if d.score >= self.options.score_threshold]

    imgs = [np.zeros((80, 80, 3), np.uint8)] * 3
    truths = [np.array([[10.0, 10.0, 20.0, 20.0]])] * 3
    thr, f1 = pick_threshold(Fake(), imgs, truths)
    assert thr == pytest.approx(0.55) and f1 == pytest.approx(1.0)
    assert Fake.options.score_threshold == 0.3  # left as it was


def test_threshold_above_pad_free_sits_just_above_the_best_false_score():
    """The bundled model's rule: the best score on pad-free images + 0.02, within [0.3, 0.95]."""
    from padpose.detect import Detection, DetectorOptions
    from padpose.train.evaluate import threshold_above_pad_free

    class Fake:
        options = DetectorOptions(score_threshold=0.9)

        def __init__(self, scores):
            self.scores = iter(scores)

        def detect(self, img):
            out = [Detection(1, 1, 5, 5, s) for s in next(self.scores)]
            return [d for d in out if d.score >= self.options.score_threshold]

    imgs = [np.zeros((20, 20, 3), np.uint8)] * 3
    assert threshold_above_pad_free(Fake([[0.2, 0.61], [], [0.4]]), imgs) == (pytest.approx(0.63), 0.61)
    assert threshold_above_pad_free(Fake([[], [0.04], []]), imgs) == (0.3, 0.0)  # below the 0.05 floor it scores
    assert threshold_above_pad_free(Fake([[0.99], [], []]), imgs) == (0.95, 0.99)  # capped
    assert Fake.options.score_threshold == 0.9


def test_threshold_is_set_on_3000_pad_free_val_frames(tmp_path):
    """`padpose train`'s rule: the val F1 threshold, raised above the best score on about 3000 pad-free
    val frames (windows of each val image clear of its pad): 0 of 3000 passing bounds the rate at
    1 per 1000 (95 %), which 12 windows of 69 val images (828 frames) could not show."""
    import cv2

    from padpose.cmd_train import THRESHOLD_PAD_FREE_FRAMES, _choose_threshold, threshold_windows
    from padpose.detect import Detection, DetectorOptions
    from padpose.train.dataset import Sample

    assert THRESHOLD_PAD_FREE_FRAMES == 3000
    assert threshold_windows(69, 12) == 44 and 69 * 44 >= 3000 > 69 * 43
    assert threshold_windows(1000, 12) == 12 and threshold_windows(5, 12) == 100
    samples = []
    for i in range(30):
        p = tmp_path / f"v{i:02d}.png"
        cv2.imwrite(str(p), np.full((90, 120, 3), 100, np.uint8))
        samples.append(Sample(p, np.array([[5.0, 5.0, 10.0, 10.0]])))

    class Fake:  # the pad found on the full images; one pad-free frame in 3000 scores 0.8
        options = DetectorOptions(score_threshold=0.9)
        calls = 0

        def detect(self, img):
            out = []
            if img.shape[:2] == (90, 120):
                out.append(Detection(5, 5, 10, 10, 0.7))
            else:
                Fake.calls += 1
                if Fake.calls == 2500:
                    out.append(Detection(1, 1, 8, 8, 0.8))
            return [d for d in out if d.score >= self.options.score_threshold]

    pick = _choose_threshold(Fake(), samples, 12, seed=3)
    assert pick["pad_free_frames"] == 3000 == Fake.calls
    assert pick["pad_free_best_score"] == pytest.approx(0.8)
    assert pick["score_threshold"] == pytest.approx(0.82) and pick["best_f1_threshold"] == pytest.approx(0.3)


@needs_torch
def test_time_limit_stops_training_and_anneals_the_schedule():
    """TrainConfig.time_limit_s: training stops once the wall-clock budget is spent (here after a
    few of the 400 planned steps), with the learning rate annealed to zero at the end."""
    from padpose.train.loop import Item, TrainConfig, train

    rng = np.random.default_rng(0)
    items = [Item(rng.integers(0, 255, (64, 96, 3), dtype=np.uint8), np.array([[20, 20, 40, 44]], np.float32))
             for _ in range(8)]
    cfg = TrainConfig(input_size=(96, 64), epochs=40, batch=4, crop=None, min_steps_per_epoch=10, warmup_steps=1,
                      time_limit_s=1.5)
    net, hist = train(items, [], cfg, progress=False)
    assert 1 <= hist["steps"] < 400
    assert hist["train_seconds"] < 30
    assert len(hist["train_loss"]) == len(hist["epoch"]) >= 1


def test_group_key_and_per_group_table():
    from padpose.train.dataset import group_key
    from padpose.train.evaluate import per_group

    assert group_key("/d/helipad-frames/images/20190926_125935_00000030.jpg") == "helipad-frames/20190926_125935"
    assert group_key("/d/helipad-photos/images/img_161.jpg") == "helipad-photos/img"
    assert group_key("/d/chessboard-left/left07.jpg") == "chessboard-left/left"
    truth = [np.array([[0, 0, 10, 10]]), np.array([[0, 0, 10, 10]]), np.zeros((0, 4))]
    pred = [np.array([[0, 0, 10, 10]]), np.zeros((0, 4)), np.array([[1, 1, 5, 5]])]
    g = per_group(pred, truth, ["a", "a", "b"])
    assert list(g) == ["a", "b"]
    assert (g["a"]["images"], g["a"]["pads"], g["a"]["tp"], g["a"]["fp"], g["a"]["fn"]) == (2, 2, 1, 0, 1)
    assert g["a"]["precision"] == 1.0 and g["a"]["recall"] == 0.5 and g["a"]["f1"] == pytest.approx(2 / 3, abs=1e-4)
    assert (g["b"]["pads"], g["b"]["fp"]) == (0, 1)


def test_background_windows_keep_clear_of_the_pads():
    from padpose.train.mining import background_windows

    rng = np.random.default_rng(0)
    box = np.array([[200.0, 100.0, 120.0, 80.0]])  # x y w h
    wins = background_windows(600, 400, box, rng, 30, frac=(0.3, 0.5), grow=0.15)
    assert len(wins) == 30
    gx0, gy0, gx1, gy1 = 200 - 18, 100 - 12, 320 + 18, 180 + 12
    for x0, y0, x1, y1 in wins:
        assert 0 <= x0 < x1 <= 600 and 0 <= y0 < y1 <= 400
        assert abs((x1 - x0) / (y1 - y0) - 1.5) < 0.05  # the image's aspect
        assert 0.29 * 600 <= x1 - x0 <= 0.51 * 600
        assert x1 <= gx0 or x0 >= gx1 or y1 <= gy0 or y0 >= gy1  # no overlap with the grown box
    # a pad filling the image leaves no room
    assert background_windows(600, 400, np.array([[0.0, 0.0, 600.0, 400.0]]), rng, 5) == []


@needs_torch
def test_copy_paste_puts_the_pad_and_its_box_together():
    """A pasted pad: its box is added where its pixels went, at the drawn scale, clear of the pads
    already there; the image outside the patch is untouched."""
    import torch

    from padpose.train.loop import Item
    from padpose.train.mining import PatchBank

    canvas = np.zeros((128, 160, 3), np.uint8)
    canvas[40:60, 50:80] = 255  # a white "pad" 30 x 20 px, box x 50..80, y 40..60
    bank = PatchBank([Item(canvas, np.array([[50.0, 40.0, 80.0, 60.0]], np.float32))], margin=0.25)
    assert len(bank) == 1 and bank.patches[0].shape == (3, 30, 46)
    g = torch.Generator().manual_seed(5)
    for _ in range(20):
        img = torch.zeros(3, 256, 320)
        old = torch.tensor([[0.0, 0.0, 40.0, 40.0]])
        boxes = bank.paste(img, old, g, side=(0.1, 0.3))
        if len(boxes) == 1:
            continue  # no room found: nothing pasted
        assert len(boxes) == 2 and torch.equal(boxes[0], old[0])
        x1, y1, x2, y2 = boxes[1].tolist()
        assert 0.1 * 256 - 1 <= max(x2 - x1, y2 - y1) <= 0.3 * 256 + 1
        assert x1 >= 40 or y1 >= 40  # clear of the pad already there
        inside = img[0, int(y1) + 2:int(y2) - 1, int(x1) + 2:int(x2) - 1]
        assert float(inside.min()) > 0.55  # the white pad, at full weight (maybe matched to the dark ground)
        far = torch.ones(256, 320, dtype=torch.bool)  # outside the box and its margin (a quarter of a side)
        bw, bh = x2 - x1, y2 - y1
        far[max(0, int(y1 - 0.3 * bh)):int(y2 + 0.3 * bh) + 2, max(0, int(x1 - 0.3 * bw)):int(x2 + 0.3 * bw) + 2] = False
        assert float(img[:, far].abs().max()) == 0.0
        ys, xs = torch.nonzero(img[0] > 0.3, as_tuple=True)
        assert abs(float(xs.float().mean()) + 0.5 - (x1 + x2) / 2) < 1.5
        assert abs(float(ys.float().mean()) + 0.5 - (y1 + y2) / 2) < 1.5
        break
    else:
        pytest.fail("never pasted")


@needs_torch
def test_distractors_are_pasted_as_background_clear_of_the_pads():
    """A distractor (mining.DistractorBank): pixels change only away from the pads (grown by a quarter),
    at the drawn scale, and no box is added; every kind is drawn, none of them blank paper alone."""
    import torch

    from padpose.train.mining import DISTRACTOR_KINDS, DistractorBank, distractor_patch

    rng = np.random.default_rng(3)
    inked = 0
    for _ in range(60):
        col, alpha = distractor_patch(rng, 48)
        assert col.dtype == np.uint8 and col.shape[2] == 3 and alpha.shape == col.shape[:2]
        assert 34 <= min(alpha.shape) <= 48 <= max(alpha.shape) <= 69  # aspect 0.7-1.4
        lum = col.astype(float).mean(axis=2)[alpha > 128]
        inked += int(lum.max() - lum.min() > 80)  # ink against its paper (blank sheets and flat disks have none)
    assert inked >= 35
    assert len(DISTRACTOR_KINDS) == 9
    bank = DistractorBank(40, seed=1)
    assert len(bank) == 40
    g = torch.Generator().manual_seed(2)
    pad = torch.tensor([[100.0, 80.0, 160.0, 140.0]])
    pasted = 0
    for _ in range(30):
        img = torch.full((3, 256, 320), 0.25)
        if not bank.paste(img, pad, g, side=(0.1, 0.4)):
            continue
        pasted += 1
        changed = (img - 0.25).abs().amax(dim=0) > 1e-6
        ys, xs = torch.nonzero(changed, as_tuple=True)
        assert len(ys) > 0
        assert not changed[80 - 15:140 + 15, 100 - 15:160 + 15].any()  # clear of the pad grown by a quarter
        side = max(int(xs.max() - xs.min()) + 1, int(ys.max() - ys.min()) + 1)
        assert side <= 0.4 * 256 + 2
    assert pasted >= 20


@needs_torch
def test_negative_pool_draws_the_hard_negatives_most():
    import torch

    from padpose.train.mining import NegativePool

    class Net(torch.nn.Module):  # scores a canvas by its brightness: the bright ones are "hard"
        def forward(self, x):
            return (x.mean(dim=1, keepdim=True) * 20 - 10).repeat(1, 5, 1, 1)[:, :, ::8, ::8]

    canvases = [np.full((32, 32, 3), v, np.uint8) for v in (0, 0, 0, 255)]
    pool = NegativePool(canvases, floor=0.05)
    rng = np.random.default_rng(0)
    first = np.bincount(pool.draw(4000, rng), minlength=4)
    assert np.all(np.abs(first / 4000 - 0.25) < 0.03)  # uniform before any mining
    h = pool.rescore(Net())
    assert h[3] > 0.99 and np.all(h[:3] < 1e-4)
    after = np.bincount(pool.draw(4000, rng), minlength=4)
    assert after[3] / 4000 > 0.85  # 1.05 / (1.05 + 3 * 0.05) = 0.875


# A few steps of the default training's machinery (distractors pasted into the batches and into the
# mined pool, copy-paste, hard negatives, the prefetch thread) on canvases large enough that torch splits
# its float sums by thread; prints a digest of the weights and the step losses.
_TINY_TRAINING = """
import hashlib, json
import numpy as np
import padpose.train.loop as loop
import padpose.train.mining as mining
from padpose.train.loop import Item, TrainConfig, train

digests = {"pool": hashlib.sha256(), "batches": hashlib.sha256(), "weights": hashlib.sha256()}
pool_init, augment = mining.NegativePool.__init__, loop.augment_batch

def pool_seen(self, canvases, *a, **k):
    for c in canvases:
        digests["pool"].update(np.ascontiguousarray(c).tobytes())
    pool_init(self, canvases, *a, **k)

def batch_seen(*a, **k):  # runs in the batch thread
    out, boxes = augment(*a, **k)
    digests["batches"].update(out.numpy().tobytes())
    return out, boxes

mining.NegativePool.__init__, loop.augment_batch = pool_seen, batch_seen
rng = np.random.default_rng(0)
img = lambda: rng.integers(0, 255, (256, 320, 3), dtype=np.uint8)
items = [Item(img(), np.array([[60.0 + 8 * i, 50.0, 150.0 + 8 * i, 140.0]], np.float32)) for i in range(6)]
negs = [img() for _ in range(NEGATIVES)]
cfg = TrainConfig(input_size=(320, 256), steps=3, batch=4, crop=None, warmup_steps=1, paste_p=0.5, distract_p=0.5,
                  distractors=40, neg_fraction=0.25, mine_every=2, context=1, seed=3)
net, hist = train(items, [], cfg, progress=False, negatives=negs)
for v in net.state_dict().values():
    digests["weights"].update(v.detach().numpy().tobytes())
print(json.dumps({**{k: d.hexdigest() for k, d in digests.items()}, "step_loss": hist["step_loss"],
                  "rounds": hist["mining_rounds"]}))
"""


@needs_torch
def test_same_seed_gives_the_same_model_whatever_the_thread_count_and_hash_seed():
    """Two trainings with one seed give bit-identical weights and losses: one in a process with
    OMP_NUM_THREADS=1 and PYTHONHASHSEED=1 (as after a test that ran `padpose bench` in the pytest
    process, which sets OMP_NUM_THREADS), one with OMP_NUM_THREADS=2 and PYTHONHASHSEED=2. torch's
    float sums split by thread; `train` sets its thread count before its first draw (the pool's
    distractor canvases were built at the caller's count, so `make test` and the test alone trained
    different models)."""
    import json
    import subprocess
    import sys

    runs = []
    for threads, hseed in (("1", "1"), ("2", "2")):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), OMP_NUM_THREADS=threads, PYTHONHASHSEED=hseed)
        r = subprocess.run([sys.executable, "-c", _TINY_TRAINING.replace("NEGATIVES", "200")], capture_output=True,
                           text=True, timeout=300, env=env)
        assert r.returncode == 0, r.stderr[-2000:]
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    assert len(runs[0]["step_loss"]) == 3 and runs[0]["rounds"] == 1
    assert runs[0] == runs[1]


@needs_torch
def test_distractor_kinds_choose_what_the_bank_draws(tmp_path):
    """`--distract-kinds` / TrainConfig.distract_kinds: the CLI's names are the bank's; a bank of blank
    sheets has no ink; an unknown kind is a ValueError in the library and exit 2 on the CLI."""
    import subprocess
    import sys

    from padpose import cmd_train
    from padpose.train.mining import DISTRACTOR_KINDS, distractor_patch

    assert cmd_train.DISTRACTOR_KINDS is DISTRACTOR_KINDS and set(cmd_train.DEFAULT_DISTRACT_KINDS) <= set(DISTRACTOR_KINDS)
    rng = np.random.default_rng(4)
    for _ in range(10):
        col, _alpha = distractor_patch(rng, 40, kinds=("blank",))
        lum = col.astype(float).mean(axis=2)
        assert lum.max() - lum.min() < 30  # one sheet, no ink
    with pytest.raises(ValueError, match="ring_glyph"):
        distractor_patch(rng, 40, kinds=("nope",))
    r = subprocess.run([sys.executable, "-m", "padpose", "train", "--data", str(tmp_path / "d.yaml"), "--out",
                        str(tmp_path / "m.onnx"), "--distract-kinds", "ring,nope"], capture_output=True, text=True,
                       timeout=120, env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    assert r.returncode == 2 and "--distract-kinds" in r.stderr and "Traceback" not in r.stderr


HELIPAD_CHECK = Path(__file__).resolve().parents[1] / "tools" / "helipad_check" / "data.yaml"
SHORT_EPOCHS = 12  # the short schedule of the test below (the default: 3000 steps)
# measured (252 steps; the same model on every run: test_same_seed_gives_the_same_model_whatever_the_thread_count...),
# the shared 2-core VM, the defaults (--distract 0.25): its own threshold 0.866 (the best of 3026 pad-free val frames
# scored 0.846) passes no pad of the video and 1 of the 776 pad-free frames (0 TP, 0 FP, 82 FN); at the val split's
# best-F1 threshold 0.75: F1 0.365 (19 TP, 3 FP, 63 FN), 24.5 per 1000 (19 in 776). The schedule is too short to be
# stable against the last bit of a float: with --distract 0.5 the pool built at two torch threads instead of one
# gave F1 0.576 and 73.5 per 1000 against 0.262 and 23.2
SHORT_OWN_FP_MAX = 2  # of the 776 pad-free frames, at the model's own threshold
SHORT_VAL_F1 = 0.2  # at the val best-F1 threshold
SHORT_VAL_FP_PER_1000 = 50.0


@needs_torch
@pytest.mark.skipif(not (HELIPAD_CHECK.parent / "../../../shared/data/helipad-frames/images").is_dir(),
                    reason="../shared/data/helipad-frames not found beside the repository (tools/helipad_check "
                           "lists its images from there)")
def test_short_schedule_generalises_to_the_held_out_video(tmp_path):
    """`padpose train` with its defaults but a short schedule, on tools/helipad_check/data.yaml (split
    by video/scene: train photos img_001-160 + video 125848, threshold on photos img_161-229), then
    `--evaluate` on video 20190926_125935, which nothing was trained or tuned on, and on the pad-free
    chessboard photos and windows of the test frames clear of the pad: at the model's own threshold
    (set clear of about 3000 pad-free val frames) and at the val pads' best-F1 threshold."""
    import json
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    model = tmp_path / "helipad.onnx"
    r = subprocess.run([sys.executable, "-m", "padpose", "train", "--data", str(HELIPAD_CHECK), "--out", str(model),
                        "--epochs", str(SHORT_EPOCHS), "--time-limit", "0", "--json"],
                       capture_output=True, text=True, timeout=900, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    trained = json.loads(r.stdout)
    assert trained["pad_free_frames"] >= 3000
    assert trained["score_threshold"] == pytest.approx(max(trained["best_f1_threshold"], trained["pad_free_threshold"]))

    def evaluate(*extra):
        r = subprocess.run([sys.executable, "-m", "padpose", "train", "--evaluate", str(model), "--data",
                            str(HELIPAD_CHECK), "--json", *extra], capture_output=True, text=True, timeout=300, env=env)
        assert r.returncode == 0, r.stderr[-2000:]
        return json.loads(r.stdout)

    own = evaluate()
    at_f1 = evaluate("--score", str(trained["best_f1_threshold"]))
    video = at_f1["groups"]["helipad-frames/20190926_125935"]
    print(json.dumps({"trained": trained, "own": [own["groups"], own["pad_free"]], "video_at_f1": video,
                      "pad_free_at_f1": at_f1["pad_free"]}))
    assert video["images"] == 82 and video["pads"] == 82
    assert own["groups"]["chessboard-left/left"]["pads"] == 0
    assert own["pad_free"]["frames"] >= 700
    assert own["pad_free"]["fp"] <= SHORT_OWN_FP_MAX, own["pad_free"]
    assert video["f1"] >= SHORT_VAL_F1, video
    assert at_f1["pad_free"]["fp_per_1000"] <= SHORT_VAL_FP_PER_1000, at_f1["pad_free"]
